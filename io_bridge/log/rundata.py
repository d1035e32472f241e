"""A run read back from its MCAP log alone, in one streaming pass, in memory independent of the
run's length: the resolved config, per-tick arrays of reference, ground truth, the sensor
channels' values as the controller saw them, the commands and timing, thinned to at most
``max_rows`` rows (for plots), what the controller estimated (the ``estimates`` its commands
carry, e.g. stewart-ct's observer and adaptation), and the run's events.  The reference of a
built-in plant's ``/sensors`` record, which the log leaves out, is recomputed from the logged
config by the bridge's own code (:mod:`io_bridge.reference`).  A function of ``on_tick_of``
sees every complete tick (``io_bridge.analysis.metrics`` computes the metrics there).

Every plant's channels are read by name (the run's channel map, from its config):
:meth:`RunData.sensor` (what the controller saw), :meth:`RunData.truth_of` (the plant variable
behind a channel), :meth:`RunData.reference_of` and :meth:`RunData.command`.

:class:`RunReader` is the per-record half of :func:`read_run`; the live view feeds it the
records of a running run's view frames (``io_bridge.live.view``)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from controller_service.microlabbox.channels import ChannelMap
from controller_service.protocol.measurement import set_reference
from io_bridge.config.plant import channel_map_of, plant_kind
from io_bridge.errors import LogError
from io_bridge.log.reader import LogInfo, RunLog, read_run_log, stream_log
from io_bridge.reference import reference_blocks

TRUTH_FIELDS = {
    "stewart": ["pose", "pose_rate", "leg_length", "leg_velocity", "p1", "p2", "hydraulic_force", "friction_force",
                "end_stop", "valve_voltage"],
    "arm": ["theta", "omega", "tip", "torque"],
    "channels": ["outputs", "inputs"],
}
REFERENCE_FIELDS = {"stewart": ["pose", "leg"], "arm": ["theta", "omega"], "channels": ["reference"]}
#: the sensors message's arrays in the order of the channel map's sensor channels
SENSOR_ARRAYS = {"stewart": ["leg_length", "p1", "p2", "leg_velocity"], "arm": ["theta", "omega"],
                 "channels": ["values"]}
COMMAND_FIELD = {"stewart": "valve_voltage", "arm": "voltage", "channels": "values"}
TIMING_FIELDS = {"compute": "controller_compute", "latency": "latency", "jitter": "tick_jitter",
                 "step": "step_duration", "late": "late"}
MAX_EVENTS = 10_000  # events kept; the others are counted
#: the topics a read without rows decodes (the ticks, the events and the states), not the
#: commands and timing that only fill rows
TICK_TOPICS = ("/sensors", "/truth", "/shadow/command", "/events", "/status")


@dataclass
class RunData:
    info: LogInfo
    config: dict
    kind: str  # stewart | arm | channels
    ticks: int = 0  # complete ticks in the log (each with its sensors and its truth)
    last_time: float = math.nan  # s, the last complete tick
    stride: int = 1  # the arrays hold every stride-th tick
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s, of the kept ticks and the hold after an abort
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    reference: dict[str, np.ndarray] = field(default_factory=dict)
    timing: dict[str, np.ndarray] = field(default_factory=dict)  # "time" and TIMING_FIELDS' keys, s
    estimates: dict[str, np.ndarray] = field(default_factory=dict)  # "time" [s] and the commands' estimates fields
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # sensor channels as the controller saw them
    commands: dict[str, np.ndarray] = field(default_factory=dict)  # "time" [s], "values" (rows, actuators) [V]
    #: commands answered but not applied (/shadow/command: a swap's new controller in its shadow,
    #: the old one while the new one blends in), every one: "time" [s], "values" (rows, actuators) [V]
    not_applied: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (time [s], kind, detail)
    events_left_out: int = 0
    metrics: dict | None = None  # set by io_bridge.analysis.metrics.run_with_metrics
    metrics_problem: str = ""  # why there are no metrics

    @property
    def path(self) -> Path:
        return self.info.path

    @property
    def period(self) -> float:
        return float(self.config["run"]["period"])

    @property
    def channels(self) -> ChannelMap:
        """The run's channel map (from its config)."""
        return channel_map_of(self.config)

    def sensor(self, name: str) -> np.ndarray:
        """Sensor channel ``name`` as the controller saw it, per kept tick, in its unit."""
        return self.values[:, self.channels.names[name]]

    def reference_of(self, name: str) -> np.ndarray | None:
        """The reference of sensor channel ``name`` per kept tick (None: it has none; of the
        built-in plants, their leg and joint channels have one)."""
        if self.kind == "channels":
            signals = [s["sensor"] for s in self.config["reference"].get("signal", [])]
            return self.reference["reference"][:, signals.index(name)] if name in signals else None
        element = self.channels.sensor(name).variable
        field_name, i = _element(element)
        of = {"leg_length": "leg", "theta": "theta", "omega": "omega"}.get(field_name)
        return None if of is None else self.reference[of][:, i]

    def truth_of(self, name: str) -> np.ndarray | None:
        """The plant variable behind sensor or actuator channel ``name`` per kept tick, in its
        unit (an actuator: the plant input applied); None for a derived channel without one."""
        actuators = [a.name for a in self.channels.actuators]
        if name in actuators:
            if self.kind == "channels":
                return self.truth["inputs"][:, actuators.index(name)]
            variable = self.channels.actuators[actuators.index(name)].variable
        else:
            variable = self.channels.sensor(name).variable
        if variable is None:
            return None
        if self.kind == "channels":
            outputs = self.info.metadata.get("plant", {}).get("outputs", "").split(",")
            return self.truth["outputs"][:, outputs.index(variable)]
        field_name, i = _element(variable)
        return self.truth[field_name.lower()][:, i]

    def command(self, name: str) -> np.ndarray:
        """Actuator channel ``name``'s command as applied [V], per kept command (``commands["time"]``)."""
        return self.commands["values"][:, [a.name for a in self.channels.actuators].index(name)]

    @property
    def duration(self) -> float:
        """Simulated span the log covers [s]: the configured duration if the log is whole."""
        configured = float(self.config["run"]["duration"])
        return configured if self.info.complete else (
            min(configured, self.last_time + self.period) if self.ticks else 0.0)


