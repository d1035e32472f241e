"""``hil fmu export``: the installed FMUs, each with its ``sources/``, copied to a folder."""

from __future__ import annotations

import shutil
from pathlib import Path

from plant_fmu.plants import PLANTS


def export(out_dir: str | Path) -> list[Path]:
    """Copy ``<model>.fmu`` of every plant into ``out_dir`` (created); the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy(p.fmu(), out / f"{p.model}.fmu")) for p in PLANTS.values()]
