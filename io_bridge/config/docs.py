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
    if f.when:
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


if __name__ == "__main__":
    print(schema_markdown(), end="")
