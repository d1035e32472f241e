"""Tracking metrics from a run's log: the built-in plants' in the layout of Vargas (2021),
Table 7.6 (docs/models/stewart-control.md#metrics), any plant's per channel
(:class:`ChannelMetrics`).

RMSE and maximum absolute error (EMA) of the concatenated translation errors [m],
rotation errors [deg] and joint errors [m] (the arm: joint errors [rad]) over the window
2..20 s of a 20 s run, scaled to other durations (0.1 D .. D for a run of D seconds).

The metrics are accumulated tick by tick as the log streams past (:class:`StewartMetrics`,
:class:`ArmMetrics`), so a log of any length takes the same memory.  A log that is not whole
(a killed run, a full disk, a corrupt record) gives metrics over the part of the window it
covers, with ``complete`` false and the span in ``logged_s``.
"""

from __future__ import annotations

import math
from array import array
from pathlib import Path

import numpy as np

from io_bridge.errors import LogError
from io_bridge.log.rundata import RunData, read_run

SEED_TABLE_7_6 = {  # Vargas (2021), Table 7.6: translation, rotation, joints as (RMSE, EMA) in mm, deg, mm
    "PI, Trajectory 1, simulation": ((1.83, 4.96), (0.34, 0.88), (3.57, 9.60)),
    "PI, Trajectory 1, experiment": ((2.03, 5.63), (0.29, 0.72), (3.65, 7.84)),
    "CT, Trajectory 1, simulation": ((0.34, 1.23), (0.04, 0.14), (0.23, 1.10)),
    "CT, Trajectory 1, experiment": ((0.88, 3.11), (0.10, 0.32), (1.01, 4.10)),
    "CT, Trajectory 2, experiment": ((1.77, 5.32), (0.04, 0.30), (2.07, 6.78)),
}
SETTLE_BAND = 0.02  # of the reference's largest move: the settling band of an arm run


def window(duration: float) -> tuple[float, float]:
    """Metric window [s]: 2..20 s of a 20 s run, the same fractions of another duration."""
    return 0.1 * duration, duration


class _Error:
    """RMSE and max |e| of error samples added one by one."""

    def __init__(self):
        self.sq, self.max, self.n = 0.0, 0.0, 0

    def add(self, e: float) -> None:
        self.sq += e * e
        self.n += 1
        if abs(e) > self.max:
            self.max = abs(e)

    def rmse(self) -> float:
        return math.sqrt(self.sq / self.n)


class StewartMetrics:
    """Table 7.6 of a Stewart run of ``duration`` s, tick by tick: the errors desired - actual of
    the pose (translation [m], rotation [deg]) and the legs [m], and the applied valve volts."""

    def __init__(self, duration: float):
        self.t0, self.t1 = window(duration)
        self.translation, self.rotation, self.joint = _Error(), _Error(), _Error()
        self.valve_min, self.valve_max = math.inf, -math.inf

    def add(self, time: float, sensors, truth) -> None:
        if not self.t0 - 1e-9 <= time <= self.t1 + 1e-9:
            return
        pose, ref = truth.pose, sensors.reference.pose
        for j in range(3):
            self.translation.add(ref[j] - pose[j])
            self.rotation.add(math.degrees(ref[j + 3] - pose[j + 3]))
        for desired, actual in zip(sensors.reference.leg, truth.leg_length):
            self.joint.add(desired - actual)
        volts = truth.valve_voltage
        self.valve_min, self.valve_max = min(self.valve_min, *volts), max(self.valve_max, *volts)

    def result(self) -> dict[str, float]:
        return {"translation_rmse_m": self.translation.rmse(), "translation_max_m": self.translation.max,
                "rotation_rmse_deg": self.rotation.rmse(), "rotation_max_deg": self.rotation.max,
                "joint_rmse_m": self.joint.rmse(), "joint_max_m": self.joint.max,
                "valve_min_v": self.valve_min, "valve_max_v": self.valve_max}

    @property
    def ticks(self) -> int:
        return self.joint.n // 6


