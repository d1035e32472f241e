"""Identification of the hydraulic actuator of the Stewart platform from rig signals (Vargas
(2021), section 6.2; docs/models/stewart-identification.md): valve dead zone, bulk modulus and
flow coefficients, friction curve.  Equation and table numbers are those of Vargas (2021).

Every function takes what the rig measures, sampled every ``dt`` seconds: the piston position
x = L - l_min [m], the chamber pressures P1, P2 [Pa], and the voltage applied to the valve u
[V] (the commanded volts after the rig's own command filter and DAC), with ``u[k]`` applied
over [t_k, t_k+1] and the sensors of sample k measured at t_k.  ``p`` is a
:class:`~plant_fmu.params.StewartParams` with the measurable parameters of
Table 6.4 (A_1, A_2, V_10, V_20, P_s, P_r, m_p, stroke).

Sensor filters: when the rig low-passes its sensors (``sensor_filter`` = (b, a) of that
filter), the valve signal is passed through the same filter before it is paired with the
sensors, so that both carry the same lag.

Derivatives (piston velocity, pressure rates) are Savitzky-Golay derivatives
(``scipy.signal.savgol_filter``, cubic, window ``window`` samples), non-causal, so they add no
lag; they are computed offline from the logged samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from plant_fmu.stewart import actuator as act

__all__ = [
    "DeadZoneEdge",
    "FlowLeastSquares",
    "VelocityLaw",
    "StribeckFit",
    "STRIBECK_PARAMETERS",
    "align",
    "derivative",
    "dead_zone_edges",
    "flow_least_squares",
    "fit_velocity_law",
    "flow_residuals",
    "constant_velocity_segments",
    "fit_stribeck",
    "stribeck",
]


def align(u: np.ndarray, sensor_filter: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """The valve signal as the sensors see it: ``u`` through ``sensor_filter`` (b, a), started
    in steady state; unchanged without a filter."""
    if sensor_filter is None:
        return np.asarray(u, dtype=float)
    b, a = sensor_filter
    zi = signal.lfilter_zi(b, a) * u[0]
    return signal.lfilter(b, a, u, zi=zi)[0]


def derivative(y: np.ndarray, dt: float, window: int = 31) -> np.ndarray:
    """dy/dt by a cubic Savitzky-Golay filter over ``window`` samples [unit of y per s]."""
    return signal.savgol_filter(y, window, 3, deriv=1, delta=dt)


# ---------------------------------------------------------------- dead zone (section 6.2.1)


@dataclass
class DeadZoneEdge:
    """One dead-zone edge found at a zero crossing of the slow sine."""

    side: str  # "zmd" (u > 0, chamber 1 opens to supply) or "zme" (u < 0, chamber 2)
    value: float  # V, the edge (positive number)
    time: float  # s, time of the zero crossing
    samples: int  # samples in the fit
    rms: float  # Pa, rms residual of the fit


def _onset_fit(u_side: np.ndarray, pressure: np.ndarray, rod: np.ndarray | None, dt: float, sensor_filter,
               z_max: float):
    """Fit P[k] = P0 + K R[k] + K2 R[k]^2 (+ K3 dx[k]), R[k] = dt sum_{j<k} max(u_side[j] - z, 0)
    (then ``sensor_filter``), for the edge z: variable projection, z by a grid then
    ``optimize.minimize_scalar``, the coefficients by linear least squares for each z.  K2 takes
    up the slow change of the rise rate (sqrt of the pressure drop); K3 = -+beta_c A / V the
    compression by the rod's own displacement dx = ``rod`` [m] (eqs. (4.12), (4.13)), when given."""
    extra = [] if rod is None else [rod]

    def design(z):
        ramp = np.concatenate(([0.0], np.cumsum(np.maximum(u_side[:-1] - z, 0.0)) * dt))
        if sensor_filter is not None:
            # the ramps start at 0 (filter at rest), the constant passes unchanged (steady state)
            ramps = [signal.lfilter(*sensor_filter, c) for c in (ramp, ramp**2)]
        else:
            ramps = [ramp, ramp**2]
        return np.column_stack([np.ones_like(ramp), *ramps, *extra])

    def cost(z):
        d = design(z)
        coef, *_ = np.linalg.lstsq(d, pressure, rcond=None)
        r = pressure - d @ coef
        return float(r @ r)

    grid = np.linspace(0.0, z_max, 201)
    best = grid[int(np.argmin([cost(z) for z in grid]))]
    step = grid[1] - grid[0]
    res = optimize.minimize_scalar(cost, bounds=(max(0.0, best - step), min(z_max, best + step)),
                                   method="bounded", options={"xatol": 1e-7})
    return float(res.x), float(np.sqrt(res.fun / len(pressure)))


