"""The built-in plants' I/O chains (their channel maps on the one chain) against the sensor
specs (the model page docs/models/microlabbox.md) and independent mappings."""

import math

import numpy as np
import pytest
from scipy import signal

from chains import arm_chain, arm_sense, stewart_chain, stewart_reset, stewart_sense

from controller_service.microlabbox.rigs import make_io
from controller_service.microlabbox.settings import (ARM_PRESETS, PRESETS, SETTINGS, STEWART_PRESETS, SettingsError,
                                                     resolve_settings)

L_MIN, L_MAX = 0.534, 0.834
STROKE = 0.300
BAR = 1e5
ADC_LSB_V = 20.0 / 2**14
DAC_LSB_V = 20.0 / 2**16
POS_LSB = ADC_LSB_V * STROKE / 10.0  # 4-20 mA -> 0-10 V over the 300 mm stroke
P_LSB = ADC_LSB_V * 100 * BAR / 10.0  # 0-100 bar -> 0-10 V


def rest_outputs(rng=None):
    rng = rng or np.random.default_rng(42)
    L = rng.uniform(L_MIN + 0.01, L_MAX - 0.01, 6)
    p1 = rng.uniform(2 * BAR, 48 * BAR, 6)
    p2 = rng.uniform(2 * BAR, 48 * BAR, 6)
    return L, np.zeros(6), p1, p2


def volts_expected(L, p1, p2):
    """Independent sensor mapping: x = L - l_min over 300 mm -> 4..20 mA -> 0..10 V;
    0..100 bar -> 0..10 V."""
    i_ma = 4.0 + 16.0 * (L - L_MIN) / STROKE
    v_pos = (i_ma - 4.0) / 16.0 * 10.0
    return np.r_[v_pos, p1 / (100 * BAR) * 10.0, p2 / (100 * BAR) * 10.0]


def run_rest(io, n, outs):
    return [stewart_sense(io, *outs) for _ in range(n)]


def StewartIO(settings=None, seed=0):
    return stewart_chain(settings, seed)


def ArmIO(settings=None, seed=0):
    return arm_chain(settings, seed)


# ---------------------------------------------------------------- presets / settings
def test_presets_cover_every_setting():
    for kind, presets in PRESETS.items():
        assert set(presets) == {"ideal", "microlabbox"}
        for name, p in presets.items():
            assert set(p) == set(SETTINGS[kind]), (kind, name)
            for key, value in p.items():
                assert SETTINGS[kind][key].check(value, key)[1] == [], (kind, name, key)


def test_unknown_or_bad_setting_names_the_key():
    with pytest.raises(SettingsError, match="adcc"):
        resolve_settings("stewart", {"adcc": True})
    with pytest.raises(SettingsError, match="position_noise_std"):
        resolve_settings("stewart", {"position_noise_std": -1.0})
    with pytest.raises(SettingsError, match="preset"):
        resolve_settings("arm", {"preset": "dspace"})
    with pytest.raises(ValueError):
        make_io("hexapod")


def test_microlabbox_preset_is_the_seed_table():
    p = STEWART_PRESETS["microlabbox"]
    assert (p["adc_bits"], p["dac_bits"]) == (14, 16)
    assert p["adc_span"] == p["dac_span"] == [-10.0, 10.0]
    # Vargas (2021), Table 7.3 and Fig. 7.5
    assert p["position_cutoff"] == p["pressure_cutoff"] == p["command_cutoff"] == 100.0
    assert (p["velocity_cutoff_1"], p["velocity_deadband"], p["velocity_cutoff_2"]) == (10.0, 0.005, 100.0)


# ---------------------------------------------------------------- StewartIO ideal
def test_stewart_ideal_returns_inputs_bit_for_bit():
    io = stewart_chain({"preset": "ideal"}, seed=1)
    rng = np.random.default_rng(7)
    for _ in range(20):
        L = rng.uniform(0.5, 0.9, 6)
        v = rng.normal(0, 0.1, 6)
        p1 = rng.uniform(-1e5, 60e5, 6)
        p2 = rng.uniform(-1e5, 60e5, 6)
        values, raw = stewart_sense(io, L, v, p1, p2)
        for name, x in (("leg_length", L), ("leg_velocity", v), ("p1", p1), ("p2", p2)):
            assert values[name].dtype == np.float64
            assert values[name].tobytes() == x.tobytes(), name
        # raw volts are the unquantized sensor voltages
        np.testing.assert_allclose(raw, volts_expected(L, p1, p2), rtol=0, atol=1e-12)
        assert raw.shape == (18,)
    u = np.array([-12.0, -10.0, -4.9, 0.0, 2.6, 11.0])
    np.testing.assert_array_equal(io.actuate(u), [-10.0, -10.0, -4.9, 0.0, 2.6, 10.0])
    io2 = StewartIO({"preset": "ideal", "saturation": False})
    np.testing.assert_array_equal(io2.actuate(u), u)


