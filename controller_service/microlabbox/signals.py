"""Signal elements of the MicroLabBox stand-in (Vargas (2021), sections 6.1.3 and 7.2;
docs/models/microlabbox.md).

Small, stateful where needed, vectorised over channels with numpy: the reference of the
compiled chain (``io_chain.c``, which runs these operations in the same order and is tested
against them bit for bit).

- :class:`Adc`, :class:`Dac`: mid-tread quantizers over a voltage span (14 and 16 bit over
  -10..+10 V on the MicroLabBox).
- :class:`LowPass`: first-order Butterworth low-pass, coefficients from
  ``scipy.signal.butter`` (bilinear transform at the loop period), applied sample by sample.
- :class:`VelocityEstimator`: the thesis' composite velocity filter (Vargas (2021), Fig. 7.5).
- :class:`Saturation`: symmetric clamp.
- :class:`Noise`: Gaussian white noise per channel, from its own seeded generator.

Inputs are expected finite; the bridge rejects or clamps non-finite commands before they
reach these elements (docs/reference/wire-protocol.md#refused).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Quantizer", "Adc", "Dac", "LowPass", "VelocityEstimator", "Saturation", "Noise", "butter1"]


class Quantizer:
    """Mid-tread uniform quantizer of ``bits`` bits over ``span = (lo, hi)`` volts.

    lsb = (hi - lo) / 2**bits; code = round((v - lo) / lsb) clipped to [0, 2**bits - 1];
    output = lo + code * lsb.  As on a real bipolar converter, 0 V is a level (exactly 0 V
    out for 0 V in when the span is symmetric) and the top level is hi - lsb (+9.99878 V
    for 14 bit over +-10 V), so the error is at most lsb/2 on [lo, hi - lsb/2] and the
    input is clipped outside.
    """

    def __init__(self, bits: int, span=(-10.0, 10.0)):
        bits = int(bits)
        lo, hi = (float(s) for s in span)
        if not 1 <= bits <= 32:
            raise ValueError(f"bits must be in 1..32, got {bits}")
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise ValueError(f"span must be finite with hi > lo, got {span!r}")
        self.bits = bits
        self.span = (lo, hi)
        self.lo = lo
        self.levels = 1 << bits
        self.lsb = (hi - lo) / self.levels
        self._inv_lsb = 1.0 / self.lsb
        self._cmax = float(self.levels - 1)
        # codes relative to 0 V when lo is a whole number of lsb (any symmetric span):
        # saves two ufuncs per call, same levels
        k0 = lo * self._inv_lsb
        self._k0 = float(round(k0)) if abs(k0 - round(k0)) < 1e-9 else None

    @property
    def max_level(self) -> float:
        """Highest output voltage (hi - lsb)."""
        return self.lo + self._cmax * self.lsb

    def code(self, v) -> np.ndarray:
        """Integer codes 0 .. 2**bits - 1 of the input voltage(s)."""
        c = np.rint((np.asarray(v, dtype=float) - self.lo) * self._inv_lsb)
        np.maximum(c, 0.0, out=c)
        np.minimum(c, self._cmax, out=c)
        return c.astype(np.int64)

    def __call__(self, v) -> np.ndarray:
        """Quantized voltage(s), same shape as ``v``."""
        if self._k0 is not None:
            c = np.multiply(v, self._inv_lsb)
            np.rint(c, out=c)
            np.maximum(c, self._k0, out=c)
            np.minimum(c, self._k0 + self._cmax, out=c)
            c *= self.lsb
            return c
        c = np.subtract(v, self.lo)
        c *= self._inv_lsb
        np.rint(c, out=c)
        # np.maximum/np.minimum: same result as np.clip, several times cheaper per call
        np.maximum(c, 0.0, out=c)
        np.minimum(c, self._cmax, out=c)
        c *= self.lsb
        c += self.lo
        return c

    def __repr__(self):
        return f"{type(self).__name__}(bits={self.bits}, span={self.span})"


class Adc(Quantizer):
    """Analog input: 14 bit over -10..+10 V by default (MicroLabBox, Vargas (2021), section 6.1.3)."""

    def __init__(self, bits: int = 14, span=(-10.0, 10.0)):
        super().__init__(bits, span)


class Dac(Quantizer):
    """Analog output: 16 bit over -10..+10 V by default (MicroLabBox, Vargas (2021), section 6.1.3)."""

    def __init__(self, bits: int = 16, span=(-10.0, 10.0)):
        super().__init__(bits, span)


def butter1(omega_c: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the first-order Butterworth low-pass with cutoff ``omega_c`` [rad/s]
    discretised at ``dt`` [s] by the bilinear transform prewarped at the cutoff (what
    ``scipy.signal.butter(1, omega_c / 2 pi, fs=1/dt)`` gives): K = tan(omega_c dt / 2),
    b0 = b1 = K / (1 + K), a1 = (K - 1) / (K + 1)."""
    omega_c = float(omega_c)
    dt = float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be > 0, got {dt}")
    if not (0 < omega_c < math.pi / dt):
        raise ValueError(f"cutoff must be in (0, pi/dt) = (0, {math.pi / dt:g}) rad/s, got {omega_c}")
    k = math.tan(omega_c * dt / 2.0)
    return np.array([k / (1.0 + k)] * 2), np.array([1.0, (k - 1.0) / (k + 1.0)])


