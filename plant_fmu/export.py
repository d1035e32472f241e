"""``hil fmu export``: the installed FMUs of one FMI version, each with its ``sources/``,
copied to a folder."""

from __future__ import annotations

import shutil
from pathlib import Path

from plant_fmu.plants import PLANTS


def export(out_dir: str | Path, fmi_version: int = 2) -> list[Path]:
    """Copy ``<model>.fmu`` of every plant, FMI version 2 or 3, into ``out_dir`` (created);
    the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy(p.fmu(fmi_version), out / f"{p.model}.fmu")) for p in PLANTS.values()]
