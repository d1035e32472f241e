"""The MicroLabBox I/O settings of each plant: one :class:`~controller_service.settings.Field`
per element of the chain (each a switch or a figure), and the two presets, ``ideal`` (the
seeds' simulations) and ``microlabbox`` (the seed's experiments).  A run's ``[io]`` table is
a preset plus overrides, resolved here.

Choices made here (the seeds are silent on them), also listed in ``hil_configs/README.md``:

- Position conditioning: 4-20 mA over the 300 mm stroke -> 0-10 V (``position_volts``).
  With the 14-bit ADC over +-10 V (lsb 1.22 mV) that is 36.6 um per lsb, ten times coarser
  than the sensor's own resolution (0.2 uA = 3.75 um), so the ADC sets the resolution.
- Position noise 30 um rms (0.01 % of the stroke, 1 mV rms at the ADC, about one lsb),
  clipped at 4 sigma: a real 14-bit acquisition of a 4-20 mA loop dithers over a few codes;
  a noiseless one would sit on one code.  It is far below the seed's joint errors
  (1-4 mm), so it exercises the velocity filter without dominating tracking.
  White noise this small does not by itself explain the seed's 5 mm/s velocity dead band
  (after the 100 and 10 rad/s filters it leaves ~0.07 mm/s rms); the dead band is kept as
  in the seed.
- Pressure "total error within +-1 % FS" (Parker SCP01-100, 100 bar): a static offset per
  sensor drawn once, uniform in +-0.5 % FS (+-0.5 bar), plus white noise 0.1 % FS rms
  (0.1 bar) clipped at 4 sigma (+-0.4 bar): worst case 0.5 + 0.4 + ADC lsb/2 (0.006 bar)
  = 0.906 bar < 1 bar, before the filter; the filter (positive impulse response, unit DC
  gain) keeps a constant pressure's error inside the same bound.
- Arm encoders: 4096 counts per turn (a 1024-line incremental encoder, quadrature x4 decoded)
  on each joint: 1.53 mrad (0.088 deg) per count, 0.77 mm at the tip of the stretched 0.5 m arm.
  Counts are rounded to the nearest (a counter read with a half-count zero offset), so the
  error is at most half a count.
- Arm velocity noise: white, 0.03 rad/s rms.  The seed adds white noise to the velocity but
  gives no level; its velocity-error plots with noise stay within +-0.1 .. +-0.15 rad/s
  (Figs. 25, 33, 41), i.e. about +-3.5 sigma for sigma = 0.03 rad/s.
- Arm velocity signal through the ADC (when ``adc`` is on) as a tachometer-like voltage,
  0.5 V per rad/s (+-10 V = +-20 rad/s; the seed's excitation peaks near 5 rad/s): lsb
  2.4 mrad/s, well under the noise.
- Arm amplifier 2 N m per V: +-10 V = +-20 N m.  The identification trajectory (Costa (2016),
  eqs. (101), (102), Table 2) with theta_max = pi/2 needs up to 12.8 N m at joint 1 and 8.9 N m
  at joint 2 (inertia at 25 rad/s, 1 N m Coulomb, 1 N m s viscous, gravity); 0.5 N m/V
  (+-5 N m) would saturate.  DAC lsb: 0.61 mN m.
- Saturation stays on in the ``ideal`` preset: the valve (and amplifier) input range is
  physically +-10 V; it is a switch like every other element.
"""

from __future__ import annotations

import copy
import re
from typing import Any, Mapping

from controller_service.microlabbox.channels import ActuatorChannel, ChannelMap, SensorChannel
from controller_service.settings import Field, did_you_mean
from plant_fmu import plant

BAR = 1e5


