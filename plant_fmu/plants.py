"""The plants of this package, one row each: every other module looks a plant up here.

A plant is named by its FMI model name (``"StewartHydraulic"``, as in a run config's
``plant.model``) or by its short kind (``"stewart"``, as controllers and the wire protocol
name it).  Its sources live in ``plant_fmu/<folder>/``: ``model.toml`` (the variable table),
``model.c`` (the C model of the FMU) and the Python physics written from the same equations
(docs/models/).
"""

from __future__ import annotations

import platform
from dataclasses import dataclass
from pathlib import Path

from plant_fmu.params import ArmParams, StewartParams
from plant_fmu.variables import PACKAGE_DIR

BUILD_DIR = PACKAGE_DIR / "build"
FMI_VERSIONS = (2, 3)
SHARED_LIBRARY_SUFFIX = {"Linux": ".so", "Darwin": ".dylib", "Windows": ".dll"}[platform.system()]


def fmu_dir(root: Path, fmi_version: int) -> Path:
    """Where the FMUs of an FMI version live under a build folder: FMI 2.0 in it, 3.0 in fmi3/."""
    return root if fmi_version == 2 else root / "fmi3"


@dataclass(frozen=True)
class Plant:
    """One plant: its names, its FMU input and its Python parameter set."""

    model: str  # FMI model name and model identifier
    kind: str  # short name: "stewart" | "arm"
    folder: str  # plant_fmu/<folder>/ holds model.toml, model.c and the Python physics
    input: str  # the FMU's input array: valve voltages [V] or joint torques [N m]
    channels: int  # elements of that input, and command channels of a controller
    params: type  # the parameter dataclass read from model.toml (StewartParams, ArmParams)

    @property
    def directory(self) -> Path:
        return PACKAGE_DIR / self.folder

    def fmu(self, fmi_version: int = 2) -> Path:
        """The built ``<model>.fmu`` of FMI version 2 or 3; FileNotFoundError if it was not built."""
        if fmi_version not in FMI_VERSIONS:
            raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
        path = fmu_dir(BUILD_DIR, fmi_version) / f"{self.model}.fmu"
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: install the project (pip install .) "
                                    "or run `python -m plant_fmu.build`")
        return path


PLANTS = {
    "StewartHydraulic": Plant("StewartHydraulic", "stewart", "stewart", "valve_voltage", 6, StewartParams),
    "PlanarArm2DOF": Plant("PlanarArm2DOF", "arm", "arm", "torque", 2, ArmParams),
}
KINDS = {p.kind: p for p in PLANTS.values()}


def plant(name: str) -> Plant:
    """The plant of model name ``name`` ("StewartHydraulic") or of kind ``name`` ("stewart")."""
    found = PLANTS.get(name) or KINDS.get(name)
    if found is None:
        raise ValueError(f"unknown plant {name!r}; one of {', '.join([*PLANTS, *KINDS])}")
    return found
