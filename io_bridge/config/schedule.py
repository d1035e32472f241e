"""Changes a run makes at set times (``[[schedule]]``): what ``hil tune`` and ``hil swap`` do
to a live run, written in its config, so that a lockstep run with them is the same run every
time.  Each entry has ``at`` [s] and ``set`` (keys as ``--set`` writes them, quoted or as
nested tables) or ``swap``::

    [[schedule]]
    at = 5.0
    set = {"controller.parameters.kp" = 600, "io.position_cutoff" = 80}

    [[schedule]]
    at = 10.0
    swap = {controller = "stewart-ct", shadow_ticks = 200, blend_ticks = 100}

A ``set`` takes effect at the tick of ``at``; a ``swap``'s new controller takes control at
that tick, after its shadow ticks before it (:mod:`io_bridge.run.swap`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from controller_service.settings import Field, did_you_mean

#: what a setting's key may start with: the settings that may change while the run runs
PREFIXES = ("controller.parameters.", "plant.parameters.", "io.")
#: ticks a new controller answers in shadow before it takes control, and ticks its command
#: blends in over, unless a swap says otherwise
SHADOW_TICKS = 200
BLEND_TICKS = 100

FIELDS: dict[str, Field] = {
    "at": Field("float", "when: a set takes effect, a swap's new controller takes control", ge=0, unit="s"),
    "set": Field("table", "settings to change, KEY = value with keys as --set writes them", None),
    "swap": Field("table", "a controller to take over: controller, parameters, shadow_ticks, blend_ticks", None),
}
SWAP_FIELDS: dict[str, Field] = {
    "controller": Field("str", "the new controller: a registered name or module:Class"),
    "parameters": Field("table", "its [controller.parameters]", {}),
    "shadow_ticks": Field("int", "ticks it answers in shadow (its commands logged, not applied) before it takes "
                                 "control", SHADOW_TICKS, ge=1, le=100_000),
    "blend_ticks": Field("int", "ticks over which the applied command goes from the old controller's to the new "
                                "one's", BLEND_TICKS, ge=1, le=100_000),
}


@dataclass(frozen=True)
class SwapSpec:
    """A new controller to take over (``hil swap``, or a scheduled swap)."""

    controller: str
    parameters: dict = field(default_factory=dict)
    shadow_ticks: int = SHADOW_TICKS
    blend_ticks: int = BLEND_TICKS


@dataclass(frozen=True)
class Entry:
    """One ``[[schedule]]`` entry: at ``at`` [s], ``settings`` ((key, value) each) or ``swap``;
    ``where``: its key in the config, ``schedule[N]``."""

    at: float
    settings: tuple[tuple[str, Any], ...] = ()
    swap: SwapSpec | None = None
    where: str = ""


def flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """A set table's (dotted key, value) pairs: nested tables joined with dots."""
    out = []
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        out.extend(flatten(value, dotted + ".") if isinstance(value, dict) else [(dotted, value)])
    return out


def _fields(table, spec: dict[str, Field], where: str, what: str) -> tuple[dict, list]:
    values, problems = {}, []
    if not isinstance(table, dict):
        return values, [(where, f"must be a table, got {table!r}")]
    for key in table:
        if key not in spec:
            hint = did_you_mean(key, spec)
            problems.append((f"{where}.{key}", f"unknown key of {what}" + (f"; {hint}" if hint else "")))
    for key, f in spec.items():
        if key in table:
            value, why = f.check(table[key], f"{where}.{key}")
            problems.extend(why)
            values[key] = value
        elif f.required:
            problems.append((f"{where}.{key}", "required"))
        elif f.default is not None:
            values[key] = f.default
    return values, problems


def schedule_errors(tables, duration: float | None) -> tuple[list[Entry], list[tuple[str, str]]]:
    """The ``[[schedule]]`` tables as :class:`Entry` s, in time order, and every problem as
    ``(schedule[N].key, message)``; what each key may change is checked as the run starts."""
    entries, errors = [], []
    for n, table in enumerate(tables or [], start=1):
        where = f"schedule[{n}]"
        values, problems = _fields(table, FIELDS, where, "a schedule entry")
        if not problems and ("set" in values) == ("swap" in values):
            problems.append((where, "give one of set = {...} or swap = {...}"))
        if not problems and duration is not None and values["at"] >= duration:
            problems.append((f"{where}.at", f"must be < run.duration ({duration:g}), got {values['at']:g}"))
        swap = None
        if values.get("swap") is not None:
            spec, why = _fields(values["swap"], SWAP_FIELDS, f"{where}.swap", "a swap")
            swap = SwapSpec(**spec) if not why else None
            problems.extend(why)
        settings = tuple(flatten(values["set"])) if "set" in values and not problems else ()
        if "set" in values and not problems and not settings:
            problems.append((f"{where}.set", "is empty"))
        errors.extend(problems)
        if not problems:
            entries.append(Entry(values["at"], settings, swap, where))
    return sorted(entries, key=lambda e: e.at), errors


def schedule_of(config) -> list[Entry]:
    """The schedule of a validated config, in time order."""
    entries, _ = schedule_errors(config.get("schedule", []), None)
    return entries
