"""What ``hil review`` and ``hil report`` both need from a run read back by
:func:`io_bridge.log.rundata.read_run`: the plant geometry of the run, its status (complete or
not), its timing and events, and its metrics when there are any.

A truncated log (a run that was killed) is a normal input here: every function works on
whatever ticks the log holds, including none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from io_bridge.analysis.metrics import format_arm_row, format_stewart_row, format_table, metrics_of, percentiles
from io_bridge.log.rundata import RunData
from plant_fmu import plant

STEWART_COORDS = ("p_x", "p_y", "p_z", "alpha", "beta", "gamma")
ARM_JOINTS = ("theta_1", "theta_2")


def plant_params(run: RunData):
    """StewartParams or ArmParams of the run's plant (its config's ``plant.parameters``)."""
    return plant(run.kind).params.of_plant(run.config["plant"]["parameters"])


@dataclass
class Status:
    complete: bool  # footer and run_status record read
    status: str  # completed | aborted | failed | incomplete
    reason: str
    simulated: float  # s of simulated time the log covers
    duration: float  # configured duration, s
    ticks: int  # ticks with sensors and truth

    @property
    def incomplete(self) -> bool:
        return not self.complete

    @property
    def headline(self) -> str:
        """One line: ``completed: 20000 ticks`` or ``INCOMPLETE LOG: ...``."""
        if self.complete:
            return f"{self.status}: {self.reason}" if self.reason else self.status
        return (f"INCOMPLETE LOG: it ends at {self.simulated:.3f} s of the configured {self.duration:g} s "
                f"({self.ticks} whole ticks): {self.reason}. Everything here covers only what was logged")


def status_of(run: RunData) -> Status:
    log = run.log
    duration = float(run.config["run"]["duration"])
    if log.complete:
        meta = log.metadata.get("run_status", {})
        return Status(True, meta.get("status", "?"), meta.get("reason", ""), run.duration, duration, len(run.time))
    reason = log.error or ("no run_status record" if log.has_footer else "no footer")
    return Status(False, "incomplete", reason, run.duration, duration, len(run.time))


def label_of(run: RunData) -> str:
    """The run's label in tables: the log's file stem, marked when the log is incomplete."""
    return run.log.path.stem + ("" if run.log.complete else " (INCOMPLETE)")


def safe_metrics(run: RunData) -> tuple[dict[str, float] | None, str]:
    """(metrics, markdown table) of the run, or (None, why not)."""
    try:
        m = metrics_of(run)
    except ValueError as exc:
        return None, f"No metrics: {exc}."
    return m, format_table(label_of(run), m)


def description_lines(run: RunData, status: Status) -> list[str]:
    """Markdown bullets: the config's name and description, plant, controller, reference, I/O
    preset, mode, duration, period and how much the log holds."""
    cfg = run.config
    c = cfg.get("controller", {})
    return [f"- config `{cfg.get('name')}`: {cfg.get('description', '')}",
            f"- plant `{cfg['plant']['model']}`, controller `{c.get('name')}` {c.get('parameters', {})}, "
            f"reference `{cfg.get('reference', {}).get('kind')}`, I/O preset `{cfg.get('io', {}).get('preset')}`",
            f"- mode `{cfg['run']['mode']}`, duration {cfg['run']['duration']:g} s, period "
            f"{cfg['run']['period'] * 1e3:g} ms; logged {status.ticks} ticks ({status.simulated:.3f} s)"]


def metrics_lines(metrics: dict[str, float] | None, table: str, status: Status) -> list[str]:
    """Markdown: the metric window, then the table (or why there is none)."""
    if not metrics:
        return [table, ""]
    return [f"Window {metrics['window_start_s']:g} .. {metrics['window_end_s']:g} s"
            + (" (of the logged part only: the log is incomplete)" if status.incomplete else "") + ".", "",
            table, ""]


def metrics_row(run: RunData, m: dict[str, float]) -> str:
    return (format_stewart_row if run.kind == "stewart" else format_arm_row)(label_of(run), m)


def timing_of(run: RunData) -> dict[str, np.ndarray]:
    """/timing as arrays: time [s] (seq x period), compute, latency, jitter, step [s]; empty
    arrays when the log has no timing."""
    msgs = run.log.topics.get("/timing", [])
    period = float(run.config["run"]["period"])
    if not msgs:
        return {k: np.zeros(0) for k in ("time", "compute", "latency", "jitter", "step")}
    a = run.log.arrays("/timing", ["seq", "controller_compute", "latency", "tick_jitter", "step_duration"])
    return {"time": a["seq"].astype(float) * period, "compute": a["controller_compute"], "latency": a["latency"],
            "jitter": a["tick_jitter"], "step": a["step_duration"]}


def events_of(run: RunData) -> list[tuple[float, str, str]]:
    """(time [s], kind, detail) of every /events record and /status change, in time order."""
    out = [(float(e.time), e.kind, e.detail) for e in run.log.topics.get("/events", [])]
    period = float(run.config["run"]["period"])
    previous = None
    for s in run.log.topics.get("/status", []):  # STARTING repeats until the controller answers
        state = type(s).State.Name(s.state)
        if (state, s.reason) != previous:
            out.append((s.tick * period, f"status {state}", s.reason))
        previous = (state, s.reason)
    out.sort(key=lambda e: e[0])
    return out


def timing_percentiles(values: np.ndarray, missing: str = "n/a") -> str:
    n, logged = np.asarray(values).size, int(np.isfinite(np.asarray(values, dtype=float)).sum())
    if logged == 0:
        return missing
    p = percentiles(values)
    return (f"p50 {p['p50'] * 1e6:.0f} us, p99 {p['p99'] * 1e6:.0f} us, max {p['max'] * 1e6:.0f} us"
            + (f" (logged for {logged} of {n} ticks)" if logged < n else ""))


def timing_lines(run: RunData, timing: dict[str, np.ndarray]) -> list[str]:
    """Markdown list items: p50 / p99 / max of each /timing series."""
    lockstep = run.config["run"]["mode"] == "lockstep"
    out = []
    for key, label in (("compute", "controller compute"), ("latency", "sensor-to-command latency"),
                       ("jitter", "tick jitter"), ("step", "FMU step")):
        missing = "not measured (lockstep: ticks are not scheduled on the wall clock)" if (
            key == "jitter" and lockstep) else "n/a"
        out.append(f"- {label}: {timing_percentiles(timing[key], missing)}")
    return out