class ArmMetrics:
    """The arm's metrics of a run of ``duration`` s, tick by tick: joint errors [rad] and
    applied torque [N m] over the window; ``final_error_rad``, the largest joint error over the
    last 10 % of the run; ``settling_time_s``, when the error last leaves the band of
    SETTLE_BAND times the reference's largest distance from the arm's initial angles (None if
    it is outside at the end).  Keeps one error per tick (8 bytes) for the settling time."""

    def __init__(self, duration: float):
        self.t0, self.t1 = window(duration)
        self.joint, self.torque = _Error(), _Error()
        self.times, self.errors = array("d"), array("d")
        self.start: tuple[float, float] | None = None
        self.reach = 0.0  # largest |reference - initial angle|, rad

    def add(self, time: float, sensors, truth) -> None:
        theta, ref = truth.theta, sensors.reference.theta
        if self.start is None:
            self.start = (theta[0], theta[1])
        self.reach = max(self.reach, abs(ref[0] - self.start[0]), abs(ref[1] - self.start[1]))
        e0, e1 = ref[0] - theta[0], ref[1] - theta[1]
        self.times.append(time)
        self.errors.append(max(abs(e0), abs(e1)))
        if self.t0 - 1e-9 <= time <= self.t1 + 1e-9:
            self.joint.add(e0)
            self.joint.add(e1)
            for tau in truth.torque:
                self.torque.add(tau)

    def result(self, duration: float) -> dict[str, float | None]:
        """``duration``: the span the log covers [s]."""
        time, error = np.frombuffer(self.times), np.frombuffer(self.errors)
        outside = np.nonzero(error > SETTLE_BAND * self.reach)[0]
        period = float(time[1] - time[0]) if len(time) > 1 else 0.0
        if len(outside) == 0:
            settling = float(time[0])
        elif outside[-1] == len(time) - 1:
            settling = None
        else:
            settling = float(time[outside[-1]] + period)
        return {"joint_rmse_rad": self.joint.rmse(), "joint_max_rad": self.joint.max,
                "torque_rms_nm": self.torque.rmse(), "torque_max_nm": self.torque.max,
                "final_error_rad": float(error[time >= 0.9 * duration - 1e-9].max()),
                "settling_time_s": settling}

    @property
    def ticks(self) -> int:
        return self.joint.n // 2


class ChannelMetrics:
    """Any plant's metrics of a run of ``duration`` s, tick by tick, over the same window as
    the built-in plants': for each sensor channel with a reference, the RMSE and maximum of
    reference - plant (the variable behind the channel; a derived channel without one: the
    channel as the controller saw it), ``NAME.rmse`` and ``NAME.max_error`` in its unit; for
    each actuator, the range of the plant input applied, ``NAME.min`` and ``NAME.max``."""

    def __init__(self, run: RunData):
        self.t0, self.t1 = window(float(run.config["run"]["duration"]))
        channels = run.channels
        outputs = run.info.metadata.get("plant", {}).get("outputs", "").split(",")
        self.tracked = []  # (name, reference index, ("outputs", i) or ("values", i))
        for k, signal in enumerate(run.config["reference"].get("signal", [])):
            c = channels.sensor(signal["sensor"])
            source = (("outputs", outputs.index(c.variable)) if c.variable in outputs else
                      ("values", channels.names[c.name]))
            self.tracked.append((c.name, k, source))
        self.errors = {name: _Error() for name, _, _ in self.tracked}
        self.actuators = [a.name for a in channels.actuators]
        self.low, self.high = [math.inf] * len(self.actuators), [-math.inf] * len(self.actuators)
        self.n = 0

    def add(self, time: float, sensors, truth) -> None:
        if not self.t0 - 1e-9 <= time <= self.t1 + 1e-9:
            return
        self.n += 1
        for name, k, (where, i) in self.tracked:
            actual = truth.outputs[i] if where == "outputs" else sensors.values[i]
            self.errors[name].add(sensors.reference[k] - actual)
        for j, u in enumerate(truth.inputs):
            self.low[j], self.high[j] = min(self.low[j], u), max(self.high[j], u)

    @property
    def ticks(self) -> int:
        return self.n

    def result(self) -> dict[str, float]:
        out = {}
        for name, e in self.errors.items():
            out[f"{name}.rmse"], out[f"{name}.max_error"] = e.rmse(), e.max
        for name, lo, hi in zip(self.actuators, self.low, self.high):
            out[f"{name}.min"], out[f"{name}.max"] = lo, hi
        return out