class SettingsError(ValueError):
    """A bad I/O setting; ``key`` names it."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


_ANALOG = {
    "adc_bits": Field("int", "ADC resolution", unit="bit", ge=1, le=24),
    "adc_span": Field("pair", "ADC input range [lo, hi]", unit="V"),
    "dac_bits": Field("int", "DAC resolution", unit="bit", ge=1, le=24),
    "dac_span": Field("pair", "DAC output range [lo, hi]", unit="V"),
    "saturation": Field("bool", "clamp the command to +-saturation_limit before the DAC"),
    "saturation_limit": Field("float", "command saturation", unit="V", gt=0),
}

STEWART_SETTINGS: dict[str, Field] = {
    "adc": Field("bool", "quantize the 18 sensor voltages (6 positions, 12 pressures) with the ADC"),
    "dac": Field("bool", "quantize the 6 valve voltages with the DAC"),
    **_ANALOG,
    "noise": Field("bool", "white noise on the position and pressure signals"),
    "position_noise_std": Field("float", "rms noise of each position signal", unit="m", ge=0),
    "pressure_noise_std": Field("float", "rms white noise of each pressure signal", unit="Pa", ge=0),
    "noise_truncation": Field("float", "Gaussian noise is clipped at this many sigma", unit="sigma", gt=0),
    "sensor_errors": Field("bool", "static offset per pressure sensor, drawn once from the seed"),
    "pressure_offset_max": Field("float", "offsets uniform in +-this", unit="Pa", ge=0),
    "filter_position": Field("bool", "first-order Butterworth on the leg lengths"),
    "position_cutoff": Field("float", "position filter cutoff", unit="rad/s", gt=0),
    "filter_pressure": Field("bool", "first-order Butterworth on the 12 pressures"),
    "pressure_cutoff": Field("float", "pressure filter cutoff", unit="rad/s", gt=0),
    "velocity": Field("str", "leg velocity: 'estimator' (derivative of the filtered position, "
                             "Vargas (2021), Fig. 7.5) or 'plant' (the plant's true leg velocity)",
                      choices=("estimator", "plant")),
    "filter_velocity": Field("bool", "estimator stages after the backward difference "
                                     "(low-pass, dead band, low-pass); off: plain difference"),
    "velocity_cutoff_1": Field("float", "first velocity low-pass", unit="rad/s", gt=0),
    "velocity_deadband": Field("float", "velocity set to 0 where |v| < this (0: no dead band)", unit="m/s", ge=0),
    "velocity_cutoff_2": Field("float", "second velocity low-pass", unit="rad/s", gt=0),
    "filter_command": Field("bool", "first-order Butterworth on the valve command"),
    "command_cutoff": Field("float", "command filter cutoff", unit="rad/s", gt=0),
    "position_volts": Field("pair", "conditioning output at 4 mA (x = 0) and at 20 mA (x = stroke)", unit="V"),
    "pressure_full_scale": Field("float", "pressure sensor full scale", unit="Pa", gt=0),
    "pressure_volts": Field("pair", "pressure sensor output at 0 and at full scale", unit="V"),
}

ARM_SETTINGS: dict[str, Field] = {
    "encoder": Field("bool", "quantize the joint angles to encoder counts"),
    "encoder_counts": Field("int", "encoder counts per joint turn (after quadrature decoding)", unit="1/rev", ge=1),
    "noise": Field("bool", "additive white noise on the joint velocities"),
    "velocity_noise_std": Field("float", "rms velocity noise", unit="rad/s", ge=0),
    "adc": Field("bool", "the velocity signals pass through the ADC"),
    "tacho_gain": Field("float", "velocity signal scale at the ADC", unit="V/(rad/s)", gt=0),
    "dac": Field("bool", "quantize the 2 torque commands with the DAC"),
    **_ANALOG,
    "amplifier_gain": Field("float", "motor amplifier: joint torque per DAC volt", unit="N m/V", gt=0),
}

SETTINGS: dict[str, dict[str, Field]] = {"stewart": STEWART_SETTINGS, "arm": ARM_SETTINGS}

_ANALOG_DEFAULTS = {
    "adc_bits": 14,
    "adc_span": [-10.0, 10.0],
    "dac_bits": 16,
    "dac_span": [-10.0, 10.0],
    "saturation": True,
    "saturation_limit": 10.0,
}

_STEWART_MLB = {
    "adc": True,
    "dac": True,
    **_ANALOG_DEFAULTS,
    "noise": True,
    "position_noise_std": 30e-6,
    "pressure_noise_std": 0.1 * BAR,
    "noise_truncation": 4.0,
    "sensor_errors": True,
    "pressure_offset_max": 0.5 * BAR,
    "filter_position": True,
    "position_cutoff": 100.0,
    "filter_pressure": True,
    "pressure_cutoff": 100.0,
    "velocity": "estimator",
    "filter_velocity": True,
    "velocity_cutoff_1": 10.0,
    "velocity_deadband": 0.005,
    "velocity_cutoff_2": 100.0,
    "filter_command": True,
    "command_cutoff": 100.0,
    "position_volts": [0.0, 10.0],
    "pressure_full_scale": 100 * BAR,
    "pressure_volts": [0.0, 10.0],
}

STEWART_PRESETS: dict[str, dict[str, Any]] = {
    "microlabbox": _STEWART_MLB,
    "ideal": {
        **_STEWART_MLB,
        "adc": False,
        "dac": False,
        "noise": False,
        "sensor_errors": False,
        "filter_position": False,
        "filter_pressure": False,
        "filter_velocity": False,
        "filter_command": False,
        "velocity": "plant",
    },
}

_ARM_MLB = {
    "encoder": True,
    "encoder_counts": 4096,
    "noise": True,
    "velocity_noise_std": 0.03,
    "adc": True,
    "tacho_gain": 0.5,
    "dac": True,
    **_ANALOG_DEFAULTS,
    "amplifier_gain": 2.0,
}

ARM_PRESETS: dict[str, dict[str, Any]] = {
    "microlabbox": _ARM_MLB,
    "ideal": {**_ARM_MLB, "encoder": False, "noise": False, "adc": False, "dac": False},
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {"stewart": STEWART_PRESETS, "arm": ARM_PRESETS}

def setting_errors(name: str, settings: Mapping[str, Any] | None) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """Resolve ``settings`` (optional ``"preset"`` key, default ``"microlabbox"``, plus
    overrides) against the schema of plant ``name`` (a model name or kind): (full settings,
    [(key, message), ...])."""
    kind = plant(name).kind
    schema = SETTINGS[kind]
    settings = dict(settings or {})
    errors: list[tuple[str, str]] = []
    preset = settings.pop("preset", "microlabbox")
    if preset not in PRESETS[kind]:
        errors.append(("preset", f"must be one of {sorted(PRESETS[kind])}, got {preset!r}"))
        preset = "microlabbox"
    out = dict(PRESETS[kind][preset])
    for key, value in settings.items():
        st = schema.get(key)
        if st is None:
            errors.append((key, f"unknown {kind} I/O setting; known: {', '.join(schema)}"))
            continue
        v, problems = st.check(value, key)
        errors.extend(problems)
        if not problems:
            out[key] = v
    return out, errors


def resolve_settings(name: str, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Full, validated settings dict of plant ``name``; raises :class:`SettingsError` on the
    first bad key."""
    out, errors = setting_errors(name, settings)
    if errors:
        raise SettingsError(*errors[0])
    return out


