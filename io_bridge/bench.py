"""Benchmarks (``hil bench ...``): they print their figures; no test asserts on them."""

from __future__ import annotations

import gc
import platform
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from io_bridge.plant import PlantFMU
from plant_fmu import PACKAGE_DIR, fmu_path
from plant_fmu.build import fmi_headers_dir, platform_dir

FAST_STEWART = {"step_size": 5e-4, "v_stick": 0.005}  # a documented trade: see plant_fmu/README.md


def machine() -> str:
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    return f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, load {load}"


def _c_step_cost(model: str, steps: int, parameters: dict[str, float]) -> float:
    """ns per 1 ms fmi2DoStep of the FMU's own binary, timed in C."""
    md = read_model_description(str(fmu_path(model)))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "input")
    params = ",".join(f"{vr[k]}={v}" for k, v in parameters.items())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu_path(model)) as z:
            lib = z.extract(f"binaries/{platform_dir()}/{model}.so", tmp)
        exe = tmp / "step_bench"
        subprocess.run(["cc", "-std=c99", "-O2", f"-I{fmi_headers_dir()}", str(PACKAGE_DIR / "bench" / "step_bench.c"),
                        "-o", str(exe), "-ldl", "-lm"], check=True)
        out = subprocess.run([str(exe), lib, md.guid, str(steps), "0.001", inputs, params],
                             check=True, capture_output=True, text=True)
    return float(out.stdout.strip())


def _fmpy_step_cost(model: str, steps: int, parameters: dict[str, float]) -> float:
    """ns per 1 ms step through fmpy: set inputs, doStep, read every output."""
    with PlantFMU(model) as plant:
        plant.set_parameters(parameters)
        plant.initialize()
        name = plant.input_names[0]
        n_in = len(plant.array_refs(name))
        u = 1.5 * np.sin(3.1 * 1e-3 * np.arange(steps)[:, None] + np.arange(n_in))
        began = time.perf_counter()
        for k in range(steps):
            plant.set_input(name, u[k])
            plant.step(k * 1e-3, 1e-3)
            plant.outputs()
        return 1e9 * (time.perf_counter() - began) / steps


def bench_fmu(steps: int = 5000) -> list[dict]:
    """Cost of one 1 ms communication step of each FMU, C alone and through fmpy."""
    cases = [("StewartHydraulic", "default", {}), ("StewartHydraulic", "fast", FAST_STEWART),
             ("PlanarArm2DOF", "default", {})]
    rows = []
    print(f"FMU step cost per 1 ms communication step ({machine()}), {steps} steps each")
    print("| FMU | parameters | C compute [us] | through fmpy [us] |\n|---|---|---|---|")
    for model, label, params in cases:
        c = _c_step_cost(model, steps, params) / 1e3
        py = _fmpy_step_cost(model, steps, params) / 1e3
        shown = ", ".join(f"{k}={v:g}" for k, v in params.items()) or "defaults"
        print(f"| {model} | {shown} | {c:.1f} | {py:.1f} |")
        rows.append({"model": model, "case": label, "parameters": params, "c_us": c, "fmpy_us": py})
    return rows


class _Payload:
    def __init__(self, data: bytes):
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, data: bytes):
        self.payload = _Payload(data)


class InProcessSession:
    """The benchmark's baseline link: a put calls the subscribers of its key at once, in
    the caller's thread.  It measures what the bridge loop costs without zenoh and a
    second process; runs and tests always use real zenoh sessions."""

    def __init__(self):
        self._subscribers: dict[str, list] = {}

    def declare_publisher(self, key: str):
        session = self

        class Publisher:
            def put(self, payload: bytes) -> None:
                session.put(key, payload)

        return Publisher()

    def declare_subscriber(self, key: str, callback):
        self._subscribers.setdefault(key, []).append(callback)

        class Subscriber:
            def undeclare(self) -> None:
                pass

        return Subscriber()

    def put(self, key: str, payload: bytes) -> None:
        for callback in self._subscribers.get(key, []):
            callback(_Sample(bytes(payload)))


def _in_process_run(config_path: Path, overrides: list[str], log_dir: Path):
    from controller_service.controllers.base import Rig
    from controller_service.process import ControllerNode
    from io_bridge.bridge import Bridge
    from io_bridge.mcap_log import RunLogWriter
    from io_bridge.rig import make_rig
    from io_bridge.run import prepare

    config, plant = prepare(config_path, overrides)
    rig = make_rig(config)
    log = RunLogWriter(log_dir / "in_process.mcap")
    session = InProcessSession()
    node = ControllerNode(config.controller.name, "bench", dict(config.controller.parameters),
                          Rig(config.run.period, rig.io.settings), session)
    bridge = Bridge(config, rig, plant, log, session, "bench")
    node.say_hello()
    result = bridge.run()
    log.close(result.status)
    plant.close()
    return result


