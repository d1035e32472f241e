"""Open-loop valve signals for the identification experiments of Vargas (2021), section 6.2
(docs/models/stewart-identification.md), registered as ``stewart-openloop``: one leg gets a
signal, the other five 0 V (closed centre).

``[controller.parameters]`` (unknown names are an error):

- ``leg`` = 1: the driven leg, 1..6.
- ``waveform`` = "sine": one of
  - "sine": u = ``offset`` + ``amplitude`` sin(``omega`` t + ``phase``) [V, V, rad/s, rad];
    the dead-zone run (section 6.2.1: 100 s period, up to 10 V) and the flow run (section 6.2.4:
    1.5 V, 1 rad/s).
  - "constant": u = ``volts`` [V] for the whole run.
  - "shuttle": constant-velocity runs at several valve openings (section 6.2.3). For each opening
    u_k of the list ``volts`` [V] the leg extends at +u_k, then retracts at -u_k; a stroke
    ends when the measured piston position leaves ``band`` = [x_lo, x_hi] [m, from l_min]
    in its direction of motion, or after ``segment_time`` [s]. After the last opening the
    valve closes (0 V).
- ``l_min`` [m] = the model's 0.534: leg length at x = 0, to turn the measured leg length
  into the piston position for "shuttle".

The signal depends on the time of the measurement and, for "shuttle", on the measured leg
length only.
"""

from __future__ import annotations

import math

import numpy as np

from controller_service.controllers.base import Command, Rig, StewartMeasurement, check_names, parameter, setting
from plant_fmu.params import StewartParams

__all__ = ["StewartOpenLoop"]

_WAVEFORMS = ("sine", "constant", "shuttle")


def _volts(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or abs(value) > 10.0:
        raise ValueError(f"controller.parameters.{name} must be a number of volts in [-10, 10], got {value!r}")
    return float(value)


class StewartOpenLoop:
    """Signal generator on one valve (see the module docstring)."""

    kind = "stewart"

    PARAMETERS = ("leg", "waveform", "amplitude", "omega", "offset", "phase", "volts", "band", "segment_time",
                  "l_min")
    _FOR = {"amplitude": "sine", "omega": "sine", "offset": "sine", "phase": "sine", "band": "shuttle",
            "segment_time": "shuttle", "l_min": "shuttle"}

    def __init__(self, parameters: dict, rig: Rig):
        check_names(parameters, "stewart-openloop", self.PARAMETERS)
        leg = parameters.get("leg", 1)
        if isinstance(leg, bool) or not isinstance(leg, int) or not 1 <= leg <= 6:
            raise ValueError(f"controller.parameters.leg must be an integer 1..6, got {leg!r}")
        self.leg = leg - 1
        self.waveform = setting(parameters, "waveform", "str", "sine", choices=_WAVEFORMS)
        for name, waveform in self._FOR.items():
            if name in parameters and waveform != self.waveform:
                raise ValueError(f"controller.parameters.{name} is only for waveform = {waveform!r}")
        if "volts" in parameters and self.waveform == "sine":
            raise ValueError("controller.parameters.volts is only for waveform = 'constant' or 'shuttle'")
        self.amplitude = _volts(parameters.get("amplitude", 1.0), "amplitude")
        self.omega = parameter(parameters, "omega", 1.0)  # rad/s
        self.offset = _volts(parameters.get("offset", 0.0), "offset")
        self.phase = parameter(parameters, "phase", 0.0)  # rad
        if not (self.omega > 0 and math.isfinite(self.omega)):
            raise ValueError(f"controller.parameters.omega must be > 0 rad/s, got {self.omega!r}")
        if abs(self.offset) + self.amplitude > 10.0:
            raise ValueError("controller.parameters: |offset| + amplitude must not exceed 10 V")
        self._openings: list[float] = []
        if self.waveform == "constant":
            self.volts = _volts(parameters.get("volts", 0.0), "volts")
        if self.waveform == "shuttle":
            openings = parameters.get("volts")
            if not isinstance(openings, list) or not openings:
                raise ValueError(f"controller.parameters.volts must be a non-empty list of valve openings [V] "
                                 f"for waveform = 'shuttle', got {openings!r}")
            self._openings = [_volts(v, "volts") for v in openings]
            if any(v <= 0 for v in self._openings):
                raise ValueError("controller.parameters.volts: shuttle openings must be > 0 V")
            band = parameters.get("band", [0.03, 0.27])
            if (not isinstance(band, list) or len(band) != 2
                    or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band)
                    or not band[0] < band[1]):
                raise ValueError(f"controller.parameters.band must be [x_lo, x_hi] in m with x_lo < x_hi, "
                                 f"got {band!r}")
            self.band = (float(band[0]), float(band[1]))
            self.segment_time = parameter(parameters, "segment_time", 2.0)  # s
            if not self.segment_time > 0:
                raise ValueError(f"controller.parameters.segment_time must be > 0 s, got {self.segment_time!r}")
            self.l_min = parameter(parameters, "l_min", StewartParams.defaults().l_min)  # m
        self.reset()

    def reset(self) -> None:
        self._segment = 0  # shuttle: index into (opening, direction) pairs
        self._segment_start = None  # s

    def _shuttle(self, t: float, x: float) -> float:
        """The shuttle's voltage at time t [s] and piston position x [m]."""
        if self._segment_start is None:
            self._segment_start = t
        while self._segment < 2 * len(self._openings):
            direction = 1.0 if self._segment % 2 == 0 else -1.0
            beyond = x >= self.band[1] if direction > 0 else x <= self.band[0]
            if not beyond and t - self._segment_start < self.segment_time:
                return direction * self._openings[self._segment // 2]
            self._segment += 1
            self._segment_start = t
        return 0.0

    def step(self, m: StewartMeasurement) -> Command:
        volts = np.zeros(6)
        if self.waveform == "sine":
            volts[self.leg] = self.offset + self.amplitude * math.sin(self.omega * m.time + self.phase)
        elif self.waveform == "constant":
            volts[self.leg] = self.volts
        else:
            volts[self.leg] = self._shuttle(m.time, float(m.leg_length[self.leg]) - self.l_min)
        return Command(volts)
