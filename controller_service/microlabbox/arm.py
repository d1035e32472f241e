"""The I/O chain of the 2-DOF arm (SPEC 3): joint encoders, a tachometer velocity with white
noise through the ADC, and the torque command through saturation, the 16-bit DAC and the
motor amplifier.  In numpy, the reference: runs use its compiled twin,
:class:`~controller_service.microlabbox.compiled.CompiledArmIO`."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from controller_service.microlabbox.settings import resolve_settings
from controller_service.microlabbox.signals import Adc, Dac, Noise, Saturation

N_JOINTS = 2


class ArmIO:
    """I/O of the 2-DOF arm: joint encoders, joint velocity with additive white noise
    (optionally through the ADC as a +-10 V signal), torque command through saturation,
    16-bit DAC and a motor amplifier of ``amplifier_gain`` N m per V.

    :meth:`sense` returns ``({"theta", "theta_dot"}, raw)`` with raw = [encoder count 1,
    count 2, velocity volts 1, volts 2] (see :attr:`RAW_NAMES`).  With everything off the
    values are the inputs bit for bit.
    """

    RAW_NAMES = ["encoder_1", "encoder_2", "velocity_1", "velocity_2"]

    def __init__(self, settings: Mapping[str, Any] | None = None, dt: float = 0.001, seed: int = 0):
        s = resolve_settings("arm", settings)
        self.settings = s
        self.dt = float(dt)
        self.seed = int(seed)
        self.counts_per_rad = s["encoder_counts"] / (2.0 * math.pi)
        self.rad_per_count = 1.0 / self.counts_per_rad
        self.tacho_gain = s["tacho_gain"]
        self.amplifier_gain = s["amplifier_gain"]
        (ss_noise,) = np.random.SeedSequence(self.seed).spawn(1)
        on = bool(s["noise"] and s["velocity_noise_std"] > 0)
        self._noise = Noise(ss_noise, np.full(N_JOINTS, s["velocity_noise_std"])) if on else None
        self.adc = Adc(s["adc_bits"], s["adc_span"]) if s["adc"] else None
        self._sat = Saturation(s["saturation_limit"]) if s["saturation"] else None
        self.dac = Dac(s["dac_bits"], s["dac_span"]) if s["dac"] else None
        self._encoder = bool(s["encoder"])

    @property
    def torque_limit(self) -> float:
        """Largest torque the chain can apply [N m]."""
        lim = self.settings["saturation_limit"] if self._sat is not None else math.inf
        if self.dac is not None:
            lim = min(lim, max(abs(self.dac.lo), abs(self.dac.max_level)))
        return lim * self.amplifier_gain

    def volts_for_torque(self, torque) -> np.ndarray:
        """Command voltage that asks for ``torque`` [N m] (before saturation and DAC)."""
        return np.asarray(torque, dtype=float) / self.amplifier_gain

    def describe(self) -> dict[str, Any]:
        return {
            "plant": "arm",
            "seed": self.seed,
            "dt": self.dt,
            "settings": dict(self.settings),
            "rad_per_count": self.rad_per_count,
            "velocity_lsb_rad_s": self.adc.lsb / self.tacho_gain if self.adc else 0.0,
            "torque_lsb_Nm": self.dac.lsb * self.amplifier_gain if self.dac else 0.0,
            "torque_limit_Nm": self.torque_limit,
            "raw_names": list(self.RAW_NAMES),
        }

    def reset(self, theta=None, theta_dot=None, command=0.0) -> None:
        """No filter state in the arm chain; kept for the common interface."""

    def sense(self, theta, theta_dot) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Joint angles [rad] and velocities [rad/s] (2 each) -> (measured values, raw)."""
        th = np.array(theta, dtype=float)
        counts = th * self.counts_per_rad
        if self._encoder:
            np.rint(counts, out=counts)
            th = counts * self.rad_per_count
        w = np.array(theta_dot, dtype=float)
        if self._noise is not None:
            w += self._noise.next()
        volts = w * self.tacho_gain
        if self.adc is not None:
            volts = self.adc(volts)
            w = volts / self.tacho_gain
        return {"theta": th, "theta_dot": w}, np.concatenate((counts, volts))

    def actuate(self, volts) -> np.ndarray:
        """Command voltages (2,) -> joint torques [N m]: saturation, DAC, amplifier gain."""
        u = np.asarray(volts, dtype=float)
        if self._sat is not None:
            u = self._sat(u)
        if self.dac is not None:
            u = self.dac(u)
        return u * self.amplifier_gain