def active_cutoffs(name: str, settings: Mapping[str, Any]) -> dict[str, float]:
    """The filter cutoffs [rad/s] that a chain built from full ``settings`` would use
    (each must be below pi / period)."""
    if plant(name).kind != "stewart":
        return {}
    s = settings
    keys = []
    if s["filter_position"]:
        keys.append("position_cutoff")
    if s["filter_pressure"]:
        keys.append("pressure_cutoff")
    if s["velocity"] == "estimator" and s["filter_velocity"]:
        keys += ["velocity_cutoff_1", "velocity_cutoff_2"]
    if s["filter_command"]:
        keys.append("command_cutoff")
    return {k: float(s[k]) for k in keys}


# ---------------------------------------------------------------- the channels of a user's FMU

CHANNEL_NAME = r"^[A-Za-z_][A-Za-z0-9_]*$"
_CHANNEL_NAME_DOC = "a letter or '_', then letters, digits and '_'"

SENSOR_CHANNEL: dict[str, Field] = {
    "name": Field("str", "the channel's name on the wire and in the log", pattern=CHANNEL_NAME,
                  pattern_doc=_CHANNEL_NAME_DOC),
    "variable": Field("str", "the FMU output it reads: a scalar, or an element of an FMI 3.0 array written "
                             "y[2] (1-based)"),
    "unit": Field("str", "the value's unit (default: the FMU variable's declared unit)", ""),
    "scale": Field("float", "conditioning: volts per unit at the converter (encoder: counts per unit)", 1.0,
                   unit="V/unit"),
    "offset": Field("float", "conditioning: volts at a value of 0", 0.0, unit="V"),
    "errors": Field("bool", "apply the sensor's errors (gain_error, offset_error, the drawn offset)", True),
    "gain_error": Field("float", "relative error of the sensor's scale", 0.0, gt=-1.0),
    "offset_error": Field("float", "a fixed offset of the sensor", 0.0, unit="unit"),
    "offset_max": Field("float", "an offset drawn once from io.seed, uniform in +-this", 0.0, ge=0, unit="unit"),
    "noise_std": Field("float", "rms white noise, drawn from io.seed", 0.0, ge=0, unit="unit"),
    "noise_truncation": Field("float", "the noise is clipped at this many sigma", 4.0, gt=0, unit="sigma"),
    "adc": Field("bool", "quantize the volts with the ADC (ideal: false, microlabbox: true)", False),
    "adc_bits": Field("int", "ADC resolution", 14, ge=1, le=24, unit="bit"),
    "adc_span": Field("pair", "ADC input range [lo, hi]", [-10.0, 10.0], unit="V"),
    "encoder": Field("bool", "the reading is a count: whole counts of `scale` per unit, no span (replaces the ADC)",
                     False),
    "cutoff": Field("float", "first-order Butterworth low-pass on the value (none: no filter)", None, gt=0,
                    unit="rad/s"),
    "derivative": Field("str", "the name of a derived channel: the backward difference of this channel's "
                               "filtered value, then derivative_cutoff, derivative_deadband, derivative_cutoff_2",
                        None, pattern=CHANNEL_NAME, pattern_doc=_CHANNEL_NAME_DOC),
    "derivative_cutoff": Field("float", "low-pass after the difference (none: no filter)", None, gt=0,
                               unit="rad/s"),
    "derivative_deadband": Field("float", "the derivative is set to 0 where smaller than this", 0.0, ge=0,
                                 unit="unit/s"),
    "derivative_cutoff_2": Field("float", "low-pass after the dead band (none: no filter)", None, gt=0,
                                 unit="rad/s"),
}

