"""The I/O chains of the two plants: sensor models, conditioning, ADC, filters, DAC.

:class:`StewartIO` mimics the dSPACE MicroLabBox of the Stewart seed (S-6.1.3, S-7.2,
SPEC 2.6); :class:`ArmIO` the arm's encoders, noisy velocity and torque amplifier (SPEC 3).
Both are built from a plain dict of settings: a preset (``"ideal"`` or ``"microlabbox"``)
plus per-element overrides, validated against :data:`SETTINGS`.  All randomness comes from
one integer seed (numpy ``SeedSequence``), so a run is reproducible.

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
- Arm amplifier 2 N m per V: +-10 V = +-20 N m.  The identification trajectory (A-101,
  A-102, Table A-2) with theta_max = pi/2 needs up to 12.8 N m at joint 1 and 8.9 N m at
  joint 2 (inertia at 25 rad/s, 1 N m Coulomb, 1 N m s viscous, gravity); 0.5 N m/V
  (+-5 N m) would saturate.  DAC lsb: 0.61 mN m.
- Saturation stays on in the ``ideal`` preset: the valve (and amplifier) input range is
  physically +-10 V; it is a switch like every other element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .checks import check_value, is_number
from .signals import Adc, Dac, LowPass, Saturation, VelocityEstimator

__all__ = [
    "Setting",
    "SettingsError",
    "SETTINGS",
    "PRESETS",
    "STEWART_PRESETS",
    "ARM_PRESETS",
    "plant_kind",
    "resolve_settings",
    "setting_errors",
    "active_cutoffs",
    "StewartIO",
    "ArmIO",
    "make_io",
]

N_LEGS = 6
N_JOINTS = 2
BAR = 1e5


class SettingsError(ValueError):
    """A bad I/O setting; ``key`` names it."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class Setting:
    """Declarative description of one I/O setting.

    kind: ``bool``, ``int``, ``float``, ``cutoff`` (a float in rad/s, must also be below
    pi / period), ``str`` (one of ``choices``) or ``pair`` ([lo, hi] numbers, hi > lo).
    """

    kind: str
    doc: str
    unit: str = ""
    choices: tuple = ()
    gt: float | None = None
    ge: float | None = None
    le: float | None = None

    def check(self, value: Any) -> tuple[Any, str | None]:
        """(normalised value, None) or (None, error message)."""
        if self.kind == "pair":
            if (not isinstance(value, (list, tuple)) or len(value) != 2
                    or not all(is_number(v) for v in value)):
                return None, f"must be a list of two numbers [lo, hi], got {value!r}"
            lo, hi = float(value[0]), float(value[1])
            if not (math.isfinite(lo) and math.isfinite(hi)):
                return None, f"must be finite, got {value!r}"
            if not hi > lo:
                return None, f"needs hi > lo, got {value!r}"
            return [lo, hi], None
        kind = "float" if self.kind == "cutoff" else self.kind
        return check_value(kind, value, choices=self.choices, gt=self.gt, ge=self.ge, le=self.le)


_ANALOG = {
    "adc_bits": Setting("int", "ADC resolution", "bit", ge=1, le=24),
    "adc_span": Setting("pair", "ADC input range [lo, hi]", "V"),
    "dac_bits": Setting("int", "DAC resolution", "bit", ge=1, le=24),
    "dac_span": Setting("pair", "DAC output range [lo, hi]", "V"),
    "saturation": Setting("bool", "clamp the command to +-saturation_limit before the DAC"),
    "saturation_limit": Setting("float", "command saturation", "V", gt=0),
}

