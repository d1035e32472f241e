"""The channel map of the 2-DOF arm's rig, made from its ``[io]`` settings
(``settings.ARM_SETTINGS``; model page ``docs/models/microlabbox.md``): joint encoders, a
tachometer velocity with white noise through the ADC, and the torque command through
saturation, the 16-bit DAC and the motor amplifier."""

from __future__ import annotations

import math
from typing import Any, Mapping

from controller_service.microlabbox.channels import ActuatorChannel, ChannelMap, SensorChannel
from controller_service.microlabbox.settings import resolve_settings

N_JOINTS = 2
JOINTS = range(1, N_JOINTS + 1)


def arm_map(settings: Mapping[str, Any] | None = None) -> ChannelMap:
    """The arm rig's channel map from its ``[io]`` settings (a preset plus overrides)."""
    s = resolve_settings("arm", settings)
    counts_per_rad = s["encoder_counts"] / (2.0 * math.pi)
    angles = [SensorChannel(f"theta_{i}", f"theta[{i}]", "rad", scale=counts_per_rad,
                            converter="encoder" if s["encoder"] else "none") for i in JOINTS]
    velocities = [SensorChannel(f"omega_{i}", f"omega[{i}]", "rad/s", scale=s["tacho_gain"],
                                noise_std=s["velocity_noise_std"], converter="adc" if s["adc"] else "none",
                                adc_bits=s["adc_bits"], adc_span=tuple(s["adc_span"])) for i in JOINTS]
    motors = [ActuatorChannel(f"motor_{i}", f"torque[{i}]", "N m", saturation=s["saturation"],
                              limit=s["saturation_limit"], dac=s["dac"], dac_bits=s["dac_bits"],
                              dac_span=tuple(s["dac_span"]), scale=s["amplifier_gain"]) for i in JOINTS]
    return ChannelMap(tuple(angles + velocities), tuple(motors), noise=s["noise"])


#: where each array of the ArmSensors message lies in the chain's output: theta, omega, then
#: the raw readings (encoder counts, tachometer volts: the message's raw_volts)
SENSORS_SPANS = {"theta": (0, 2), "omega": (2, 4), "raw_volts": (4, 8)}
