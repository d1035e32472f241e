"""``hil report``: PNG figures and a ``report.md`` of one or more runs, from their MCAP logs.

Figures in the spirit of the Stewart seed's chapter 7: desired vs actual trajectories per
coordinate, errors in task and joint space, control signals and hydraulic forces (the arm:
angles vs references, errors, torques; a user's FMU: each channel).  Lengths in mm and angles in deg for the Stewart
platform, rad for the arm (as in the metrics tables); errors are desired - actual.  The
metric window (docs/models/stewart-control.md#metrics) is marked in every error figure; the
part before it (start-up transient) is shaded.

Layout of DIR: ``report.md``, ``metrics.json`` (label -> metrics, null where a log has no
complete tick) and one folder of figures per run, named after the log.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from io_bridge.analysis import runinfo
from io_bridge.analysis.metrics import ARM_HEADER, CHANNEL_HEADER, STEWART_HEADER, percentiles
from io_bridge.config.faults import EVENT_END, EVENT_START
from io_bridge.config.toml import to_toml
from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.log.rundata import RunData

MAX_ROWS = 20_000  # points of each plotted series: a longer run is thinned to every n-th tick
LEG_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"]
DESIRED = dict(color="black", linestyle="--", linewidth=1.0)
ACTUAL = dict(color="#1f77b4", linewidth=1.2)
DPI = 110


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class _Figures:
    """Figure helpers bound to one run: its time axis, metric window and output folder.

    Every figure: a title with the log's name (and INCOMPLETE LOG when cut short), one
    legend for the figure above the panels (never over the data), units on every axis,
    simulated time on x over the whole run, and the part before the metric window shaded.
    """

    def __init__(self, run: RunData, folder: Path, metrics: dict | None, status: runinfo.Status):
        self.run, self.folder, self.status = run, folder, status
        self.t = run.time
        self.window = (metrics["window_start_s"], metrics["window_end_s"]) if metrics else None
        self.written: list[tuple[str, Path]] = []
        self.plt = _plt()
        self.t_end = max(status.duration, status.simulated, 1e-3)  # an incomplete log: the missing part shows
        self.faults = [(t, kind) for t, kind, _ in run.events if kind in (EVENT_START, EVENT_END)]

    def grid(self, rows: int, cols: int, title: str, height: float = 2.2, width: float = 5.4, sharey=False):
        fig, axes = self.plt.subplots(rows, cols, figsize=(width * cols if cols > 1 else 2 * width, height * rows + 1.2),
                                      sharex=True, sharey=sharey, squeeze=False, layout="constrained")
        suffix = (f"   [INCOMPLETE LOG: it ends at {self.status.simulated:.2f} s of {self.status.duration:g} s]"
                  if self.status.incomplete else "")
        fig.suptitle(f"{title}\n{self.run.path.stem}{suffix}", fontsize=10)
        for ax in axes[-1]:
            ax.set_xlabel("simulated time [s]")
        for ax in axes.flat:
            ax.grid(True, alpha=0.3)
            ax.set_xlim(0.0, self.t_end)
        fig._hil_clipped = False  # set by fit_to_window
        return fig, axes

    def shade(self, ax) -> None:
        """Shade the part before the metric window (start-up), mark every fault's start (dashed)
        and end (dotted) in red, and, for an incomplete log, hatch the part of the configured
        duration that is not in the log."""
        if self.window:
            ax.axvspan(0.0, self.window[0], color="0.85", alpha=0.6, linewidth=0, zorder=0)
            ax.axvline(self.window[0], color="0.4", linestyle=":", linewidth=1.0)
        for t, kind in self.faults:
            ax.axvline(t, color="#d62728", linestyle="--" if kind == EVENT_START else ":", linewidth=0.9)
        self.hatch_missing(ax)

    def hatch_missing(self, ax) -> None:
        if self.status.incomplete and self.status.simulated < self.t_end:
            ax.axvspan(self.status.simulated, self.t_end, facecolor="none", edgecolor="#d62728", hatch="//",
                       linewidth=0, alpha=0.5, zorder=0)

    def fit_to_window(self, fig, ax, values) -> None:
        """Fit the y range to the values inside the metric window, so that the start-up
        transient does not flatten the tracking errors (the figure legend says so)."""
        if not self.window:
            return
        full = np.asarray(values, dtype=float)
        v = full[self.t >= self.window[0] - 1e-9]
        if not v.size or not np.isfinite(v).any():
            return
        lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
        pad = 0.12 * max(hi - lo, 1e-12)
        lo, hi = min(lo - pad, 0.0) if lo <= 0 else lo - pad, hi + pad
        if np.nanmin(full) < lo or np.nanmax(full) > hi:
            ax.set_ylim(lo, hi)
            fig._hil_clipped = True

    def legend(self, fig, handles, labels, shaded: bool = True) -> None:
        handles, labels = list(handles), list(labels)
        if shaded and self.window:
            from matplotlib.patches import Patch

            handles.append(Patch(facecolor="0.85", edgecolor="0.4", linestyle=":"))
            labels.append(f"before the metric window (0 .. {self.window[0]:g} s"
                          + ("; y range fits the window, start-up clipped)" if fig._hil_clipped else ")"))
        if self.faults:
            from matplotlib.lines import Line2D

            handles += [Line2D([], [], color="#d62728", linestyle="--"), Line2D([], [], color="#d62728", linestyle=":")]
            labels += ["a fault starts", "a fault ends"]
        if self.status.incomplete:
            from matplotlib.patches import Patch

            handles.append(Patch(facecolor="none", edgecolor="#d62728", hatch="//"))
            labels.append(f"not in the log (cut short at {self.status.simulated:.2f} s)")
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 7), fontsize=8, frameon=False)

    def save(self, fig, name: str, caption: str) -> None:
        path = self.folder / f"{name}.png"
        fig.savefig(path, dpi=DPI)
        self.plt.close(fig)
        self.written.append((caption, path))

    def desired_actual(self, name, caption, title, desired, actual, labels, units, scale, cols=2,
                       dlabel="desired", alabel="actual", limits=None):
        """One panel per coordinate; ``limits``: (low, high, label) drawn in every panel,
        which then share that y range."""
        k = actual.shape[1]
        rows = (k + cols - 1) // cols
        fig, axes = self.grid(rows, cols, title, sharey=limits is not None)
        flat = axes.flatten(order="F")
        for j in range(k):
            ax = flat[j]
            ha = ax.plot(self.t, actual[:, j] * scale[j], **ACTUAL)[0]
            hd = ax.plot(self.t, desired[:, j] * scale[j], **DESIRED)[0]
            ax.set_ylabel(f"{labels[j]} [{units[j]}]")
            self.shade(ax)
            if limits is not None:
                ax.tick_params(labelleft=True)
                hl = [ax.axhline(v, color="#d62728", linestyle="-.", linewidth=0.8) for v in limits[:2]][0]
                span = limits[1] - limits[0]
                ax.set_ylim(limits[0] - 0.05 * span, limits[1] + 0.05 * span)
        handles, names = [hd, ha], [dlabel, alabel]
        if limits is not None:
            handles.append(hl)
            names.append(limits[2])
        self.legend(fig, handles, names)
        self.save(fig, name, caption)

    def per_leg(self, name, caption, title, values, ylabel, label=None, second=None, second_label=None,
                fit=False, zero=False):
        """A 3 x 2 grid, leg 1..3 left and 4..6 right, one y range for all six legs."""
        fig, axes = self.grid(3, 2, title, sharey=True)
        handles = []
        for i, ax in enumerate(axes.flatten(order="F")):
            h = ax.plot(self.t, values[:, i], color=LEG_COLORS[i], linewidth=1.0)[0]
            if second is not None:
                h2 = ax.plot(self.t, second[:, i], color="0.35", linewidth=1.0, linestyle="--")[0]
            ax.set_ylabel(f"leg {i + 1}: {ylabel}")
            if zero:
                ax.axhline(0.0, color="0.5", linewidth=0.6)
            ax.tick_params(labelleft=True)
            self.shade(ax)
            if i == 0 and label:
                handles = [(h, label)] + ([(h2, second_label)] if second is not None else [])
        if fit:
            self.fit_to_window(fig, axes[0, 0], values)
        self.legend(fig, [h for h, _ in handles], [lab for _, lab in handles])
        self.save(fig, name, caption)

    def errors(self, name, caption, title, panels, fit=True, offsets=None):
        """panels: (values (n, k), labels, ylabel) per subplot, one row each; the colours
        run on across the panels (``offsets``: first colour of each panel)."""
        fig, axes = self.grid(len(panels), 1, title, height=2.6)
        handles, labels = [], []
        first = 0
        for p, (ax, (values, names, ylabel)) in enumerate(zip(axes[:, 0], panels)):
            first = offsets[p] if offsets else first
            for j in range(values.shape[1]):
                handles.append(ax.plot(self.t, values[:, j], color=LEG_COLORS[(first + j) % 6], linewidth=1.0)[0])
                labels.append(names[j])
            first += values.shape[1]
            ax.axhline(0.0, color="0.5", linewidth=0.6)
            ax.set_ylabel(ylabel)
            self.shade(ax)
            if fit:
                self.fit_to_window(fig, ax, values)
        self.legend(fig, handles, labels)
        self.save(fig, name, caption)


def _stewart_figures(f: _Figures) -> None:
    tr, ref = f.run.truth, f.run.reference
    p = runinfo.plant_params(f.run)
    deg = np.degrees(1.0)
    coords = ["p_x", "p_y", "p_z", "alpha", "beta", "gamma"]
    units = ["mm"] * 3 + ["deg"] * 3
    f.desired_actual("pose", "Pose: desired vs actual per coordinate", "Top pose: desired vs actual",
                     ref["pose"], tr["pose"], coords, units, [1e3] * 3 + [deg] * 3)
    f.desired_actual("legs", "Leg lengths: desired vs actual", "Leg lengths: desired vs actual",
                     ref["leg"], tr["leg_length"], [f"L{i + 1}" for i in range(6)], ["mm"] * 6, [1e3] * 6,
                     limits=(p.l_min * 1e3, p.l_max * 1e3,
                             f"stroke limits l_min = {p.l_min * 1e3:g} mm, l_max = {p.l_max * 1e3:g} mm"))
    err = ref["pose"] - tr["pose"]
    f.errors("task_errors", "Errors in task space (desired - actual)", "Task-space errors (desired - actual)",
             [(err[:, :3] * 1e3, ["e_x", "e_y", "e_z"], "translation error [mm]"),
              (err[:, 3:] * deg, ["e_alpha", "e_beta", "e_gamma"], "rotation error [deg]")])
    f.per_leg("joint_errors", "Errors in joint space (desired - actual leg length)",
              "Joint-space errors (desired - actual leg length)", (ref["leg"] - tr["leg_length"]) * 1e3,
              "error [mm]", fit=True, zero=True)
    f.per_leg("valves", "Control signals: valve voltages applied (after the DAC)",
              "Control signals: valve voltages applied (after the DAC)", tr["valve_voltage"], "voltage [V]",
              zero=True, fit=True)
    f.per_leg("forces", "Hydraulic forces p1 A1 - p2 A2 (positive pushes the leg out)",
              "Hydraulic forces p1 A1 - p2 A2 (positive pushes the leg out)", tr["hydraulic_force"], "force [N]",
              zero=True)
    f.per_leg("pressures", "Chamber pressures", "Chamber pressures", tr["p1"] / 1e5, "pressure [bar]",
              label="p1 (chamber 1)", second=tr["p2"] / 1e5, second_label="p2 (chamber 2)")


def _arm_figures(f: _Figures) -> None:
    tr, ref = f.run.truth, f.run.reference
    f.desired_actual("angles", "Joint angles vs references", "Joint angles vs references", ref["theta"],
                     tr["theta"], ["theta_1", "theta_2"], ["rad"] * 2, [1.0, 1.0], cols=1, dlabel="reference")
    f.desired_actual("velocities", "Joint velocities vs references", "Joint velocities vs references",
                     ref["omega"], tr["omega"], ["omega_1", "omega_2"], ["rad/s"] * 2, [1.0, 1.0], cols=1,
                     dlabel="reference")
    # a step response is all transient: the error plots keep their full range
    f.errors("errors", "Joint errors (reference - actual)", "Joint errors (reference - actual)",
             [((ref["theta"] - tr["theta"])[:, [j]], [f"e_{j + 1}"], f"e_{j + 1} [rad]") for j in range(2)],
             fit=False, offsets=(0, 1))
    f.errors("torques", "Joint torques applied (after the DAC and the amplifier)",
             "Joint torques applied (after the DAC and the amplifier)",
             [(tr["torque"][:, [j]], [f"tau_{j + 1}"], f"tau_{j + 1} [N m]") for j in range(2)],
             fit=False, offsets=(0, 1))


def _channel_figures(f: _Figures) -> None:
    """A user's FMU: each sensor channel (reference, as the controller saw it, the plant) and each
    actuator (the plant input applied), one panel each."""
    run = f.run
    sensors, actuators = run.channels.sensors, run.channels.actuators
    fig, axes = f.grid(len(sensors), 1, "Sensor channels: reference, as the controller saw it, the plant", height=2.2)
    handles = {}
    for ax, c in zip(axes[:, 0], sensors):
        for values, label, style in ((run.reference_of(c.name), "reference", DESIRED),
                                     (run.sensor(c.name), "sensor", ACTUAL),
                                     (run.truth_of(c.name), "plant", dict(color="#2ca02c", linewidth=0.8))):
            if values is not None:
                handles[label] = ax.plot(f.t, values, **style)[0]
        ax.set_ylabel(f"{c.name} [{c.unit}]" if c.unit else c.name)
        f.shade(ax)
    f.legend(fig, list(handles.values()), list(handles))
    f.save(fig, "sensors", "Sensor channels")
    f.errors("actuators", "Actuators: the plant inputs applied (after the DAC and scale)",
             "Actuators: the plant inputs applied (after the DAC and scale)",
             [(run.truth_of(a.name)[:, None], [a.name], f"{a.name} [{a.unit}]" if a.unit else a.name)
              for a in actuators], fit=False, offsets=list(range(len(actuators))))


def _timing_figure(f: _Figures, timing: dict) -> None:
    if not len(timing["time"]):
        return
    series = [(k, lab) for k, lab in (("compute", "controller compute"), ("latency", "sensor-to-command latency"),
                                      ("jitter", "tick jitter"), ("step", "FMU step"))
              if np.isfinite(timing[k]).any()]  # tick jitter: NaN throughout a lockstep run
    fig, axes = f.grid(len(series), 1, "Timing per tick (wall clock, from /timing)", height=2.0)
    h = None
    for ax, (k, lab) in zip(axes[:, 0], series):
        v = timing[k] * 1e6
        finite = v[np.isfinite(v)]
        if finite.size < 0.9 * v.size:  # NaN = not known when the tick was logged: a line would break up
            ax.plot(timing["time"], v, ".", color="#1f77b4", markersize=2)
        else:
            ax.plot(timing["time"], v, color="#1f77b4", linewidth=0.6)
        p50, p99 = (percentiles(finite)[q] for q in ("p50", "p99"))
        h = ax.axhline(p99, color="#d62728", linestyle="--", linewidth=0.8)
        note = f"p50 {p50:.0f} us, p99 {p99:.0f} us, max {finite.max():.0f} us"
        if finite.size < v.size:
            note += f"; in the log for {finite.size} of {v.size} ticks"
        if finite.max() > 4 * p99 > 0:  # a few outliers would flatten the plot
            ax.set_ylim(min(0.0, float(finite.min())), 2 * p99)
            note += " (y clipped at 2 x p99)"
        ax.text(0.99, 0.95, note, transform=ax.transAxes, ha="right", va="top", fontsize=7,
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8))
        ax.set_ylabel(f"{lab} [us]", fontsize=8)
        f.hatch_missing(ax)
    f.legend(fig, [h], ["p99"], shaded=False)
    f.save(fig, "timing", "Timing per tick")


def _unique_folder(out: Path, stem: str, used: set[str]) -> str:
    name, i = stem, 2
    while name in used:
        name, i = f"{stem}-{i}", i + 1
    used.add(name)
    return name


def _run_section(run: RunData, out: Path, folder_name: str) -> tuple[str, runinfo.Status]:
    status = runinfo.status_of(run)
    metrics, timing = run.metrics, run.timing
    folder = out / folder_name
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"## {run.path.stem}", ""]
    if status.incomplete:
        lines += [f"**{status.headline}.**", ""]
    else:
        lines += [f"**Status**: {status.headline}", ""]
    lines += [f"- log: `{run.path}`"] + runinfo.description_lines(run, status) + [""]
    counters = {k: v for k, v in run.info.metadata.get("run_status", {}).items() if k not in ("status", "reason")}
    if counters:
        lines += ["- counters: " + ", ".join(f"{k} {v}" for k, v in counters.items()), ""]
    lines += ["### Metrics", ""] + runinfo.metrics_lines(run, status)
    lines += ["### Timing", ""]
    lines += runinfo.timing_lines(run)
    events = [e for e in run.events if not e[1].startswith("status")]
    lines += ["", "### Events", ""]
    if events:
        shown = events[:20]
        lines += ["| time [s] | kind | detail |", "|---|---|---|"]
        lines += [f"| {t:.3f} | {k} | {d} |" for t, k, d in shown]
        if len(events) > len(shown):
            lines.append(f"\n({len(events) - len(shown)} more events not shown)")
    else:
        lines.append("none")
    lines += ["", "### Figures", ""]
    if len(run.time):
        f = _Figures(run, folder, metrics, status)
        {"stewart": _stewart_figures, "arm": _arm_figures, "channels": _channel_figures}[run.kind](f)
        _timing_figure(f, timing)
        if f.window:
            lines += [f"Shaded: before the metric window ({f.window[0]:g} s, start-up transient). "
                      "Errors are desired - actual.", ""]
        for caption, path in f.written:
            lines += [f"{caption}:", "", f"![{caption}]({path.relative_to(out).as_posix()})", ""]
    else:
        lines += ["none: the log holds no complete tick", ""]
    lines += ["### Config", "", "```toml", to_toml(run.config), "```", ""]
    return "\n".join(lines), status


def report(log_paths, out_dir: str | Path) -> Path:
    """Write figures, ``report.md`` and ``metrics.json`` of the runs to ``out_dir``; returns
    the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    used: set[str] = set()
    sections, rows, all_metrics = [], {"stewart": [], "arm": [], "channels": []}, {}
    statuses = []
    for path in log_paths:
        run = run_with_metrics(path, max_rows=MAX_ROWS)
        text, status = _run_section(run, out, _unique_folder(out, Path(path).stem, used))
        sections.append(text)
        statuses.append((runinfo.label_of(run), status))
        all_metrics[runinfo.label_of(run)] = run.metrics
        if run.metrics:
            rows[run.kind].append(runinfo.metrics_row(run))
    head = ["# HIL run report", "", f"{len(sections)} run(s), from their MCAP logs (`hil report`).", ""]
    if len(sections) > 1:
        head += ["## All runs", ""]
        head += [f"- {label}: {'**' + s.headline + '**' if s.incomplete else s.headline}" for label, s in statuses]
        head.append("")
        for kind, header in (("stewart", STEWART_HEADER), ("arm", ARM_HEADER), ("channels", CHANNEL_HEADER)):
            if rows[kind]:
                head += [header, *rows[kind], ""]
    md = out / "report.md"
    md.write_text("\n".join(head + sections))
    (out / "metrics.json").write_text(json.dumps(all_metrics, indent=2))
    return md