STEWART_SETTINGS: dict[str, Setting] = {
    "adc": Setting("bool", "quantize the 18 sensor voltages (6 positions, 12 pressures) with the ADC"),
    "dac": Setting("bool", "quantize the 6 valve voltages with the DAC"),
    **_ANALOG,
    "noise": Setting("bool", "white noise on the position and pressure signals"),
    "position_noise_std": Setting("float", "rms noise of each position signal", "m", ge=0),
    "pressure_noise_std": Setting("float", "rms white noise of each pressure signal", "Pa", ge=0),
    "noise_truncation": Setting("float", "Gaussian noise is clipped at this many sigma", "sigma", gt=0),
    "sensor_errors": Setting("bool", "static offset per pressure sensor, drawn once from the seed"),
    "pressure_offset_max": Setting("float", "offsets uniform in +-this", "Pa", ge=0),
    "filter_position": Setting("bool", "first-order Butterworth on the leg lengths"),
    "position_cutoff": Setting("cutoff", "position filter cutoff", "rad/s", gt=0),
    "filter_pressure": Setting("bool", "first-order Butterworth on the 12 pressures"),
    "pressure_cutoff": Setting("cutoff", "pressure filter cutoff", "rad/s", gt=0),
    "velocity": Setting("str", "leg velocity: 'estimator' (derivative of the filtered position, "
                               "Fig. S-7.5) or 'plant' (the plant's true leg velocity)",
                        choices=("estimator", "plant")),
    "filter_velocity": Setting("bool", "estimator stages after the backward difference "
                                       "(low-pass, dead band, low-pass); off: plain difference"),
    "velocity_cutoff_1": Setting("cutoff", "first velocity low-pass", "rad/s", gt=0),
    "velocity_deadband": Setting("float", "velocity set to 0 where |v| < this (0: no dead band)", "m/s", ge=0),
    "velocity_cutoff_2": Setting("cutoff", "second velocity low-pass", "rad/s", gt=0),
    "filter_command": Setting("bool", "first-order Butterworth on the valve command"),
    "command_cutoff": Setting("cutoff", "command filter cutoff", "rad/s", gt=0),
    "position_volts": Setting("pair", "conditioning output at 4 mA (x = 0) and at 20 mA (x = stroke)", "V"),
    "pressure_full_scale": Setting("float", "pressure sensor full scale", "Pa", gt=0),
    "pressure_volts": Setting("pair", "pressure sensor output at 0 and at full scale", "V"),
}

ARM_SETTINGS: dict[str, Setting] = {
    "encoder": Setting("bool", "quantize the joint angles to encoder counts"),
    "encoder_counts": Setting("int", "encoder counts per joint turn (after quadrature decoding)", "1/rev", ge=1),
    "noise": Setting("bool", "additive white noise on the joint velocities"),
    "velocity_noise_std": Setting("float", "rms velocity noise", "rad/s", ge=0),
    "adc": Setting("bool", "the velocity signals pass through the ADC"),
    "tacho_gain": Setting("float", "velocity signal scale at the ADC", "V/(rad/s)", gt=0),
    "dac": Setting("bool", "quantize the 2 torque commands with the DAC"),
    **_ANALOG,
    "amplifier_gain": Setting("float", "motor amplifier: joint torque per DAC volt", "N m/V", gt=0),
}

SETTINGS: dict[str, dict[str, Setting]] = {"stewart": STEWART_SETTINGS, "arm": ARM_SETTINGS}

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

_PLANT_ALIASES = {
    "stewart": "stewart",
    "StewartHydraulic": "stewart",
    "arm": "arm",
    "PlanarArm2DOF": "arm",
}


def plant_kind(plant: str) -> str:
    """``"stewart"`` or ``"arm"`` from a plant kind or FMU model name."""
    try:
        return _PLANT_ALIASES[plant]
    except (KeyError, TypeError):
        raise ValueError(f"unknown plant {plant!r}; expected one of {sorted(_PLANT_ALIASES)}") from None


def setting_errors(plant: str, settings: Mapping[str, Any] | None) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """Resolve ``settings`` (optional ``"preset"`` key, default ``"microlabbox"``, plus
    overrides) against the plant's schema: (full settings, [(key, message), ...])."""
    kind = plant_kind(plant)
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
        v, err = st.check(value)
        if err:
            errors.append((key, err))
        else:
            out[key] = v
    return out, errors


