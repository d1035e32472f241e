"""A run's faults (``[[fault]]``, :mod:`io_bridge.config.faults`), applied by the bridge at tick
boundaries: the bridge asks :class:`FaultSchedule` at every tick, and a tick with no fault
starting, ending or active costs one comparison (:attr:`FaultSchedule.due`).

- A sensor's signal fault changes the compiled chain's conditioning of that channel while it
  lasts (``CompiledChain.override_sensor``): volts' = gain volts + offset, before the ADC, with
  the value read back from the converter; drift and noise update it every tick.
- An actuator's signal fault transforms the volts that leave its DAC, on the plant inputs
  (:meth:`FaultSchedule.inputs`).
- Frame faults act on the sensors message before it is published (:meth:`FaultSchedule.sensors`)
  or on a command's volts before the chain (:meth:`FaultSchedule.command`).
- Process faults signal the controller process; plant faults set an FMU parameter between steps.

Random faults (dropped frames, noise) draw from a generator of their own, seeded by the run's
``io.seed`` and the fault's place in the list: a lockstep run with the same faults and seed is
the same run.
"""

from __future__ import annotations

import math
import signal
from collections import deque

import numpy as np

from io_bridge.config.faults import EVENT_END, EVENT_START, FRAME, Fault


class _Active:
    """One fault while it lasts: its state and its generator."""

    def __init__(self, fault: Fault, index: int, seed: int):
        self.fault, self.index = fault, index
        self.rng = np.random.default_rng([seed, 0xFA017, index])
        self.history: deque = deque(maxlen=(fault.ticks or 0) + 1)  # delayed: the values of the ticks before
        self.held = None  # dropped channel: its last delivered value; stuck actuator: its volts
        self.restore = None  # what the fault changed, to put back at its end