ACTUATOR_CHANNEL: dict[str, Field] = {
    "name": Field("str", "the channel's name on the wire and in the log", pattern=CHANNEL_NAME,
                  pattern_doc=_CHANNEL_NAME_DOC),
    "variable": Field("str", "the FMU input it drives: a scalar, or an element of an FMI 3.0 array written "
                             "u[2] (1-based)"),
    "unit": Field("str", "the input's unit (default: the FMU variable's declared unit)", ""),
    "cutoff": Field("float", "first-order Butterworth low-pass on the command (none: no filter)", None, gt=0,
                    unit="rad/s"),
    "saturation": Field("bool", "clamp the command to +-limit before the DAC", True),
    "limit": Field("float", "command saturation", 10.0, gt=0, unit="V"),
    "dac": Field("bool", "quantize the command with the DAC (ideal: false, microlabbox: true)", False),
    "dac_bits": Field("int", "DAC resolution", 16, ge=1, le=24, unit="bit"),
    "dac_span": Field("pair", "DAC output range [lo, hi]", [-10.0, 10.0], unit="V"),
    "scale": Field("float", "the FMU input per DAC volt (an amplifier's gain)", 1.0, unit="unit/V"),
    "offset": Field("float", "the FMU input at 0 V", 0.0, unit="unit"),
    "safe": Field("float", "the command the watchdog applies", 0.0, unit="V"),
}

