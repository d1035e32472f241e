"""``hil report``: PNG figures and a ``report.md`` of one or more runs, from their MCAP logs.

Figures in the spirit of the Stewart seed's chapter 7: desired vs actual trajectories per
coordinate, errors in task and joint space, control signals and hydraulic forces (the arm:
angles vs references, errors, torques).  Lengths in mm and angles in deg for the Stewart
platform, rad for the arm (as in the metrics tables); errors are desired - actual.  The
metric window (SPEC 2.5) is marked in every error figure; the part before it (start-up
transient) is shaded.

Layout of DIR: ``report.md``, ``metrics.json`` (label -> metrics, null where a log has no
complete tick) and one folder of figures per run, named after the log.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from io_bridge import runinfo
from io_bridge.logreader import RunData, read_run
from io_bridge.metrics import ARM_HEADER, STEWART_HEADER

REPORT_TOPICS = ("/truth", "/sensors", "/timing", "/events", "/status")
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
    """Figure helpers bound to one run: its time axis, metric window and output folder."""

    def __init__(self, run: RunData, folder: Path, metrics: dict | None, status: runinfo.Status):
        self.run, self.folder, self.status = run, folder, status
        self.t = run.time
        self.window = (metrics["window_start_s"], metrics["window_end_s"]) if metrics else None
        self.written: list[tuple[str, Path]] = []
        self.plt = _plt()

    def grid(self, rows: int, cols: int, title: str, height: float = 2.3):
        fig, axes = self.plt.subplots(rows, cols, figsize=(5.2 * cols, height * rows + 0.8), sharex=True,
                                      squeeze=False)
        suffix = "  [INCOMPLETE LOG]" if self.status.incomplete else ""
        fig.suptitle(f"{title}\n{self.run.log.path.stem}{suffix}", fontsize=10)
        for ax in axes[-1]:
            ax.set_xlabel("simulated time [s]")
        for ax in axes.flat:
            ax.grid(True, alpha=0.3)
            ax.set_xlim(0.0, max(self.status.duration if not self.status.incomplete else self.status.simulated,
                                 1e-3))
        return fig, axes

    def mark_window(self, ax, values=None) -> None:
        """Shade the start-up part before the metric window; with ``values`` (the plotted
        errors), fit the y range to the window so the transient does not flatten it."""
        if not self.window:
            return
        t0 = self.window[0]
        ax.axvspan(0.0, t0, color="0.85", alpha=0.5, linewidth=0, zorder=0)
        ax.axvline(t0, color="0.4", linestyle=":", linewidth=1.0)
        if values is not None:
            inside = self.t >= t0 - 1e-9
            v = np.asarray(values)[inside]
            full = np.asarray(values)
            if v.size and np.isfinite(v).any():
                lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
                pad = 0.15 * max(hi - lo, 1e-12)
                lo, hi = lo - pad, hi + pad
                if np.nanmin(full) < lo or np.nanmax(full) > hi:
                    ax.set_ylim(lo, hi)
                    ax.text(0.5 * t0, hi, "start-up transient\n(clipped)", ha="center", va="top", fontsize=7,
                            color="0.3")

    def save(self, fig, name: str, caption: str) -> None:
        fig.tight_layout()
        path = self.folder / f"{name}.png"
        fig.savefig(path, dpi=DPI)
        self.plt.close(fig)
        self.written.append((caption, path))

    def desired_actual(self, name, caption, title, desired, actual, labels, units, scale, cols=2,
                       dlabel="desired", alabel="actual", order="F"):
        k = actual.shape[1]
        rows = (k + cols - 1) // cols
        fig, axes = self.grid(rows, cols, title)
        flat = axes.flatten(order=order)
        for j in range(k):
            ax = flat[j]
            ax.plot(self.t, actual[:, j] * scale[j], label=alabel, **ACTUAL)
            ax.plot(self.t, desired[:, j] * scale[j], label=dlabel, **DESIRED)
            ax.set_ylabel(f"{labels[j]} [{units[j]}]")
            ax.legend(loc="upper right", fontsize=7)
        self.save(fig, name, caption)

    def per_leg(self, name, caption, title, values, ylabel, legend=None, second=None, second_label=None,
                window=False, symmetric=False):
        fig, axes = self.grid(3, 2, title)
        for i, ax in enumerate(axes.flatten(order="F")):
            ax.plot(self.t, values[:, i], color=LEG_COLORS[i], linewidth=1.0, label=legend or f"leg {i + 1}")
            if second is not None:
                ax.plot(self.t, second[:, i], color="0.35", linewidth=1.0, linestyle="--", label=second_label)
            ax.set_ylabel(f"leg {i + 1}: {ylabel}")
            if symmetric:
                ax.axhline(0.0, color="0.5", linewidth=0.6)
            if window:
                self.mark_window(ax, values[:, i])
            if second is not None or legend:
                ax.legend(loc="upper right", fontsize=7)
        self.save(fig, name, caption)

    def errors(self, name, caption, title, panels):
        """panels: (values (n, k), labels, ylabel) per subplot, one row each."""
        fig, axes = self.grid(len(panels), 1, title, height=2.6)
        for ax, (values, labels, ylabel) in zip(axes[:, 0], panels):
            for j in range(values.shape[1]):
                ax.plot(self.t, values[:, j], color=LEG_COLORS[j % 6], linewidth=1.0, label=labels[j])
            ax.axhline(0.0, color="0.5", linewidth=0.6)
            ax.set_ylabel(ylabel)
            ax.legend(loc="upper right", fontsize=7, ncol=min(values.shape[1], 6))
            self.mark_window(ax, values)
        self.save(fig, name, caption)


def _stewart_figures(f: _Figures) -> None:
    tr, ref = f.run.truth, f.run.reference
    deg = np.degrees(1.0)
    coords = ["p_x", "p_y", "p_z", "alpha", "beta", "gamma"]
    units = ["mm"] * 3 + ["deg"] * 3
    f.desired_actual("pose", "Pose: desired vs actual per coordinate", "Top pose: desired vs actual",
                     ref["pose"], tr["pose"], coords, units, [1e3] * 3 + [deg] * 3)
    f.desired_actual("legs", "Leg lengths: desired vs actual", "Leg lengths: desired vs actual",
                     ref["leg"], tr["leg_length"], [f"L{i + 1}" for i in range(6)], ["mm"] * 6, [1e3] * 6)
    err = ref["pose"] - tr["pose"]
    f.errors("task_errors", "Errors in task space (desired - actual)", "Task-space errors (desired - actual)",
             [(err[:, :3] * 1e3, ["e_x", "e_y", "e_z"], "translation error [mm]"),
              (err[:, 3:] * deg, ["e_alpha", "e_beta", "e_gamma"], "rotation error [deg]")])
    f.per_leg("joint_errors", "Errors in joint space (desired - actual leg length)",
              "Joint-space errors (desired - actual leg length)", (ref["leg"] - tr["leg_length"]) * 1e3,
              "error [mm]", window=True, symmetric=True)
    f.per_leg("valves", "Control signals: valve voltages applied (after the DAC)",
              "Valve voltages applied (after the DAC)", tr["valve_voltage"], "voltage [V]", symmetric=True)
    f.per_leg("forces", "Hydraulic forces (p1 A1 - p2 A2; positive pushes the top up)",
              "Hydraulic forces (p1 A1 - p2 A2, positive = pushing)", tr["hydraulic_force"], "force [N]",
              symmetric=True)
    f.per_leg("pressures", "Chamber pressures", "Chamber pressures", tr["p1"] / 1e5, "pressure [bar]",
              legend="p1 (chamber 1)", second=tr["p2"] / 1e5, second_label="p2 (chamber 2)")


def _arm_figures(f: _Figures) -> None:
    tr, ref = f.run.truth, f.run.reference
    f.desired_actual("angles", "Joint angles vs references", "Joint angles vs references", ref["theta"],
                     tr["theta"], ["theta_1", "theta_2"], ["rad"] * 2, [1.0, 1.0], cols=1, dlabel="reference")
    f.desired_actual("velocities", "Joint velocities vs references", "Joint velocities vs references",
                     ref["omega"], tr["omega"], ["omega_1", "omega_2"], ["rad/s"] * 2, [1.0, 1.0], cols=1,
                     dlabel="reference")
    f.errors("errors", "Joint errors (reference - actual)", "Joint errors (reference - actual)",
             [((ref["theta"] - tr["theta"])[:, [j]], [f"e_{j + 1}"], f"e_{j + 1} [rad]") for j in range(2)])
    fig, axes = f.grid(2, 1, "Joint torques applied (after DAC and amplifier)", height=2.6)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(f.t, tr["torque"][:, j], color=LEG_COLORS[j], linewidth=1.0, label=f"tau_{j + 1}")
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.set_ylabel(f"tau_{j + 1} [N m]")
        ax.legend(loc="upper right", fontsize=7)
    f.save(fig, "torques", "Joint torques applied")


def _timing_figure(f: _Figures, timing: dict) -> None:
    if not len(timing["time"]):
        return
    series = [(k, lab) for k, lab in (("compute", "controller compute"), ("latency", "sensor-to-command latency"),
                                      ("jitter", "tick jitter"), ("step", "FMU step"))
              if np.isfinite(timing[k]).any()]
    fig, axes = f.grid(len(series), 1, "Timing per tick (wall clock, from /timing)", height=2.0)
    for ax, (k, lab) in zip(axes[:, 0], series):
        v = timing[k] * 1e6
        ax.plot(timing["time"], v, color="#1f77b4", linewidth=0.6, label=lab)
        finite = v[np.isfinite(v)]
        p99 = float(np.percentile(finite, 99))
        ax.axhline(p99, color="#d62728", linestyle="--", linewidth=0.8, label=f"p99 = {p99:.0f} us")
        if finite.max() > 4 * p99 > 0:  # a few outliers would flatten the plot
            ax.set_ylim(min(0.0, float(finite.min())), 2 * p99)
            ax.text(0.99, 0.95, f"clipped, max {finite.max():.0f} us", transform=ax.transAxes, ha="right",
                    va="top", fontsize=7, color="0.3")
        ax.set_ylabel(f"{lab} [us]", fontsize=8)
        ax.legend(loc="upper left", fontsize=7)
    f.save(fig, "timing", "Timing per tick")


def _unique_folder(out: Path, stem: str, used: set[str]) -> str:
    name, i = stem, 2
    while name in used:
        name, i = f"{stem}-{i}", i + 1
    used.add(name)
    return name


def _run_section(run: RunData, out: Path, folder_name: str) -> tuple[str, dict | None, runinfo.Status]:
    status = runinfo.status_of(run)
    metrics, table = runinfo.safe_metrics(run)
    timing = runinfo.timing_of(run)
    folder = out / folder_name
    folder.mkdir(parents=True, exist_ok=True)
    cfg = run.config
    c = cfg.get("controller", {})
    lines = [f"## {run.log.path.stem}", ""]
    if status.incomplete:
        lines += [f"**Status: {status.headline}.**", ""]
    else:
        lines += [f"**Status**: {status.headline}", ""]
    lines += [f"- log: `{run.log.path}`",
              f"- config `{cfg.get('name')}`: {cfg.get('description', '')}",
              f"- plant `{cfg['plant']['model']}`, controller `{c.get('name')}` {c.get('parameters', {})}, "
              f"reference `{cfg.get('reference', {}).get('kind')}`, I/O preset `{cfg.get('io', {}).get('preset')}`",
              f"- mode `{cfg['run']['mode']}`, duration {cfg['run']['duration']:g} s, period "
              f"{cfg['run']['period'] * 1e3:g} ms; logged {status.ticks} ticks ({status.simulated:.3f} s)", ""]
    counters = {k: v for k, v in run.log.metadata.get("run_status", {}).items() if k not in ("status", "reason")}
    if counters:
        lines += ["- counters: " + ", ".join(f"{k} {v}" for k, v in counters.items()), ""]
    lines += ["### Metrics", ""]
    if metrics:
        lines += [f"Window {metrics['window_start_s']:g} .. {metrics['window_end_s']:g} s"
                  + (" (of the logged part only: the log is incomplete)" if status.incomplete else "") + ".", "",
                  table, ""]
    else:
        lines += [table, ""]
    lines += ["### Timing", ""]
    for key, label in (("compute", "controller compute"), ("latency", "sensor-to-command latency"),
                       ("jitter", "tick jitter"), ("step", "FMU step")):
        lines.append(f"- {label}: {runinfo.timing_percentiles(timing[key])}")
    events = [e for e in runinfo.events_of(run) if not e[1].startswith("status")]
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
        (_stewart_figures if run.kind == "stewart" else _arm_figures)(f)
        _timing_figure(f, timing)
        if f.window:
            lines += [f"Shaded: before the metric window ({f.window[0]:g} s, start-up transient). "
                      "Errors are desired - actual.", ""]
        for caption, path in f.written:
            lines += [f"{caption}:", "", f"![{caption}]({path.relative_to(out).as_posix()})", ""]
    else:
        lines += ["none: the log holds no complete tick", ""]
    lines += ["### Config", "", "```toml", runinfo.to_toml(cfg), "```", ""]
    return "\n".join(lines), metrics, status


def report(log_paths, out_dir: str | Path) -> Path:
    """Write figures, ``report.md`` and ``metrics.json`` of the runs to ``out_dir``; returns
    the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    used: set[str] = set()
    sections, rows, all_metrics = [], {"stewart": [], "arm": []}, {}
    statuses = []
    for path in log_paths:
        run = read_run(path, topics=REPORT_TOPICS)
        text, metrics, status = _run_section(run, out, _unique_folder(out, Path(path).stem, used))
        sections.append(text)
        statuses.append((runinfo.label_of(run), status))
        all_metrics[runinfo.label_of(run)] = metrics
        if metrics:
            rows[run.kind].append(runinfo.metrics_row(run, metrics))
    head = ["# HIL run report", "", f"{len(sections)} run(s), from their MCAP logs (`hil report`).", ""]
    if len(sections) > 1:
        head += ["## All runs", ""]
        head += [f"- {label}: {'**' + s.headline + '**' if s.incomplete else s.headline}" for label, s in statuses]
        head.append("")
        for kind, header in (("stewart", STEWART_HEADER), ("arm", ARM_HEADER)):
            if rows[kind]:
                head += [header, *rows[kind], ""]
    md = out / "report.md"
    md.write_text("\n".join(head + sections))
    (out / "metrics.json").write_text(json.dumps(all_metrics, indent=2))
    return md
