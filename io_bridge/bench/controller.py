"""``hil bench controller``: the computed-torque controller's compute per tick, in isolation
and in its own process, beside a fixed workload (the machine's noise)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from controller_service.controllers.base import Rig
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.protocol.measurement import from_sensors
from controller_service.protocol.messages import StewartSensors
from hil_configs import bundled
from io_bridge.analysis.metrics import percentiles
from io_bridge.bench.machine import machine
from io_bridge.config.load import load_config
from io_bridge.log.reader import read_run_log
from io_bridge.run.launch import run


def _fixed_workload_us(n: int) -> np.ndarray:
    """Per-iteration time [us] of a fixed numpy workload of about the controller's size (25
    inverses of a 6x6): what this machine's scheduling noise alone does to a p99."""
    a = np.eye(6) * 6.0 + np.arange(36.0).reshape(6, 6) / 36.0
    out = np.empty(n)
    for k in range(n):
        began = time.perf_counter()
        for _ in range(25):
            np.linalg.inv(a)
        out[k] = time.perf_counter() - began
    return out * 1e6


def bench_controller(duration: float = 20.0, passes: int = 3) -> dict:
    """The computed-torque controller (``stewart-ct``): its compute per tick in isolation,
    replaying the /sensors messages of a CT run on Trajectory 1 (ideal I/O) through a fresh
    controller and timing ``step()`` alone, ``passes`` times; and the lockstep speed of that
    run (controller in its own process over zenoh).  Prints a table."""
    config = bundled("stewart_ct_traj1_ideal")
    parameters = dict(load_config(config).controller.parameters)
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lock = run(config, [f"run.duration={float(duration)}", f'run.log_dir="{tmp}"'], quiet=True, out=None)
        if not lock.ok:
            raise RuntimeError(f"the CT run did not complete: {lock.status}, {lock.reason}")
        log = read_run_log(lock.log, topics=["/sensors"])
    figures["lockstep_processes_x_realtime"] = lock.ticks * 1e-3 / lock.wall_time
    figures["compute_in_process_us"] = {k: v * 1e6 for k, v in lock.timing["compute"].percentiles().items()}
    # the logged messages are decoded with the log's own schema: re-parse them as the wire type
    measurements = [from_sensors(StewartSensors.FromString(m.SerializeToString()))
                    for m in log.topics["/sensors"]]
    rows = []
    for _ in range(passes):
        controller = StewartCT(parameters, Rig())
        controller.reset()
        ts = np.empty(len(measurements))
        for k, m in enumerate(measurements):
            began = time.perf_counter()
            controller.step(m)
            ts[k] = time.perf_counter() - began
        rows.append({k: v * 1e6 for k, v in percentiles(ts).items()})
    figures["step_isolated_us"] = rows
    noise = _fixed_workload_us(len(measurements))
    figures["fixed_workload_us"] = {"p50": float(np.percentile(noise, 50)), "p99": float(np.percentile(noise, 99))}
    c, n = figures["compute_in_process_us"], figures["fixed_workload_us"]
    print(f"Controller benchmark, stewart-ct, Stewart Trajectory 1 ideal, {duration:g} s ({machine()})")
    print("| figure | value |\n|---|---|")
    for i, r in enumerate(rows, 1):
        print(f"| step() in isolation, pass {i} of {len(measurements)} ticks: p50 / p99 / max "
              f"| {r['p50']:.0f} / {r['p99']:.0f} / {r['max']:.0f} us |")
    print(f"| same machine, a fixed numpy workload: p50 / p99 (its p99/p50 is scheduling noise) "
          f"| {n['p50']:.0f} / {n['p99']:.0f} us |")
    print(f"| controller compute in its process (decode + step + encode): p50 / p99 "
          f"| {c['p50']:.0f} / {c['p99']:.0f} us |")
    print(f"| lockstep, controller in its own process over zenoh | {figures['lockstep_processes_x_realtime']:.2f}x real time |")
    return figures
