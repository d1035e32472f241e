"""What a live change may touch, and how: each ``KEY = value`` (keys as ``hil run --set``
writes them) checked before anything changes and turned into a :class:`Change` that the
bridge's loop applies at a tick boundary.

- ``controller.parameters.NAME``: a parameter the controller declares tunable (its
  ``tunables()``).  Checked by building the controller again with the changed parameters (the
  same checks as at start, on the bridge's side); sent to the controller process with the next
  sensors message, whose ``tune`` it applies before that tick's step.
- ``plant.parameters.NAME``: an FMU parameter of variability tunable, set between steps.
- ``io.KEY``: an I/O setting that may change while the loop runs: a filter's cutoff, a sensor's
  noise, an actuator's saturation limit (the built-in plants' ``io.position_cutoff``,
  ``io.pressure_noise_std``, ``io.saturation_limit``, ...; a user FMU's
  ``io.sensor.NAME.cutoff``, ``io.actuator.NAME.limit``, ...).  The config with every I/O
  change so far and this one is checked whole, its channel map made, and only those fields may
  differ from the map before it.

A request's changes are checked together and applied together, or none is.  The state a check
starts from is the run's now (:class:`LiveState`), changed only on the loop's thread.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from typing import Any, Callable

from controller_service.controllers.registry import resolve
from io_bridge.config.load import apply_overrides, validate_config
from io_bridge.config.plant import channel_map_of, plant_kind
from io_bridge.config.schedule import PREFIXES
from io_bridge.config.toml import toml_literal
from io_bridge.errors import ConfigError

#: the fields of a channel that may change while the loop runs
SENSOR_FIELDS = ("cutoff", "derivative_cutoff", "derivative_cutoff_2", "noise_std")
ACTUATOR_FIELDS = ("cutoff", "limit")


@dataclass
class LiveState:
    """What a run may change of itself, as it stands: the controller in control (its name,
    its parameters with every tune so far, the rig it was given and an instance of it built
    with them: ``twin``), and the ``--set`` overrides of every I/O change so far."""

    controller: str
    parameters: dict
    rig: Any  # controller_service.controllers.base.Rig
    twin: Any
    io_overrides: list[str] = field(default_factory=list)

    @classmethod
    def of(cls, controller: str, parameters: dict, rig, io_overrides=()) -> "LiveState":
        """The state of controller ``controller`` built with ``parameters`` (ValueError and the
        like when they do not hold: the controller's own checks)."""
        return cls(controller, parameters, rig, resolve(controller)(parameters, rig), list(io_overrides))

    def tunables(self) -> dict:
        return self.twin.tunables() if hasattr(self.twin, "tunables") else {}


@dataclass
class Change:
    """One checked change: what it sets (``key``, ``new``; ``old`` once applied, both as TOML
    literals) and ``apply()``, run by the loop at the tick boundary, which returns the old
    value."""

    key: str
    new: str
    apply: Callable[[], Any]
    old: str = ""
    controller: tuple[str, Any] | None = None  # (NAME, value): for the controller process


@dataclass
class Plan:
    """The changes of one request, all checked; ``state``: the run's live state once they
    are applied (None: unchanged)."""

    changes: list[Change] = field(default_factory=list)
    state: LiveState | None = None


def literal(value) -> str:
    """A value as people read it in /events and replies (a TOML literal; none for None)."""
    return toml_literal(value, exact=False) if value is not None else "none"


def plan(run, state: LiveState, settings: list[tuple[str, Any]]) -> Plan:
    """The checked changes of ``settings`` ((key, value) each) on ``run`` (a bridge: its
    ``config`` as the run started, ``rig``, ``plant``) whose live state is ``state``, the
    controller's first, then the plant's, then the I/O's; ConfigError naming the first key
    that cannot change (nothing changes then)."""
    if not settings:
        raise ConfigError([("", "nothing to change: give KEY=VALUE settings")])
    for key, _ in settings:
        if not key.startswith(PREFIXES):
            raise ConfigError([(key, "not tunable while the run runs: controller.parameters.*, plant.parameters.* "
                                     "(tunable FMU parameters) and io.* (cutoffs, noise, saturation limits) are")])
    out, after = Plan(), state
    controller, plant, io = ([(k, v) for k, v in settings if k.startswith(prefix)] for prefix in PREFIXES)
    if controller:
        changes, after = _controller_changes(after, controller)
        out.changes.extend(changes)
    out.changes.extend(_plant_change(run.plant, key, value) for key, value in plant)
    if io:
        changes, overrides = _io_changes(run, after, io)
        out.changes.extend(changes)
        after = LiveState(after.controller, after.parameters, after.rig, after.twin, overrides)
    out.state = after if after is not state else None
    return out


def _controller_changes(state: LiveState, settings) -> tuple[list[Change], LiveState]:
    tunable = state.tunables()
    for key, _ in settings:
        if key.removeprefix(PREFIXES[0]) not in tunable:
            raise ConfigError([(key, f"not a tunable parameter of {state.controller}; tunable: "
                                     f"{', '.join(sorted(tunable)) or 'none'}")])
    parameters = apply_overrides(state.parameters, [f"{k.removeprefix(PREFIXES[0])}={_override(v)}"
                                                    for k, v in settings])
    try:
        after = LiveState.of(state.controller, parameters, state.rig, state.io_overrides)
    except (ValueError, TypeError, KeyError) as exc:
        raise ConfigError([controller_error(exc, settings[0][0])]) from None
    twin = after.twin
    changes = []
    for key, value in settings:
        tuned = key.removeprefix(PREFIXES[0])
        new = twin.tunables()[tuned]
        changes.append(Change(key, literal(new), lambda tuned=tuned: state.tunables()[tuned],
                              controller=(tuned, new)))
    return changes, after


def _override(value) -> str:
    return toml_literal(value)


def _plant_change(plant, key: str, value) -> Change:
    name = key.removeprefix(PREFIXES[1])
    if name not in plant.tunable():
        raise ConfigError([(key, f"not a tunable parameter of {plant.description.modelName}; tunable: "
                                 f"{', '.join(sorted(plant.tunable())) or 'none'}")])
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError([(key, f"must be a number, got {value!r}")])

    def apply():  # on the loop's thread: the FMU is called by one thread only
        old = plant.get_parameter(name)
        plant.set_parameter(name, float(value))
        return old

    return Change(key, literal(value), apply)


def config_after(config, overrides: list[str]):
    """``config`` (the run's, as it started) with the ``--set`` ``overrides`` of I/O changes,
    checked whole (ConfigError)."""
    raw = config.to_dict()
    for signal in raw.get("reference", {}).get("signal", []):  # a table's rows are read from its file again
        signal.pop("times", None)
        signal.pop("values", None)
    return validate_config(apply_overrides(raw, overrides), source=config.source)


#: the built-in plants' [io] settings that may change while the loop runs, each with the switch
#: that puts it in effect
LIVE_IO = {"stewart": {"position_noise_std": "noise", "pressure_noise_std": "noise",
                       "position_cutoff": "filter_position", "pressure_cutoff": "filter_pressure",
                       "velocity_cutoff_1": "filter_velocity", "velocity_cutoff_2": "filter_velocity",
                       "command_cutoff": "filter_command", "saturation_limit": "saturation"},
           "arm": {"velocity_noise_std": "noise", "saturation_limit": "saturation"}}


def live_io(config) -> dict:
    """The I/O settings of ``config`` in effect that may change while the loop runs, key ->
    value: a built-in plant's LIVE_IO whose switch is on, a user FMU's channel fields that have
    a value."""
    kind = plant_kind(config)
    if kind in LIVE_IO:
        io = config["io"]
        return {f"io.{key}": io[key] for key, switch in LIVE_IO[kind].items() if io.get(switch) and key in io}
    out = {}
    channels = channel_map_of(config)
    for role, allowed, items in (("sensor", SENSOR_FIELDS, channels.sensors),
                                 ("actuator", ACTUATOR_FIELDS, channels.actuators)):
        for channel in items:
            for name in allowed:
                if getattr(channel, name, None) is not None:
                    out[f"io.{role}.{channel.name}.{name}"] = getattr(channel, name)
    return out


def _io_changes(run, state: LiveState, settings) -> tuple[list[Change], list[str]]:
    """Changes of I/O settings and the overrides after them: the config with every I/O change
    so far and these is checked whole, its channel map made, and each channel field that differs
    from the map of the changes so far must be one that may change live."""
    overrides = state.io_overrides + [f"{k}={_override(v)}" for k, v in settings]
    before_map = channel_map_of(config_after(run.config, state.io_overrides))
    after_map = channel_map_of(config_after(run.config, overrides))
    first = settings[0][0]
    changes = []
    for role, allowed, old_list, new_list in (("sensor", SENSOR_FIELDS, before_map.sensors, after_map.sensors),
                                              ("actuator", ACTUATOR_FIELDS, before_map.actuators, after_map.actuators)):
        for i, (a, b) in enumerate(zip(old_list, new_list)):
            for f in fields(a):
                old, new = getattr(a, f.name), getattr(b, f.name)
                if old == new:
                    continue
                key = f"io.{role}.{a.name}.{f.name}"
                if f.name not in allowed:
                    raise ConfigError([(first, f"changes {key}, which cannot change while the run runs "
                                               f"(a channel's {', '.join(allowed)} can)")])
                if f.name != "noise_std" and (old is None or new is None):
                    raise ConfigError([(first, f"would switch {key} {'on' if old is None else 'off'}: a filter's "
                                               "cutoff can change while the run runs, not whether it has one")])
                if f.name == "noise_std" and not run.rig.io.noisy:
                    raise ConfigError([(first, "the run's I/O draws no noise (io noise off): its level cannot "
                                               "change while the run runs")])
                changes.append(Change(key, literal(new), _io_apply(run.rig.io, role, i, f.name, new, old)))
    if not changes:
        config = run.config.to_dict()
        switch = LIVE_IO.get(plant_kind(config), {}).get(first.removeprefix("io."))
        off = switch is not None and not config["io"].get(switch)
        raise ConfigError([(first, f"changes nothing: io.{switch} is off in this run" if off else
                                   "changes nothing: the run has this value already")])
    return changes, overrides


def _io_apply(chain, role: str, index: int, name: str, value, old) -> Callable[[], Any]:
    def apply():
        (chain.tune_sensor if role == "sensor" else chain.tune_actuator)(index, name, value)
        return old

    return apply


def controller_error(exc: Exception, key: str) -> tuple[str, str]:
    """A controller's refusal of its parameters as (key, message): a message that starts with
    its own ``controller.parameters...`` key (then a colon or not) keeps it, any other goes
    under ``key``."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)  # a KeyError's str is quoted
    named = re.match(r"(controller\.parameters[\w.\[\]]*):? (.+)", text, re.S)
    return (named[1], named[2]) if named else (key, text)


def first_line(error: ConfigError) -> str:
    """The first problem of a ConfigError as one line."""
    key, message = error.errors[0]
    return f"{key}: {message}" if key else message