def resolve_settings(plant: str, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Full, validated settings dict; raises :class:`SettingsError` on the first bad key."""
    out, errors = setting_errors(plant, settings)
    if errors:
        raise SettingsError(*errors[0])
    return out


def active_cutoffs(plant: str, settings: Mapping[str, Any]) -> dict[str, float]:
    """The filter cutoffs [rad/s] that a chain built from full ``settings`` would use
    (each must be below pi / period)."""
    if plant_kind(plant) != "stewart":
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


class _Noise:
    """Gaussian white noise for ``n`` channels with per-channel ``std``, drawn in blocks
    (one numpy call per ``block`` ticks) from its own generator; optionally clipped at
    +-``truncation`` sigma."""

    def __init__(self, seed: np.random.SeedSequence, std, truncation: float | None = None, block: int = 256):
        self._rng = np.random.default_rng(seed)
        self._std = np.asarray(std, dtype=float)
        self._trunc = truncation
        self._block = int(block)
        self._buf = np.empty((0, self._std.size))
        self._i = 0

    def next(self) -> np.ndarray:
        if self._i >= self._buf.shape[0]:
            z = self._rng.standard_normal((self._block, self._std.size))
            if self._trunc is not None:
                np.clip(z, -self._trunc, self._trunc, out=z)
            z *= self._std
            self._buf = z
            self._i = 0
        r = self._buf[self._i]
        self._i += 1
        return r


class StewartIO:
    """MicroLabBox I/O of the hydraulic Stewart platform.

    Sensing chain per tick (each element switchable, see :data:`STEWART_SETTINGS`):
    leg length L -> piston position x = L - l_min -> 4-20 mA -> conditioning to volts;
    pressures 0..full scale -> 0..10 V; + white noise, + static pressure offsets; 14-bit ADC
    (``raw_volts``); back to SI (m, Pa); 100 rad/s low-pass on positions and pressures;
    leg velocity from :class:`~io_bridge.signals.VelocityEstimator` on the filtered
    positions, or the plant's true velocity.

    Command chain: 100 rad/s low-pass, saturation +-10 V, 16-bit DAC.

    With every element off (``ideal`` preset) :meth:`sense` returns its inputs bit for bit.
    Filters start in steady state at the first measurement (or at :meth:`reset`'s values),
    so a plant at rest gives no start-up transient.  Inputs must be finite.
    """

    RAW_NAMES = (
        [f"position_{i + 1}" for i in range(N_LEGS)]
        + [f"p1_{i + 1}" for i in range(N_LEGS)]
        + [f"p2_{i + 1}" for i in range(N_LEGS)]
    )

    def __init__(self, settings: Mapping[str, Any] | None = None, l_min: float = 0.534,
                 l_max: float = 0.834, dt: float = 0.001, seed: int = 0):
        s = resolve_settings("stewart", settings)
        self.settings = s
        self.l_min = float(l_min)
        self.l_max = float(l_max)
        self.stroke = self.l_max - self.l_min
        if not self.stroke > 0:
            raise ValueError(f"need l_max > l_min, got l_min={l_min}, l_max={l_max}")
        self.dt = float(dt)
        self.seed = int(seed)
        n = 3 * N_LEGS

        # engineering units -> volts: volts = gain * value + bias
        v4, v20 = s["position_volts"]
        g_pos = (v20 - v4) / self.stroke  # V per m of leg length
        pv0, pvfs = s["pressure_volts"]
        g_p = (pvfs - pv0) / s["pressure_full_scale"]  # V per Pa
        self.position_gain, self.pressure_gain = g_pos, g_p
        self._gain = np.r_[np.full(N_LEGS, g_pos), np.full(2 * N_LEGS, g_p)]
        self._bias = np.r_[np.full(N_LEGS, v4 - g_pos * self.l_min), np.full(2 * N_LEGS, pv0)]
        self._inv_gain = 1.0 / self._gain

        # randomness: offsets and noise from independent child streams of one seed
        ss_offset, ss_noise = np.random.SeedSequence(self.seed).spawn(2)
        offsets = np.random.default_rng(ss_offset).uniform(
            -s["pressure_offset_max"], s["pressure_offset_max"], 2 * N_LEGS)
        self._offsets_on = bool(s["sensor_errors"] and s["pressure_offset_max"] > 0)
        self.pressure_offsets = offsets if self._offsets_on else np.zeros(2 * N_LEGS)  # Pa, p1 then p2
        self._offset_v = np.r_[np.zeros(N_LEGS), self.pressure_offsets * g_p]
        self._bias_sensor = self._bias + self._offset_v  # what the sensors output; _bias is the nominal calibration
        pos_noise = bool(s["noise"] and s["position_noise_std"] > 0)
        pres_noise = bool(s["noise"] and s["pressure_noise_std"] > 0)
        std_v = np.r_[np.full(N_LEGS, s["position_noise_std"] * g_pos * pos_noise),
                      np.full(2 * N_LEGS, s["pressure_noise_std"] * g_p * pres_noise)]
        self._noise = _Noise(ss_noise, std_v, s["noise_truncation"]) if (pos_noise or pres_noise) else None

        self.adc = Adc(s["adc_bits"], s["adc_span"]) if s["adc"] else None
        # which signals must be recovered from volts (else passed through exactly)
        pos_mod = bool(s["adc"] or pos_noise)
        pres_mod = bool(s["adc"] or pres_noise or self._offsets_on)
        self._conv = slice(0, n) if (pos_mod and pres_mod) else (
            slice(0, N_LEGS) if pos_mod else (slice(N_LEGS, n) if pres_mod else None))

        # position + pressure filters on one contiguous channel range
        fp, fq = s["filter_position"], s["filter_pressure"]
        if fp or fq:
            lo = 0 if fp else N_LEGS
            hi = n if fq else N_LEGS
            cut = np.r_[np.full(N_LEGS, s["position_cutoff"]), np.full(2 * N_LEGS, s["pressure_cutoff"])]
            self._filt = slice(lo, hi)
            self._lp = LowPass(cut[lo:hi], self.dt, hi - lo)
        else:
            self._filt, self._lp = None, None

        if s["velocity"] == "estimator":
            fv = s["filter_velocity"]
            self._vel = VelocityEstimator(
                self.dt, N_LEGS,
                omega1=s["velocity_cutoff_1"] if fv else None,
                deadband=s["velocity_deadband"] if fv else 0.0,
                omega2=s["velocity_cutoff_2"] if fv else None,
            )
        else:
            self._vel = None

        self._cmd_lp = LowPass(s["command_cutoff"], self.dt, N_LEGS) if s["filter_command"] else None
        self._sat = Saturation(s["saturation_limit"]) if s["saturation"] else None
        self.dac = Dac(s["dac_bits"], s["dac_span"]) if s["dac"] else None
        self._started = False

    # ---- derived figures (for docs, logs and tests) ----
    @property
    def position_lsb(self) -> float:
        """ADC resolution of a leg length [m] (0 without ADC)."""
        return self.adc.lsb / abs(self.position_gain) if self.adc else 0.0

    @property
    def pressure_lsb(self) -> float:
        """ADC resolution of a pressure [Pa] (0 without ADC)."""
        return self.adc.lsb / abs(self.pressure_gain) if self.adc else 0.0

    @property
    def position_error_bound(self) -> float:
        """Worst-case error of a constant leg length once the filter has settled [m]."""
        s = self.settings
        noise = s["position_noise_std"] * s["noise_truncation"] if s["noise"] else 0.0
        return noise + 0.5 * self.position_lsb

    @property
    def pressure_error_bound(self) -> float:
        """Worst-case error of a constant pressure once the filter has settled [Pa]."""
        s = self.settings
        noise = s["pressure_noise_std"] * s["noise_truncation"] if s["noise"] else 0.0
        off = s["pressure_offset_max"] if s["sensor_errors"] else 0.0
        return off + noise + 0.5 * self.pressure_lsb

    def describe(self) -> dict[str, Any]:
        """Settings and derived figures, for the run log."""
        return {
            "plant": "stewart",
            "seed": self.seed,
            "dt": self.dt,
            "l_min": self.l_min,
            "l_max": self.l_max,
            "settings": dict(self.settings),
            "position_lsb_m": self.position_lsb,
            "pressure_lsb_Pa": self.pressure_lsb,
            "position_error_bound_m": self.position_error_bound,
            "pressure_error_bound_Pa": self.pressure_error_bound,
            "pressure_offsets_Pa": self.pressure_offsets.tolist(),
            "raw_names": list(self.RAW_NAMES),
        }

    def engineering_units(self, raw) -> np.ndarray:
        """Raw ADC volts (18,) -> leg lengths [m], p1, p2 [Pa] (18,) by the nominal calibration
        (the conversion the chain applies before its filters; sensor offsets stay in)."""
        return (np.asarray(raw, dtype=float) - self._bias) * self._inv_gain

    # ---- the chain ----
    def _volts(self, eng: np.ndarray, noise: bool) -> np.ndarray:
        volts = eng * self._gain
        volts += self._bias_sensor
        if noise and self._noise is not None:
            volts += self._noise.next()
        return volts

    def _measure(self, eng: np.ndarray, raw: np.ndarray) -> np.ndarray:
        c = self._conv
        if c is None:
            return eng
        if c.start == 0 and c.stop == 3 * N_LEGS:
            meas = raw - self._bias
            meas *= self._inv_gain
            return meas
        meas = eng.copy()
        meas[c] = (raw[c] - self._bias[c]) * self._inv_gain[c]
        return meas

    def _start(self, meas: np.ndarray, leg_velocity, command=0.0) -> None:
        if self._lp is not None:
            self._lp.reset(meas[self._filt])
        if self._vel is not None:
            self._vel.reset(meas[:N_LEGS], leg_velocity if leg_velocity is not None else 0.0)
        if self._cmd_lp is not None:
            self._cmd_lp.reset(command)
        self._started = True

    def reset(self, leg_length, leg_velocity=None, p1=None, p2=None, command=0.0) -> None:
        """Put every filter in steady state at the noiseless measurement of these plant
        outputs (pressures default to 0 if omitted), the velocity estimator at
        ``leg_velocity`` (default rest), the command filter at ``command`` volts."""
        p1 = np.zeros(N_LEGS) if p1 is None else p1
        p2 = np.zeros(N_LEGS) if p2 is None else p2
        eng = np.concatenate((leg_length, p1, p2)).astype(float, copy=False)
        volts = self._volts(eng, noise=False)
        raw = self.adc(volts) if self.adc is not None else volts
        self._start(self._measure(eng, raw), leg_velocity, command)

    def sense(self, leg_length, leg_velocity, p1, p2) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Plant outputs (m, m/s, Pa, Pa; 6 each) -> (measured values in SI, raw ADC volts (18,):
        6 positions, 6 p1, 6 p2; see :attr:`RAW_NAMES`)."""
        eng = np.concatenate((leg_length, p1, p2)).astype(float, copy=False)
        raw = self._volts(eng, noise=True)
        if self.adc is not None:
            raw = self.adc(raw)
        meas = self._measure(eng, raw)
        if not self._started:
            self._start(meas, leg_velocity)
        if self._lp is not None:
            f = self._filt
            meas[f] = self._lp(meas[f])
        if self._vel is not None:
            vel = self._vel(meas[:N_LEGS])
        else:
            vel = np.array(leg_velocity, dtype=float)
        values = {
            "leg_length": meas[:N_LEGS],
            "leg_velocity": vel,
            "p1": meas[N_LEGS:2 * N_LEGS],
            "p2": meas[2 * N_LEGS:],
        }
        return values, raw

    def actuate(self, volts) -> np.ndarray:
        """Controller valve voltages (6,) -> voltages applied to the valves: command filter,
        saturation, DAC (each if on).  Input must be finite."""
        u = np.asarray(volts, dtype=float)
        x = u
        if self._cmd_lp is not None:
            u = self._cmd_lp(u)
        if self._sat is not None:
            u = self._sat(u)
        if self.dac is not None:
            u = self.dac(u)
        return u.copy() if u is x else u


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
        self._noise = _Noise(ss_noise, np.full(N_JOINTS, s["velocity_noise_std"])) if on else None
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


def _param(params, name: str, default: float) -> float:
    if params is None:
        return default
    if isinstance(params, Mapping):
        return float(params.get(name, default))
    return float(getattr(params, name, default))


def make_io(plant: str, settings: Mapping[str, Any] | None = None, params=None, seed: int = 0,
            dt: float = 0.001) -> StewartIO | ArmIO:
    """Build the I/O chain of ``plant`` (``"stewart"``/``"arm"`` or the FMU model name).

    ``settings``: optional ``"preset"`` (default ``"microlabbox"``) plus overrides of
    :data:`SETTINGS`; ``params``: mapping or object with ``l_min``, ``l_max`` (Stewart;
    defaults 0.534, 0.834 m); ``seed``: integer seed of all noise and offsets; ``dt``: loop
    period of the filters [s].
    """
    kind = plant_kind(plant)
    if kind == "stewart":
        return StewartIO(settings, l_min=_param(params, "l_min", 0.534),
                         l_max=_param(params, "l_max", 0.834), dt=dt, seed=seed)
    return ArmIO(settings, dt=dt, seed=seed)
