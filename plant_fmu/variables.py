"""The variable table of a plant FMU, read from its ``model.toml`` (the one reader of those files).

One table per model gives every FMI variable once; ``build.py`` writes both the
``modelDescription.xml`` and the C header ``model_variables.h`` from it, and the Python
parameter sets (``params.py``) read their defaults from it, so no number is written twice.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent

# FMI causality and variability of each section of model.toml; a parameter entry may say
# `variability = "tunable"` (a Real parameter the importer may set between steps)
SECTIONS = {
    "parameter": ("parameter", "fixed"),
    "input": ("input", "continuous"),
    "state": (None, "continuous"),  # causality given per state (output or local)
    "output": ("output", "continuous"),
    "local": ("local", "continuous"),
}


@dataclass
class Variable:
    """One scalar FMI variable (an element of an array variable is one Variable)."""

    name: str  # FMI name, e.g. "leg_length[3]"
    base: str  # array name, e.g. "leg_length"
    element: int  # 0-based index in the array (0 for scalars)
    type: str  # Real, Integer, Boolean, Enumeration
    causality: str
    variability: str
    start: float | int | bool | None
    unit: str | None
    description: str
    section: str
    enum: str | None = None  # declared enumeration type of an Enumeration variable
    vr: int = -1
    index: int = -1  # 1-based position in ModelVariables
    derivative_of: str | None = None  # name of the state this is the derivative of
    nominal: float = 1.0  # typical magnitude of a state (FMI nominal), in its unit
    size: int | None = None  # elements of the array variable (None: a scalar)
    depends: list[str] = field(default_factory=list)  # an output's knowns: "x" all of x, "x[i]" its own element


@dataclass
class ModelTable:
    name: str
    description: str
    guid: str
    variables: list[Variable]
    enums: dict[str, list[str]] = field(default_factory=dict)

    def by_name(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def states(self) -> list[Variable]:
        return [v for v in self.variables if v.section == "state"]

    def arrays(self) -> list[list[Variable]]:
        """The variables as FMI 3.0 has them: each array (or scalar) once, its elements in order."""
        out: list[list[Variable]] = []
        for v in self.variables:
            if v.element == 0:
                out.append([])
            out[-1].append(v)
        return out

    def dependencies(self, v: Variable) -> list[Variable]:
        """The known variables (states) that output element ``v`` depends on, in table order."""
        known = []
        for d in v.depends:
            if d.endswith("[i]"):
                known.append(self.by_name(f"{d[:-3]}[{v.element + 1}]"))
            else:
                known += [k for k in self.variables if k.base == d]
        return sorted(known, key=lambda k: k.index)


def _depends(entry: dict, section: str, name: str) -> list[str]:
    """The states an output depends on, as model.toml gives them; a state that is an output
    depends on itself."""
    if section == "state" and entry.get("causality") == "output":
        return [f"{entry['name']}[i]" if "size" in entry else entry["name"]]
    return list(entry.get("depends", []))


def _parameter_variability(entry: dict, vtype: str) -> str:
    """"fixed" (the default) or "tunable", as the entry says; only a Real can be tunable."""
    variability = entry.get("variability", "fixed")
    if variability not in ("fixed", "tunable"):
        raise ValueError(f"parameter {entry['name']}: variability must be \"fixed\" or \"tunable\", "
                         f"got {variability!r}")
    if variability == "tunable" and vtype != "Real":
        raise ValueError(f"parameter {entry['name']}: only a Real parameter can be tunable, not a {vtype}")
    return variability


def _expand(entry: dict, section: str) -> list[Variable]:
    size = entry.get("size")
    vtype = entry.get("type", "Real")
    causality, variability = SECTIONS[section]
    if section == "state":
        causality = entry.get("causality", "local")
    if section == "parameter":
        variability = _parameter_variability(entry, vtype)
    start = entry.get("start")
    unit = entry.get("unit")
    if unit and "|" in unit:  # mixed units (pose: m and rad) are named in the description
        unit = None
    names = [entry["name"]] if size is None else [f"{entry['name']}[{i + 1}]" for i in range(size)]
    out = []
    for i, name in enumerate(names):
        s = start[i] if isinstance(start, list) else start
        out.append(
            Variable(
                name=name,
                base=entry["name"],
                element=i,
                type=vtype,
                causality=causality,
                variability="discrete" if vtype != "Real" and variability == "continuous" else variability,
                start=s,
                unit=unit,
                description=entry.get("description", ""),
                section=section,
                enum=entry.get("enum"),
                nominal=float(entry.get("nominal", 1.0)),
                size=size,
                depends=_depends(entry, section, name),
            )
        )
    return out


@functools.lru_cache(maxsize=None)
def model_toml(folder: str) -> dict:
    """The parsed ``plant_fmu/<folder>/model.toml`` (read once; callers must not modify it)."""
    return tomllib.loads((PACKAGE_DIR / folder / "model.toml").read_text(encoding="utf-8"))


def load(folder: str) -> ModelTable:
    """The variable table of the plant in ``plant_fmu/<folder>/`` ("stewart" or "arm")."""
    raw = model_toml(folder)
    variables: list[Variable] = []
    for section in SECTIONS:
        for entry in raw.get(section, []):
            variables.extend(_expand(entry, section))
    # value references: one numbering per FMI base type (Enumeration shares Integer's)
    counters: dict[str, int] = {}
    for i, v in enumerate(variables):
        kind = "Integer" if v.type == "Enumeration" else v.type
        v.vr = counters.get(kind, 0)
        counters[kind] = v.vr + 1
        v.index = i + 1
    table = ModelTable(
        name=raw["model"]["name"],
        description=raw["model"]["description"],
        guid=raw["model"]["guid"],
        variables=variables,
        enums={e["name"]: e["items"] for e in raw.get("enum", [])},
    )
    for entry in raw.get("state", []):
        for i in range(entry.get("size", 1)):
            suffix = f"[{i + 1}]" if "size" in entry else ""
            table.by_name(entry["derivative"] + suffix).derivative_of = entry["name"] + suffix
    return table
