"""A run's data read back from its MCAP log alone: the resolved config and per-tick arrays of
reference and ground truth (``io_bridge.analysis.metrics`` computes the metrics from them)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcap.exceptions import McapError

from io_bridge.errors import LogError
from io_bridge.log.reader import RunLog, read_run_log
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
    """The run logged at ``path``, with the messages of ``topics``; LogError for a file that is
    missing, not MCAP, or not a run log of this project."""
    try:
        log = read_run_log(path, topics=list(topics))
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror or exc}") from None
    except McapError as exc:
        raise LogError(f"{path}: not an MCAP file ({exc})") from None
    if "config" not in log.metadata:
        raise LogError(f"{path} is not a run log of this project (no config metadata)")
    config = json.loads(log.metadata["config"]["json"])
    kind = plant(config["plant"]["model"]).kind
    truth_msgs = log.topics.get("/truth", [])
    sensor_msgs = log.topics.get("/sensors", [])
    n = min(len(truth_msgs), len(sensor_msgs))  # ticks with both (the hold after an abort has truth only)
    truth = {f: a[:n] for f, a in log.arrays("/truth", TRUTH_FIELDS[kind]).items()} if n else {}
    reference = {f.split(".", 1)[1]: a[:n] for f, a in log.arrays("/sensors", REFERENCE_FIELDS[kind]).items()} if n else {}
    time = np.array([m.time for m in truth_msgs[:n]])
    return RunData(log, config, kind, time, truth, reference)
