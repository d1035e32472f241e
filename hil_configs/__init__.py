"""The bundled run configurations (``<name>.toml``) and the arm's bundled identification
(``arm_identification.json``), shipped as package data: ``hil run stewart_pi_traj1_ideal``
finds a bundled config by name from any directory."""

from __future__ import annotations

from pathlib import Path

DIRECTORY = Path(__file__).resolve().parent
ARM_IDENTIFICATION = DIRECTORY / "arm_identification.json"


def names() -> list[str]:
    """The names of the bundled configs."""
    return sorted(p.stem for p in DIRECTORY.glob("*.toml"))


def bundled(name: str) -> Path:
    """The bundled config ``name`` (with or without ``.toml``); LookupError naming the others."""
    path = DIRECTORY / (name if name.endswith(".toml") else f"{name}.toml")
    if not path.is_file():
        raise LookupError(f"no bundled config {name!r}; bundled: {', '.join(names())}")
    return path
