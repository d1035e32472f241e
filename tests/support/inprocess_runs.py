"""Lockstep runs of the bundled configs with the controller called in the bridge's process
(``io_bridge.run.inprocess``), in the test's process or in worker processes that stay up for
many runs: the runs the solver and robustness tests set beside a config's real ``hil run``.

Such a run gives the same data as ``hil run`` with the controller in its own process over
zenoh, and ``run.scheduling`` changes none of it (tests/io_bridge/test_run.py::
test_the_controller_called_in_process_gives_the_run_of_hil_run).  It costs less: no second
process to start, no zenoh (20 s of ``stewart_ct_traj1_ideal``: 10.0 s of CPU, where ``hil
run`` takes 11.5 s).  Here ``run.scheduling = []``: with ``pin`` every worker's
bridge would take the same core."""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from hil_configs import DIRECTORY as CONFIGS


def run_in_process(config: str, overrides: list[str], log_dir: str) -> str:
    """The lockstep run of bundled ``config`` with ``overrides``, the controller called in
    this process; it must complete.  The log's path."""
    from io_bridge.run.inprocess import InProcessController
    from io_bridge.run.launch import run

    result = run(CONFIGS / f"{config}.toml", [*overrides, "run.scheduling=[]", f"run.log_dir={json.dumps(log_dir)}"],
                 quiet=True, out=None, controller=InProcessController())
    assert result.ok, f"{config} {overrides}: {result.status}: {result.reason}"
    return str(result.log)


def metrics_in_process(config: str, overrides: list[str], log_dir: str) -> dict:
    """The metrics of :func:`run_in_process`'s log."""
    from io_bridge.analysis.metrics import metrics_from_log

    return metrics_from_log(run_in_process(config, overrides, log_dir))


class InProcessRuns:
    """Worker processes (started fresh, not forked from the test process), one per core this
    process may use, each doing one run at a time in submission order."""

    def __init__(self):
        self._pool = ProcessPoolExecutor(len(os.sched_getaffinity(0)), mp_context=multiprocessing.get_context("spawn"))

    def log(self, config: str, overrides, log_dir: Path) -> Future:
        """A future of the log's path of the run (:func:`run_in_process`)."""
        return self._pool.submit(run_in_process, config, list(overrides), str(log_dir))

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)
