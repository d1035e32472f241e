"""Build the compiled I/O chain (``io_chain.c``) into a shared library with the machine's C
compiler; ``setup.py`` runs it at install, like the plant FMUs.

    python -m controller_service.microlabbox.build [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from plant_fmu.plants import SHARED_LIBRARY_SUFFIX

SOURCE = Path(__file__).parent / "io_chain.c"
LIBRARY_NAME = f"libio_chain{SHARED_LIBRARY_SUFFIX}"
BUILD_DIR = Path(__file__).parent / "build"
LIBRARY = BUILD_DIR / LIBRARY_NAME  # where compiled.py loads it from


def build(out_dir: Path = BUILD_DIR) -> Path:
    """Compile ``io_chain.c`` into ``out_dir/libio_chain.so`` and return its path.

    ``-ffp-contract=off``: no fused multiply-adds, so that every operation rounds as numpy's
    does and the chain equals the numpy reference bit for bit."""
    from plant_fmu.build import install_shared_library  # the compiler's machinery: not for compiled.py's import

    return install_shared_library(SOURCE.parent, out_dir / LIBRARY_NAME, [SOURCE.name], flags=("-ffp-contract=off",))


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else BUILD_DIR))
