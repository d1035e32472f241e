"""``hil bench controller``: the computed-torque controller's compute per tick, in isolation
and in its own process, beside a fixed workload (the machine's noise)."""

from __future__ import annotations

import gc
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
from io_bridge.run.machine import machine
from io_bridge.config.load import load_config
from io_bridge.errors import ExperimentError
from io_bridge.log.rundata import sensors_as_sent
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


CT_VARIANTS = {  # stewart-ct options measured by bench_controller, as controller.parameters overrides
    "plain CT (the seed's law)": {},
    'velocity_estimator = "observer"': {"velocity_estimator": "observer"},
    'payload = "adaptive"': {"payload": "adaptive"},
    "observer + adaptive": {"velocity_estimator": "observer", "payload": "adaptive"},
    'payload and friction_compensation = "adaptive"': {"payload": "adaptive", "friction_compensation": "adaptive"},
    'plain CT, backend = "numpy"': {"backend": "numpy"},  # in its process: the reference's figure beside the compiled
}


BACKENDS = ("numpy", "compiled")  # stewart-ct's backend: the numpy reference and the compiled tick (native/ct.c)


def bench_controller(duration: float = 20.0, passes: int = 3) -> dict:
    """The computed-torque controller (``stewart-ct``) and its options (:data:`CT_VARIANTS`):
    for each, a lockstep CT run on Trajectory 1 (ideal I/O; controller in its own process over
    zenoh) gives its compute per tick there and the run's speed, and its ``step()`` alone is
    timed ``passes`` times replaying the /sensors messages of the plain CT run through a fresh
    controller, with each backend (numpy and compiled) in turn.  The lockstep runs use the
    default backend (compiled).  Prints a table."""
    config = bundled("stewart_ct_traj1_ideal")
    base = load_config(config)
    figures: dict = {}
    measurements = None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, options in CT_VARIANTS.items():
            sets = [f"run.duration={float(duration)}", f'run.log_dir="{tmp}"',
                    *(f'controller.parameters.{k}="{v}"' for k, v in options.items())]
            lock = run(config, sets, quiet=True, out=None)
            if not lock.ok:
                raise ExperimentError(f"the CT run ({name}) did not complete: {lock.status}, {lock.reason}")
            figures[name] = {"lockstep_processes_x_realtime": lock.ticks * 1e-3 / lock.wall_time,
                             "compute_in_process_us": {k: v * 1e6 for k, v in lock.timing["compute"].percentiles().items()}}
            if measurements is None:
                # as the controller got them; decoded with the log's own schema: re-parsed as the wire type
                measurements = [from_sensors(StewartSensors.FromString(m.SerializeToString()))
                                for m in sensors_as_sent(lock.log)]
    gc.collect()  # the log's objects are garbage now: collected here, not inside a timed step
    rig = Rig(base.run.period, base.io_settings())
    for name, options in CT_VARIANTS.items():
        if "backend" in options:  # timed alone under both backends in its own row already
            continue
        for backend in BACKENDS:
            parameters = {**dict(base.controller.parameters), **options, "backend": backend}
            rows = []
            for _ in range(passes):
                controller = StewartCT(parameters, rig)
                controller.reset()
                ts = np.empty(len(measurements))
                for k, m in enumerate(measurements):
                    began = time.perf_counter()
                    controller.step(m)
                    ts[k] = time.perf_counter() - began
                rows.append({k: v * 1e6 for k, v in percentiles(ts).items()})
            figures[name][f"step_isolated_us_{backend}"] = rows
    noise = _fixed_workload_us(len(measurements))
    figures["fixed_workload_us"] = {"p50": float(np.percentile(noise, 50)), "p99": float(np.percentile(noise, 99))}
    print(f"Controller benchmark, stewart-ct, Stewart Trajectory 1 ideal, {duration:g} s ({machine()})")
    print(f"step() alone: {passes} passes replaying the plain run's {len(measurements)} sensor messages; "
          "in its process: decode + step + encode, over zenoh in a lockstep run")
    print("| variant | step() alone p50 / p99 [us], each pass: numpy | compiled | in its process p50 / p99 [us] "
          "| lockstep speed |\n|---|---|---|---|---|")
    for name in CT_VARIANTS:
        f = figures[name]
        alone = [", ".join(f"{r['p50']:.0f} / {r['p99']:.0f}" for r in f.get(f"step_isolated_us_{b}", ())) or "-"
                 for b in BACKENDS]
        c = f["compute_in_process_us"]
        print(f"| {name} | {alone[0]} | {alone[1]} | {c['p50']:.0f} / {c['p99']:.0f} | "
              f"{f['lockstep_processes_x_realtime']:.2f}x real time |")
    n = figures["fixed_workload_us"]
    print(f"same machine, a fixed numpy workload: p50 / p99 {n['p50']:.0f} / {n['p99']:.0f} us "
          "(its p99/p50 is scheduling noise)")
    return figures
