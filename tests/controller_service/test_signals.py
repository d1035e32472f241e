"""Signal elements against independent computations (scipy, closed forms)."""

import math

import numpy as np
import pytest
from scipy import signal

from controller_service.microlabbox.signals import (Adc, Dac, LowPass, Noise, Quantizer, Saturation, VelocityEstimator,
                                                    butter1)

DT = 1e-3


# ---------------------------------------------------------------- ADC / DAC
@pytest.mark.parametrize("cls,bits", [(Adc, 14), (Dac, 16)])
def test_quantizer_error_within_half_lsb_inside_span(cls, bits):
    q = cls()
    assert q.bits == bits
    lsb = 20.0 / 2**bits
    v = np.linspace(-10.0, 10.0 - lsb / 2, 200_001)
    out = q(v)
    assert np.max(np.abs(out - v)) <= lsb / 2 * (1 + 1e-9)
    # outputs are levels lo + k lsb
    k = (out + 10.0) / lsb
    assert np.allclose(k, np.round(k), atol=1e-6)


@pytest.mark.parametrize("cls,bits", [(Adc, 14), (Dac, 16)])
def test_quantizer_clips_outside_span(cls, bits):
    q = cls()
    lsb = 20.0 / 2**bits
    out = q(np.array([-1e3, -10.5, -10.0 - 0.4 * lsb, 10.0, 10.7, 1e3]))
    np.testing.assert_allclose(out, [-10, -10, -10, 10 - lsb, 10 - lsb, 10 - lsb], rtol=0, atol=1e-12)
    assert q.max_level == pytest.approx(10 - lsb)


@pytest.mark.parametrize("cls,bits", [(Adc, 14), (Dac, 16)])
def test_quantizer_distinct_levels_over_full_sweep(cls, bits):
    q = cls()
    out = q(np.linspace(-11.0, 11.0, 2**bits * 6))
    assert np.unique(out).size == 2**bits
    codes = q.code(np.linspace(-11.0, 11.0, 2**bits * 6))
    assert codes.min() == 0 and codes.max() == 2**bits - 1


def test_quantizer_mid_tread_and_small_example():
    a = Adc()
    lsb = 20.0 / 2**14
    assert a(np.array([0.0]))[0] == 0.0  # 0 V is a level: closed centre stays 0 V
    assert np.all(a(np.array([0.49 * lsb, -0.49 * lsb])) == 0.0)
    # 3 bits over 0..8 V: lsb 1 V, levels 0..7 (non-symmetric span takes the general path)
    q = Quantizer(3, (0.0, 8.0))
    v = np.array([-1.0, 0.2, 0.6, 3.49, 3.51, 7.4, 7.6, 9.0])
    np.testing.assert_array_equal(q(v), [0, 0, 1, 3, 4, 7, 7, 7])


def test_quantizer_rejects_bad_arguments():
    with pytest.raises(ValueError):
        Quantizer(0)
    with pytest.raises(ValueError):
        Quantizer(14, (1.0, -1.0))


# ---------------------------------------------------------------- LowPass
def test_lowpass_coefficients_are_scipys_butterworth():
    """The closed form against scipy's own design (bilinear transform prewarped at the cutoff)."""
    for wc in (10.0, 100.0, 1000.0, 3000.0):
        b, a = butter1(wc, DT)
        sb, sa = signal.butter(1, wc / (2 * np.pi), btype="low", fs=1 / DT)
        np.testing.assert_allclose(b, sb, rtol=1e-12)
        np.testing.assert_allclose(a, sa, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("wc", [10.0, 100.0])
def test_lowpass_minus_3db_at_cutoff_by_sine_fit(wc):
    lp = LowPass(wc, DT, 1)
    t = np.arange(0, 3.0, DT)
    x = np.sin(wc * t)
    y = np.array([lp(np.array([xi]))[0] for xi in x])
    ss = t > 1.5  # well after the transient (time constant 1/wc <= 0.1 s)
    A = np.column_stack([np.sin(wc * t[ss]), np.cos(wc * t[ss])])
    coef, *_ = np.linalg.lstsq(A, y[ss], rcond=None)
    gain_db = 20 * math.log10(math.hypot(*coef))
    assert gain_db == pytest.approx(-3.0103, abs=0.01)
    # the same from the coefficients' frequency response
    _, h = signal.freqz(lp.b, lp.a, worN=[wc / (2 * math.pi)], fs=1 / DT)
    assert 20 * math.log10(abs(h[0])) == pytest.approx(-3.0103, abs=1e-6)


def test_lowpass_step_response_matches_lfilter():
    lp = LowPass(100.0, DT, 3)
    x = np.outer(np.r_[np.zeros(5), np.ones(300)], [1.0, -2.0, 0.5])
    y = np.array([lp(xi) for xi in x])
    ref = signal.lfilter(lp.b, lp.a, x, axis=0)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-13)
    # and the closed form of the discrete first-order step response
    b0, a1 = lp.b[0], lp.a[1]
    k = np.arange(300)
    # y_k = 1 - (1 - b0) * (-a1)**k  for a unit step starting at k = 0 (b0 = b1)
    closed = 1 - (1 - b0) * (-a1) ** k
    np.testing.assert_allclose(y[5:, 0], closed, atol=1e-12)


