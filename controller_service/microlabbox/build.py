"""Build the compiled I/O chain (``io_chain.c``) into a shared library with the machine's C
compiler; ``setup.py`` runs it at install, like the plant FMUs.

    python -m controller_service.microlabbox.build [OUT_DIR]
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

SOURCE = Path(__file__).parent / "io_chain.c"
LIBRARY_NAME = "libio_chain" + {"Linux": ".so", "Darwin": ".dylib", "Windows": ".dll"}[platform.system()]
BUILD_DIR = Path(__file__).parent / "build"
LIBRARY = BUILD_DIR / LIBRARY_NAME  # where compiled.py loads it from


def build(out_dir: Path = BUILD_DIR, cc: str | None = None) -> Path:
    """Compile ``io_chain.c`` into ``out_dir/libio_chain.so`` and return its path.

    ``-ffp-contract=off``: no fused multiply-adds, so that every operation rounds as numpy's
    does and the chain equals the numpy reference bit for bit."""
    cc = cc or os.environ.get("CC", "cc")
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / LIBRARY_NAME
    partial = out.with_name(out.name + ".partial")  # replaced in one step: running processes keep theirs
    cmd = [cc, "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-ffp-contract=off",
           str(SOURCE), "-o", str(partial), "-lm"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"compiling {out.name} failed:\n{' '.join(cmd)}\n{result.stderr}")
    partial.replace(out)
    return out


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else BUILD_DIR))
