"""``hil compare LOG.mcap [LOG.mcap ...]``: Stewart runs side by side in the layout of
Vargas (2021), Table 7.6 (docs/results/stewart.md#table), one row per run, each preceded by
the seed's row it reproduces; arm runs in a table of their own (joint errors, settling,
torque), ranked by joint RMSE per reference beside Costa (2016)'s ranking of its three designs.

The seed row of a run is chosen from the run's own config metadata: the controller
(``stewart-pi`` -> PI, ``stewart-ct`` -> CT), the trajectory, and the I/O preset (``ideal`` ->
the seed's simulation, ``microlabbox`` -> its experiment).  A run with no such seed row (a
user's controller, or a combination the seed did not report, such as CT on Trajectory 2 in
simulation) is listed without one.  Every row is labelled with its config name,
controller, trajectory and preset, plus any ``--set`` overrides the run had (except
``run.log_dir``) and its duration when it is not the seed's 20 s.  The metrics are
recomputed from each log (``io_bridge.analysis.metrics``), over 2..20 s of a 20 s run.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from io_bridge.analysis.metrics import (ARM_HEADER, CHANNEL_HEADER, SEED_TABLE_7_6, STEWART_HEADER, format_arm_row,
                                        format_channel_rows, format_stewart_row, metrics_of, run_with_metrics)
from io_bridge.errors import LogError

SEED_CONTROLLER = {"stewart-pi": "PI", "stewart-ct": "CT"}
SEED_TRAJECTORY = {"trajectory1": "Trajectory 1", "trajectory2": "Trajectory 2"}
SEED_COLUMN = {"ideal": "simulation", "microlabbox": "experiment"}
SEED_DURATION = 20.0  # s
SEED_ARM_RANKING = ("Costa (2016) ranks its designs hinf-decay (eq. (100)) best, then hinf-polytopic (eq. (99)), "
                    "then polytopic (eq. (84))")


@dataclass
class ComparedRun:
    path: Path
    kind: str  # stewart | arm | channels
    name: str  # config name
    controller: str
    trajectory: str  # Stewart: the sine table; arm: the reference kind
    preset: str
    overrides: list[str]
    duration: float  # s, the span the log covers
    metrics: dict[str, float]

    @property
    def seed_key(self) -> str | None:
        """The key of SEED_TABLE_7_6 this run stands beside, or None."""
        key = (f"{SEED_CONTROLLER.get(self.controller)}, {SEED_TRAJECTORY.get(self.trajectory)}, "
               f"{SEED_COLUMN.get(self.preset)}")
        return key if key in SEED_TABLE_7_6 else None

    @property
    def label(self) -> str:
        text = f"{self.name} ({self.controller}, {self.trajectory}, {self.preset}"
        if abs(self.duration - SEED_DURATION) > 1e-6:
            text += f", {self.duration:g} s"
        if self.overrides:
            text += ", " + ", ".join(self.overrides)
        return text + ")"


def load(path: str | Path) -> ComparedRun:
    """One log's labels and metrics; LogError for a log that cannot be compared."""
    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: a folder, not a run log")
    run = run_with_metrics(path, max_rows=0)
    metrics = metrics_of(run)
    config = run.config
    raw = run.info.metadata["config"].get("overrides", "[]")
    overrides = [o for o in json.loads(raw) if not o.startswith("run.log_dir=")]
    reference = config.get("reference", {})
    trajectory = reference.get("trajectory", "?") if run.kind == "stewart" else reference.get("kind", "?")
    return ComparedRun(path, run.kind, config.get("name", path.stem), config["controller"]["name"], trajectory,
                       config.get("io", {}).get("preset", "?"), overrides, run.duration, metrics)


def seed_row(key: str) -> str:
    (t_rmse, t_ema), (r_rmse, r_ema), (j_rmse, j_ema) = SEED_TABLE_7_6[key]
    return (f"| seed: {key} | {t_rmse:.2f} / {t_ema:.2f} | {r_rmse:.2f} / {r_ema:.2f} "
            f"| {j_rmse:.2f} / {j_ema:.2f} | |")


def table(runs: list[ComparedRun]) -> str:
    """The markdown table(s): Stewart runs, each after the seed's row (once), then arm runs."""
    lines = []
    stewart = [run for run in runs if run.kind == "stewart"]
    if stewart:
        lines.append(STEWART_HEADER)
        shown: set[str] = set()
        for run in stewart:
            key = run.seed_key
            if key is not None and key not in shown:
                lines.append(seed_row(key))
                shown.add(key)
            lines.append(format_stewart_row(run.label, run.metrics))
        alone = [run.name for run in stewart if run.seed_key is None]
        if alone:
            lines.append("")
            lines.append("no seed row for: " + ", ".join(alone) + " (Vargas (2021), Table 7.6, has PI and CT on Trajectory 1, "
                         "simulation and experiment, and CT on Trajectory 2, experiment)")
    channels = [run for run in runs if run.kind == "channels"]
    if channels:
        if lines:
            lines.append("")
        lines.append(CHANNEL_HEADER)
        for run in channels:
            lines.extend(format_channel_rows(run.label, run.metrics))
    arm = [run for run in runs if run.kind == "arm"]
    if arm:
        if lines:
            lines.append("")
        lines.append(ARM_HEADER)
        lines.extend(format_arm_row(run.label, run.metrics) for run in arm)
        lines.append("")
        for reference in dict.fromkeys(run.trajectory for run in arm):
            ranked = sorted((run for run in arm if run.trajectory == reference), key=lambda r: r.metrics["joint_rmse_rad"])
            lines.append(f"ranked by joint RMSE, {reference}: " + " < ".join(run.name for run in ranked))
        lines.append(SEED_ARM_RANKING)
    return "\n".join(lines)


def compare(paths) -> str:
    """``hil compare``: the table of the logs at ``paths``."""
    return table([load(p) for p in paths])
