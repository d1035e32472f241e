"""PID control of any plant, one loop per ``[[controller.parameters.loop]]``, bound to the
run's channels by name (model page ``docs/models/pid.md``).

Each loop reads one sensor channel y and drives one actuator channel u [V].  At tick k, with
period h and setpoint r_k (the loop's ``setpoint``, else its sensor's ``[[reference.signal]]``):

    e_k = r_k - y_k
    I_k = I_{k-1} + ki h e_k                          (held: see anti-windup)
    d_k = d_{k-1} + h / (tf + h) (-(y_k - y_{k-1}) / h - d_{k-1})
    v_k = bias + kp e_k + I_k + kd d_k,   u_k = min(max(v_k, umin), umax)

The derivative acts on the measurement, not the error, so a setpoint step gives no kick, and is
filtered by a first-order lag of time constant ``tf`` (backward Euler); it starts at 0 with
y_{-1} = y_0.  Anti-windup by clamping: when v_k lies beyond a limit and e_k would push it
further, the tick's integration is undone (I_k = I_{k-1}).  An actuator with no loop gets 0 V.

Tunable live, per loop (named by its actuator, ``loop.ACTUATOR.kp``): ``kp``, ``ki``, ``kd``
and ``setpoint`` (a loop given a setpoint holds it in place of its sensor's signal from then
on); the integral and the filtered rate stay as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller_service.controllers.base import ChannelMeasurement, Command, Rig, check_names, not_tunable
from controller_service.settings import check_value

#: a loop's keys: name -> (default, unit, meaning), for the configuration reference
LOOP_DOCS = {
    "sensor": ("**required**", "", "the sensor channel y the loop reads"),
    "actuator": ("**required**", "", "the actuator channel u it drives (one loop per actuator)"),
    "kp": ("`0.0`", "V/unit", "proportional gain"),
    "ki": ("`0.0`", "V/(unit s)", "integral gain"),
    "kd": ("`0.0`", "V s/unit", "derivative gain, on the measurement"),
    "tf": ("ten periods", "s", "time constant of the derivative's first-order filter"),
    "umin": ("`-10.0`", "V", "lower output limit (and the anti-windup's)"),
    "umax": ("`10.0`", "V", "upper output limit"),
    "bias": ("`0.0`", "V", "added to the output"),
    "setpoint": ("the sensor's signal", "unit", "a constant setpoint in place of the sensor's [[reference.signal]]"),
}
LOOP_KEYS = tuple(LOOP_DOCS)
#: a loop's numbers that may change while the loop runs
LOOP_TUNABLE = ("kp", "ki", "kd", "setpoint")
#: a loop's numbers: name -> (default, rules); tf's default is ten periods
NUMBERS = {"kp": (0.0, {}), "ki": (0.0, {}), "kd": (0.0, {}), "tf": (None, {"gt": 0}), "umin": (-10.0, {}),
           "umax": (10.0, {}), "bias": (0.0, {}), "setpoint": (0.0, {})}


@dataclass
class Loop:
    """One loop's gains (kp [V/unit], ki [V/(unit s)], kd [V s/unit]), filter time constant tf
    [s], output limits [V], bias [V], and where it reads and writes."""

    sensor: int  # index in the sensors message's values
    actuator: int  # index in the command's values
    reference: int | None  # index in the message's reference, None: the constant setpoint
    kp: float
    ki: float
    kd: float
    tf: float
    umin: float
    umax: float
    bias: float
    setpoint: float
    integral: float = 0.0
    rate: float = 0.0  # d_k, the filtered measurement rate [unit/s]
    previous: float | None = None  # y_{k-1}


def _loop(table: dict, n: int, rig: Rig) -> Loop:
    key = f"controller.parameters.loop[{n}]"
    if not isinstance(table, dict):
        raise ValueError(f"{key}: must be a table ([[controller.parameters.loop]]), got {table!r}")
    unknown = sorted(set(table) - set(LOOP_KEYS))
    if unknown:
        raise ValueError(f"{key}.{unknown[0]}: unknown key of a loop; known: {', '.join(LOOP_KEYS)}")

    for name in ("sensor", "actuator"):
        if not isinstance(table.get(name), str):
            raise ValueError(f"{key}.{name}: required, the name of a{'n' if name == 'actuator' else ''} {name} channel")
    channels = rig.channels
    sensor = channels.sensor(table["sensor"], f"{key}.sensor")
    actuator = channels.actuator(table["actuator"], f"{key}.actuator")
    reference = None if "setpoint" in table else channels.reference(table["sensor"], f"{key}.sensor")
    if reference is None and "setpoint" not in table:
        raise ValueError(f"{key}.sensor: {table['sensor']!r} has no [[reference.signal]]; give it one, or give the "
                         "loop a setpoint")
    values = {}
    for name, (default, rules) in NUMBERS.items():
        value, why = check_value("float", table.get(name, 10 * rig.period if default is None else default), **rules)
        if why is not None:
            raise ValueError(f"{key}.{name}: {why}")
        values[name] = value
    if not values["umax"] > values["umin"]:
        raise ValueError(f"{key}.umax: must be > umin ({values['umin']:g}), got {values['umax']:g}")
    return Loop(sensor, actuator, reference, **values)


class PID:
    """PID loops on any plant's channels (module docstring)."""

    kind = "channels"
    PARAMETERS = ("loop",)

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "pid", self.PARAMETERS)
        tables = parameters.get("loop")
        if not isinstance(tables, list) or not tables:
            raise ValueError("controller.parameters.loop: required, one [[controller.parameters.loop]] table per loop")
        self.h = rig.period
        self.loops = [_loop(t, n, rig) for n, t in enumerate(tables, start=1)]
        driven = [loop.actuator for loop in self.loops]
        for n, loop in enumerate(self.loops, start=1):
            if driven.count(loop.actuator) > 1:
                raise ValueError(f"controller.parameters.loop[{n}].actuator: {rig.channels.actuators[loop.actuator]!r} "
                                 "is driven by another loop too")
        self.n_actuators = len(rig.channels.actuators)
        self.names = [rig.channels.actuators[loop.actuator] for loop in self.loops]

    def reset(self) -> None:
        for loop in self.loops:
            loop.integral, loop.rate, loop.previous = 0.0, 0.0, None

    def tunables(self) -> dict:
        """Each loop's gains and setpoint (None while it follows its sensor's signal)."""
        return {f"loop.{name}.{key}": None if key == "setpoint" and loop.reference is not None else getattr(loop, key)
                for name, loop in zip(self.names, self.loops) for key in LOOP_TUNABLE}

    def tune(self, name: str, value) -> None:
        if name not in self.tunables():
            raise not_tunable(name, "pid", list(self.tunables()))
        _, actuator, key = name.split(".")
        number, why = check_value("float", value, **NUMBERS[key][1])
        if why is not None:
            raise ValueError(f"controller.parameters.{name}: {why}")
        loop = self.loops[self.names.index(actuator)]
        setattr(loop, key, number)
        if key == "setpoint":
            loop.reference = None

    def step(self, m: ChannelMeasurement) -> Command:
        h = self.h
        u = np.zeros(self.n_actuators)
        for loop in self.loops:
            y = float(m.values[loop.sensor])
            r = loop.setpoint if loop.reference is None else float(m.reference[loop.reference])
            e = r - y
            previous = y if loop.previous is None else loop.previous
            loop.previous = y
            loop.rate += h / (loop.tf + h) * (-(y - previous) / h - loop.rate)
            push = loop.ki * h * e
            v = loop.bias + loop.kp * e + loop.integral + push + loop.kd * loop.rate
            if (v > loop.umax and push > 0) or (v < loop.umin and push < 0):
                v -= push  # clamped: this tick's integration undone
            else:
                loop.integral += push
            u[loop.actuator] = min(max(v, loop.umin), loop.umax)
        return Command(u)