def _rss_mb(who: int) -> float:
    import resource

    return resource.getrusage(who).ru_maxrss / 1024.0


def machine_floor(seconds: float = 5.0) -> dict:
    """What this machine does to a loop with no work at all, the floor under every realtime
    figure: the jitter [us] of a bare loop sleeping to absolute 1 ms deadlines, and the gaps
    of a busy loop reading the clock (a gap over 2 ms is the host taking the CPU away)."""
    from io_bridge.metrics import percentiles

    n = int(seconds * 1e3)
    jitter = np.empty(n)
    t0 = time.perf_counter() + 0.01
    for k in range(n):
        deadline = t0 + k * 1e-3
        remaining = deadline - time.perf_counter()
        if remaining > 0:
            time.sleep(remaining)
        jitter[k] = time.perf_counter() - deadline
    gaps, last = [], time.perf_counter()
    end = last + seconds
    while last < end:
        now = time.perf_counter()
        if now - last > 2e-3:
            gaps.append(now - last)
        last = now
    return {"sleep_jitter_us": {k: v * 1e6 for k, v in percentiles(jitter).items()},
            "busy_gaps_over_2ms": len(gaps), "busy_gap_max_ms": max(gaps, default=0.0) * 1e3,
            "busy_lost_fraction": sum(gaps) / seconds}


def bench_runtime(duration: float = 60.0) -> dict:
    """Lockstep speed across processes and in-process, realtime timing over ``duration``
    seconds, peak RSS and MCAP size; prints a table."""
    import resource

    from io_bridge.metrics import percentiles
    from io_bridge.run import run

    config = Path(__file__).resolve().parents[1] / "hil_configs" / "stewart_pi_traj1_ideal.toml"
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lock = run(config, ["run.duration=10.0", f'run.log_dir="{tmp}"'], quiet=True, out=None)
        figures["lockstep_processes_x_realtime"] = lock.ticks * 1e-3 / lock.wall_time
        mcap = lock.log
        figures["mcap_kB_per_sim_s"] = mcap.stat().st_size / 1e3 / (lock.ticks * 1e-3)
        base = _in_process_run(config, ["run.duration=10.0"], tmp)
        figures["lockstep_in_process_x_realtime"] = base.ticks * 1e-3 / base.wall_time
        rt = run(config, ["run.mode=\"realtime\"", f"run.duration={duration}", f'run.log_dir="{tmp}"'], quiet=True,
                 out=None)
    figures["machine_floor"] = floor = machine_floor(min(duration, 5.0))
    figures["realtime_jitter_us"] = {k: v * 1e6 for k, v in percentiles(rt.timing["jitter"]).items()}
    figures["realtime_latency_us"] = {k: v * 1e6 for k, v in percentiles(rt.timing["latency"]).items()}
    figures["realtime_late_fraction"] = rt.counters["late_commands"] / max(rt.ticks, 1)
    figures["controller_compute_us"] = {k: v * 1e6 for k, v in percentiles(lock.timing["compute"]).items()}
    figures["peak_rss_bridge_mb"] = _rss_mb(resource.RUSAGE_SELF)
    figures["peak_rss_controller_mb"] = _rss_mb(resource.RUSAGE_CHILDREN)
    j, lat = figures["realtime_jitter_us"], figures["realtime_latency_us"]
    c = figures["controller_compute_us"]
    print(f"Runtime benchmark, PI controller, Stewart Trajectory 1 ideal ({machine()})")
    print("| figure | value |\n|---|---|")
    print(f"| lockstep, controller in its own process over zenoh | {figures['lockstep_processes_x_realtime']:.2f}x real time |")
    print(f"| lockstep, controller called in-process (baseline) | {figures['lockstep_in_process_x_realtime']:.2f}x real time |")
    print(f"| realtime {duration:g} s: tick jitter p50 / p99 / max | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} us |")
    print(f"| realtime: sensor-to-command latency p50 / p99 / max | {lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} us |")
    print(f"| realtime: late ticks | {figures['realtime_late_fraction']:.2%} |")
    fj = floor["sleep_jitter_us"]
    print(f"| machine floor: bare 1 ms sleep loop, jitter p50 / p99 / max | {fj['p50']:.0f} / {fj['p99']:.0f} / {fj['max']:.0f} us |")
    print(f"| machine floor: busy loop, gaps over 2 ms (CPU taken away) | {floor['busy_gaps_over_2ms']} gaps, longest "
          f"{floor['busy_gap_max_ms']:.1f} ms, {floor['busy_lost_fraction']:.1%} of the time lost |")
    print(f"| controller compute p50 / p99 (in its process) | {c['p50']:.0f} / {c['p99']:.0f} us |")
    print(f"| peak RSS bridge / controller | {figures['peak_rss_bridge_mb']:.0f} / {figures['peak_rss_controller_mb']:.0f} MB |")
    print(f"| MCAP size | {figures['mcap_kB_per_sim_s']:.0f} kB per simulated second |")
    return figures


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
}


