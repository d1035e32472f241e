"""``hil bench campaign``: campaign throughput on a local Ray (the campaign's own execution,
:func:`io_bridge.campaign.execute.execute`), with 1 and with N workers: runs per minute, the
fraction of time a worker is busy, and the overhead per run beyond the run itself, task start
and log transfer, against a run of DURATION s (PI, Stewart Trajectory 1, ideal I/O).

Per run, from the times the task and the driver take (one clock, one machine):

- task start: from the moment a worker could take the run (its submission, or the end of
  that worker's previous task) to the start of the task's body; a worker's first task also
  imports the project (numpy, scipy, fmpy, zenoh, ...), once per worker: shown apart;
- log transfer: from the end of the metrics to the log written in OUT by the driver (reading
  the file, the result through Ray's object store, writing it);
- metrics: ``metrics_from_log`` on the node (what ``hil run`` also does at the end of a run);
- busy: the task bodies' time over N x the span from the first submission to the last result;
- CPU per run: the CPU time [s] of the bridge's process (the Ray worker: bridge, its zenoh
  threads, the log's writer, and Ray's own threads) and of the controller's process during
  the run (start-up included), and the cores the run had (:mod:`io_bridge.campaign.cores`);
- the bridge's loop thread (the task's): its time on a CPU and its time runnable, waiting for
  one (the kernel's schedstat); the rest of the run it waits for the controller (or sleeps);
- cores busy over the span: the runs' processes (their CPU time over the span) and the whole
  machine (``/proc/stat``: every job on it), and the time the hypervisor took (steal).

The 1- and N-worker campaigns take turns, ``rounds`` times (other jobs on the machine come and
go meanwhile); then N workers' runs per minute over 1 worker's, over all rounds and per round:
up to N on N free cores.
"""

from __future__ import annotations

import os
import secrets
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from hil_configs import bundled
from io_bridge.campaign.cores import cpulist
from io_bridge.run.machine import machine
from io_bridge.campaign.execute import execute
from io_bridge.errors import HilError


def _mean(values: list) -> float:
    return float(np.mean(values)) if values and None not in values else float("nan")


class MachineCPU:
    """/proc/stat's CPU times, every ``every`` s in a thread while the block lasts."""

    def __init__(self, every: float = 0.2):
        self.every, self.samples = every, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    @staticmethod
    def read() -> tuple[float, float, float] | None:
        """(busy, steal, all) [s of CPU] since boot, summed over the cores."""
        try:
            fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
        except (OSError, ValueError):
            return None
        user, nice, system, idle, iowait, irq, softirq, steal = fields
        tick = os.sysconf("SC_CLK_TCK")
        return (user + nice + system + irq + softirq) / tick, steal / tick, sum(fields) / tick

    def _sample(self):
        while not self._stop.is_set():
            if (now := self.read()) is not None:
                self.samples.append((time.time(), now))
            self._stop.wait(self.every)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def cores(self, begin: float, end: float) -> tuple[float, float]:
        """Cores busy and cores the hypervisor took, on average from ``begin`` to ``end``
        (the samples nearest inside); nan without samples."""
        inside = [(t, v) for t, v in self.samples if begin <= t <= end]
        if len(inside) < 2:
            return float("nan"), float("nan")
        (t0, a), (t1, b) = inside[0], inside[-1]
        return (b[0] - a[0]) / (t1 - t0), (b[1] - a[1]) / (t1 - t0)


def _campaign(workers: int, runs: int, duration: float, out: Path) -> dict:
    text = bundled("stewart_pi_traj1_ideal").read_text()
    nonce = secrets.token_hex(3)
    jobs = [(f"bench-{workers}-{i}-{nonce}", text, [f"run.duration={duration}", f'name="bench-{workers}-{i}-{nonce}"'])
            for i in range(runs)]
    began = time.time()
    done = []
    with MachineCPU() as machine_cpu:
        for _, outcome, submitted, _ in execute(jobs, None, workers):
            if outcome.status != "completed":
                raise HilError(f"a benchmark run did not complete: {outcome.status}: {outcome.reason}")
            (out / outcome.log_name).write_bytes(outcome.log_bytes)
            done.append((outcome, submitted, time.time()))
    first = min(s for _, s, _ in done)
    span = max(w for _, _, w in done) - first
    machine_busy, steal = machine_cpu.cores(first, first + span)
    free_since: dict[int, float] = {}
    first_starts, starts = [], []
    for outcome, submitted, _ in sorted(done, key=lambda d: d[0].started_at):
        later = outcome.worker in free_since
        (starts if later else first_starts).append(outcome.started_at - max(submitted, free_since.get(outcome.worker, 0)))
        free_since[outcome.worker] = outcome.ended_at
    run = np.array([o.wall_time_s for o, _, _ in done])
    metrics = np.array([o.metrics_s for o, _, _ in done])
    transfer = np.array([w - o.started_at - o.wall_time_s - o.metrics_s for o, _, w in done])
    busy = sum(o.ended_at - o.started_at for o, _, _ in done) / (workers * span)
    cpus = sorted({cpulist(o.cpus) for o, _, _ in done if o.cpus is not None})
    return {"workers": workers, "runs": runs, "span_s": span, "ray_start_s": first - began, "runs_per_min": 60 * runs / span,
            "busy": busy, "run_s": float(run.mean()), "task_start_s": float(np.mean(starts)),
            "first_task_start_s": float(np.mean(first_starts)),
            "transfer_s": float(transfer.mean()), "metrics_s": float(metrics.mean()),
            "log_mb": float(np.mean([len(o.log_bytes) for o, _, _ in done])) / 1e6,
            "bridge_cpu_s": float(np.mean([o.bridge_cpu_s for o, _, _ in done])),
            "controller_cpu_s": float(np.mean([o.controller_cpu_s for o, _, _ in done])),
            "loop_cpu_s": _mean([o.loop_cpu_s for o, _, _ in done]),
            "loop_runqueue_s": _mean([o.loop_runqueue_s for o, _, _ in done]),
            "runs_cores": sum(o.bridge_cpu_s + o.controller_cpu_s for o, _, _ in done) / span,
            "machine_cores": machine_busy, "steal_cores": steal,
            "cpus": " / ".join("{" + c + "}" for c in cpus)}


