"""The campaign's ``report.md``: the runs' status, a summary table of every metric per
combination of the swept parameters (mean and 95 % interval over repeats), the runs that did
not complete with their reasons, and one PNG per swept parameter with every metric against it,
one line per value of a second parameter, a band over the repeats.

Statistics are over completed runs only.  The 95 % interval is that of the mean (Student's
t, n - 1 degrees of freedom); the band in the plots is the spread of the repeats (min .. max).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from io_bridge.campaign.results import CHECK, check_names, metric_columns  # noqa: E402
from io_bridge.campaign.spec import REPEAT_KEY  # noqa: E402

MAX_GROUPS = 8  # a second parameter with more values than this is not used to group lines
WINDOW = ("window_start_s", "window_end_s")  # the metric window: said once, not plotted


def interval95(values) -> tuple[float, float, float]:
    """(mean, lo, hi) of the 95 % confidence interval of the mean of ``values`` (lo = hi =
    mean for one value)."""
    v = np.asarray(values, float)
    mean = float(v.mean())
    if len(v) < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
    return mean, mean - half, mean + half


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _axes(campaign) -> list[str]:
    """The columns to plot against: each grid key, each zip axis by its name, each drawn key
    (not the repeats)."""
    out = []
    for axis in campaign.axes:
        if axis.kind == "draw":
            out += axis.keys
        elif axis.kind != "repeat":
            out.append(axis.name)
    return out


def _groups(rows, keys):
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return out


def summary_table(campaign, rows: list[dict], metrics: list[str]) -> str:
    """Markdown: one line per combination of the swept axes, every metric as its mean (with
    the 95 % interval when there are repeats), and how many runs completed."""
    axes = _axes(campaign)
    repeats = any(a.kind == "repeat" for a in campaign.axes)
    lines = ["| " + " | ".join([*axes, "completed", *metrics]) + " |", "|" + "---|" * (len(axes) + 1 + len(metrics))]
    for key, group in _groups(rows, axes).items():
        done = [r for r in group if r["status"] == "completed"]
        cells = []
        for m in metrics:
            values = [r[m] for r in done if r.get(m) is not None]
            if not values:
                cells.append("")
            elif repeats and len(values) > 1:
                mean, lo, hi = interval95(values)
                cells.append(f"{mean:.4g} [{lo:.4g}, {hi:.4g}]")
            else:
                cells.append(_fmt(float(np.mean(values))))
        lines.append("| " + " | ".join([*map(_fmt, key), f"{len(done)}/{len(group)}", *cells]) + " |")
    return "\n".join(lines)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_against(campaign, rows: list[dict], metrics: list[str], x: str, path: Path) -> Path:
    """One PNG: a panel per metric against column ``x``, a line per value of the second axis
    with the fewest values (at most MAX_GROUPS), the mean over the other axes and repeats
    with their min .. max as a band."""
    done = [r for r in rows if r["status"] == "completed"]
    others = [a for a in _axes(campaign) if a != x]
    sizes = {a: len({r.get(a) for r in done}) for a in others}
    group = min((a for a in others if 1 < sizes[a] <= MAX_GROUPS), key=lambda a: sizes[a], default=None)
    xs = list(dict.fromkeys(r.get(x) for r in rows))
    numeric = _numeric(xs)
    if numeric:
        xs = sorted(xs)
    cols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / cols)
    fig, panels = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.0 * nrows), squeeze=False)
    for ax, m in zip(panels.flat, metrics):
        for label, members in (_groups(done, [group]).items() if group else [((None,), done)]):
            pos, mean, lo, hi = [], [], [], []
            for i, xv in enumerate(xs):
                values = [r[m] for r in members if r.get(x) == xv and r.get(m) is not None]
                if values:
                    pos.append(xv if numeric else i)
                    mean.append(float(np.mean(values)))
                    lo.append(min(values))
                    hi.append(max(values))
            if not pos:
                continue
            line, = ax.plot(pos, mean, "o-", ms=3, label=f"{group} = {label[0]}" if group else None)
            if any(h > lw for h, lw in zip(hi, lo)):
                ax.fill_between(pos, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(m, fontsize=9)
        ax.tick_params(labelsize=7)
        if not numeric:
            ax.set_xticks(range(len(xs)), [str(v) for v in xs], rotation=30, ha="right", fontsize=6)
        ax.set_xlabel(x, fontsize=8)
    for ax in panels.flat[len(metrics):]:
        ax.set_visible(False)
    if group:
        panels.flat[0].legend(fontsize=6)
    fig.suptitle(f"{campaign.name}: every metric against {x}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_repeats(campaign, rows: list[dict], metrics: list[str], path: Path) -> Path:
    """One PNG for a campaign of repeats alone: each metric's value per io.seed, its mean and
    the 95 % interval of the mean."""
    done = [r for r in rows if r["status"] == "completed"]
    cols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / cols)
    fig, panels = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.0 * nrows), squeeze=False)
    for ax, m in zip(panels.flat, metrics):
        pairs = [(r[REPEAT_KEY], r[m]) for r in done if r.get(m) is not None]
        if pairs:
            seeds, values = zip(*pairs)
            mean, lo, hi = interval95(values)
            ax.plot(seeds, values, "o", ms=3)
            ax.axhline(mean, color="k", lw=1)
            ax.axhspan(lo, hi, color="k", alpha=0.15, lw=0)
        ax.set_title(m, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel(REPEAT_KEY, fontsize=8)
    for ax in panels.flat[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle(f"{campaign.name}: every metric per {REPEAT_KEY}, mean and its 95 % interval", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def check_lines(rows: list[dict]) -> list[str]:
    """The report's section on the runs' checks: passes per check, and every check that failed
    with its value and bound (none without checks)."""
    names = check_names(rows)
    if not names:
        return []
    col = {name: {part: f"{CHECK}{name}.{part}" for part in ("value", "bound", "passed")} for name in names}
    have = [r for r in rows if any(r.get(col[n]["passed"]) is not None for n in names)]
    whole = sum(all(r.get(col[n]["passed"]) for n in names) for r in have)
    lines = ["## Checks", "", f"{whole} of {len(rows)} runs passed every check"
             + (f" ({len(rows) - len(have)} without verdicts: no log)" if len(have) < len(rows) else "") + ".", "",
             "| check | bound | passed | failed | not measured |", "|---|---|---|---|---|"]
    failed = []
    for name in names:
        c = col[name]
        bounds = sorted({r[c["bound"]] for r in have if r.get(c["bound"]) is not None})
        passed = sum(bool(r.get(c["passed"])) for r in have)
        unmeasured = sum(r.get(c["value"]) is None for r in have)
        bound = " .. ".join(_fmt(b) for b in dict.fromkeys(bounds[:1] + bounds[-1:]))
        lines.append(f"| {name} | {bound} | {passed} | {len(have) - passed - unmeasured} | {unmeasured} |")
        failed += [(r, name) for r in have if not r.get(c["passed"]) and r.get(c["value"]) is not None]
    lines.append("")
    if failed:
        lines += ["Checks that failed:", "", "| index | point | check | value | bound |", "|---|---|---|---|---|"]
        lines += [f"| {r['index']} | {r['point']} | {name} | {_fmt(r.get(col[name]['value']))} | "
                  f"{_fmt(r.get(col[name]['bound']))} |" for r, name in sorted(failed, key=lambda f: f[0]["index"])]
        lines.append("")
    return lines


def write_report(folder: Path, campaign, rows: list[dict]) -> Path:
    """``folder/report.md`` and its PNGs (``folder/plots/``); the report's path."""
    rows = sorted(rows, key=lambda r: r["index"])
    metrics = [m for m in metric_columns(rows, campaign.columns)
               if m not in WINDOW and any(r.get(m) is not None for r in rows)]
    windows = {(r.get(WINDOW[0]), r.get(WINDOW[1])) for r in rows if r.get(WINDOW[0]) is not None}
    counts = {s: sum(r["status"] == s for r in rows) for s in ("completed", "aborted", "failed")}
    lines = [f"# Campaign {campaign.name}", "", campaign.description, "",
             f"{len(rows)} runs: {counts['completed']} completed, {counts['aborted']} aborted, {counts['failed']} failed. "
             f"Source: `{campaign.source}`. Table: `results.parquet`, `results.csv`."
             + "".join(f" Metric window {lo:g} .. {hi:g} s." for lo, hi in sorted(windows)), ""]
    if metrics:
        lines += ["## Summary", "", "Means over the completed runs"
                  + (", with the 95 % interval of the mean over the repeats (io.seed)" if
                     any(a.kind == "repeat" for a in campaign.axes) else "") + ".", "",
                  summary_table(campaign, rows, metrics), ""]
    lines += check_lines(rows)
    bad = [r for r in rows if r["status"] != "completed"]
    if bad:
        lines += ["## Runs that did not complete", "", "| index | point | status | reason |", "|---|---|---|---|"]
        lines += [f"| {r['index']} | {r['point']} | {r['status']} | {r['reason']} |" for r in bad]
        lines.append("")
    plots = folder / "plots"
    plots.mkdir(exist_ok=True)
    figures = []
    if metrics and any(r["status"] == "completed" for r in rows):
        axes = _axes(campaign)
        if axes:
            figures = [plot_against(campaign, rows, metrics, x, plots / f"against_{x}.png") for x in axes]
        elif any(a.kind == "repeat" for a in campaign.axes):
            figures = [plot_repeats(campaign, rows, metrics, plots / "repeats.png")]
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}](plots/{p.name})" for p in figures] + [""]
    path = folder / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