class FaultSchedule:
    """The faults of a run on its ``rig`` (:class:`~io_bridge.run.rig.Rig`), period ``period``
    [s], random faults seeded by ``seed``; ``controller``: the controller side (``signal(sig)``)
    for process faults."""

    def __init__(self, faults: list[Fault], rig, period: float, seed: int, controller=None):
        self.rig, self.period, self.seed, self.controller = rig, period, seed, controller
        self._transitions = sorted(
            [(self._tick(f.start), 0, i) for i, f in enumerate(faults)]
            + [(self._tick(f.end), 1, i) for i, f in enumerate(faults) if f.end is not None])
        self._faults = faults
        self.active: dict[int, _Active] = {}
        self.stopped = False  # the controller is stopped (SIGSTOP): a lockstep bridge does not wait for it
        self.due = self._transitions[0][0] if self._transitions else math.inf  # the next tick with work to do
        self._sensor_names = [c.name for c in rig.map.sensors]
        self._actuator_names = [a.name for a in rig.map.actuators]

    def _tick(self, t: float) -> int:
        return int(round(t / self.period))

    # ---- starts and ends ----

    def step(self, k: int) -> list[tuple[str, str]]:
        """Start and end the faults due at tick ``k`` and update the ones that change every tick
        (drift, noise); the events to log.  Called when ``k >= due``."""
        events = []
        while self._transitions and self._transitions[0][0] <= k:
            _, ends, i = self._transitions.pop(0)
            fault = self._faults[i]
            if ends:
                self._end(self.active.pop(i))
                events.append((EVENT_END, fault.describe()))
            else:
                self.active[i] = _Active(fault, i, self.seed)
                self._start(self.active[i], k)
                events.append((EVENT_START, fault.describe()))
        for a in self.active.values():
            if a.fault.kind in ("drift", "noise") and a.fault.channel in self._sensor_names:
                self._sensor_offset(a, k)
        per_tick = any(a.fault.kind in ("drift", "noise") or a.fault.kind in FRAME or
                       a.fault.channel in self._actuator_names for a in self.active.values())
        self.due = k + 1 if per_tick else (self._transitions[0][0] if self._transitions else math.inf)
        return events

    def _start(self, a: _Active, k: int) -> None:
        f, chain = a.fault, self.rig.io
        if f.kind == "killed":
            self.controller.signal(signal.SIGKILL)
        elif f.kind == "stopped":
            self.controller.signal(signal.SIGSTOP)
            self.stopped = True
        elif f.kind == "parameter":
            a.restore = self.rig.plant.get_parameter(f.parameter)
            self.rig.plant.set_parameter(f.parameter, f.value)
        elif f.kind in FRAME:
            pass
        elif f.channel in self._sensor_names:
            a.restore = chain.sensor_conditioning(f.channel)
            gain, bias = a.restore["gain"], a.restore["bias_sensor"]
            if f.kind == "stuck":
                chain.override_sensor(f.channel, gain=0.0, bias=chain.last_raw(f.channel), noise=False)
            elif f.kind == "value":
                chain.override_sensor(f.channel, gain=0.0, bias=f.value, noise=False)
            elif f.kind == "offset":
                chain.override_sensor(f.channel, bias=bias + f.value)
            elif f.kind == "gain":
                chain.override_sensor(f.channel, gain=gain * f.value, bias=bias * f.value)
            elif f.kind == "quantize":
                chain.override_sensor(f.channel, bits=f.bits)
            else:  # drift, noise: every tick (_sensor_offset)
                chain.override_sensor(f.channel)
        elif f.kind == "stuck":  # an actuator: the volts it had
            a.held = self._volts_out(f.channel, self.rig.last_inputs)

    def _end(self, a: _Active) -> None:
        f = a.fault
        if f.kind == "stopped":
            self.controller.signal(signal.SIGCONT)
            self.stopped = False
        elif f.kind == "parameter":
            self.rig.plant.set_parameter(f.parameter, a.restore)
        elif f.kind not in FRAME and f.channel in self._sensor_names:
            self.rig.io.restore_sensor(f.channel, a.restore)

    def _sensor_offset(self, a: _Active, k: int) -> None:
        f, base = a.fault, a.restore["bias_sensor"]
        extra = f.value * (k - self._tick(f.start)) * self.period if f.kind == "drift" else f.value * a.rng.standard_normal()
        self.rig.io.override_sensor(f.channel, bias=base + extra)

    # ---- the frames and the inputs, on ticks with an active fault ----

    def sensors(self, k: int, msg):
        """The sensors message of tick ``k`` as the faults on the sensor path leave it; None
        when the whole message is dropped."""
        for a in self.active.values():
            f = a.fault
            if f.kind not in FRAME or f.path != "sensor":
                continue
            if f.channel is None:
                if f.kind == "dropped" and a.rng.random() < f.probability:
                    return None
                if f.kind == "delayed":
                    a.history.append(self.rig.values_of(msg))
                    self.rig.set_values(msg, a.history[0])
                continue
            i = self._sensor_names.index(f.channel)
            value = self.rig.values_of(msg)[i]
            if f.kind == "delayed":
                a.history.append(value)
                self.rig.set_value(msg, i, a.history[0])
            elif a.rng.random() < f.probability:  # dropped: the last delivered value
                self.rig.set_value(msg, i, value if a.held is None else a.held)
            else:
                a.held = value
        return msg

    def command(self, k: int, volts: np.ndarray | None) -> np.ndarray | None:
        """The command volts the chain gets at tick ``k`` (``volts``: the answer's, None when
        there is none) as the faults on the command path leave them; None: apply nothing new."""
        for a in self.active.values():
            f = a.fault
            if f.kind not in FRAME or f.path != "command":
                continue
            if f.channel is None:
                if f.kind == "dropped" and volts is not None and a.rng.random() < f.probability:
                    volts = None
                elif f.kind == "delayed":
                    a.history.append(volts)
                    volts = a.history[0] if len(a.history) == a.history.maxlen else None
                continue
            if volts is None:
                continue
            j = self._actuator_names.index(f.channel)
            volts = np.array(volts, dtype=float)
            if f.kind == "delayed":
                a.history.append(volts[j])
                volts[j] = a.history[0] if len(a.history) == a.history.maxlen else self.rig.last_volts[j]
            elif a.rng.random() < f.probability:
                volts[j] = self.rig.last_volts[j]
        return volts

    def inputs(self, k: int, inputs: np.ndarray) -> np.ndarray:
        """The plant inputs as the actuators' signal faults leave them (the volts out of each DAC
        changed, then scaled to the plant's unit)."""
        out = None
        for a in self.active.values():
            f = a.fault
            if f.kind in FRAME or f.channel not in self._actuator_names:
                continue
            out = np.array(inputs if out is None else out, dtype=float)
            j = self._actuator_names.index(f.channel)
            volts = self._volts_out(f.channel, out)
            elapsed = (k - self._tick(f.start)) * self.period
            volts = {"stuck": lambda v: a.held, "value": lambda v: f.value, "offset": lambda v: v + f.value,
                     "gain": lambda v: v * f.value, "drift": lambda v: v + f.value * elapsed,
                     "noise": lambda v: v + f.value * a.rng.standard_normal(),
                     "quantize": lambda v: self._requantized(f.channel, v, f.bits)}[f.kind](volts)
            channel = self.rig.map.actuators[j]
            out[j] = volts * channel.scale + channel.offset
        return inputs if out is None else out

    def _volts_out(self, name: str, inputs: np.ndarray) -> float:
        j = self._actuator_names.index(name)
        channel = self.rig.map.actuators[j]
        return (float(inputs[j]) - channel.offset) / channel.scale

    def _requantized(self, name: str, volts: float, bits: int) -> float:
        lo, hi = self.rig.map.actuators[self._actuator_names.index(name)].dac_span
        lsb = (hi - lo) / (1 << bits)
        return lo + lsb * min(max(round((volts - lo) / lsb), 0), (1 << bits) - 1)
