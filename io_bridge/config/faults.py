"""The faults of a run config (``[[fault]]``), each with a start time and an optional end,
applied by the bridge at tick boundaries (:mod:`io_bridge.run.faults`).

- Signal faults on a sensor or actuator channel, in volts at its converter (a sensor's signal
  before the ADC, an actuator's after the DAC, as a fault insertion unit sees the wire):
  ``stuck`` (holds the volts it had), ``value`` (forced: an open wire reads 0 V, a short a
  rail), ``offset`` [V], ``gain`` [1], ``drift`` [V/s from the start], ``noise`` [V rms, from
  the run's seed], ``quantize`` (``bits``: the converter's bits over its span).
- Frame faults on the sensor or the command path (``path``), of one channel or of the whole
  message: ``dropped`` (each tick with ``probability``, from the run's seed: a dropped channel
  keeps its last delivered value, a dropped message is not sent or not applied) and
  ``delayed`` (by ``ticks``: the controller sees the values of that many ticks before, or the
  plant gets the command of that many ticks before).
- Process faults: the controller ``killed`` (SIGKILL) or ``stopped`` (SIGSTOP until ``end``,
  then SIGCONT).
- Plant faults: ``parameter``, a tunable FMU parameter set to ``value`` (and back at ``end``).
"""

from __future__ import annotations

from dataclasses import dataclass

from controller_service.microlabbox.channels import ChannelMap
from controller_service.settings import Field, did_you_mean

SIGNAL = ("stuck", "value", "offset", "gain", "drift", "noise", "quantize")
FRAME = ("dropped", "delayed")
PROCESS = ("killed", "stopped")
PLANT = ("parameter",)
KINDS = SIGNAL + FRAME + PROCESS + PLANT
#: the events of a fault's start and end in the log's /events (the fault's description their detail)
EVENT_START, EVENT_END = "fault_start", "fault_end"

FIELDS: dict[str, Field] = {
    "name": Field("str", "a name for the fault, which an override or a campaign addresses it by "
                         "(fault.NAME.start=5.0)", None, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
                  pattern_doc="a letter or '_', then letters, digits and '_'"),
    "kind": Field("str", " | ".join(KINDS), choices=KINDS),
    "channel": Field("str", "the sensor or actuator channel (signal faults; frame faults: one channel, "
                            "else the whole message)", None),
    "path": Field("str", "frame faults: the sensor path (the controller's input) or the command path",
                  None, choices=("sensor", "command")),
    "start": Field("float", "when it starts", ge=0, unit="s"),
    "end": Field("float", "when it ends (default: never)", None, ge=0, unit="s"),
    "value": Field("float", "value: the forced volts; offset [V]; gain; drift [V/s]; noise [V rms]; parameter: "
                            "the parameter's value", None),
    "bits": Field("int", "quantize: the converter's bits", None, ge=1, le=24),
    "probability": Field("float", "dropped: the chance of each tick", None, gt=0, le=1),
    "ticks": Field("int", "delayed: by how many ticks", None, ge=1, le=1000),
    "parameter": Field("str", "parameter: the FMU parameter", None),
}
#: what each kind needs besides kind and start
NEEDS = {"stuck": ("channel",), "value": ("channel", "value"), "offset": ("channel", "value"),
         "gain": ("channel", "value"), "drift": ("channel", "value"), "noise": ("channel", "value"),
         "quantize": ("channel", "bits"), "dropped": ("path", "probability"), "delayed": ("path", "ticks"),
         "killed": (), "stopped": ("end",), "parameter": ("parameter", "value")}
#: the keys each kind may have besides kind, start and end
ALLOWED = {kind: set(need) | ({"channel"} if kind in FRAME else set()) for kind, need in NEEDS.items()}


