"""The MicroLabBox I/O chain of the hydraulic Stewart platform (S-6.1.3, S-7.2, SPEC 2.6):
six position sensors and twelve pressure sensors through conditioning, noise, offsets,
the 14-bit ADC and the filters, and the velocity estimator; six valve commands through
the command filter, saturation and the 16-bit DAC.  In numpy, the reference: runs use its
compiled twin, :class:`~controller_service.microlabbox.compiled.CompiledStewartIO`."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from controller_service.microlabbox.settings import resolve_settings
from controller_service.microlabbox.signals import Adc, Dac, LowPass, Noise, Saturation, VelocityEstimator

N_LEGS = 6


class StewartIO:
    """MicroLabBox I/O of the hydraulic Stewart platform.

    Sensing chain per tick (each element switchable, see :data:`STEWART_SETTINGS`):
    leg length L -> piston position x = L - l_min -> 4-20 mA -> conditioning to volts;
    pressures 0..full scale -> 0..10 V; + white noise, + static pressure offsets; 14-bit ADC
    (``raw_volts``); back to SI (m, Pa); 100 rad/s low-pass on positions and pressures;
    leg velocity from :class:`~controller_service.microlabbox.signals.VelocityEstimator` on the filtered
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
        self._noise = Noise(ss_noise, std_v, s["noise_truncation"]) if (pos_noise or pres_noise) else None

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

    # ---- the chain ----
    def _volts(self, eng: np.ndarray, noise: bool) -> np.ndarray:
        volts = eng * self._gain
        volts += self._bias_sensor
        if noise and self._noise is not None:
            volts += self._noise.next()
        return volts

    def engineering_units(self, raw) -> np.ndarray:
        """Raw ADC volts (18,) -> leg lengths [m], p1, p2 [Pa] (18,) by the nominal calibration
        (the conversion the chain applies before its filters; sensor offsets stay in)."""
        return (np.asarray(raw, dtype=float) - self._bias) * self._inv_gain

    def _measure(self, eng: np.ndarray, raw: np.ndarray) -> np.ndarray:
        c = self._conv
        if c is None:
            return eng
        if c.start == 0 and c.stop == 3 * N_LEGS:
            return self.engineering_units(raw)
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