def test_lowpass_per_channel_cutoffs_match_separate_filters():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((400, 2))
    lp = LowPass([10.0, 100.0], DT, 2)
    y = np.array([lp(xi) for xi in x])
    for j, wc in enumerate((10.0, 100.0)):
        b, a = signal.butter(1, wc / (2 * np.pi), fs=1 / DT)
        np.testing.assert_allclose(y[:, j], signal.lfilter(b, a, x[:, j]), atol=1e-12)


def test_lowpass_reset_gives_no_transient():
    lp = LowPass(100.0, DT, 4)
    v = np.array([0.6839, 13e5, -3.0, 0.0])
    lp.reset(v)
    for _ in range(50):
        y = lp(v)
        np.testing.assert_allclose(y, v, rtol=1e-14, atol=1e-15)
    # without reset the same input starts from zero
    lp2 = LowPass(100.0, DT, 4)
    assert np.all(np.abs(lp2(v) - v) > 0.5 * np.abs(v) - 1e-12)


def test_lowpass_rejects_cutoff_above_nyquist():
    with pytest.raises(ValueError):
        LowPass(math.pi / DT, DT, 1)
    with pytest.raises(ValueError):
        LowPass(-1.0, DT, 1)


# ---------------------------------------------------------------- VelocityEstimator
def _ramp(speed, n, x0=0.3):
    return x0 + speed * DT * np.arange(n)


@pytest.mark.parametrize("speed", [0.05, -0.02, 0.2])
def test_velocity_estimator_converges_on_ramp(speed):
    est = VelocityEstimator(DT, 1)
    x = _ramp(speed, 2000)
    est.reset(x[0], 0.0)
    v = np.array([est(np.array([xi]))[0] for xi in x])
    # 10 rad/s stage: time constant 0.1 s; after 1.5 s the error is e^-15 of the step
    np.testing.assert_allclose(v[1500:], speed, rtol=1e-6)


def test_velocity_estimator_below_deadband_outputs_zero():
    est = VelocityEstimator(DT, 3)
    speeds = np.array([0.004, -0.0049, 0.0])
    x = 0.5 + np.outer(np.arange(3000) * DT, speeds)
    est.reset(x[0], 0.0)
    v = np.array([est(xi) for xi in x])
    assert np.all(v == 0.0)


def test_velocity_estimator_stages_match_independent_chain():
    rng = np.random.default_rng(3)
    t = np.arange(0, 2.0, DT)
    x = 0.1 * np.sin(2 * np.pi * 0.5 * t) + 1e-4 * rng.standard_normal(t.size)
    est = VelocityEstimator(DT, 1, omega1=10.0, deadband=0.005, omega2=100.0)
    est.reset(x[0], 0.0)
    v = np.array([est(np.array([xi]))[0] for xi in x])
    # independent: backward difference (0 at k = 0), lfilter, dead band, lfilter
    d = np.r_[0.0, np.diff(x) / DT]
    b1, a1 = signal.butter(1, 10.0 / (2 * np.pi), fs=1 / DT)
    b2, a2 = signal.butter(1, 100.0 / (2 * np.pi), fs=1 / DT)
    s1 = signal.lfilter(b1, a1, d)
    s2 = np.where(np.abs(s1) < 0.005, 0.0, s1)
    ref = signal.lfilter(b2, a2, s2)
    np.testing.assert_allclose(v, ref, atol=1e-10)


def test_velocity_estimator_plain_difference_and_first_call():
    est = VelocityEstimator(DT, 2, omega1=None, deadband=0.0, omega2=None)
    assert np.all(est(np.array([1.0, 2.0])) == 0.0)  # no previous sample yet
    np.testing.assert_allclose(est(np.array([1.001, 1.998])), [1.0, -2.0], rtol=1e-9)


def test_velocity_estimator_reset_moving_has_no_transient():
    est = VelocityEstimator(DT, 1)
    x = _ramp(0.05, 200)
    est.reset(x[0] - 0.05 * DT, 0.05)
    v = np.array([est(np.array([xi]))[0] for xi in x])
    np.testing.assert_allclose(v, 0.05, rtol=1e-9)


# ---------------------------------------------------------------- Saturation
def test_saturation():
    s = Saturation(10.0)
    np.testing.assert_array_equal(s(np.array([-20.0, -10.0, -3.0, 0.0, 9.99, 10.0, 1e9])),
                                  [-10, -10, -3, 0, 9.99, 10, 10])
    with pytest.raises(ValueError):
        Saturation(0.0)


# ---------------------------------------------------------------- Noise
def test_noise_is_the_same_stream_whatever_the_block():
    """Drawn one tick at a time, in blocks of 256 (the runs) or of 1000: the same numbers,
    each tick's row a per-tick draw of the seeded generator, clipped and scaled."""
    std, seed = np.linspace(1e-3, 2.0, 18), np.random.SeedSequence(5)
    rows = {block: np.array([n.next() for _ in range(1100)])
            for block in (1, 256, 1000) for n in [Noise(seed, std, truncation=4.0, block=block)]}
    rng = np.random.default_rng(seed)
    per_tick = np.array([np.clip(rng.standard_normal(18), -4.0, 4.0) * std for _ in range(1100)])
    for block, r in rows.items():
        assert r.tobytes() == per_tick.tobytes(), block
    assert np.abs(per_tick / std).max() == 4.0  # the clip acts
