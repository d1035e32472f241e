"""The topics and metadata records of a run's MCAP log: one table, read by the log's
reference page (``io_bridge.docs``) and held by the tests to what a real run writes."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    """One channel of the log: its protobuf message type for each plant kind that writes
    it, how often, and what it holds."""

    name: str
    schemas: dict[str, str]  # plant kind ("stewart", "arm", "channels": a user's FMU) -> full message name
    rate: str
    holds: str


def _every(stewart: str, arm: str | None = None, channels: str | None = None) -> dict[str, str]:
    return {"stewart": stewart, "arm": arm or stewart, "channels": channels or stewart}


TOPICS: tuple[Topic, ...] = (
    Topic("/sensors", _every("hil.v1.StewartSensors", "hil.v1.ArmSensors", "hil.v1.ChannelSensors"),
          "every tick",
          "the sensors message the controller got; a built-in plant's without its reference (a function of "
          "the config and the time, which readers recompute with the bridge's own code)"),
    Topic("/command", _every("hil.v1.StewartCommand", "hil.v1.ArmCommand", "hil.v1.ChannelCommand"),
          "every tick that got an answer",
          "the command as applied (after clamping), with the controller's estimates if it sent any"),
    Topic("/truth", _every("hil.v1.StewartTruth", "hil.v1.ArmTruth", "hil.v1.ChannelTruth"), "every tick",
          "the plant's ground truth after the FMU step, and the inputs applied after the DAC (a user's FMU: "
          "every Real output and the actuators' inputs, named in the plant metadata)"),
    Topic("/shadow/command", _every("hil.v1.StewartCommand", "hil.v1.ArmCommand", "hil.v1.ChannelCommand"),
          "every tick of a swap's shadow and blend",
          "the command of the controller not in control while a swap is under way (hil swap, a scheduled "
          "swap): the new one's in its shadow, the old one's while the new one's blends in"),
    Topic("/timing", _every("hil.v1.TickTiming"), "every tick",
          "jitter, sensor-to-command latency, FMU step and controller compute of the tick"),
    Topic("/events", _every("hil.v1.RunEvent"), "when something happens",
          "end stops, forward kinematics failures, rejected, clamped or ahead commands, the watchdog, "
          "FMU errors, faults, live changes (tune: key, old and new value) and swaps"),
    Topic("/status", _every("hil.v1.BridgeStatus"), "on every change of the run's state",
          "the state the bridge published to the controller, with the command counters"),
    Topic("/tf", {"stewart": "foxglove.FrameTransform"}, "50 Hz",
          "the top's pose as a transform from frame base to frame top"),
    Topic("/scene", {"stewart": "foxglove.SceneUpdate"}, "50 Hz",
          "the six legs as lines from base to top joints, coloured by hydraulic force"),
)

#: topics a run writes only when something happens
OCCASIONAL = ("/events", "/shadow/command")

#: the metadata records of a log, in the order a run writes them: name -> what it holds
METADATA: dict[str, str] = {
    "config": "the resolved run configuration as JSON, its source file and the overrides given",
    "versions": "the versions of Python, this project and its main libraries",
    "io": "the rig's channels as JSON: every sensor and actuator channel, the drawn offsets, the converters' "
          "resolutions",
    "plant": "the FMU file, its model name and FMI version, and the names of the truth record's outputs and inputs",
    "run": "the run id, the zenoh endpoint and the start time (UTC)",
    "layout": "the channel layout the bridge announced to the controller (wire.proto's ChannelLayout) as JSON",
    "controller": "the controller's name, version and process id, from its hello",
    "scheduling": "what the bridge got of run.scheduling, and any note",
    "run_status": "how the run ended (completed, aborted, failed), why, and the command counters",
}


def topics_of(kind: str) -> dict[str, str]:
    """topic -> message type of every topic a run of plant ``kind`` may write."""
    return {t.name: t.schemas[kind] for t in TOPICS if kind in t.schemas}
