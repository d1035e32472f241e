"""The checks of a run config (``[[check]]``): what a HIL test asserts of a run, each over a
named signal in a time window, checked before the run starts and evaluated from its log alone
(:mod:`io_bridge.analysis.verdicts`).

A signal is named as the channel map names it: ``NAME`` (a sensor channel as the controller saw
it, an actuator's command as it reached the plant, in volts), ``truth.NAME`` (the plant variable
behind the channel; an actuator's plant input), ``error.NAME`` (the reference minus the sensor),
``metric.KEY`` (a metric of ``hil metrics``), ``event.KIND`` (the events of a kind: ``abort``,
``fault_start``, ``end_stop``, ``late`` for a tick whose command came late, ...)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from controller_service.microlabbox.channels import ChannelMap
from controller_service.settings import Field, did_you_mean
from io_bridge.errors import ConfigError

KINDS = ("max_abs", "rms", "within", "settles", "never", "event")
#: the kinds that take a ``signal`` (the others, an ``event``)
SIGNAL_KINDS = ("max_abs", "rms", "within", "settles")
STEWART_METRICS = ("translation_rmse_m", "translation_max_m", "rotation_rmse_deg", "rotation_max_deg", "joint_rmse_m",
                   "joint_max_m", "valve_min_v", "valve_max_v")
ARM_METRICS = ("joint_rmse_rad", "joint_max_rad", "final_error_rad", "settling_time_s", "torque_rms_nm",
               "torque_max_nm")

FIELDS: dict[str, Field] = {
    "name": Field("str", "what the check says, its testcase's name in the JUnit file"),
    "kind": Field("str", "max_abs (the largest |value|), rms, within (the largest |value - reference|), settles "
                         "(the time it last left its band), never (how many events), event (the time to the "
                         "first event)", choices=KINDS),
    "signal": Field("str", "NAME, truth.NAME, error.NAME or metric.KEY (module docstring); not for never and event",
                    None),
    "event": Field("str", "never, event: the event kind (abort, fault_start, fault_end, end_stop, late, "
                          "rejected_command, fmu_error, ...)", None),
    "start": Field("float", "the window's start (after `after`'s event if given)", 0.0, ge=0, unit="s"),
    "end": Field("float", "the window's end (default: the end of the log)", None, ge=0, unit="s"),
    "after": Field("str", "the window counts from the first event of this kind (e.g. fault_start, abort)", None),
    "bound": Field("float", "the largest value that passes (never: the number of events, default 0; settles "
                            "and event: a time)", None),
    "tolerance": Field("float", "settles: the band around the reference (or the target)", None, gt=0),
    "target": Field("float", "settles: the value to settle on, in place of the reference", None),
}


@dataclass(frozen=True)
class Check:
    """One ``[[check]]`` table, validated (module docstring)."""

    name: str
    kind: str
    signal: str | None = None
    event: str | None = None
    start: float = 0.0
    end: float | None = None
    after: str | None = None
    bound: float = 0.0
    tolerance: float | None = None
    target: float | None = None

    def describe_bound(self) -> str:
        op = {"never": "<=", "event": "<=", "settles": "by"}.get(self.kind, "<=")
        unit = " s" if self.kind in ("settles", "event") else ""
        return f"{op} {self.bound:g}{unit}"


def signal_problem(signal: str, channels: ChannelMap, kind: str, references: set[str]) -> str | None:
    """Why ``signal`` names nothing of this run (None when it names something)."""
    head, _, rest = signal.partition(".")
    sensors = [c.name for c in channels.sensors]
    actuators = [a.name for a in channels.actuators]
    if head == "metric":
        known = (STEWART_METRICS if kind == "stewart" else ARM_METRICS if kind == "arm" else
                 [f"{r}.{m}" for r in references for m in ("rmse", "max_error")] +
                 [f"{a}.{m}" for a in actuators for m in ("min", "max")])
        return None if rest in known else _unknown("metric", rest, known)
    if head in ("truth", "error") and rest:
        names = sensors + actuators if head == "truth" else sensors
        if rest not in names:
            return _unknown("channel", rest, names)
        if head == "truth" and rest in sensors and channels.sensor(rest).variable is None:
            return f"{rest} is a derived channel with no plant variable behind it"
        if head == "error" and rest not in references:
            return f"{rest} has no reference"
        return None
    if head == "event":
        return "an event is a check's `event`, with kind never or event"
    return None if signal in sensors + actuators else _unknown("channel", signal, sensors + actuators)


def _unknown(what: str, name: str, known) -> str:
    hint = did_you_mean(name, known)
    return f"no {what} {name!r}" + (f"; {hint}" if hint else f"; known: {', '.join(known)}")


def check_errors(tables, channels: ChannelMap | None, kind: str, references: set[str]
                 ) -> tuple[list[Check], list[tuple[str, str]]]:
    """The ``[[check]]`` tables as :class:`Check` s and every problem as ``(check[N].key,
    message)``; ``channels``: the run's channel map (None: the signals are not looked up)."""
    checks, errors = [], []
    for n, table in enumerate(tables or [], start=1):
        where = f"check[{n}]"
        values, problems = {}, []
        for key, f in FIELDS.items():
            if key in table:
                v, why = f.check(table[key], f"{where}.{key}")
                problems.extend(why)
                values[key] = v
            elif f.required:
                problems.append((f"{where}.{key}", "required"))
        for key in table:
            if key not in FIELDS:
                problems.append((f"{where}.{key}", _unknown("key of a check", key, FIELDS)))
        check_kind = values.get("kind")
        if check_kind in SIGNAL_KINDS and values.get("signal") is None:
            problems.append((f"{where}.signal", f"required for kind = {check_kind!r}"))
        if check_kind in ("never", "event") and values.get("event") is None:
            problems.append((f"{where}.event", f"required for kind = {check_kind!r}"))
        if check_kind in ("never", "event") and values.get("signal") is not None:
            problems.append((f"{where}.signal", f"not used by kind = {check_kind!r} (it counts `event`s)"))
        if check_kind != "never" and check_kind in KINDS and values.get("bound") is None:
            problems.append((f"{where}.bound", "required"))
        if check_kind == "settles" and values.get("tolerance") is None:
            problems.append((f"{where}.tolerance", "required for kind = 'settles'"))
        if check_kind in ("within", "settles") and values.get("signal") and values.get("target") is None:
            name = values["signal"].removeprefix("truth.")
            if name not in references and "." not in values["signal"].removeprefix("truth."):
                problems.append((f"{where}.signal", f"{name} has no reference to be {check_kind} of"
                                 + (" (give a target)" if check_kind == "settles" else "")))
        if values.get("end") is not None and values["end"] <= values.get("start", 0.0):
            problems.append((f"{where}.end", f"must be > start ({values.get('start', 0.0):g}), got {values['end']:g}"))
        if values.get("signal") and channels is not None:
            why = signal_problem(values["signal"], channels, kind, references)
            if why:
                problems.append((f"{where}.signal", why))
        errors.extend(problems)
        if not problems:
            values.setdefault("bound", 0.0)
            checks.append(Check(**{k: v for k, v in values.items() if v is not None}))
    return checks, errors


def read_checks(path: str | Path) -> list[dict]:
    """The ``[[check]]`` tables of a TOML file (``hil check LOG --checks FILE``)."""
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    tables = raw.get("check", [])
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{path}: no [[check]] tables")
    return tables

