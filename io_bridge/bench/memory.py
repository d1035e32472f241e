"""``hil bench memory``: peak RSS of a long lockstep run (Stewart PI, Trajectory 1, ideal I/O)
-- the bridge (this process) and the controller (its child) -- and of each reader of its log
(``hil metrics``, ``compare``, ``review``, ``report``), each in a process of its own."""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from hil_configs import bundled
from io_bridge.run.machine import machine, rss_mb
from io_bridge.errors import ExperimentError
from io_bridge.run.launch import run

#: a reader in a fresh process: run ``hil ARGS`` and print its own peak RSS [kB] last
READER = ("import resource, sys; from io_bridge.cli import main; code = main(sys.argv[1:]); "
          "print('PEAK_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(code)")
BOUND_MB = 300.0  # every process of a 1 h run and every reader within this


def _reader_peak_mb(args: list[str]) -> float:
    done = subprocess.run([sys.executable, "-c", READER, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise ExperimentError(f"hil {' '.join(args)} failed: {done.stderr.strip()}")
    return int(done.stdout.strip().splitlines()[-1].split()[1]) / 1024.0


def bench_memory(duration: float = 600.0) -> dict:
    """Run ``duration`` simulated seconds in lockstep, then read the log four ways; prints a table."""
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        result = run(bundled("stewart_pi_traj1_ideal"), [f"run.duration={duration}", f'run.log_dir="{tmp}"'],
                     quiet=True, out=None)
        if not result.ok:
            raise ExperimentError(f"the run did not complete: {result.reason}")
        figures["bridge_mb"] = rss_mb(resource.RUSAGE_SELF)
        figures["controller_mb"] = rss_mb(resource.RUSAGE_CHILDREN)
        figures["log_mb"] = result.log.stat().st_size / 1e6
        log = str(result.log)
        for name, args in (("metrics", ["metrics", log]), ("compare", ["compare", log]),
                           ("review", ["review", log, "--rrd", str(tmp / "run.rrd")]),
                           ("report", ["report", log, "--out", str(tmp / "report")])):
            figures[f"{name}_mb"] = _reader_peak_mb(args)
    print(f"Memory benchmark, {duration:g} s lockstep Stewart PI run, log {figures['log_mb']:.0f} MB ({machine()})")
    print("| process | peak RSS [MB] |\n|---|---|")
    for key, label in (("bridge_mb", "bridge (hil run)"), ("controller_mb", "controller"),
                       ("metrics_mb", "hil metrics"), ("compare_mb", "hil compare"), ("review_mb", "hil review"),
                       ("report_mb", "hil report")):
        print(f"| {label} | {figures[key]:.0f}{'' if figures[key] <= BOUND_MB else f' (over {BOUND_MB:g})'} |")
    return figures
