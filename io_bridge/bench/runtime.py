"""``hil bench runtime``: every figure of the 1 kHz loop for PI and CT on Stewart Trajectory 1
(ideal I/O and MicroLabBox I/O) and for the bundled user FMU (``dc_motor_pid``: a DC motor
packaged by pythonfmu, under pid), each realtime figure beside the machine's floor measured
right before it in the same bench run: lockstep speed (controller in its own process, and
in-process), realtime late ticks, jitter and latency, the bridge's work per tick outside the
wait stage by stage, the controller's compute, MCAP size and peak RSS.

``hil bench scheduling``: realtime and lockstep runs with each ``run.scheduling`` option
alone, none and all, each realtime run beside a floor measured right before it.  A floor
beside a run with ``poll_idle`` is measured with idle cores polling too: the machine as the
run has it."""

from __future__ import annotations

import resource
import tempfile
from pathlib import Path

from hil_configs import bundled
from io_bridge.run.inprocess import InProcessController
from io_bridge.run.machine import machine, machine_floor, rss_mb
from io_bridge.config.schema import SCHEMA
from io_bridge.run.launch import run

CONFIGS = ("stewart_pi_traj1_ideal", "stewart_ct_traj1_ideal", "stewart_pi_traj1_microlabbox",
           "stewart_ct_traj1_microlabbox", "dc_motor_pid")
DURATION = 5.0  # s of each run (simulated; realtime: also wall clock), the default
DEFAULT_SCHEDULING = SCHEMA.fields["run"].fields["scheduling"].default


def _us(stat) -> dict:
    return {k: v * 1e6 for k, v in stat.percentiles().items()}


def _run(name: str, tmp: Path, duration: float, realtime: bool, *overrides, controller=None):
    mode = ['run.mode="realtime"'] if realtime else []
    return run(bundled(name), [*mode, f"run.duration={duration}", f'run.log_dir="{tmp}"', *overrides],
               quiet=True, out=None, controller=controller)


def realtime_figures(result, floor: dict) -> dict:
    """Late fraction, jitter, latency [us] and stages of a realtime ``result`` beside ``floor``."""
    return {"late_fraction": result.counters["late_commands"] / max(result.ticks, 1),
            "floor_overrun_fraction": floor["overrun_fraction"],
            "jitter_us": _us(result.timing["jitter"]), "floor_jitter_us": floor["sleep_jitter_us"],
            "latency_us": _us(result.timing["latency"]),
            "stages_us": {k: _us(v) for k, v in result.stages.items()}, "scheduling": result.scheduling}


