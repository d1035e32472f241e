"""What a live change may touch, and how: each ``KEY=VALUE`` (keys as ``hil run --set`` writes
them) checked before anything changes and turned into a :class:`Change` that the bridge applies
at a tick boundary.

- ``controller.parameters.NAME``: a parameter the controller declares tunable; checked by the
  controller's own ``tune`` on the bridge's twin of it, then sent to the controller process in
  the next sensors message (``tune``), which it applies before that tick's step.
- ``plant.parameters.NAME``: an FMU parameter the FMU declares tunable, set between steps.
- ``io.KEY``: an I/O setting that is safe to change while the loop runs: a filter's cutoff, a
  sensor's noise, an actuator's saturation limit (the built-in plants' ``io.position_cutoff``,
  ``io.pressure_noise_std``, ``io.saturation_limit``, ...; a user FMU's
  ``io.sensor.NAME.cutoff``, ``io.actuator.NAME.limit``, ...).  The config with the change is
  checked as a whole, the channel map made again, and only those fields may differ.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from typing import Callable

from io_bridge.config.load import apply_overrides, validate_config
from io_bridge.config.plant import channel_map_of
from io_bridge.config.toml import parse_value, toml_literal
from io_bridge.errors import ConfigError

#: the fields of a channel that may change while the loop runs
SENSOR_FIELDS = ("cutoff", "derivative_cutoff", "derivative_cutoff_2", "noise_std")
ACTUATOR_FIELDS = ("cutoff", "limit")


@dataclass
class Change:
    """One checked change: what it sets (``key``, old and new values as TOML literals) and
    ``apply(tick)``, run by the bridge's loop at the tick boundary."""

    key: str
    old: str
    new: str
    apply: Callable[[int], None]
    controller: tuple[str, object] | None = None  # (key, value) the controller process gets


@dataclass
class Plan:
    """The changes of one request, all checked: applied together or not at all; ``config``:
    the run's config once they are (None: unchanged, no I/O setting among them)."""

    changes: list[Change] = field(default_factory=list)
    config: object | None = None


def _literal(value) -> str:
    return toml_literal(value, exact=False) if value is not None else "none"


def plan(bridge, settings: list[tuple[str, str]]) -> Plan:
    """The checked changes of ``settings`` ((key, TOML literal) each) on the running ``bridge``;
    ConfigError naming the first key that cannot change (nothing changes then)."""
    out = Plan()
    io_settings = []
    for key, text in settings:
        value = parse_value(text)
        if key.startswith("controller.parameters."):
            out.changes.append(_controller_change(bridge, key, value))
        elif key.startswith("plant.parameters."):
            out.changes.append(_plant_change(bridge, key, value))
        elif key.startswith("io."):
            io_settings.append((key, text))
        else:
            raise ConfigError([(key, "not tunable while the run runs: controller.parameters.*, plant.parameters.* "
                                     "(tunable FMU parameters) and io.* (cutoffs, noise, saturation limits) are")])
    if io_settings:
        changes, out.config = _io_changes(bridge, io_settings)
        out.changes.extend(changes)
    return out


def _controller_change(bridge, key: str, value) -> Change:
    name = key.removeprefix("controller.parameters.")
    twin = bridge.controller_twin
    tunables = twin.tunables() if twin is not None and hasattr(twin, "tunables") else {}
    if name not in tunables:
        known = ", ".join(sorted(tunables)) or "none"
        raise ConfigError([(key, f"not a tunable parameter of {bridge.config.controller.name}; tunable: {known}")])
    old = tunables[name]
    try:
        twin.tune(name, value)  # the controller's own check, on the bridge's twin of it
    except (ValueError, TypeError) as exc:
        raise ConfigError([(key, str(exc))]) from None
    return Change(key, _literal(old), _literal(value), lambda tick: None, controller=(name, value))


def _plant_change(bridge, key: str, value) -> Change:
    name = key.removeprefix("plant.parameters.")
    plant = bridge.plant
    if name not in plant.tunable():
        known = ", ".join(sorted(plant.tunable())) or "none"
        raise ConfigError([(key, f"not a tunable parameter of {plant.description.modelName}; tunable: {known}")])
    if isinstance(value, bool) or not isinstance(value, (int, float, list)):
        raise ConfigError([(key, f"must be a number, got {value!r}")])
    change = Change(key, "", _literal(value), lambda tick: None)

    def apply(tick: int) -> None:  # on the loop's thread: the FMU is called by one thread only
        change.old = _literal(plant.get_parameter(name))
        plant.set_parameter(name, value)

    change.apply = apply
    return change


def _io_changes(bridge, settings: list[tuple[str, str]]) -> tuple[list[Change], dict]:
    """Changes of I/O settings and the config after them: the config with them is checked whole,
    its channel map made, and each channel's field that differs must be one that may change live."""
    raw = apply_overrides(_checkable(bridge.config.to_dict()), [f"{k}={v}" for k, v in settings])
    after = validate_config(raw, source=bridge.config.source)
    before_map, after_map = bridge.rig.map, channel_map_of(after)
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
                    raise ConfigError([(settings[0][0], f"changes {key}, which cannot change while the run runs "
                                                        f"(a channel's {', '.join(allowed)} can)")])
                if f.name != "noise_std" and (old is None or new is None):
                    raise ConfigError([(settings[0][0], f"would switch {key} {'on' if old is None else 'off'}: a "
                                                        "filter's cutoff can change while the run runs, not whether "
                                                        "it has one")])
                if f.name == "noise_std" and not bridge.rig.io.noisy:
                    raise ConfigError([(settings[0][0], "the run's I/O has no noise to change (its noise is off)")])
                changes.append(Change(key, _literal(old), _literal(new), _io_apply(bridge, role, i, f.name, new)))
    if not changes:
        raise ConfigError([(settings[0][0], "changes nothing")])
    return changes, after


def _checkable(config: dict) -> dict:
    """The run's config as it can be checked again: a table signal's rows read from its file
    are read again."""
    out = copy.deepcopy(config)
    for signal in out.get("reference", {}).get("signal", []):
        signal.pop("times", None)
        signal.pop("values", None)
    return out


def _io_apply(bridge, role: str, index: int, name: str, value) -> Callable[[int], None]:
    chain = bridge.rig.io

    def apply(tick: int) -> None:
        (chain.tune_sensor if role == "sensor" else chain.tune_actuator)(index, name, value)

    return apply


def first_line(error: ConfigError) -> str:
    """The first problem of a ConfigError as one line."""
    key, message = error.errors[0]
    return f"{key}: {message}" if key else message
