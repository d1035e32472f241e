"""Markdown tables of every configuration key (``python -m io_bridge.config.docs``; the
documentation's configuration reference shows them): the run schema and both plants' I/O
settings."""

from __future__ import annotations

from controller_service.settings import Field
from io_bridge.config.schema import SCHEMA, Table
from io_bridge.config.toml import toml_literal
from controller_service.microlabbox import settings as io_settings
from plant_fmu import PLANTS


def iter_fields(table: Table = SCHEMA, prefix: str = ""):
    """(dotted key, Field) for every fixed key of the schema, in order."""
    for name, spec in table.fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if isinstance(spec, Table):
            yield from iter_fields(spec, key)
        else:
            yield key, spec


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _doc_default(f: Field) -> str:
    if f.required:
        return "**required**"
    if f.default_doc:
        return f.default_doc
    if f.default is None:
        return "none"
    if f.default is None:
        return "none"
    return f"`{toml_literal(f.default, exact=False)}`"


def _doc_allowed(f: Field) -> str:
    parts = []
    if f.choices:
        parts.append(" \\| ".join(f'`"{c}"`' for c in f.choices))
    if f.kind == "floats" and f.length:
        parts.append(f"{f.length} numbers")
    for op, lim in (("> ", f.gt), (">= ", f.ge), ("<= ", f.le)):
        if lim is not None:
            parts.append(f"{op}{lim:g}")
    if f.when == ("plant.model", (None,)):
        parts.append("only for plant.fmu")
    elif f.when:
        parts.append(f"only for {f.when[0]} = " + " \\| ".join(f.when[1]))
    if not parts:
        parts.append({"str": "string", "strs": "list of strings", "params": "table", "table": "table",
                      "int": "integer", "float": "number", "bool": "bool"}.get(f.kind, f.kind))
    return ", ".join(parts)


def fields_markdown(fields) -> str:
    """A table of ``(dotted key, Field)`` pairs: default, allowed values, unit, meaning."""
    lines = ["| key | default | allowed | unit | meaning |", "|---|---|---|---|---|"]
    for key, f in fields:
        lines.append(f"| `{key}` | {_doc_default(f)} | {_doc_allowed(f)} | {f.unit} | {_cell(f.doc)} |")
    return "\n".join(lines) + "\n"


def schema_markdown() -> str:
    """Markdown tables of every key (run schema and both plants' I/O settings)."""
    lines = fields_markdown(iter_fields()).splitlines()
    for title, kind in ((p.model, p.kind) for p in PLANTS.values()):
        lines += ["", f"### `[io]` settings for {title}", "",
                  "| key | ideal | microlabbox | unit | meaning |", "|---|---|---|---|---|"]
        for key, st in io_settings.SETTINGS[kind].items():
            vals = [f"`{toml_literal(io_settings.PRESETS[kind][preset][key], exact=False)}`" for preset in ("ideal", "microlabbox")]
            lines.append(f"| `io.{key}` | {vals[0]} | {vals[1]} | {st.unit} | {_cell(st.doc)} |")
    return "\n".join(lines) + "\n"


def channel_keys_markdown() -> str:
    """The keys of a user FMU's channel tables, ``[[io.sensor]]`` and ``[[io.actuator]]`` (with
    each preset's defaults), ``[[reference.signal]]``, and the pid controller's loops."""
    from controller_service.controllers.pid import LOOP_DOCS
    from io_bridge.config.schema import SIGNAL

    lines = []
    for role, title in (("sensor", "[[io.sensor]]"), ("actuator", "[[io.actuator]]")):
        lines += ["", f"### `{title}`", "", "| key | ideal | microlabbox | unit | meaning |", "|---|---|---|---|---|"]
        for key, f in io_settings.CHANNEL_FIELDS[role].items():
            vals = [_doc_default(f) if key not in io_settings.CHANNEL_PRESETS[p][role] else
                    f"`{toml_literal(io_settings.CHANNEL_PRESETS[p][role][key], exact=False)}`"
                    for p in ("ideal", "microlabbox")]
            lines.append(f"| `{key}` | {vals[0]} | {vals[1]} | {f.unit} | {_cell(f.doc)} |")
    lines += ["", "### `[[reference.signal]]`", "", "| key | default | kinds | unit | meaning |",
              "|---|---|---|---|---|"]
    for key, (f, kinds) in SIGNAL.items():
        lines.append(f"| `{key}` | {_doc_default(f)} | {', '.join(kinds)} | {f.unit} | {_cell(f.doc)} |")
    lines += ["", "### `[[controller.parameters.loop]]` (controller `pid`)", "", "| key | default | unit | meaning |",
              "|---|---|---|---|"]
    for key, (default, unit, doc) in LOOP_DOCS.items():
        lines.append(f"| `{key}` | {default} | {unit} | {_cell(doc)} |")
    return "\n".join(lines).lstrip("\n") + "\n"


def fault_and_check_keys_markdown() -> str:
    """The keys of ``[[fault]]`` and ``[[check]]`` tables."""
    from io_bridge.config import checks, faults

    lines = ["### `[[fault]]`", "", *fields_markdown(faults.FIELDS.items()).splitlines(), "",
             "What each kind needs besides `kind` and `start`:", "",
             "| kind | keys |", "|---|---|"]
    lines += [f"| `{kind}` | {', '.join(f'`{k}`' for k in need) or 'none'} |" for kind, need in faults.NEEDS.items()]
    lines += ["", "### `[[check]]`", "", *fields_markdown(checks.FIELDS.items()).splitlines()]
    return "\n".join(lines) + "\n"


def schedule_keys_markdown() -> str:
    """The keys of ``[[schedule]]`` tables and of their ``swap``."""
    from io_bridge.config import schedule

    return "\n".join(["### `[[schedule]]`", "", *fields_markdown(schedule.FIELDS.items()).splitlines(), "",
                      "### `[[schedule]]`'s `swap`", "", *fields_markdown(schedule.SWAP_FIELDS.items()).splitlines()]) + "\n"


if __name__ == "__main__":
    print(schema_markdown(), end="")
