"""The bundled run configurations (``<name>.toml``), campaigns (``campaigns/<name>.toml``),
the arm's bundled identification (``arm_identification.json``) and the example of a user's
FMU (``fmus/dc_motor.py``, packaged into ``fmus/DCMotor.fmu`` at install), shipped as package data:
``hil run stewart_pi_traj1_ideal`` and ``hil campaign stewart_payload`` find them by name
from any directory."""

from __future__ import annotations

from pathlib import Path

DIRECTORY = Path(__file__).resolve().parent
ARM_IDENTIFICATION = DIRECTORY / "arm_identification.json"
CAMPAIGNS = DIRECTORY / "campaigns"


def names() -> list[str]:
    """The names of the bundled configs."""
    return sorted(p.stem for p in DIRECTORY.glob("*.toml"))


def bundled(name: str) -> Path:
    """The bundled config ``name`` (with or without ``.toml``); LookupError naming the others."""
    path = DIRECTORY / (name if name.endswith(".toml") else f"{name}.toml")
    if not path.is_file():
        raise LookupError(f"no bundled config {name!r}; bundled: {', '.join(names())}")
    return path


def bundled_campaign(name: str) -> Path:
    """The bundled campaign ``name`` (with or without ``.toml``); LookupError naming the others."""
    path = CAMPAIGNS / (name if name.endswith(".toml") else f"{name}.toml")
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in CAMPAIGNS.glob("*.toml")))
        raise LookupError(f"no bundled campaign {name!r}; bundled: {known}")
    return path