class LowPass:
    """First-order Butterworth low-pass on ``n_channels`` channels.

    ``omega_c`` [rad/s] is a scalar or one cutoff per channel.  Coefficients come from
    :func:`butter1` (scipy); each call advances one sample with the transposed direct-form II
    update  y = b0 x + z,  z <- b1 x - a1 y  (same difference equation as
    ``scipy.signal.lfilter(b, a, x)``).  The state starts at zero, as ``lfilter`` without
    ``zi``; :meth:`reset` puts it in steady state at a given value.
    """

    def __init__(self, omega_c, dt: float, n_channels: int = 1):
        n = int(n_channels)
        if n < 1:
            raise ValueError("n_channels must be >= 1")
        w = np.broadcast_to(np.asarray(omega_c, dtype=float), (n,))
        coeffs = {}
        for wc in np.unique(w):
            coeffs[float(wc)] = butter1(float(wc), dt)
        self.n_channels = n
        self.dt = float(dt)
        self.omega_c = w.copy()
        b = np.array([coeffs[float(wc)][0] for wc in w])  # (n, 2)
        a = np.array([coeffs[float(wc)][1] for wc in w])  # (n, 2), a[:, 0] == 1
        if len(coeffs) == 1:
            self.b, self.a = next(iter(coeffs.values()))
        else:
            self.b, self.a = b, a
        self._b0 = b[:, 0].copy()
        self._b1 = b[:, 1].copy()
        self._a1 = a[:, 1].copy()
        self._z = np.zeros(n)
        self._t = np.empty(n)

    def reset(self, value=0.0) -> None:
        """Steady state at ``value`` (scalar or per channel): the next output for input
        ``value`` is ``value`` exactly up to rounding, so no start-up transient."""
        v = np.broadcast_to(np.asarray(value, dtype=float), (self.n_channels,))
        # steady state: y = x = v  =>  z = y - b0 x = (b1 - a1) v
        self._z[:] = (self._b1 - self._a1) * v

    def __call__(self, x) -> np.ndarray:
        """Filter one sample per channel; returns a new array."""
        y = self._b0 * x
        y += self._z
        z = self._z
        np.multiply(self._b1, x, out=z)
        np.multiply(self._a1, y, out=self._t)
        z -= self._t
        return y

    def __repr__(self):
        return f"LowPass(omega_c={self.omega_c.tolist()}, dt={self.dt}, n_channels={self.n_channels})"


class VelocityEstimator:
    """Velocity from a (filtered) position signal, Vargas (2021), Fig. 7.5
    (docs/models/microlabbox.md#velocity-estimator).

    v_raw = (x_k - x_{k-1}) / dt, then a first-order Butterworth low-pass at ``omega1``
    (10 rad/s), then a dead band that sets the output to 0 where |v| < ``deadband``
    (0.005 m/s), then a second low-pass at ``omega2`` (100 rad/s).  ``omega1`` or
    ``omega2 = None`` skips that stage, ``deadband = 0`` skips the dead band (all None/0:
    the plain backward difference).  The dead band acts on the signal passed on, not on
    the state of the first filter.

    Before the first :meth:`reset` the first call only stores the position and returns 0.
    """

    def __init__(self, dt: float, n: int, omega1: float | None = 10.0, deadband: float = 0.005,
                 omega2: float | None = 100.0):
        if not (dt > 0):
            raise ValueError("dt must be > 0")
        if deadband < 0:
            raise ValueError("deadband must be >= 0")
        self.dt = float(dt)
        self.n = int(n)
        self._inv_dt = 1.0 / self.dt
        self.deadband = float(deadband)
        self.lp1 = LowPass(omega1, dt, n) if omega1 else None
        self.lp2 = LowPass(omega2, dt, n) if omega2 else None
        self._prev: np.ndarray | None = None

    def _dead(self, v: np.ndarray) -> np.ndarray:
        if self.deadband > 0.0:
            v = v * (np.abs(v) >= self.deadband)
        return v

    def reset(self, position, velocity=0.0) -> None:
        """Start from ``position`` moving at ``velocity`` (default at rest) in steady state."""
        self._prev = np.array(np.broadcast_to(np.asarray(position, dtype=float), (self.n,)))
        v = np.array(np.broadcast_to(np.asarray(velocity, dtype=float), (self.n,)))
        if self.lp1 is not None:
            self.lp1.reset(v)
        if self.lp2 is not None:
            self.lp2.reset(self._dead(v))

    def __call__(self, position) -> np.ndarray:
        x = np.array(position, dtype=float)  # copy: becomes the stored previous sample
        if self._prev is None:
            self._prev = x
            v = np.zeros(self.n)
        else:
            v = x - self._prev
            v *= self._inv_dt
            self._prev = x
        if self.lp1 is not None:
            v = self.lp1(v)
        v = self._dead(v)
        if self.lp2 is not None:
            v = self.lp2(v)
        return v


class Saturation:
    """Clamp to [-limit, +limit] (the valve input range, +-10 V)."""

    def __init__(self, limit: float = 10.0):
        limit = float(limit)
        if not limit > 0:
            raise ValueError(f"limit must be > 0, got {limit}")
        self.limit = limit

    def __call__(self, x) -> np.ndarray:
        y = np.maximum(x, -self.limit)
        np.minimum(y, self.limit, out=y)
        return y

    def __repr__(self):
        return f"Saturation(limit={self.limit})"


class Noise:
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

    def block(self) -> np.ndarray:
        """The noise of the next ``block`` ticks, one row per tick (C order)."""
        z = self._rng.standard_normal((self._block, self._std.size))
        if self._trunc is not None:
            np.clip(z, -self._trunc, self._trunc, out=z)
        z *= self._std
        return z

    def next(self) -> np.ndarray:
        """The noise of the next tick (one row of the current block)."""
        if self._i >= self._buf.shape[0]:
            self._buf = self.block()
            self._i = 0
        r = self._buf[self._i]
        self._i += 1
        return r
