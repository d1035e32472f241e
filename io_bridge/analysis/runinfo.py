"""What ``hil review`` and ``hil report`` both need from a run read back by
:func:`io_bridge.analysis.metrics.run_with_metrics`: the plant geometry of the run, its status
(complete or not), the lines that describe it, its timing and its metrics when there are any.

A log that is not whole (a killed run, a full disk, a corrupt record) is a normal input here:
every function works on whatever ticks the log holds, including none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from io_bridge.analysis.metrics import (format_arm_row, format_channel_rows, format_stewart_row, format_table,
                                        percentiles)
from io_bridge.config.plant import channel_units
from io_bridge.log.rundata import RunData
from plant_fmu import plant

STEWART_COORDS = ("p_x", "p_y", "p_z", "alpha", "beta", "gamma")
ARM_JOINTS = ("theta_1", "theta_2")


def plant_params(run: RunData):
    """StewartParams or ArmParams of the run's plant (its config's ``plant.parameters``)."""
    return plant(run.kind).params.of_plant(run.config["plant"]["parameters"])


@dataclass
class Status:
    complete: bool  # footer and run_status record read, every message decoded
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
    info, duration = run.info, float(run.config["run"]["duration"])
    if info.complete:
        meta = info.metadata.get("run_status", {})
        return Status(True, meta.get("status", "?"), meta.get("reason", ""), run.duration, duration, run.ticks)
    return Status(False, "incomplete", info.problem, run.duration, duration, run.ticks)


def label_of(run: RunData) -> str:
    """The run's label in tables: the log's file stem."""
    return run.path.stem


def table_of(run: RunData) -> str:
    """The markdown metrics table of the run, or why there is none."""
    if run.metrics is None:
        return f"No metrics: {run.metrics_problem}."
    return format_table(label_of(run), run.metrics, channel_units(run.config))


def description_lines(run: RunData, status: Status) -> list[str]:
    """Markdown bullets: the config's name and description, plant, controller, reference, I/O
    preset, mode, duration, period and how much the log holds."""
    cfg = run.config
    c = cfg.get("controller", {})
    kept = f", plots from every {run.stride}th tick" if run.stride > 1 else ""
    return [f"- config `{cfg.get('name')}`: {cfg.get('description', '')}",
            f"- plant `{cfg['plant'].get('model') or cfg['plant'].get('fmu')}`, "
            f"controller `{c.get('name')}` {c.get('parameters', {})}, "
            f"reference `{cfg.get('reference', {}).get('kind')}`, I/O preset `{cfg.get('io', {}).get('preset')}`",
            f"- mode `{cfg['run']['mode']}`, duration {cfg['run']['duration']:g} s, period "
            f"{cfg['run']['period'] * 1e3:g} ms; logged {status.ticks} ticks ({status.simulated:.3f} s){kept}"]


def metrics_lines(run: RunData, status: Status) -> list[str]:
    """Markdown: the metric window, then the table (or why there is none)."""
    if run.metrics is None:
        return [table_of(run), ""]
    m = run.metrics
    return [f"Window {m['window_start_s']:g} .. {m['window_end_s']:g} s"
            + (" (of the logged part only: the log is incomplete)" if status.incomplete else "") + ".", "",
            table_of(run), ""]


def metrics_row(run: RunData) -> str:
    """The run's row(s) of the metrics table of its plant kind."""
    if run.kind == "channels":
        return "\n".join(format_channel_rows(label_of(run), run.metrics, channel_units(run.config)))
    return (format_stewart_row if run.kind == "stewart" else format_arm_row)(label_of(run), run.metrics)


def timing_percentiles(values: np.ndarray, missing: str = "n/a") -> str:
    n, logged = np.asarray(values).size, int(np.isfinite(np.asarray(values, dtype=float)).sum())
    if logged == 0:
        return missing
    p = percentiles(values)
    return (f"p50 {p['p50'] * 1e6:.0f} us, p99 {p['p99'] * 1e6:.0f} us, max {p['max'] * 1e6:.0f} us"
            + (f" (logged for {logged} of {n} ticks)" if logged < n else ""))


def timing_lines(run: RunData) -> list[str]:
    """Markdown list items: p50 / p99 / max of each /timing series (of the ticks kept)."""
    lockstep = run.config["run"]["mode"] == "lockstep"
    out = []
    for key, label in (("compute", "controller compute"), ("latency", "sensor-to-command latency"),
                       ("jitter", "tick jitter"), ("step", "FMU step")):
        missing = "not measured (lockstep: ticks are not scheduled on the wall clock)" if (
            key == "jitter" and lockstep) else "n/a"
        out.append(f"- {label}: {timing_percentiles(run.timing[key], missing)}")
    if run.stride > 1:
        out.append(f"- (of every {run.stride}th tick)")
    return out