class _Rows:
    """Rows of named fields of messages, gathered tick by tick into arrays allocated once for
    ``capacity`` rows (scalar fields: one column, repeated fields: one per element)."""

    def __init__(self, names, capacity: int, prefix: str = ""):
        self.names, self.capacity = list(names), capacity
        values = attrgetter(*(prefix + n for n in self.names))  # a dotted name reads a nested field
        self._values = values if len(self.names) > 1 else lambda message: (values(message),)
        self._columns: list[tuple[np.ndarray, bool]] = []  # (array, scalar) in the order of names
        self.count = 0

    def add(self, message) -> None:
        values = self._values(message)
        if not self._columns:  # the first row gives the shapes
            scalars = [isinstance(v, (int, float)) for v in values]
            self._columns = [(np.empty((self.capacity, 1 if scalar else len(v))), scalar)
                             for v, scalar in zip(values, scalars)]
        row = self.count
        for (a, scalar), v in zip(self._columns, values):
            a[row] = v if scalar else v[:]
        self.count += 1

    def add_missing(self) -> None:
        """A row of NaN (a tick with no such message), once the first row gave the shapes."""
        if self._columns:
            for a, _ in self._columns:
                a[self.count] = np.nan
            self.count += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The rows gathered: (rows, elements) per repeated field, (rows,) per scalar one."""
        if not self._columns:  # no row at all
            return {n: np.zeros(0) for n in self.names}
        return {n: a[:self.count, 0] if scalar else a[:self.count] for n, (a, scalar) in zip(self.names, self._columns)}


def sensors_as_sent(path: str | Path) -> list:
    """The /sensors message of every complete tick of the run logged at ``path``, as the
    bridge sent it to the controller (the reference filled back in)."""
    sent: list = []
    read_run(path, max_rows=0, on_tick_of=lambda run: lambda time, sensors, truth: sent.append(sensors))
    return sent


def read_run(path: str | Path, *, max_rows: int | None = 50_000, on_tick_of=None) -> RunData:
    """The run logged at ``path``; ``max_rows`` (None: every tick, 0: none) bounds the rows of
    the arrays; ``on_tick_of(run)``, called once the run's config is read, gives the function
    called with ``(time, sensors, truth)`` of every complete tick.  LogError for a file that
    is missing, not MCAP, or not a run log of this project."""
    info = LogInfo(Path(path))
    reader = None
    try:
        for topic, _, msg in stream_log(path, None if max_rows != 0 else TICK_TOPICS, info):
            if reader is None:
                run = _start(info, path, max_rows)
                capacity = int(round(run.config["run"]["duration"] / run.period)) // run.stride + 1
                reader = RunReader(run, capacity if max_rows != 0 else 0,
                                   on_tick_of(run) if on_tick_of is not None else None)
            reader.add(topic, msg)
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror or exc}") from None
    except McapError as exc:
        raise LogError(f"{path}: not an MCAP file ({exc})") from None
    if reader is None:  # no message at all: a run killed before its first tick, or no run log
        reader = RunReader(_start(info, path, max_rows), 0)
    return reader.finish()


class RunReader:
    """The records of a run, decoded, fed in the log's order (:meth:`add`) into ``run``'s
    arrays (:meth:`finish`): :func:`read_run` feeds it a log file, the live view the records of
    a running run's view frames.  ``capacity``: rows the arrays hold (0: none, only the ticks,
    events and ``on_tick`` of each complete tick); the arrays keep every ``run.stride``-th tick
    by seq, or every row with ``thin=False`` (the view's frames are thinned already)."""

    def __init__(self, run: RunData, capacity: int, on_tick=None, thin: bool = True):
        self.run, self.capacity, self.on_tick = run, capacity, on_tick
        self.every = run.stride if thin else 1
        self.rows = self._new_rows() if capacity else None
        self._pending: dict = {}  # seq -> the sensors whose truth comes next
        self._last_status = None
        self._reference = None
        self._not_applied: list = []  # (seq, values) of the /shadow/command records

    def _new_rows(self) -> dict[str, _Rows]:
        kind, capacity = self.run.kind, self.capacity
        return {"truth": _Rows(["time", *TRUTH_FIELDS[kind]], capacity),
                "reference": _Rows(REFERENCE_FIELDS[kind], capacity, "" if kind == "channels" else "reference."),
                "values": _Rows(SENSOR_ARRAYS[kind], capacity),
                "command": _Rows(["seq", COMMAND_FIELD[kind]], capacity),
                "timing": _Rows(["seq", *TIMING_FIELDS.values()], capacity)}

    def add(self, topic: str, msg) -> None:
        """One decoded record of the run's log."""
        run, rows, every = self.run, self.rows, self.every
        if topic == "/sensors":
            if run.kind != "channels" and not msg.HasField("reference"):  # recomputed, as the bridge sent it
                self._reference = self._reference or reference_blocks(run.config)
                set_reference(msg, self._reference.row(msg.seq))
            self._pending = {msg.seq: msg}  # its truth follows before the next tick's sensors
        elif topic == "/truth":
            sensors = self._pending.pop(msg.seq, None)
            if sensors is None:  # the hold after an abort: the plant's truth, no sensors went out
                if rows is not None and msg.seq % every == 0:
                    rows["truth"].add(msg)
                    rows["reference"].add_missing()
                    rows["values"].add_missing()
                return
            run.ticks += 1
            run.last_time = msg.time
            if self.on_tick is not None:
                self.on_tick(msg.time, sensors, msg)
            if rows is not None and msg.seq % every == 0:
                rows["truth"].add(msg)
                rows["reference"].add(sensors)
                rows["values"].add(sensors)
        elif topic == "/timing" and rows is not None and msg.seq % every == 0:
            rows["timing"].add(msg)
        elif topic == "/command" and rows is not None and msg.seq % every == 0:
            rows["command"].add(msg)
            _add_estimates(rows, msg)
        elif topic == "/shadow/command":
            self._not_applied.append((msg.seq, list(getattr(msg, COMMAND_FIELD[run.kind]))))
        elif topic == "/events":
            _event(run, (float(msg.time), msg.kind, msg.detail))
        elif topic == "/status":
            state = type(msg).State.Name(msg.state)
            if (state, msg.reason) != self._last_status:  # STARTING repeats until the controller answers
                _event(run, (msg.tick * run.period, f"status {state}", msg.reason))
            self._last_status = (state, msg.reason)

    @property
    def full(self) -> bool:
        """Whether the arrays hold ``capacity`` rows (the next row would not fit)."""
        return self.rows is not None and any(r.count >= self.capacity for r in self.rows.values())

    def finish(self) -> RunData:
        """The run with the arrays of the rows gathered."""
        run, rows = self.run, self.rows
        if rows is not None:
            run.truth, run.reference = rows["truth"].arrays(), rows["reference"].arrays()
            run.time = run.truth.pop("time")
            values = rows["values"].arrays()
            run.values = np.column_stack([values[n] for n in SENSOR_ARRAYS[run.kind]]) if run.time.size else \
                np.zeros((0, len(run.channels.sensors)))
            command = rows["command"].arrays()
            run.commands = {"time": command["seq"] * run.period, "values": command[COMMAND_FIELD[run.kind]].reshape(
                len(command["seq"]), -1) if len(command["seq"]) else np.zeros((0, len(run.channels.actuators)))}
            timing = rows["timing"].arrays()
            run.timing = {"time": timing.get("seq", np.zeros(0)) * run.period,
                          **{key: timing.get(f, np.zeros(0)) for key, f in TIMING_FIELDS.items()}}
            if "estimates" in rows:
                estimates = rows["estimates"].arrays()
                run.estimates = {"time": estimates.pop("seq") * run.period,
                                 **{name.removeprefix("estimates."): a for name, a in estimates.items()}}
        else:
            run.timing = {key: np.zeros(0) for key in ("time", *TIMING_FIELDS)}
        seqs = np.array([seq for seq, _ in self._not_applied], dtype=float)
        run.not_applied = {"time": seqs * run.period, "values": np.array(
            [v for _, v in self._not_applied], dtype=float).reshape(len(seqs), len(run.channels.actuators))}
        run.events.sort(key=lambda e: e[0])
        return run

    def take(self) -> RunData:
        """The run gathered so far (:meth:`finish`), and a fresh one of the same log to gather
        into from here (the live view's next chunk): the sensors awaiting their truth, the
        last status and the reference go on."""
        done = self.finish()
        self.run = RunData(done.info, done.config, done.kind, stride=done.stride)
        self.rows = self._new_rows() if self.capacity else None
        self._not_applied = []
        return done


def _add_estimates(rows: dict, command) -> None:
    """A row of the estimates a command carries: the fields of the first command that carried
    any (a command without them, or with other fields, e.g. a safe one, adds none)."""
    if "estimates" not in command.DESCRIPTOR.fields_by_name or not command.HasField("estimates"):
        return
    names = ["seq", *(f"estimates.{fd.name}" for fd, _ in command.estimates.ListFields())]
    if "estimates" not in rows:
        rows["estimates"] = _Rows(names, rows["timing"].capacity)
    if rows["estimates"].names == names:
        rows["estimates"].add(command)


def config_of(info: LogInfo) -> dict:
    """The resolved run config of a log whose metadata has been read (it precedes every message)."""
    if "config" not in info.metadata:
        raise LogError(f"{info.path} is not a run log of this project (no config metadata)")
    return json.loads(info.metadata["config"]["json"])


def read_short_run(path: str | Path, topics) -> tuple[dict, RunLog]:
    """(config, every message on ``topics`` in memory) of a short run, such as an
    identification experiment's."""
    try:
        log = read_run_log(path, topics=topics)
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror or exc}") from None
    except McapError as exc:
        raise LogError(f"{path}: not an MCAP file ({exc})") from None
    return config_of(log), log


def _start(info: LogInfo, path, max_rows: int | None) -> RunData:
    """The run of a log whose metadata has been read (it precedes every message)."""
    config = config_of(info)
    ticks = int(round(config["run"]["duration"] / config["run"]["period"]))
    stride = max(1, math.ceil(ticks / max_rows)) if max_rows else 1
    return RunData(info, config, plant_kind(config), stride=stride)


def _event(run: RunData, event: tuple[float, str, str]) -> None:
    if len(run.events) < MAX_EVENTS:
        run.events.append(event)
    else:
        run.events_left_out += 1


def _element(name: str) -> tuple[str, int]:
    """("leg_length", 2) of "leg_length[3]"; (name, 0) of a scalar."""
    base, _, index = name.partition("[")
    return base, int(index.rstrip("]")) - 1 if index else 0