def bench_controller(duration: float = 20.0, passes: int = 3) -> dict:
    """The computed-torque controller (``stewart-ct``) and its options (:data:`CT_VARIANTS`):
    for each, a lockstep CT run on Trajectory 1 (ideal I/O; controller in its own process over
    zenoh) gives its compute per tick there and the run's speed, and its ``step()`` alone is
    timed ``passes`` times replaying the /sensors messages of the plain CT run through a fresh
    controller.  Prints a table."""
    from controller_service.controllers.base import Rig
    from controller_service.controllers.stewart_ct import StewartCT
    from controller_service.process import measurement
    from io_bridge import wire_pb2
    from io_bridge.metrics import percentiles
    from io_bridge.config import load_config
    from io_bridge.mcap_log import read_run_log
    from io_bridge.run import run

    config = Path(__file__).resolve().parents[1] / "hil_configs" / "stewart_ct_traj1_ideal.toml"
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
                raise RuntimeError(f"the CT run ({name}) did not complete: {lock.status}, {lock.reason}")
            figures[name] = {"lockstep_processes_x_realtime": lock.ticks * 1e-3 / lock.wall_time,
                             "compute_in_process_us": {k: v * 1e6 for k, v in percentiles(lock.timing["compute"]).items()}}
            if measurements is None:
                log = read_run_log(lock.log, topics=["/sensors"])
                # the logged messages are decoded with the log's own schema: re-parse them as the wire type
                measurements = [measurement(wire_pb2.StewartSensors.FromString(m.SerializeToString()))
                                for m in log.topics["/sensors"]]
    del log
    gc.collect()  # the log's objects are garbage now: collected here, not inside a timed step
    rig = Rig(base.run.period, {"preset": base.io.preset})
    for name, options in CT_VARIANTS.items():
        parameters = {**dict(base.controller.parameters), **options}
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
        figures[name]["step_isolated_us"] = rows
    noise = _fixed_workload_us(len(measurements))
    figures["fixed_workload_us"] = {"p50": float(np.percentile(noise, 50)), "p99": float(np.percentile(noise, 99))}
    print(f"Controller benchmark, stewart-ct, Stewart Trajectory 1 ideal, {duration:g} s ({machine()})")
    print(f"step() alone: {passes} passes replaying the plain run's {len(measurements)} sensor messages; "
          "in its process: decode + step + encode, over zenoh in a lockstep run")
    print("| variant | step() alone p50 / p99 [us], each pass | in its process p50 / p99 [us] | lockstep speed |\n"
          "|---|---|---|---|")
    for name in CT_VARIANTS:
        f = figures[name]
        alone = ", ".join(f"{r['p50']:.0f} / {r['p99']:.0f}" for r in f["step_isolated_us"])
        c = f["compute_in_process_us"]
        print(f"| {name} | {alone} | {c['p50']:.0f} / {c['p99']:.0f} | {f['lockstep_processes_x_realtime']:.2f}x real time |")
    n = figures["fixed_workload_us"]
    print(f"same machine, a fixed numpy workload: p50 / p99 {n['p50']:.0f} / {n['p99']:.0f} us "
          "(its p99/p50 is scheduling noise)")
    return figures


def bench_design(samples: int = 100_000, repeats: int = 3) -> dict:
    """Seconds for the Monte Carlo of eta with ``samples`` samples and for each LMI design
    (SPEC 3), best of ``repeats``, over the bundled identification."""
    from controller_service.robust import design, eta_bounds, identified_masses
    from controller_service.robust.lmi import METHODS
    from io_bridge.cli import DEFAULT_IDENTIFICATION

    masses = identified_masses(DEFAULT_IDENTIFICATION)
    mc = []
    for _ in range(repeats):
        began = time.perf_counter()
        bounds = eta_bounds(samples, seed=0, **masses)
        mc.append(time.perf_counter() - began)
    figures = {"monte_carlo_s": min(mc), "samples": samples}
    for method in METHODS:
        figures[f"{method}_s"] = min(design(method, bounds.vertices).solve_time for _ in range(repeats))
    print(f"Design benchmark, arm, {len(bounds.vertices)} vertices, best of {repeats} ({machine()})")
    print("| figure | seconds |\n|---|---|")
    print(f"| Monte Carlo of eta, {samples} samples | {figures['monte_carlo_s']:.4f} |")
    for method in METHODS:
        print(f"| design {method} (cvxpy, CLARABEL; both steps for H-infinity) | {figures[f'{method}_s']:.3f} |")
    return figures