# ---------------------------------------------------------------- StewartIO microlabbox
def test_stewart_pressure_error_within_one_percent_full_scale():
    worst = 0.0
    for seed in range(12):
        io = StewartIO(seed=seed)
        outs = rest_outputs(np.random.default_rng(100 + seed))
        stewart_reset(io, *outs)
        res = run_rest(io, 300, outs)
        for values, _ in res[50:]:  # 100 rad/s filter: time constant 10 ms
            err = np.r_[values["p1"] - outs[2], values["p2"] - outs[3]]
            worst = max(worst, np.max(np.abs(err)))
        # offsets are real: each sensor's mean error is its own static offset
        mean_err = np.mean([np.r_[v["p1"], v["p2"]] for v, _ in res[50:]], axis=0) - np.r_[outs[2], outs[3]]
        assert np.std(mean_err) > 0.05 * BAR
        assert np.all(np.abs(mean_err) <= 0.5 * BAR + P_LSB)
    assert worst <= 1.0 * BAR  # total error within +-1 % of 100 bar
    assert worst > 0.3 * BAR  # and the model does use a good part of it


def test_stewart_pressure_noise_level():
    io = StewartIO({"sensor_errors": False, "adc": False, "filter_pressure": False}, seed=3)
    outs = rest_outputs()
    res = run_rest(io, 4000, outs)
    err = np.array([np.r_[v["p1"], v["p2"]] for v, _ in res]) - np.r_[outs[2], outs[3]]
    assert np.std(err) == pytest.approx(0.1 * BAR, rel=0.05)
    assert np.max(np.abs(err)) <= 4 * 0.1 * BAR * (1 + 1e-9)  # clipped at 4 sigma


def test_stewart_position_error_within_noise_and_lsb():
    sigma = STEWART_PRESETS["microlabbox"]["position_noise_std"]
    for seed in range(8):
        io = StewartIO(seed=seed)
        outs = rest_outputs(np.random.default_rng(seed))
        stewart_reset(io, *outs)
        res = run_rest(io, 300, outs)
        err = np.array([v["leg_length"] for v, _ in res[50:]]) - outs[0]
        assert np.max(np.abs(err)) <= 4 * sigma + POS_LSB / 2 + 1e-12
        # at rest the estimated velocity is held at zero by the dead band
        assert all(np.all(v["leg_velocity"] == 0.0) for v, _ in res)


def test_stewart_raw_volts_map_back_to_engineering_values():
    outs = rest_outputs()
    L, v, p1, p2 = outs
    # filters off: the values are the raw volts converted back, exactly the inverse mapping
    io = StewartIO({"filter_position": False, "filter_pressure": False}, seed=4)
    for values, raw in run_rest(io, 50, outs):
        k = raw / ADC_LSB_V
        np.testing.assert_allclose(k, np.round(k), atol=1e-9)  # ADC levels
        np.testing.assert_allclose(values["leg_length"], L_MIN + raw[:6] / 10.0 * STROKE, atol=1e-12)
        np.testing.assert_allclose(values["p1"], raw[6:12] / 10.0 * 100 * BAR, atol=1e-6)
        np.testing.assert_allclose(values["p2"], raw[12:] / 10.0 * 100 * BAR, atol=1e-6)
        # and the raw volts are the sensor voltages within noise, offsets and the lsb
        dv = raw - volts_expected(L, p1, p2)
        assert np.all(np.abs(dv[:6]) <= (4 * 30e-6) * 10 / STROKE + ADC_LSB_V / 2 + 1e-12)
        assert np.all(np.abs(dv[6:]) <= 0.9 * BAR * 10 / (100 * BAR) + ADC_LSB_V / 2 + 1e-12)


def test_stewart_velocity_estimator_tracks_a_moving_leg():
    io = StewartIO(seed=5)
    _, _, p1, p2 = rest_outputs()
    speed = np.array([0.05, -0.05, 0.02, -0.02, 0.1, 0.0])
    L0 = np.full(6, 0.684)
    stewart_reset(io, L0, speed, p1, p2)
    vel = []
    for k in range(1, 1500):
        L = L0 + speed * k * 1e-3
        values, _ = stewart_sense(io, L, speed, p1, p2)
        vel.append(values["leg_velocity"])
    vel = np.array(vel)
    np.testing.assert_allclose(vel[-300:].mean(axis=0), speed, atol=1e-3)
    assert np.all(vel[-300:, 5] == 0.0)