def dead_zone_edges(u: np.ndarray, p1: np.ndarray, p2: np.ndarray, dt: float, rise: float = 1e4,
                    sensor_filter=None, z_max: float = 0.5, x: np.ndarray | None = None) -> list[DeadZoneEdge]:
    """The dead-zone edges from the pressure jumps of a slow sine (section 6.2.1, Valdiero's method).

    At each upward zero crossing of ``u`` chamber 1 is sealed until u passes zmd, then its
    pressure rises at a rate proportional to u - zmd; at each downward crossing the same holds
    for chamber 2 and -zme.  The rise is P0 + K int max(u - z, 0) dt to first order; it is
    fitted from the crossing until the pressure has risen by ``rise`` [Pa], and z is the edge.
    The unloaded rod starts to move as the chamber fills, which compresses or expands it:
    with the measured leg length ``x`` [m] that term is fitted too (without it, a 100 s sine
    gives zmd 0.49 mV low at a 10 kPa rise, with it 0.001 mV).  ``z_max`` [V] bounds the search.

    A crossing counts only after the valve has been open the other way (beyond ``z_max``):
    that leaves the rod held on its end stop by the other chamber, so the chamber fills sealed.
    At a crossing from rest (the sine's start, the rod balanced mid-stroke) the rod creeps as
    soon as the chamber fills and the rise is not the sealed one (measured: zmd 0.050 V for a
    true 0.1 V on the seed's 100 s sine with MicroLabBox I/O).
    """
    edges = []
    s = np.sign(u)
    for k in np.nonzero((s[:-1] <= 0) & (s[1:] > 0) | (s[:-1] >= 0) & (s[1:] < 0))[0]:
        up = u[k + 1] > 0
        side, pressure, u_side = ("zmd", p1, u) if up else ("zme", p2, -u)
        before = u_side[:k + 1]
        if not (before < -z_max).any() or (before[int(np.nonzero(before < -z_max)[0][-1]):] > z_max).any():
            continue  # the valve was not open the other way since the last crossing
        start = k + 1
        rest = np.nonzero((pressure[start:] - pressure[start] > rise) | (u_side[start:] > z_max))[0]
        if len(rest) == 0:
            continue
        stop = start + int(rest[0])
        if stop - start < 10 or u_side[stop] <= 0:
            continue
        rod = None if x is None else x[start:stop + 1] - x[start]
        z, rms = _onset_fit(u_side[start:stop + 1], pressure[start:stop + 1], rod, dt, sensor_filter, z_max)
        edges.append(DeadZoneEdge(side, z, start * dt, stop - start + 1, rms))
    return edges


# ---------------------------------------------------------------- flow coefficients (eqs. (6.5) .. (6.14))


def _sqrt(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(x, 0.0))


def regressors(ue: np.ndarray, p1: np.ndarray, p2: np.ndarray, p) -> tuple[np.ndarray, ...]:
    """w1 .. w4 of eqs. (6.6), (6.7), (6.9), (6.10) [V Pa^0.5] from the dead-zoned voltage ue."""
    pos = ue >= 0
    w1 = np.where(pos, ue * _sqrt(p.P_s - p1), 0.0)
    w2 = np.where(pos, 0.0, ue * _sqrt(p1 - p.P_r))
    w3 = np.where(pos, -ue * _sqrt(p2 - p.P_r), 0.0)
    w4 = np.where(pos, 0.0, -ue * _sqrt(p.P_s - p2))
    return w1, w2, w3, w4


