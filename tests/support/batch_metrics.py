"""The metrics of docs/models/stewart-control.md#metrics computed a second way, with numpy over
whole per-tick arrays: the reference the streaming accumulators of io_bridge.analysis.metrics
are held to."""

import numpy as np

SETTLE_BAND = 0.02


def _rmse_max(errors: np.ndarray) -> tuple[float, float]:
    return float(np.sqrt(np.mean(errors**2))), float(np.max(np.abs(errors)))


def stewart(time, pose, ref_pose, legs, ref_legs, duration: float, command) -> dict[str, float]:
    """time (n,) [s], pose and ref_pose (n, 6) [m, rad], legs and ref_legs (n, 6) [m], command
    (n, 6) [V]; the window 0.1 D .. D."""
    t0, t1 = 0.1 * duration, duration
    inside = (np.asarray(time) >= t0 - 1e-9) & (np.asarray(time) <= t1 + 1e-9)
    error = (np.asarray(ref_pose) - np.asarray(pose))[inside]
    joint = (np.asarray(ref_legs) - np.asarray(legs))[inside]
    out = {}
    out["translation_rmse_m"], out["translation_max_m"] = _rmse_max(error[:, :3])
    out["rotation_rmse_deg"], out["rotation_max_deg"] = _rmse_max(np.degrees(error[:, 3:]))
    out["joint_rmse_m"], out["joint_max_m"] = _rmse_max(joint)
    volts = np.asarray(command)[inside]
    out["valve_min_v"], out["valve_max_v"] = float(volts.min()), float(volts.max())
    return out


def arm(time, theta, ref_theta, duration: float, torque) -> dict[str, float | None]:
    """time (n,) [s], theta and ref_theta (n, 2) [rad], torque (n, 2) [N m]."""
    time, theta, ref_theta = np.asarray(time), np.asarray(theta), np.asarray(ref_theta)
    inside = (time >= 0.1 * duration - 1e-9) & (time <= duration + 1e-9)
    error = np.abs(ref_theta - theta).max(axis=1)
    out = {}
    out["joint_rmse_rad"], out["joint_max_rad"] = _rmse_max((ref_theta - theta)[inside])
    out["torque_rms_nm"], out["torque_max_nm"] = _rmse_max(np.asarray(torque)[inside])
    out["final_error_rad"] = float(error[time >= 0.9 * duration - 1e-9].max())
    outside = np.nonzero(error > SETTLE_BAND * float(np.abs(ref_theta - theta[0]).max()))[0]
    if len(outside) == 0:
        out["settling_time_s"] = float(time[0])
    elif outside[-1] == len(time) - 1:
        out["settling_time_s"] = None
    else:
        out["settling_time_s"] = float(time[outside[-1]] + (time[1] - time[0]))
    return out


def agree(streamed: dict, batch: dict, rel: float = 1e-12) -> bool:
    """Every value of ``batch`` is in ``streamed``, equal to ``rel`` (the sums run in another order)."""
    for key, value in batch.items():
        got = streamed[key]
        if (value is None) != (got is None) or (value is not None and abs(got - value) > rel * max(abs(value), 1e-300)):
            return False
    return True
