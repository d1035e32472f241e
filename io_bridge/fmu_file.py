"""What an FMU file declares, read with fmpy before anything runs: its FMI version, whether it
has Co-Simulation and a binary for this platform, and its variables as scalar elements named
as in its own modelDescription notation (``w``; ``y[2]``, 1-based, for an element of an FMI 3.0
array, ``M[2,1]`` for a matrix; an FMI 2.0 scalar keeps its name, ``valve_voltage[3]``).

Array sizes come from the FMU's dimensions: a fixed ``start``, or a structural parameter
(FMI 3.0), at the value the run configures or else at its start value.  Every problem is a
:class:`PlantFileError` that names the file and what is wrong, in one line.
"""

from __future__ import annotations

import itertools
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import fmpy
from fmpy import read_model_description, supported_platforms

from controller_service.settings import did_you_mean
from io_bridge.errors import HilError

REAL_TYPES = ("Real", "Float64")  # FMI 2.0, FMI 3.0


class PlantFileError(HilError):
    """An FMU file that cannot be a plant: the message names the file and why."""


@dataclass(frozen=True)
class Element:
    """One scalar of an FMU variable: the variable itself, or one element of an FMI 3.0 array."""

    name: str  # as the config writes it: "w", "y[2]"
    variable: str  # the FMU variable's name
    index: int  # 0-based position in the variable's values (row-major), 0 for a scalar
    causality: str
    variability: str
    type: str
    unit: str
    value_reference: int

    @property
    def real(self) -> bool:
        return self.type in REAL_TYPES


def _indices(shape: tuple[int, ...]) -> list[str]:
    """'[i]' or '[i,j]' (1-based) of every element of an array of ``shape``, row-major."""
    return ["[" + ",".join(str(i + 1) for i in index) + "]" for index in itertools.product(*map(range, shape))]


class FmuFile:
    """The declarations of the FMU at ``path``; ``structural``: structural parameter values
    the run sets (name -> int), which size the arrays that refer to them."""

    def __init__(self, path: str | Path, structural: Mapping[str, object] | None = None, _description=None):
        self.path = Path(path)
        self.description = _description or _read(self.path)
        md = self.description
        self.fmi_version = int(md.fmiVersion[0])
        self.model_name = md.modelName
        if md.coSimulation is None:
            kinds = "Model Exchange only" if md.modelExchange is not None else "no interface type"
            raise PlantFileError(f"{self.path}: the FMU has {kinds}; hil steps Co-Simulation FMUs (export it for "
                                 "Co-Simulation, or with a solver inside)")
        platforms = supported_platforms(str(self.path))
        if fmpy.platform not in platforms:
            has = ", ".join(platforms) or "none"
            raise PlantFileError(f"{self.path}: the FMU has no binary for this platform ({fmpy.platform}); "
                                 f"it has: {has}")
        self.variables = {v.name: v for v in md.modelVariables}
        self.sizes = self._sizes(structural or {})
        self.elements: dict[str, Element] = {}
        for v in md.modelVariables:
            shape = self.sizes.get(v.name, ())
            names = [v.name] if not shape else [v.name + i for i in _indices(shape)]
            for k, name in enumerate(names):
                self.elements[name] = Element(name, v.name, k, v.causality, v.variability, v.type,
                                              _unit(v), v.valueReference)

    def _sizes(self, structural: Mapping[str, object]) -> dict[str, tuple[int, ...]]:
        """The shape of every FMI 3.0 array variable, with the configured structural values."""
        by_reference = {v.valueReference: v for v in self.description.modelVariables}
        shapes = {}
        for v in self.description.modelVariables:
            if not v.dimensions:
                continue
            shape = []
            for d in v.dimensions:
                if d.start is not None:
                    shape.append(int(d.start))
                    continue
                size_var = d.variable or by_reference.get(d.valueReference)
                value = structural.get(size_var.name, size_var.start)
                shape.append(int(value))
            shapes[v.name] = tuple(shape)
        return shapes

    def resized(self, structural: Mapping[str, object]) -> "FmuFile":
        """The same FMU with its arrays sized by these structural parameter values."""
        return FmuFile(self.path, structural, _description=self.description)

    def size(self, variable: str) -> int:
        """The number of values of ``variable`` (1 for a scalar)."""
        n = 1
        for d in self.sizes.get(variable, ()):
            n *= d
        return n

    def element(self, name: str) -> Element:
        """The element ``name``; LookupError naming the close matches (or the array's range)."""
        found = self.elements.get(name)
        if found is not None:
            return found
        base = name.split("[", 1)[0]
        if "[" in name and base in self.sizes:
            raise LookupError(f"{name!r} is out of range: {base} has {self.size(base)} elements "
                              f"({base}{_indices(self.sizes[base])[0]} .. {base}{_indices(self.sizes[base])[-1]})")
        hint = did_you_mean(name, self.elements)
        raise LookupError(f"no variable {name!r} in {self.path.name}" + (f"; {hint}" if hint else ""))

    def of_causality(self, *causalities: str) -> list[Element]:
        return [e for e in self.elements.values() if e.causality in causalities]

    def parameter_names(self) -> set[str]:
        """Every name ``[plant.parameters]`` may set: parameters and structural parameters, as
        whole variables and as elements."""
        kinds = ("parameter", "structuralParameter")
        return {e.name for e in self.of_causality(*kinds)} | {e.variable for e in self.of_causality(*kinds)}


def _unit(v) -> str:
    unit = getattr(v, "unit", None) or (v.declaredType.unit if getattr(v, "declaredType", None) is not None
                                         and getattr(v.declaredType, "unit", None) else "")
    return unit or ""


def _read(path: Path):
    if not path.exists():
        raise PlantFileError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise PlantFileError(f"{path}: not an FMU (an FMU is a zip archive with a modelDescription.xml)")
    with zipfile.ZipFile(path) as z:
        if "modelDescription.xml" not in z.namelist():
            raise PlantFileError(f"{path}: not an FMU (the archive has no modelDescription.xml)")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises several types for a broken description
        raise PlantFileError(f"{path}: not an FMU (its modelDescription.xml does not read: {exc})") from None