def measure(name: str, duration: float = DURATION) -> dict:
    """Every figure of config ``name``: lockstep (own process, in-process), realtime beside the floor."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lock = _run(name, tmp, duration, False)
        figures = {"lockstep_x": lock.ticks * 1e-3 / lock.wall_time,
                   "mcap_kB_per_sim_s": lock.log.stat().st_size / 1e3 / (lock.ticks * 1e-3),
                   "compute_us": _us(lock.timing["compute"]),
                   "lockstep_stages_us": {k: _us(v) for k, v in lock.stages.items()}}
        inproc = _run(name, tmp, duration, False, controller=InProcessController())
        figures["in_process_x"] = inproc.ticks * 1e-3 / inproc.wall_time
        floor = machine_floor(duration, busy=False, poll_idle="poll_idle" in DEFAULT_SCHEDULING)
        figures.update(realtime_figures(_run(name, tmp, duration, True), floor))
    return figures


def _pp(d: dict, fmt: str = "{:.0f}") -> str:
    return f"{fmt.format(d['p50'])} / {fmt.format(d['p99'])}"


def print_table(results: dict, duration: float) -> None:
    names = list(results)
    short = {n: n.replace("stewart_", "").replace("_traj1", "") for n in names}
    print(f"| figure ({duration:g} s runs; {machine()}) | " + " | ".join(short[n] for n in names) + " | target |")
    print("|---|" + "---|" * len(names) + "---|")
    rows = [
        ("lockstep, controller in its own process [x real time]", lambda f: f"{f['lockstep_x']:.2f}x",
         "PI >= 5x, CT >= 3x"),
        ("lockstep, controller in-process [x real time]", lambda f: f"{f['in_process_x']:.2f}x", ""),
        ("realtime late ticks / floor's overruns", lambda f: f"{f['late_fraction']:.2%} / "
                                                             f"{f['floor_overrun_fraction']:.2%}",
         "within 0.5 points of the floor"),
        ("realtime jitter p50 / p99 [us]", lambda f: _pp(f["jitter_us"]), "p99 <= 1.5x floor's"),
        ("floor: bare 1 ms sleep loop, jitter p50 / p99 [us]", lambda f: _pp(f["floor_jitter_us"]), ""),
        ("realtime sensor-to-command latency p50 / p99 [us]", lambda f: _pp(f["latency_us"]), "PI <= 150 / 500"),
        ("realtime bridge work per tick outside the wait p50 / p99 [us]",
         lambda f: _pp(f["stages_us"]["work"]), "<= 60 p50"),
        ("lockstep bridge work per tick outside the wait p50 / p99 [us]",
         lambda f: _pp(f["lockstep_stages_us"]["work"]), ""),
        ("controller compute in its process (decode, step, encode) p50 / p99 [us]",
         lambda f: _pp(f["compute_us"]), "CT <= 60 / 150"),
        ("MCAP [kB per simulated s]", lambda f: f"{f['mcap_kB_per_sim_s']:.0f}", "<= 300"),
    ]
    for label, cell, target in rows:
        print(f"| {label} | " + " | ".join(cell(results[n]) for n in names) + f" | {target} |")
    print(f"\nRealtime tick, stage by stage, p50 / p99 [us] (scheduling: {', '.join(results[names[0]]['scheduling'])})")
    stages = list(results[names[0]]["stages_us"])
    print("| stage | " + " | ".join(short[n] for n in names) + " |\n|---|" + "---|" * len(names))
    for stage in stages:
        print(f"| {stage} | " + " | ".join(_pp(results[n]["stages_us"][stage]) for n in names) + " |")


def bench_runtime(duration: float = DURATION, configs=CONFIGS) -> dict:
    """Every figure of ``configs`` (``duration`` s per run: three runs and a floor each); prints the tables."""
    results = {name: measure(name, duration) for name in configs}
    print(f"Runtime benchmark, Stewart Trajectory 1 and a user FMU ({machine()})")
    print_table(results, duration)
    print(f"peak RSS bridge / controller {rss_mb(resource.RUSAGE_SELF):.0f} / "
          f"{rss_mb(resource.RUSAGE_CHILDREN):.0f} MB")
    return results


SCHEDULINGS = {"none": [], "fifo": ["fifo"], "fifo, pin": ["fifo", "pin"], "fifo, gc": ["fifo", "gc"],
               "fifo, spin": ["fifo", "spin"], "fifo, poll_idle": ["fifo", "poll_idle"],
               "all but poll_idle": ["pin", "fifo", "gc", "spin"], "all (default)": DEFAULT_SCHEDULING}


def bench_scheduling(duration: float = DURATION, name: str = "stewart_ct_traj1_ideal") -> dict:
    """Config ``name`` with each entry of SCHEDULINGS: a realtime run beside a floor measured
    right before it, and a lockstep run; prints a table."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, options in SCHEDULINGS.items():
            setting = f"run.scheduling={options!r}".replace("'", '"')
            floor = machine_floor(duration, busy=False, poll_idle="poll_idle" in options)
            out[label] = realtime_figures(_run(name, tmp, duration, True, setting), floor)
            lock = _run(name, tmp, duration, False, setting)
            out[label]["lockstep_x"] = lock.ticks * 1e-3 / lock.wall_time
    print(f"Scheduling benchmark, {name}, {duration:g} s runs ({machine()})")
    print("| run.scheduling | late / floor's overruns | jitter p50 / p99 | floor's jitter p50 / p99 | latency p50 / p99 "
          "| work p50 / p99 | lockstep |\n|---|---|---|---|---|---|---|")
    for label, f in out.items():
        print(f"| {label} | {f['late_fraction']:.2%} / {f['floor_overrun_fraction']:.2%} | {_pp(f['jitter_us'])} us "
              f"| {_pp(f['floor_jitter_us'])} us | {_pp(f['latency_us'])} us | {_pp(f['stages_us']['work'])} us "
              f"| {f['lockstep_x']:.2f}x |")
    return out