@dataclass
class FlowLeastSquares:
    """Result of the Sohl-Bobrow least squares of one chamber (eq. (6.5) or (6.8))."""

    chamber: int
    beta_c: float  # Pa
    c: tuple[float, float]  # (c1, c2) or (c3, c4), m^3/(s V Pa^0.5)
    rel_std: tuple[float, float, float]  # standard error / |estimate| of (beta_c, c_a, c_b)
    condition: float  # condition number of D
    condition_scaled: float  # condition number of D with unit-norm columns
    rms_residual: float  # m^3/s, rms of D x - b
    rows: int


@dataclass
class FlowData:
    """The signals of eqs. (6.5) .. (6.10), sample by sample (rows with the rod off its stops)."""

    x_dot: np.ndarray  # m/s
    p1_dot: np.ndarray  # Pa/s
    p2_dot: np.ndarray  # Pa/s
    v1: np.ndarray  # m^3
    v2: np.ndarray  # m^3
    w: tuple[np.ndarray, ...]  # w1 .. w4

    def chamber(self, n: int, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(-P_dot V column, [w_a, w_b] columns, b) of chamber n (eq. (6.5) or (6.8))."""
        if n == 1:
            return -self.p1_dot * self.v1, np.column_stack(self.w[:2]), p.A_1 * self.x_dot
        return -self.p2_dot * self.v2, np.column_stack(self.w[2:]), -p.A_2 * self.x_dot


def flow_data(x: np.ndarray, p1: np.ndarray, p2: np.ndarray, u: np.ndarray, dt: float, p, zmd: float, zme: float,
              window: int = 31, stop_margin: float = 2e-3, sensor_filter=None) -> FlowData:
    """Build the rows of eqs. (6.5) .. (6.10) from position x [m], pressures [Pa] and applied volts
    [V]; rows within ``stop_margin`` [m] of an end stop are dropped (the stop force is not in
    the model).  The volts are aligned with the sensors (``align``), u[k] is put at the middle
    of its interval, and the identified dead zone is compensated (section 6.2.4)."""
    u_mid = np.concatenate(([u[0]], 0.5 * (u[:-1] + u[1:])))  # the voltage around t_k
    # the identified dead zone with slopes 1, as the thesis compensates it before forming D (section 4.3.7)
    ue = act.dead_zone(align(u_mid, sensor_filter), p.replace(zmd=zmd, zme=zme, md=1.0, me=1.0))
    keep = (x > stop_margin) & (x < p.stroke - stop_margin)
    keep[: window] = keep[-window:] = False  # savgol edges
    x_dot, p1_dot, p2_dot = (derivative(s, dt, window) for s in (x, p1, p2))
    v1, v2 = act.chamber_volumes(x, p)  # eqs. (4.14), (4.15)
    w = regressors(ue, p1, p2, p)
    return FlowData(x_dot[keep], p1_dot[keep], p2_dot[keep], v1[keep], v2[keep], tuple(wi[keep] for wi in w))


def flow_least_squares(data: FlowData, p) -> list[FlowLeastSquares]:
    """Sohl-Bobrow least squares (eqs. (6.5) .. (6.10)): D [1/beta_c, c_a, c_b]^T = b per chamber,
    with the condition number of D and the standard error of each estimate from the residual
    variance, sigma^2 (D^T D)^-1 (white-residual assumption, so optimistic for filtered
    signals)."""
    out = []
    for n in (1, 2):
        col, w, b = data.chamber(n, p)
        d = np.column_stack((col, w))
        x, *_ = np.linalg.lstsq(d, b, rcond=None)
        r = d @ x - b
        m = len(b)
        cov = (r @ r) / (m - 3) * np.linalg.inv(d.T @ d)
        se = np.sqrt(np.diag(cov))
        scaled = d / np.linalg.norm(d, axis=0)
        out.append(FlowLeastSquares(n, 1.0 / x[0], (float(x[1]), float(x[2])),
                                    tuple(float(s / abs(v)) for s, v in zip(se, x)),
                                    float(np.linalg.cond(d)), float(np.linalg.cond(scaled)),
                                    float(np.sqrt(np.mean(r**2))), m))
    return out


@dataclass
class VelocityLaw:
    """c_i(x_d) = slope min(|x_d|, v_sat) + c0 (eqs. (6.11) .. (6.14)) of one coefficient."""

    slope: float  # m^2/(V Pa^0.5)
    v_sat: float  # m/s
    c0: float  # m^3/(s V Pa^0.5)
    v_max: float  # m/s, largest |x_d| in the rows of this coefficient
    saturated: bool  # v_sat < v_max: the saturation is seen in the data (else v_sat is a lower bound)
    rows: int

    def __call__(self, speed) -> np.ndarray:
        return self.slope * np.minimum(np.abs(speed), self.v_sat) + self.c0


def measured_flows(data: FlowData, p, beta_c: float) -> tuple[np.ndarray, np.ndarray]:
    """Valve flows q1, q2 [m^3/s] from the volume rates and pressure rates (eqs. (4.12), (4.13)):
    q1 = A_1 x_d + V_1 P1_d / beta_c,  q2 = -A_2 x_d + V_2 P2_d / beta_c."""
    return (p.A_1 * data.x_dot + data.v1 * data.p1_dot / beta_c,
            -p.A_2 * data.x_dot + data.v2 * data.p2_dot / beta_c)


def fit_velocity_law(data: FlowData, p, beta_c: float, min_fraction: float = 0.05) -> list[VelocityLaw]:
    """Fit c1 .. c4 (eqs. (6.11) .. (6.14)) to the measured flows, numerically (the seed tuned them
    by hand): for each coefficient, min sum (q - c(|x_d|) w)^2 over its branch's rows with
    |w| above ``min_fraction`` of its largest value; for a fixed v_sat the law is linear in
    (slope, c0), so v_sat is searched on a grid and refined with ``optimize.minimize_scalar``
    (variable projection)."""
    q1, q2 = measured_flows(data, p, beta_c)
    speed = np.abs(data.x_dot)
    laws = []
    for q, w in zip((q1, q1, q2, q2), data.w):
        rows = np.abs(w) > min_fraction * np.max(np.abs(w))
        qi, wi, vi = q[rows], w[rows], speed[rows]
        v_max = float(np.max(vi))

        def solve(v_sat):
            d = np.column_stack((np.minimum(vi, v_sat) * wi, wi))
            coef, *_ = np.linalg.lstsq(d, qi, rcond=None)
            r = qi - d @ coef
            return float(r @ r), coef

        grid = np.linspace(0.02 * v_max, v_max, 99)
        costs = [solve(v)[0] for v in grid]
        j = int(np.argmin(costs))
        lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
        v_sat = float(optimize.minimize_scalar(lambda v: solve(v)[0], bounds=(lo, hi), method="bounded",
                                               options={"xatol": 1e-6}).x)
        slope, c0 = solve(v_sat)[1]
        laws.append(VelocityLaw(float(slope), v_sat, float(c0), v_max, v_sat < 0.98 * v_max, int(rows.sum())))
    return laws


def flow_residuals(data: FlowData, p, beta_c: float, c_const, laws) -> dict[str, dict[str, float]]:
    """rms of measured minus modelled flow [m^3/s] per chamber, with the constant coefficients
    ``c_const`` (c1..c4) and with the velocity law ``laws`` (the comparison of Figs. 6.10
    and 6.13), at the same beta_c."""
    q1, q2 = measured_flows(data, p, beta_c)
    speed = np.abs(data.x_dot)
    w1, w2, w3, w4 = data.w
    out = {}
    for name, q, (wa, ia), (wb, ib) in (("chamber 1", q1, (w1, 0), (w2, 1)), ("chamber 2", q2, (w3, 2), (w4, 3))):
        const = q - (c_const[ia] * wa + c_const[ib] * wb)
        law = q - (laws[ia](speed) * wa + laws[ib](speed) * wb)
        out[name] = {"constant": float(np.sqrt(np.mean(const**2))), "velocity_law": float(np.sqrt(np.mean(law**2))),
                     "flow_rms": float(np.sqrt(np.mean(q**2)))}
    return out


# ---------------------------------------------------------------- friction (section 6.2.3, eq. (6.3))


def constant_velocity_segments(t: np.ndarray, x: np.ndarray, force: np.ndarray, u: np.ndarray,
                               settle: float = 0.4, min_samples: int = 50) -> list[tuple[float, float, float]]:
    """(opening [V], velocity [m/s], friction [N]) of each constant-voltage stroke: the
    velocity is the slope of a straight line through the measured positions and the friction
    the mean of ``force`` over the stroke after its first ``settle`` fraction (the transient
    of the valve switch and the frictional memory).  ``force`` is the hydraulic force minus
    the rod's weight: at constant velocity it equals the friction (section 6.2.3)."""
    out = []
    change = np.nonzero(np.diff(u) != 0)[0] + 1
    for a, b in zip(np.concatenate(([0], change)), np.concatenate((change, [len(u)]))):
        a = a + int(settle * (b - a))
        if b - a < min_samples or u[a] == 0:
            continue
        slope = np.polyfit(t[a:b], x[a:b], 1)[0]
        out.append((float(u[a]), float(slope), float(np.mean(force[a:b]))))
    return out


def stribeck(v, f_c_pos, f_s_pos, f_c_neg, f_s_neg, v_s) -> np.ndarray:
    """F_a(v) of eq. (6.3) [N]: sgn(v) (F_c + (F_s - F_c) exp(-|v| / v_s)), levels per sign."""
    v = np.asarray(v, dtype=float)
    return np.where(v >= 0, 1.0, -1.0) * act.stribeck_level(v, v, f_c_pos, f_s_pos, f_c_neg, f_s_neg, v_s)


STRIBECK_PARAMETERS = ("F_c_pos", "F_s_pos", "F_c_neg", "F_s_neg", "v_stribeck")  # the fields of StribeckFit below


@dataclass
class StribeckFit:
    """Eq. (6.3) fitted to (v, F) points by ``optimize.least_squares``."""

    F_c_pos: float  # N
    F_s_pos: float  # N
    F_c_neg: float  # N
    F_s_neg: float  # N
    v_stribeck: float  # m/s
    rel_std: dict[str, float]  # standard error / estimate, from the Jacobian at the optimum
    rms: float  # N
    points: int


def fit_stribeck(v: np.ndarray, force: np.ndarray, min_speed: float = 0.0) -> StribeckFit:
    """Fit eq. (6.3) (Coulomb and static levels per sign, one Stribeck velocity) to the points
    with |v| >= ``min_speed`` [m/s] (below it the rig's stick region is not eq. (6.3))."""
    v, force = np.asarray(v, float), np.asarray(force, float)
    keep = np.abs(v) >= min_speed
    v, force = v[keep], force[keep]
    res = optimize.least_squares(lambda q: stribeck(v, *q) - force, x0=[100.0, 300.0, 100.0, 300.0, 0.01],
                                 bounds=([0, 0, 0, 0, 1e-4], [np.inf, np.inf, np.inf, np.inf, 1.0]), x_scale="jac")
    dof = max(len(v) - len(STRIBECK_PARAMETERS), 1)
    s2 = 2 * res.cost / dof
    try:
        se = np.sqrt(np.diag(s2 * np.linalg.inv(res.jac.T @ res.jac)))
    except np.linalg.LinAlgError:
        se = np.full(len(STRIBECK_PARAMETERS), np.inf)
    return StribeckFit(*map(float, res.x), {n: float(s / abs(x)) for n, s, x in zip(STRIBECK_PARAMETERS, se, res.x)},
                       float(np.sqrt(2 * res.cost / len(v))), len(v))
