"""Build the CT controller's compiled tick at install (setup.py), as the FMUs are built:
ct.c with plant_fmu/stewart/platform.c and friction.c into ``build/libstewart_ct.so`` with the
machine's C compiler, -ffp-contract=off so that no fused multiply-add separates it from numpy.

    python -m controller_service.controllers.native.build [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from plant_fmu.plants import SHARED_LIBRARY_SUFFIX
from plant_fmu.variables import PACKAGE_DIR

HERE = Path(__file__).parent
PLATFORM_DIR = PACKAGE_DIR / "stewart"  # platform.c / .h and friction.c / .h, shared with the FMU
LIBRARY = f"libstewart_ct{SHARED_LIBRARY_SUFFIX}"
BUILD_DIR = HERE / "build"


def build(out_dir: Path = BUILD_DIR) -> Path:
    """Compile the library into ``out_dir`` and return its path."""
    from plant_fmu.build import install_shared_library  # the compiler's machinery: not for ctwork.py's import

    return install_shared_library(PLATFORM_DIR, out_dir / LIBRARY, ["platform.c", "friction.c", str(HERE / "ct.c")],
                                  flags=("-ffp-contract=off",))


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else BUILD_DIR))
