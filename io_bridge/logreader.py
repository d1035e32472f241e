"""A run's data read back from its MCAP log alone: the resolved config, per-tick arrays of
reference, ground truth and command, and the metrics recomputed from them."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from io_bridge.mcap_log import RunLog, read_run_log
from io_bridge.metrics import arm_metrics, stewart_metrics
from plant_fmu import plant


@dataclass
class RunData:
    log: RunLog
    config: dict
    kind: str  # stewart | arm
    time: np.ndarray  # s, one row per logged tick
    truth: dict[str, np.ndarray]
    reference: dict[str, np.ndarray]

    @property
    def duration(self) -> float:
        """Simulated span covered by the log [s] (the configured duration if complete)."""
        period = self.config["run"]["period"]
        return min(self.config["run"]["duration"], float(self.time[-1]) + period) if len(self.time) else 0.0


TRUTH_FIELDS = {
    "stewart": ["pose", "pose_rate", "leg_length", "leg_velocity", "p1", "p2", "hydraulic_force", "friction_force",
                "end_stop", "valve_voltage"],
    "arm": ["theta", "omega", "tip", "torque"],
}
REFERENCE_FIELDS = {
    "stewart": ["reference.pose", "reference.leg"],
    "arm": ["reference.theta", "reference.omega"],
}


def read_run(path: str | Path, topics=("/truth", "/sensors", "/command", "/timing", "/events", "/status")) -> RunData:
    log = read_run_log(path, topics=list(topics))
    if "config" not in log.metadata:
        raise ValueError(f"{path} is not a run log of this project (no config metadata)")
    config = json.loads(log.metadata["config"]["json"])
    kind = plant(config["plant"]["model"]).kind
    truth_msgs = log.topics.get("/truth", [])
    sensor_msgs = log.topics.get("/sensors", [])
    n = min(len(truth_msgs), len(sensor_msgs))  # ticks with both (the hold after an abort has truth only)
    truth = {f: a[:n] for f, a in log.arrays("/truth", TRUTH_FIELDS[kind]).items()} if n else {}
    reference = {f.split(".", 1)[1]: a[:n] for f, a in log.arrays("/sensors", REFERENCE_FIELDS[kind]).items()} if n else {}
    time = np.array([m.time for m in truth_msgs[:n]])
    return RunData(log, config, kind, time, truth, reference)


def metrics_of(run: RunData) -> dict[str, float]:
    if len(run.time) == 0:
        raise ValueError("the log holds no complete tick")
    if run.kind == "stewart":
        return stewart_metrics(run.time, run.truth["pose"], run.reference["pose"], run.truth["leg_length"],
                               run.reference["leg"], run.duration, command=run.truth["valve_voltage"])
    return arm_metrics(run.time, run.truth["theta"], run.reference["theta"], run.duration,
                       torque=run.truth["torque"])


def metrics_from_log(path: str | Path) -> dict[str, float]:
    """The run's metrics (SPEC 2.5 layout), from the MCAP log alone."""
    return metrics_of(read_run(path, topics=("/truth", "/sensors")))