def test_stewart_actuate_filter_saturation_dac():
    io = StewartIO(seed=0)
    stewart_reset(io, *rest_outputs())
    b, a = signal.butter(1, 100 / (2 * np.pi), fs=1000)
    u = np.array([3.0, -3.0, 0.0, 0.05, 15.0, -15.0])
    out = np.array([io.actuate(u) for _ in range(400)])
    # the command low-pass step response from 0 V, then +-10 V, then the DAC range, whose top
    # level is +10 V - 1 lsb (as on a real 16-bit bipolar converter)
    ref = np.clip(signal.lfilter(b, a, np.tile(u, (400, 1)), axis=0), -10, 10)
    ref = np.minimum(ref, 10 - DAC_LSB_V)
    assert np.max(np.abs(out - ref)) <= DAC_LSB_V / 2 + 1e-12
    k = out / DAC_LSB_V
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    np.testing.assert_allclose(out[-1], [3.0, -3.0, 0.0, 0.05, 10 - DAC_LSB_V, -10], atol=DAC_LSB_V / 2)
    assert out[-1, 2] == 0.0  # 0 V command: exactly closed centre


def test_stewart_determinism():
    outs = rest_outputs()

    def trace(seed):
        io = StewartIO(seed=seed)
        stewart_reset(io, *outs)
        vals, raws = [], []
        for k in range(600):  # crosses several noise blocks
            values, raw = stewart_sense(io, *outs)
            vals.append(np.concatenate(list(values.values())))
            raws.append(raw)
        return np.array(vals), np.array(raws), io.offsets

    a, b, c = trace(11), trace(11), trace(12)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[1], c[1])
    assert not np.array_equal(a[2], c[2])


@pytest.mark.parametrize("switch", ["adc", "noise", "sensor_errors", "filter_position", "filter_pressure"])
def test_stewart_each_sensing_switch_acts_alone(switch):
    """Turning on one element of the ideal chain changes only what that element touches."""
    outs = rest_outputs()
    L, v, p1, p2 = outs
    io = StewartIO({"preset": "ideal", switch: True}, seed=2)
    stewart_reset(io, L - 0.01, v, p1 - 2 * BAR, p2 + 2 * BAR)  # filters start elsewhere: a step
    values, _ = stewart_sense(io, L, v, p1, p2)
    pos_changed = not np.array_equal(values["leg_length"], L)
    pres_changed = not (np.array_equal(values["p1"], p1) and np.array_equal(values["p2"], p2))
    expect_pos = switch in ("adc", "noise", "filter_position")
    expect_pres = switch in ("adc", "noise", "sensor_errors", "filter_pressure")
    assert pos_changed == expect_pos
    assert pres_changed == expect_pres
    assert values["leg_velocity"].tobytes() == v.tobytes()  # ideal velocity: the plant's


def test_stewart_velocity_source_switch():
    outs = rest_outputs()
    L, _, p1, p2 = outs
    v_true = np.full(6, 0.3)  # not consistent with a resting position: shows which is used
    plant = StewartIO({"preset": "ideal"})
    est = StewartIO({"preset": "ideal", "velocity": "estimator"})
    stewart_reset(est, L, np.zeros(6), p1, p2)
    assert np.array_equal(stewart_sense(plant, L, v_true, p1, p2)[0]["leg_velocity"], v_true)
    assert np.all(stewart_sense(est, L, v_true, p1, p2)[0]["leg_velocity"] == 0.0)


def test_stewart_conditioning_mapping_is_a_parameter():
    outs = rest_outputs()
    L, v, p1, p2 = outs
    io = StewartIO({"preset": "ideal", "position_volts": [1.0, 5.0]})  # e.g. 250 ohm shunt: 1-5 V
    _, raw = stewart_sense(io, L, v, p1, p2)
    np.testing.assert_allclose(raw[:6], 1.0 + 4.0 * (L - L_MIN) / STROKE, atol=1e-12)
    io = stewart_chain({"preset": "ideal"}, l_min=0.5, l_max=0.9)
    _, raw = stewart_sense(io, L, v, p1, p2)
    np.testing.assert_allclose(raw[:6], 10.0 * (L - 0.5) / 0.4, atol=1e-12)


