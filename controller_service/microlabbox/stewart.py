"""The channel map of the hydraulic Stewart platform's MicroLabBox rig, made from its ``[io]``
settings (``settings.STEWART_SETTINGS``; model page ``docs/models/microlabbox.md``; Vargas
2021, sections 6.1.3 and 7.2).

Sensors, in the order of the wire's arrays: six leg lengths (magnetostrictive sensors,
4-20 mA over the stroke, conditioned to ``position_volts``), twelve chamber pressures (0 ..
full scale -> ``pressure_volts``, a static offset per sensor drawn once), then six leg
velocities: derived from the filtered leg lengths by the seed's estimator, or the plant's own
(``velocity = "plant"``).  Actuators: the six valves, volts in, volts to the FMU."""

from __future__ import annotations

from typing import Any, Mapping

from controller_service.microlabbox.channels import ActuatorChannel, ChannelMap, SensorChannel
from controller_service.microlabbox.settings import resolve_settings

N_LEGS = 6
LEGS = range(1, N_LEGS + 1)


def _element(array: str, leg: int) -> str:
    return f"{array}[{leg}]"


def stewart_map(settings: Mapping[str, Any] | None = None, l_min: float = 0.534, l_max: float = 0.834) -> ChannelMap:
    """The Stewart rig's channel map from its ``[io]`` settings (a preset plus overrides) and
    the legs' length range [m]."""
    s = resolve_settings("stewart", settings)
    stroke = float(l_max) - float(l_min)
    if not stroke > 0:
        raise ValueError(f"need l_max > l_min, got l_min={l_min}, l_max={l_max}")
    adc = dict(converter="adc" if s["adc"] else "none", adc_bits=s["adc_bits"], adc_span=tuple(s["adc_span"]),
               noise_truncation=s["noise_truncation"], errors=s["sensor_errors"])
    v4, v20 = s["position_volts"]
    g_position = (v20 - v4) / stroke  # V per m of leg length
    positions = [SensorChannel(f"leg_length_{i}", _element("leg_length", i), "m", scale=g_position,
                               offset=v4 - g_position * float(l_min), noise_std=s["position_noise_std"],
                               cutoff=s["position_cutoff"] if s["filter_position"] else None, **adc) for i in LEGS]
    p0, pfs = s["pressure_volts"]
    g_pressure = (pfs - p0) / s["pressure_full_scale"]  # V per Pa
    pressures = [SensorChannel(f"{chamber}_{i}", _element(variable, i), "Pa", scale=g_pressure, offset=p0,
                               offset_max=s["pressure_offset_max"], noise_std=s["pressure_noise_std"],
                               cutoff=s["pressure_cutoff"] if s["filter_pressure"] else None, **adc)
                 for chamber, variable in (("p1", "P1"), ("p2", "P2")) for i in LEGS]
    if s["velocity"] == "estimator":
        filtered = s["filter_velocity"]
        velocities = [SensorChannel(f"leg_velocity_{i}", _element("leg_velocity", i), "m/s",
                                    derivative_of=f"leg_length_{i}",
                                    derivative_cutoff=s["velocity_cutoff_1"] if filtered else None,
                                    derivative_deadband=s["velocity_deadband"] if filtered else 0.0,
                                    derivative_cutoff_2=s["velocity_cutoff_2"] if filtered else None) for i in LEGS]
    else:
        velocities = [SensorChannel(f"leg_velocity_{i}", _element("leg_velocity", i), "m/s") for i in LEGS]
    valves = [ActuatorChannel(f"valve_{i}", _element("valve_voltage", i), "V",
                              cutoff=s["command_cutoff"] if s["filter_command"] else None,
                              saturation=s["saturation"], limit=s["saturation_limit"], dac=s["dac"],
                              dac_bits=s["dac_bits"], dac_span=tuple(s["dac_span"])) for i in LEGS]
    return ChannelMap(tuple(positions + pressures + velocities), tuple(valves), noise=s["noise"])


#: where each array of the StewartSensors message lies in the chain's output: the value of
#: every sensor channel (leg lengths, p1, p2, leg velocities), then the raw readings of the
#: eighteen measured ones (the message's raw_volts)
SENSORS_SPANS = {"leg_length": (0, 6), "leg_velocity": (18, 24), "p1": (6, 12), "p2": (12, 18), "raw_volts": (24, 42)}