@dataclass(frozen=True)
class Fault:
    """One ``[[fault]]`` table, validated (module docstring); times in s."""

    kind: str
    start: float
    end: float | None = None
    name: str | None = None
    channel: str | None = None
    path: str | None = None
    value: float | None = None
    bits: int | None = None
    probability: float | None = None
    ticks: int | None = None
    parameter: str | None = None

    def describe(self) -> str:
        """One line: what the fault does to what, and when."""
        if self.kind in ("killed", "stopped"):
            what = f"the controller {self.kind}"
        elif self.kind == "parameter":
            what = f"{self.parameter} = {self.value:g}"
        else:
            target = self.channel or f"the whole {self.path} message"
            path = f" on the {self.path} path" if self.kind in FRAME and self.channel else ""
            detail = {"value": lambda: f" at {self.value:g} V", "offset": lambda: f" by {self.value:+g} V",
                      "gain": lambda: f" x{self.value:g}", "drift": lambda: f" at {self.value:+g} V/s",
                      "noise": lambda: f" of {self.value:g} V rms", "quantize": lambda: f" to {self.bits} bits",
                      "dropped": lambda: f" with probability {self.probability:g}",
                      "delayed": lambda: f" by {self.ticks} ticks"}.get(self.kind, lambda: "")()
            what = f"{target}{path} {self.kind}{detail}"
        when = f", {self.start:g} .. {self.end:g} s" if self.end is not None else f", from {self.start:g} s"
        return (f"{self.name}: " if self.name else "") + what + when


def fault_errors(tables, channels: ChannelMap | None, parameters: set[str] | None
                 ) -> tuple[list[Fault], list[tuple[str, str]]]:
    """The ``[[fault]]`` tables as :class:`Fault` s and every problem as ``(fault[N].key,
    message)``; ``channels``: the run's channel map, ``parameters``: the FMU's tunable
    parameters (None: not looked up)."""
    faults, errors = [], []
    sensors = [c.name for c in channels.sensors if not c.derived] if channels is not None else []
    actuators = [a.name for a in channels.actuators] if channels is not None else []
    for n, table in enumerate(tables or [], start=1):
        where, values, problems = f"fault[{n}]", {}, []
        for key, f in FIELDS.items():
            if key in table:
                v, why = f.check(table[key], f"{where}.{key}")
                problems.extend(why)
                values[key] = v
            elif f.required:
                problems.append((f"{where}.{key}", "required"))
        kind = values.get("kind")
        for key in table:
            if key not in FIELDS:
                hint = did_you_mean(key, FIELDS)
                problems.append((f"{where}.{key}", "unknown key of a fault" + (f"; {hint}" if hint else "")))
            elif kind in KINDS and key not in ALLOWED[kind] | {"kind", "start", "end", "name"}:
                problems.append((f"{where}.{key}", f"not used by kind = {kind!r}"))
        if kind in KINDS:
            for key in NEEDS[kind]:
                if values.get(key) is None and key in FIELDS and not any(k == f"{where}.{key}" for k, _ in problems):
                    problems.append((f"{where}.{key}", f"required for kind = {kind!r}"))
        channel = values.get("channel")
        if channel is not None and channels is not None:
            role = "" if kind not in FRAME else "sensor " if values.get("path") == "sensor" else "actuator "
            derived = [c.name for c in channels.sensors if c.derived]
            names = {"": sensors + actuators, "sensor ": sensors + derived, "actuator ": actuators}[role]
            if channel not in names:
                hint = did_you_mean(channel, names) or f"the {role}channels: {', '.join(names)}"
                problems.append((f"{where}.channel", f"no {role}channel {channel!r}; {hint}"))
        if kind == "quantize" and channel in actuators and channels is not None and \
                not channels.actuators[actuators.index(channel)].dac:
            problems.append((f"{where}.kind", f"{channel} has no DAC to quantize (io: dac = false)"))
        if kind == "quantize" and channel in sensors and channels is not None and \
                channels.sensor(channel).converter != "adc":
            problems.append((f"{where}.kind", f"{channel} has no ADC to quantize (io: adc = false)"))
        if kind == "parameter" and parameters is not None and values.get("parameter") not in parameters:
            hint = did_you_mean(str(values.get("parameter")), parameters)
            problems.append((f"{where}.parameter", f"no tunable FMU parameter {values.get('parameter')!r}"
                             + (f"; {hint}" if hint else f"; tunable: {', '.join(sorted(parameters)) or 'none'}")))
        if values.get("end") is not None and values.get("start") is not None and values["end"] <= values["start"]:
            problems.append((f"{where}.end", f"must be > start ({values['start']:g}), got {values['end']:g}"))
        errors.extend(problems)
        if not problems:
            faults.append(Fault(**{k: v for k, v in values.items() if v is not None}))
    return faults, errors


def faults_of(config) -> list[Fault]:
    """The faults of a validated config (a RunConfig or a logged config's dict)."""
    return [Fault(**table) for table in config.get("fault", [])]
