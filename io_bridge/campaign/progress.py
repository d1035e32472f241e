"""The campaign's progress bar: runs done / failed / ETA, on stderr."""

from __future__ import annotations

import math
import sys

WIDTH = 20


def progress_line(done: int, failed: int, total: int, elapsed: float) -> str:
    """``[##########..........] 7/14 runs, 1 failed, ETA 2m10s``: ``elapsed`` [s] since the
    first run started; the ETA from the mean time per finished run."""
    filled = WIDTH * done // total if total else WIDTH
    eta = elapsed / done * (total - done) if done else math.nan
    eta_text = "?" if math.isnan(eta) else f"{int(eta // 60)}m{int(eta % 60):02d}s"
    return f"[{'#' * filled}{'.' * (WIDTH - filled)}] {done}/{total} runs, {failed} failed, ETA {eta_text}"


def show_progress(done: int, failed: int, total: int, elapsed: float) -> None:
    """The bar, redrawn in place on a terminal, one line per finished run otherwise."""
    line = progress_line(done, failed, total, elapsed)
    if sys.stderr.isatty():
        print(f"\r{line}", end="\n" if done == total else "", file=sys.stderr, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)