def test_stewart_first_sense_without_reset_starts_in_steady_state():
    outs = rest_outputs()
    io = StewartIO({"noise": False}, seed=0)
    first, _ = stewart_sense(io, *outs)
    for values, _ in run_rest(io, 20, outs):
        for k in values:
            np.testing.assert_allclose(values[k], first[k], rtol=1e-12, atol=1e-9)


# ---------------------------------------------------------------- ArmIO
def test_arm_ideal_returns_inputs():
    io = arm_chain({"preset": "ideal"}, seed=0)
    th, w = np.array([0.3, -1.2]), np.array([1.5, -0.2])
    values, raw = arm_sense(io, th, w)
    assert values["theta"].tobytes() == th.tobytes()
    assert values["theta_dot"].tobytes() == w.tobytes()
    np.testing.assert_allclose(raw, np.r_[th * 4096 / (2 * np.pi), w * 0.5])


def test_arm_encoder_quantization_within_half_count():
    io = ArmIO({"preset": "ideal", "encoder": True})
    rng = np.random.default_rng(0)
    half = math.pi / 4096  # half of 2 pi / 4096
    for _ in range(500):
        th = rng.uniform(-2 * np.pi, 2 * np.pi, 2)
        values, raw = arm_sense(io, th, np.zeros(2))
        assert np.all(np.abs(values["theta"] - th) <= half * (1 + 1e-9))
        np.testing.assert_array_equal(raw[:2], np.round(raw[:2]))
        np.testing.assert_allclose(values["theta"], raw[:2] * 2 * np.pi / 4096, rtol=1e-15)
    io = ArmIO({"preset": "ideal", "encoder": True, "encoder_counts": 1000})
    np.testing.assert_allclose(arm_sense(io, [0.0033, -0.0030], [0, 0])[0]["theta"], [2 * np.pi / 1000, 0.0])


def test_arm_velocity_noise_matches_parameter():
    sigma = ARM_PRESETS["microlabbox"]["velocity_noise_std"]
    io = ArmIO({"adc": False}, seed=9)
    w = np.array([1.0, -0.5])
    n = 20000
    meas = np.array([arm_sense(io, [0.0, 0.0], w)[0]["theta_dot"] for _ in range(n)])
    e = meas - w
    np.testing.assert_allclose(e.std(axis=0), sigma, rtol=0.05)
    assert np.all(np.abs(e.mean(axis=0)) < 5 * sigma / math.sqrt(n))
    r1 = np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]
    assert abs(r1) < 0.05  # white
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.05  # independent joints
    io = ArmIO({"velocity_noise_std": 0.1}, seed=9)
    e = np.array([arm_sense(io, [0, 0], w)[0]["theta_dot"] for _ in range(n)]) - w
    np.testing.assert_allclose(e.std(axis=0), 0.1, rtol=0.05)


def test_arm_velocity_through_adc_is_quantized():
    io = ArmIO({"preset": "ideal", "adc": True})
    lsb = ADC_LSB_V / 0.5  # rad/s per lsb at 0.5 V per rad/s
    w = np.array([1.23456, -3.21])
    values, raw = arm_sense(io, [0, 0], w)
    assert np.all(np.abs(values["theta_dot"] - w) <= lsb / 2 + 1e-12)
    np.testing.assert_allclose(raw[2:] / ADC_LSB_V, np.round(raw[2:] / ADC_LSB_V), atol=1e-9)


def test_arm_actuate_saturates_and_scales_by_gain():
    io = ArmIO({"preset": "ideal"})
    np.testing.assert_allclose(io.actuate([1.0, -3.0]), [2.0, -6.0], rtol=1e-15)
    np.testing.assert_allclose(io.actuate([12.0, -50.0]), [20.0, -20.0])
    io = ArmIO({"preset": "ideal", "amplifier_gain": 0.5})
    np.testing.assert_allclose(io.actuate([4.0, 11.0]), [2.0, 5.0])
    io = ArmIO()  # with the DAC
    u = np.linspace(-9.9, 9.9, 1001)
    tau = np.array([io.actuate([x, -x]) for x in u])
    assert np.max(np.abs(tau[:, 0] - 2.0 * u)) <= 2.0 * DAC_LSB_V / 2 + 1e-12
    lo, hi = io.channels.actuators[0].volts_range
    assert (lo * 2.0, hi * 2.0) == pytest.approx((-20.0, 20.0), abs=1e-3)


def test_arm_determinism():
    def trace(seed):
        io = ArmIO(seed=seed)
        return np.array([np.r_[arm_sense(io, [0.1, 0.2], [0.5, 0.5])[1]] for _ in range(300)])

    np.testing.assert_array_equal(trace(1), trace(1))
    assert not np.array_equal(trace(1), trace(2))
