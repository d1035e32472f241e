"""The plant FMUs (FMI 2.0, Co-Simulation and Model Exchange), compiled from C at install.

``fmu_path(name)`` gives the installed ``.fmu``; ``plant_fmu.build`` rebuilds them.
"""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
BUILD_DIR = PACKAGE_DIR / "build"
MODELS = ("StewartHydraulic", "PlanarArm2DOF")


def fmu_path(model: str) -> Path:
    """Path of the built ``<model>.fmu``; raises FileNotFoundError if it was not built."""
    if model not in MODELS:
        raise ValueError(f"unknown plant model {model!r}; choose one of {', '.join(MODELS)}")
    path = BUILD_DIR / f"{model}.fmu"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: install the project (pip install -e .) "
                                "or run `python -m plant_fmu.build`")
    return path