def bench_campaign(duration: float = 5.0, workers: int | None = None, runs_per_worker: int = 4,
                   rounds: int = 2) -> list[dict]:
    """Campaigns of ``runs_per_worker`` runs per worker of ``duration`` s, on 1 and on
    ``workers`` (default: the core count) workers in turn, ``rounds`` times; prints the tables."""
    n = workers or os.cpu_count() or 1
    figures = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-campaign-") as tmp:
        for r in range(1, rounds + 1):
            for w in sorted({1, n}):
                figures.append({"round": r, **_campaign(w, w * runs_per_worker, duration, Path(tmp))})
    print(f"Campaign benchmark, local Ray on loopback, PI Stewart Trajectory 1 ideal, {duration:g} s lockstep runs, "
          f"1 and {n} workers in turn, {rounds} rounds ({machine()})")
    print("| round | workers | runs | runs/min | worker busy | run (wall) | cores of the runs | task start | log transfer "
          "| overhead per run (task start + transfer) | metrics | a worker's first task start (imports) | Ray start |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in figures:
        overhead = f["task_start_s"] + f["transfer_s"]
        print(f"| {f['round']} | {f['workers']} | {f['runs']} | {f['runs_per_min']:.1f} | {f['busy'] * 100:.1f} % | {f['run_s']:.2f} s "
              f"| {f['cpus']} | {f['task_start_s'] * 1e3:.0f} ms | {f['transfer_s'] * 1e3:.0f} ms ({f['log_mb']:.1f} MB) "
              f"| {overhead * 1e3:.0f} ms = {100 * overhead / f['run_s']:.1f} % of the run, "
              f"{100 * overhead / duration:.1f} % of {duration:g} s | {f['metrics_s'] * 1e3:.0f} ms "
              f"| {f['first_task_start_s']:.2f} s | {f['ray_start_s']:.1f} s |")
    print()
    print("Where a run's time goes: the CPU time of its processes, its bridge's loop thread (on a CPU, runnable "
          "waiting for one, the rest: waiting for the controller), and the cores busy meanwhile")
    print("| round | workers | run (wall) | CPU per run: bridge + controller | bridge's loop thread: on a CPU / waiting "
          "for one / the rest | cores busy: the runs' / the machine's (every job) | steal |")
    print("|---|---|---|---|---|---|---|")
    for f in figures:
        rest = f["run_s"] - f["loop_cpu_s"] - f["loop_runqueue_s"]
        print(f"| {f['round']} | {f['workers']} | {f['run_s']:.2f} s | {f['bridge_cpu_s']:.2f} + {f['controller_cpu_s']:.2f} s "
              f"| {f['loop_cpu_s']:.2f} / {f['loop_runqueue_s']:.2f} / {rest:.2f} s "
              f"| {f['runs_cores']:.2f} / {f['machine_cores']:.2f} of {os.cpu_count()} | {f['steal_cores']:.2f} |")
    if n > 1:
        def rate(w, rows=figures):
            rows = [f for f in rows if f["workers"] == w]
            return 60 * sum(f["runs"] for f in rows) / sum(f["span_s"] for f in rows)

        each = [rate(n, [f for f in figures if f["round"] == r]) / rate(1, [f for f in figures if f["round"] == r])
                for r in range(1, rounds + 1)]
        print(f"{n} workers: {rate(n):.1f} runs/min against {rate(1):.1f} with 1: {rate(n) / rate(1):.2f}x "
              f"(rounds: {', '.join(f'{x:.2f}x' for x in each)}; about {n}x on {n} free cores); "
              f"load {machine().rsplit('load ', 1)[-1]} at the end")
    return figures
