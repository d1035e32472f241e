"""Reference tables drawn from the packages' own tables: the bundled configs, the FMU
parameters (``model.toml``), the campaign file's keys and the log's topics."""

from __future__ import annotations

import tomllib

from hil_configs import CAMPAIGNS, DIRECTORY
from io_bridge.campaign.spec import DRAW_FIELDS, FIELDS
from io_bridge.config.docs import fields_markdown
from io_bridge.log.topics import METADATA, TOPICS
from plant_fmu import PLANTS
from plant_fmu.variables import load


def _cell(text) -> str:
    return str(text).replace("|", "\\|")


def bundled_configs_markdown() -> str:
    """Every bundled run config (``hil run NAME``) with its plant, controller, I/O preset and description."""
    out = ["| name | plant | controller | I/O | description |", "|---|---|---|---|---|"]
    for path in sorted(DIRECTORY.glob("*.toml")):
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
        if "name" not in raw:
            out.append(f"| `{path.stem}` | | | | an overlay for `--overlay`: {_cell(raw.get('description', ''))} |")
            continue
        out.append(f"| `{path.stem}` | {raw['plant']['model']} | `{raw['controller']['name']}` "
                   f"| {raw.get('io', {}).get('preset', 'microlabbox')} | {_cell(raw.get('description', ''))} |")
    return "\n".join(out) + "\n"


def bundled_campaigns_markdown() -> str:
    """Every bundled campaign (``hil campaign NAME``) and its description."""
    out = ["| name | description |", "|---|---|"]
    for path in sorted(CAMPAIGNS.glob("*.toml")):
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
        out.append(f"| `{path.stem}` | {_cell(raw.get('description', ''))} |")
    return "\n".join(out) + "\n"


def _start(group) -> str:
    values = [v.start for v in group]
    shown = [str(v).lower() if isinstance(v, bool) else f"{v:g}" if isinstance(v, float) else str(v) for v in values]
    return shown[0] if len(shown) == 1 else "[" + ", ".join(shown) + "]"


def fmu_parameters_markdown() -> str:
    """A table per plant of every FMU parameter (``plant.parameters.NAME``): default, unit
    and meaning, from the plant's ``model.toml``."""
    out = []
    for plant in PLANTS.values():
        table = load(plant.folder)
        out += [f"### {plant.model}", "", table.description + ".", "",
                "| `plant.parameters.` | default | unit | meaning |", "|---|---|---|---|"]
        for group in table.arrays():
            v = group[0]
            if v.section != "parameter":
                continue
            meaning = v.description
            if v.enum:
                items = table.enums[v.enum]
                meaning += " (items: " + ", ".join(f"{n} `{i}`" for n, i in enumerate(items, 1)) + ")"
            start = table.enums[v.enum][v.start - 1] if v.enum else _start(group)
            out.append(f"| `{v.base}` | `{start}` | {v.unit or ''} | {_cell(meaning)} |")
        out.append("")
    return "\n".join(out)


def campaign_keys_markdown() -> str:
    """The keys of a campaign file (``io_bridge/campaign/spec.py``)."""
    return fields_markdown(FIELDS.items()) + "\n" + fields_markdown((f"draw.{k}", f) for k, f in DRAW_FIELDS.items())


def topics_markdown() -> str:
    """The log's topics: message type per plant, rate, content."""
    out = ["| topic | Stewart | arm | written | holds |", "|---|---|---|---|---|"]
    for t in TOPICS:
        types = [f"`{t.schemas[k]}`" if k in t.schemas else "-" for k in ("stewart", "arm")]
        out.append(f"| `{t.name}` | {types[0]} | {types[1]} | {t.rate} | {_cell(t.holds)} |")
    return "\n".join(out) + "\n"


def metadata_markdown() -> str:
    out = ["| record | holds |", "|---|---|"]
    out += [f"| `{name}` | {_cell(text)} |" for name, text in METADATA.items()]
    return "\n".join(out) + "\n"
