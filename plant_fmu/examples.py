"""The bundled example FMUs of a user's kind: Python models packaged as Co-Simulation FMUs by
pythonfmu, a third-party exporter, at install (``setup.py``), as a user brings theirs.

    python -m plant_fmu.examples SOURCE_DIR [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

#: FMU model name -> the Python script that defines it (in the examples' folder, hil_configs/fmus/)
EXAMPLES = {"DCMotor": "dc_motor.py"}


def build_examples(source_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Package every example of ``source_dir`` into ``out_dir`` (default: beside its script)."""
    from pythonfmu.builder import FmuBuilder

    out = []
    for model, script in EXAMPLES.items():
        dest = Path(out_dir or source_dir)
        dest.mkdir(parents=True, exist_ok=True)
        out.append(Path(FmuBuilder.build_FMU(Path(source_dir) / script, dest=dest)))
    return out


if __name__ == "__main__":
    for path in build_examples(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None):
        print(path)
