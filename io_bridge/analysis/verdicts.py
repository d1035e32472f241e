"""The verdicts of a run's checks (``[[check]]``, :mod:`io_bridge.config.checks`), from its log
alone: each check's measured value over its window, its bound, pass or fail.

Values, over the window [start, end) (counted from the first ``after`` event when given: a
fault that starts at the window's end is outside it), on every logged tick:

- ``max_abs``: the largest |signal|; ``rms``: its root mean square;
- ``within``: the largest |signal - reference| (the reference of the channel named);
- ``settles``: the time from the window's start at which the signal last entered the band of
  ``tolerance`` around its reference (or ``target``) for good; infinite when it is outside at
  the window's end;
- ``never``: the number of ``event`` events in the window;
- ``event``: the time from the window's start to the first ``event`` event (infinite if none).

A value passes when it is at most the bound.  A check whose window holds no tick, or whose
``after`` event never came, fails and says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from io_bridge.config.checks import Check
from io_bridge.log.rundata import RunData


@dataclass(frozen=True)
class Verdict:
    check: Check
    passed: bool
    value: float | None  # the measured value (None: it could not be measured)
    message: str  # what was measured against what

    @property
    def bound(self) -> float:
        return self.check.bound


def _events(run: RunData, kind: str) -> np.ndarray:
    """The times [s] of every event of ``kind``: the log's /events (and /status changes as
    "status STATE"); "late" are the ticks whose command came late."""
    if kind == "late":
        late = run.timing.get("late", np.zeros(0))
        return run.timing["time"][late.astype(bool)] if len(late) else np.zeros(0)
    return np.array([t for t, k, _ in run.events if k == kind])


def _window(run: RunData, check: Check) -> tuple[float, float] | str:
    """[t0, t1] of the check's window in the run's time, or why there is none."""
    origin = 0.0
    if check.after:
        times = _events(run, check.after)
        if not len(times):
            return f"no {check.after} event in the log"
        origin = float(times.min())
    end = run.duration if check.end is None else origin + check.end
    return origin + check.start, end


def _series(run: RunData, name: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(values, reference or None) of a signal per kept tick."""
    head, _, rest = name.partition(".")
    if head == "error":
        return run.reference_of(rest) - run.sensor(rest), None
    if head == "truth":
        return run.truth_of(rest), run.reference_of(rest) if rest in run.channels.names else None
    actuators = [a.name for a in run.channels.actuators]
    if name in actuators:
        a = run.channels.actuators[actuators.index(name)]
        return (run.truth_of(name) - a.offset) / a.scale, None  # the volts that reached the plant
    return run.sensor(name), run.reference_of(name)


def verdict(run: RunData, check: Check) -> Verdict:
    """The verdict of ``check`` on ``run`` (read with every tick, metrics computed)."""
    def result(value: float, what: str) -> Verdict:
        passed = bool(value <= check.bound)
        return Verdict(check, passed, value, f"{what} = {value:.6g} {'<=' if passed else '>'} bound {check.bound:g}")

    if check.signal and check.signal.startswith("metric."):
        key = check.signal.removeprefix("metric.")
        if not run.metrics or key not in run.metrics or run.metrics[key] is None:
            return Verdict(check, False, None, f"no metric {key}: {run.metrics_problem or 'not in this run'}")
        return result(float(run.metrics[key]), key)
    window = _window(run, check)
    if isinstance(window, str):
        return Verdict(check, False, None, window)
    t0, t1 = window
    where = f"[{t0:g}, {t1:g}) s"
    if check.kind in ("never", "event"):
        times = _events(run, check.event)
        inside = times[(times >= t0 - 1e-9) & (times < t1 - 1e-9)]
        if check.kind == "never":
            return result(float(len(inside)), f"{check.event} events in {where}")
        first = float(inside.min()) - t0 if len(inside) else math.inf
        return result(first, f"time to the first {check.event} after {t0:g} s")
    values, reference = _series(run, check.signal)
    inside = (run.time >= t0 - 1e-9) & (run.time < t1 - 1e-9)
    if not inside.any():
        return Verdict(check, False, None, f"no logged tick in {where}")
    v = values[inside]
    if check.kind == "max_abs":
        return result(float(np.max(np.abs(v))), f"max |{check.signal}| in {where}")
    if check.kind == "rms":
        return result(float(np.sqrt(np.mean(v ** 2))), f"rms of {check.signal} in {where}")
    goal = np.full(v.shape, check.target) if check.target is not None else reference[inside]
    if check.kind == "within":
        return result(float(np.max(np.abs(v - goal))), f"max |{check.signal} - reference| in {where}")
    outside = np.abs(v - goal) > check.tolerance
    t = run.time[inside]
    if outside[-1]:
        return result(math.inf, f"{check.signal} still outside +-{check.tolerance:g} at {t[-1]:g} s; settling time")
    last_out = np.flatnonzero(outside)
    settled = (t[last_out[-1] + 1] if len(last_out) else t[0]) - t0
    return result(float(settled), f"{check.signal} within +-{check.tolerance:g} for good from t0 + ")


def verdicts(run: RunData, checks) -> list[Verdict]:
    return [verdict(run, c) for c in checks]
