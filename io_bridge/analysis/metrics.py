"""Tracking metrics in the layout of the Stewart seed's Table 7.6 (SPEC 2.5).

RMSE and maximum absolute error (EMA) of the concatenated translation errors [m],
rotation errors [deg] and joint errors [m] (the arm: joint errors [rad]) over the window
2..20 s of a 20 s run, scaled to shorter runs (0.1 D .. D for a run of D seconds).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from io_bridge.errors import LogError
from io_bridge.log.rundata import RunData, read_run

SEED_TABLE_7_6 = {  # SPEC 2.5: translation, rotation, joints as (RMSE, EMA) in mm, deg, mm
    "PI, Trajectory 1, simulation": ((1.83, 4.96), (0.34, 0.88), (3.57, 9.60)),
    "PI, Trajectory 1, experiment": ((2.03, 5.63), (0.29, 0.72), (3.65, 7.84)),
    "CT, Trajectory 1, simulation": ((0.34, 1.23), (0.04, 0.14), (0.23, 1.10)),
    "CT, Trajectory 1, experiment": ((0.88, 3.11), (0.10, 0.32), (1.01, 4.10)),
    "CT, Trajectory 2, experiment": ((1.77, 5.32), (0.04, 0.30), (2.07, 6.78)),
}


def window(duration: float) -> tuple[float, float]:
    """Metric window [s]: 2..20 s of a 20 s run, the same fractions of a shorter one."""
    return 0.1 * duration, duration


def _rmse_max(errors: np.ndarray) -> tuple[float, float]:
    return float(np.sqrt(np.mean(errors**2))), float(np.max(np.abs(errors)))


def stewart_metrics(time, pose, ref_pose, legs, ref_legs, duration: float, command=None) -> dict[str, float]:
    """Metrics of a Stewart run from per-tick arrays: time (n,), pose and ref_pose (n, 6)
    [m, rad], legs and ref_legs (n, 6) [m], optional valve command (n, 6) [V]."""
    t0, t1 = window(duration)
    inside = (np.asarray(time) >= t0 - 1e-9) & (np.asarray(time) <= t1 + 1e-9)
    error = (np.asarray(ref_pose) - np.asarray(pose))[inside]
    joint = (np.asarray(ref_legs) - np.asarray(legs))[inside]
    out = {}
    out["translation_rmse_m"], out["translation_max_m"] = _rmse_max(error[:, :3])
    out["rotation_rmse_deg"], out["rotation_max_deg"] = _rmse_max(np.degrees(error[:, 3:]))
    out["joint_rmse_m"], out["joint_max_m"] = _rmse_max(joint)
    if command is not None:
        volts = np.asarray(command)[inside]
        out["valve_min_v"], out["valve_max_v"] = float(volts.min()), float(volts.max())
    out["window_start_s"], out["window_end_s"] = t0, t1
    return out


def percentiles(values: np.ndarray) -> dict[str, float]:
    """p50, p99 and max of the finite values (NaN if none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


SETTLE_BAND = 0.02  # of the reference's largest move: the settling band of an arm run


def arm_metrics(time, theta, ref_theta, duration: float, torque=None) -> dict[str, float | None]:
    """Metrics of an arm run: joint errors [rad] over the window; applied torque (n, 2) [N m].

    Also: ``final_error_rad``, the largest joint error over the last 10 % of the run, and
    ``settling_time_s``, when the error last leaves the band of SETTLE_BAND times the
    reference's largest distance from the arm's initial angles (None if it is outside at the end)."""
    time, theta, ref_theta = np.asarray(time), np.asarray(theta), np.asarray(ref_theta)
    t0, t1 = window(duration)
    inside = (time >= t0 - 1e-9) & (time <= t1 + 1e-9)
    error = np.abs(ref_theta - theta).max(axis=1)
    out = {}
    out["joint_rmse_rad"], out["joint_max_rad"] = _rmse_max((ref_theta - theta)[inside])
    if torque is not None:
        tau = np.asarray(torque)[inside]
        out["torque_rms_nm"] = float(np.sqrt(np.mean(tau**2)))
        out["torque_max_nm"] = float(np.abs(tau).max())
    out["final_error_rad"] = float(error[time >= 0.9 * duration - 1e-9].max())
    band = SETTLE_BAND * float(np.abs(ref_theta - theta[0]).max())
    outside = np.nonzero(error > band)[0]
    period = float(time[1] - time[0]) if len(time) > 1 else 0.0
    if len(outside) == 0:
        out["settling_time_s"] = float(time[0])
    elif outside[-1] == len(time) - 1:
        out["settling_time_s"] = None
    else:
        out["settling_time_s"] = float(time[outside[-1]] + period)
    out["window_start_s"], out["window_end_s"] = t0, t1
    return out


def format_stewart_row(label: str, m: dict[str, float]) -> str:
    valve = f" | {m['valve_min_v']:.2f} .. {m['valve_max_v']:.2f}" if "valve_min_v" in m else " |"
    return (f"| {label} | {m['translation_rmse_m'] * 1e3:.2f} / {m['translation_max_m'] * 1e3:.2f} "
            f"| {m['rotation_rmse_deg']:.3f} / {m['rotation_max_deg']:.3f} "
            f"| {m['joint_rmse_m'] * 1e3:.2f} / {m['joint_max_m'] * 1e3:.2f}{valve} |")


STEWART_HEADER = ("| run | transl. RMSE / EMA [mm] | rot. RMSE / EMA [deg] | joints RMSE / EMA [mm] | valve V |\n"
                  "|---|---|---|---|---|")
ARM_HEADER = ("| run | joints RMSE / EMA [rad] | final error [rad] | settling [s] | torque RMS / max [N m] |\n"
              "|---|---|---|---|---|")


def format_arm_row(label: str, m: dict[str, float]) -> str:
    effort = f"{m['torque_rms_nm']:.3f} / {m['torque_max_nm']:.3f}" if "torque_rms_nm" in m else ""
    settle = "not settled" if m["settling_time_s"] is None else f"{m['settling_time_s']:.2f}"
    return (f"| {label} | {m['joint_rmse_rad']:.5f} / {m['joint_max_rad']:.5f} | {m['final_error_rad']:.2e} "
            f"| {settle} | {effort} |")


def format_table(label: str, m: dict[str, float]) -> str:
    """A one-run metrics table in markdown, Stewart or arm by the keys present."""
    if "translation_rmse_m" in m:
        return STEWART_HEADER + "\n" + format_stewart_row(label, m)
    return ARM_HEADER + "\n" + format_arm_row(label, m)


def metrics_of(run: RunData) -> dict[str, float]:
    if len(run.time) == 0:
        raise LogError(f"{run.log.path}: the log holds no complete tick")
    if run.kind == "stewart":
        return stewart_metrics(run.time, run.truth["pose"], run.reference["pose"], run.truth["leg_length"],
                               run.reference["leg"], run.duration, command=run.truth["valve_voltage"])
    return arm_metrics(run.time, run.truth["theta"], run.reference["theta"], run.duration,
                       torque=run.truth["torque"])


def metrics_from_log(path: str | Path) -> dict[str, float]:
    """The run's metrics (SPEC 2.5 layout), from the MCAP log alone."""
    return metrics_of(read_run(path, topics=("/truth", "/sensors")))
