"""``hil bench swap``: the bundled realtime swap, ``stewart_pi_to_ct_swap`` (PI on Trajectory 1
with MicroLabBox I/O; computed torque answers in shadow from 9.8 s and takes control at 10 s),
beside the same trajectory under computed torque from the start (``stewart_ct_traj1_microlabbox``
in realtime), ``rounds`` times in turn.  For each swap: the largest step of each leg's applied
valve command from the tick before the swap to the blend's end [V]; the ticks from the shadow's
start to the take-over and from the take-over to the blend's end whose command was late (not
there at the next tick: late or never sent), beside the same ticks of the computed-torque run;
the joints RMSE from the blend's end to
the run's end [mm], beside the computed-torque run's over the same span, and their ratio."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from hil_configs import bundled
from io_bridge.run.machine import machine
from io_bridge.log.rundata import read_run
from io_bridge.run.launch import run

SWAP, CT = "stewart_pi_to_ct_swap", "stewart_ct_traj1_microlabbox"


def _tick(run_data, kind: str) -> int:
    return next(int(round(t / run_data.period)) for t, k, _ in run_data.events if k == kind)


def joints_rmse(run_data, start: int) -> float:
    """The joints RMSE [m] (reference minus the true leg lengths, the six legs together) from tick ``start`` on."""
    error = np.asarray(run_data.reference["leg"]) - np.asarray(run_data.truth["leg_length"])
    return float(np.sqrt(np.mean(error[start:] ** 2)))


def swap_figures(path: Path) -> dict:
    """The figures of one logged swap (module docstring)."""
    r = read_run(path, max_rows=None)
    shadow, swap = _tick(r, "swap_shadow"), _tick(r, "swap")
    done = _tick(r, "swap_done")
    valves = np.asarray(r.truth["valve_voltage"])
    late = np.asarray(r.timing["late"], bool)
    return {"swap_tick": swap, "step_v": np.abs(np.diff(valves[swap - 1:done + 2], axis=0)).max(axis=0),
            "late_shadow": int(late[shadow:swap].sum()), "late_blend": int(late[swap:done + 1].sum()),
            "span": (shadow, done + 1), "rmse_after": joints_rmse(r, done + 1), "after": done + 1,
            "late_run": int(late.sum())}


def bench_swap(rounds: int = 1) -> None:
    print(f"{SWAP} (realtime, its default 20 s) and {CT} in realtime, {rounds} round(s) in turn ({machine()})\n")
    print("| round | swap tick | largest valve step per leg [V] | late ticks: shadow, take-over and blend, "
          "the CT run's same ticks | late in the run | joints RMSE after [mm]: swap, CT, ratio |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="hil-bench-swap-") as tmp:
        for n in range(1, rounds + 1):
            swap = run(bundled(SWAP), [f'run.log_dir="{tmp}/swap{n}"'], quiet=True, out=None)
            ct = run(bundled(CT), ['run.mode="realtime"', f'run.log_dir="{tmp}/ct{n}"'], quiet=True, out=None)
            f = swap_figures(swap.log)
            ct_run = read_run(ct.log, max_rows=None)
            ct_rmse = joints_rmse(ct_run, f["after"])
            ct_late = int(np.asarray(ct_run.timing["late"], bool)[slice(*f["span"])].sum())
            print(f"| {n} | {f['swap_tick']} | {' '.join(f'{v:.3f}' for v in f['step_v'])} | "
                  f"{f['late_shadow']}, {f['late_blend']}, {ct_late} | "
                  f"{f['late_run']} of 20000 | {f['rmse_after'] * 1e3:.3f}, {ct_rmse * 1e3:.3f}, "
                  f"{f['rmse_after'] / ct_rmse:.3f} |")