def run_with_metrics(path: str | Path, max_rows: int | None = 50_000) -> RunData:
    """The run logged at ``path`` (:func:`io_bridge.log.rundata.read_run`, ``max_rows`` rows),
    its ``metrics`` computed from every tick as the log streams past."""
    accumulator = None

    def on_tick_of(run: RunData):
        nonlocal accumulator
        duration = float(run.config["run"]["duration"])
        accumulator = (StewartMetrics(duration) if run.kind == "stewart" else ArmMetrics(duration)
                       if run.kind == "arm" else ChannelMetrics(run))
        return accumulator.add

    run = read_run(path, max_rows=max_rows, on_tick_of=on_tick_of)
    run.metrics = _result(run, accumulator)
    return run


def _result(run: RunData, accumulator) -> dict | None:
    """The metrics, with the window, ``complete`` and the simulated span ``logged_s`` the log
    covers; None when no tick of the window is in the log (``run.metrics_problem`` says why)."""
    if accumulator is None or accumulator.ticks == 0:
        run.metrics_problem = ("the log holds no complete tick" if run.ticks == 0 else
                               f"the log's ticks end at {run.last_time + run.period:.3f} s, before the metric window starts at "
                               f"{window(float(run.config['run']['duration']))[0]:g} s")
        return None
    out = accumulator.result(run.duration) if run.kind == "arm" else accumulator.result()
    out["window_start_s"], out["window_end_s"] = accumulator.t0, min(accumulator.t1, run.duration)
    out["complete"] = run.info.complete
    out["logged_s"] = run.duration
    return out


def metrics_of(run: RunData) -> dict:
    """The metrics of a run read by :func:`run_with_metrics`; LogError when it has none."""
    if run.metrics is None:
        raise LogError(f"{run.path}: no metrics: {run.metrics_problem}")
    return run.metrics


def metrics_from_log(path: str | Path) -> dict:
    """The run's metrics (the layout of docs/models/stewart-control.md#metrics), from the MCAP log
    alone; LogError when it has none."""
    return metrics_of(run_with_metrics(path, max_rows=0))


def percentiles(values: np.ndarray) -> dict[str, float]:
    """p50, p99 and max of the finite values (NaN if none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def marked(label: str, m: dict) -> str:
    """A run's label, marked INCOMPLETE with the span its log covers when the log is not whole."""
    return label if m.get("complete", True) else f"{label} (INCOMPLETE: the log covers {m['logged_s']:.3f} s)"


def format_stewart_row(label: str, m: dict[str, float]) -> str:
    valve = f" | {m['valve_min_v']:.2f} .. {m['valve_max_v']:.2f}" if "valve_min_v" in m else " |"
    label = marked(label, m)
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
    label = marked(label, m)
    return (f"| {label} | {m['joint_rmse_rad']:.5f} / {m['joint_max_rad']:.5f} | {m['final_error_rad']:.2e} "
            f"| {settle} | {effort} |")


CHANNEL_HEADER = "| run | channel | tracking RMSE / max error | plant input min .. max |\n|---|---|---|---|"


def channel_names(m: dict) -> tuple[list[str], list[str]]:
    """(tracked sensor channels, actuator channels) of a channel metrics dict, in order."""
    tracked = [k[:-len(".rmse")] for k in m if k.endswith(".rmse")]
    actuators = [k[:-len(".min")] for k in m if k.endswith(".min")]
    return tracked, actuators


def format_channel_rows(label: str, m: dict, units: dict[str, str] | None = None) -> list[str]:
    """One row per tracked sensor channel and per actuator; ``units``: channel -> unit."""
    units = units or {}
    label = marked(label, m)
    tracked, actuators = channel_names(m)
    unit = lambda name: f" {units[name]}" if units.get(name) else ""  # noqa: E731
    rows = [f"| {label} | {n} | {m[n + '.rmse']:.4g} / {m[n + '.max_error']:.4g}{unit(n)} | |" for n in tracked]
    rows += [f"| {label} | {n} | | {m[n + '.min']:.4g} .. {m[n + '.max']:.4g}{unit(n)} |" for n in actuators]
    return rows


def format_table(label: str, m: dict[str, float], units: dict[str, str] | None = None) -> str:
    """A one-run metrics table in markdown: Stewart, arm or any plant's channels, by the keys present."""
    if "translation_rmse_m" in m:
        return STEWART_HEADER + "\n" + format_stewart_row(label, m)
    if "joint_rmse_rad" in m:
        return ARM_HEADER + "\n" + format_arm_row(label, m)
    return "\n".join([CHANNEL_HEADER, *format_channel_rows(label, m, units)])