CHANNEL_FIELDS = {"sensor": SENSOR_CHANNEL, "actuator": ACTUATOR_CHANNEL}

#: what each preset sets of a channel's keys; every other key has its field's default
CHANNEL_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "ideal": {"sensor": {}, "actuator": {}},
    "microlabbox": {"sensor": {"adc": True}, "actuator": {"dac": True}},
}


def channel_errors(role: str, tables: Any, preset: str) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Resolve the ``[[io.sensor]]`` or ``[[io.actuator]]`` tables (``role``) of a user's FMU
    with the defaults of ``preset``: (tables with every key, [(key, message), ...]), keys
    relative to ``io`` and named ``sensor.NAME.key`` (``sensor[N]``, 1-based, before a valid
    name)."""
    fields, defaults = CHANNEL_FIELDS[role], CHANNEL_PRESETS.get(preset, CHANNEL_PRESETS["microlabbox"])[role]
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        return [], [(role, f"must be an array of tables ([[io.{role}]]), got {tables!r}")]
    out, errors, seen = [], [], set()
    for n, table in enumerate(tables, start=1):
        name = table.get("name")
        where = f"{role}.{name}" if isinstance(name, str) and re.match(CHANNEL_NAME, name) else f"{role}[{n}]"
        resolved = {}
        for key, f in fields.items():
            if key in table:
                v, problems = f.check(table[key], f"{where}.{key}")
                errors.extend(problems)
                if v is not None:
                    resolved[key] = v
            elif f.required:
                errors.append((f"{where}.{key}", "required"))
            elif key in defaults:
                resolved[key] = copy.deepcopy(defaults[key])
            elif f.default is not None:
                resolved[key] = copy.deepcopy(f.default)
        for key in table:
            if key not in fields:
                hint = did_you_mean(key, fields) or f"known: {', '.join(fields)}"
                errors.append((f"{where}.{key}", f"unknown key of a {role} channel; {hint}"))
        if isinstance(name, str) and name in seen:
            errors.append((f"{where}.name", f"a second {role} channel named {name!r}"))
        seen.add(name)
        out.append(resolved)
    return out, errors


def channel_map_of(sensors: list[dict[str, Any]], actuators: list[dict[str, Any]]) -> ChannelMap:
    """The channel map of a user's FMU from its resolved channel tables (:func:`channel_errors`):
    each sensor channel, and right after it the channel derived from it, if any."""
    channels = []
    for s in sensors:
        channels.append(SensorChannel(
            s["name"], s["variable"], s["unit"], scale=s["scale"], offset=s["offset"], errors=s["errors"],
            gain_error=s["gain_error"], offset_error=s["offset_error"], offset_max=s["offset_max"],
            noise_std=s["noise_std"], noise_truncation=s["noise_truncation"],
            converter="encoder" if s["encoder"] else "adc" if s["adc"] else "none", adc_bits=s["adc_bits"],
            adc_span=tuple(s["adc_span"]), cutoff=s.get("cutoff")))
        if s.get("derivative"):
            channels.append(SensorChannel(
                s["derivative"], None, f"{s['unit']}/s" if s["unit"] else "", derivative_of=s["name"],
                derivative_cutoff=s.get("derivative_cutoff"), derivative_deadband=s["derivative_deadband"],
                derivative_cutoff_2=s.get("derivative_cutoff_2")))
    motors = [ActuatorChannel(a["name"], a["variable"], a["unit"], cutoff=a.get("cutoff"), saturation=a["saturation"],
                              limit=a["limit"], dac=a["dac"], dac_bits=a["dac_bits"], dac_span=tuple(a["dac_span"]),
                              scale=a["scale"], offset=a["offset"], safe=a["safe"]) for a in actuators]
    return ChannelMap(tuple(channels), tuple(motors))
