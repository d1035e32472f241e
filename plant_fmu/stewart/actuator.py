"""Hydraulic actuator of each Stewart leg: valve, flows, chambers, friction, end stops, the
dead-zone compensation and the controller's inverse actuator model (Vargas (2021), chapter 4;
docs/models/stewart-hydraulics.md and stewart-control.md#dead-zone-compensation).

Per leg: piston position x = L - l_min in [0, c] [m] (c = l_max - l_min), rod velocity
x_d = L_dot [m/s] (positive extending), valve voltage u [V], chamber pressures P1 (cap side,
area A_1) and P2 (rod side, area A_2) [Pa], forces along the leg axis [N], positive extending.
All functions are elementwise over legs (arrays of shape (6,) or any broadcastable shape).
"""

from __future__ import annotations

import numpy as np

from plant_fmu.params import FlowModel, FrictionModel, StewartParams

__all__ = [
    "piston_position",
    "dead_zone",
    "dead_zone_compensation",
    "signed_root",
    "flow_coefficients",
    "flows",
    "chamber_volumes",
    "leak_flow",
    "pressure_rates",
    "hydraulic_force",
    "friction_force",
    "stribeck_friction",
    "stribeck_level",
    "friction_speed_rate",
    "end_stop_force",
    "u_hat",
    "h_hat",
]


def piston_position(L, p: StewartParams):
    """x = L - l_min [m] (0 retracted, c extended)."""
    return np.asarray(L, dtype=float) - p.l_min


# ---------------------------------------------------------------- valve


def dead_zone(u, p: StewartParams):
    """Effective voltage u_e [V] after the valve's dead zone (section 4.3.7, eq. (4.3), Fig. 4.13).

    u_e = md (u - zmd) for u > zmd, me (u + zme) for u < -zme, 0 in between.
    """
    u = np.asarray(u, dtype=float)
    return np.where(u > p.zmd, p.md * (u - p.zmd), np.where(u < -p.zme, p.me * (u + p.zme), 0.0))


def dead_zone_compensation(u_d, p: StewartParams, l_c: float = 0.05):
    """Voltage to command so that the dead zone yields u_d (eq. (4.30)), l_c [V] smoothing band.

    u_d <= -l_c: u_d/me - zme; -l_c <= u_d < 0: ((zme + l_c/me)/l_c) u_d;
    0 <= u_d < l_c: ((zmd + l_c/md)/l_c) u_d; u_d >= l_c: u_d/md + zmd.
    """
    u_d = np.asarray(u_d, dtype=float)
    zmd, zme, md, me = p.zmd, abs(p.zme), p.md, p.me
    l_c = abs(l_c)
    return np.where(
        u_d <= -l_c,
        u_d / me - zme,
        np.where(
            u_d < 0.0,
            ((zme + l_c / me) / l_c) * u_d,
            np.where(u_d < l_c, ((zmd + l_c / md) / l_c) * u_d, u_d / md + zmd),
        ),
    )


def signed_root(dp, dp_laminar):
    """Orifice root dp / (dp^2 + dp_laminar^2)^(1/4) [Pa^0.5].

    Sign-preserving, smooth (linear) around 0, equal to sgn(dp) sqrt|dp| for |dp| >> dp_laminar;
    never NaN when a chamber is above P_s or below P_r.
    """
    dp = np.asarray(dp, dtype=float)
    return dp / np.sqrt(np.sqrt(dp * dp + dp_laminar * dp_laminar))


def flow_coefficients(x_d, p: StewartParams):
    """Flow coefficients c1..c4 [m^3/(s V Pa^0.5)], shape x_d.shape + (4,) (e.g. (6, 4)).

    flow_model 1 (variable, eqs. (6.11) .. (6.14)): c_i = c_slope_i min(|x_d|, c_vsat_i) + c_zero_i;
    flow_model 2 (constant, Table 6.5): c_i = c_const_i.
    """
    x_d = np.asarray(x_d, dtype=float)
    if p.flow_model == FlowModel.CONSTANT:
        return np.broadcast_to(np.asarray(p.c_const), x_d.shape + (4,)).copy()
    v = np.abs(x_d)[..., None]
    return np.asarray(p.c_slope) * np.minimum(v, np.asarray(p.c_vsat)) + np.asarray(p.c_zero)


def flows(u_e, P1, P2, x_d, p: StewartParams):
    """Valve flows into chamber 1 and chamber 2, (q1, q2) [m^3/s] (eqs. (4.9), (4.10)).

    Branches on the sign of the dead-zoned voltage u_e (the inverse model below, as the thesis,
    on the sign of the rod velocity: docs/models/stewart-hydraulics.md#inverse-model):
    u_e >= 0: q1 = c1 u_e root(P_s - P1), q2 = -c3 u_e root(P2 - P_r);
    u_e <  0: q1 = c2 u_e root(P1 - P_r), q2 = -c4 u_e root(P_s - P2).
    """
    u_e = np.asarray(u_e, dtype=float)
    P1 = np.asarray(P1, dtype=float)
    P2 = np.asarray(P2, dtype=float)
    c = flow_coefficients(x_d, p)
    c1, c2, c3, c4 = c[..., 0], c[..., 1], c[..., 2], c[..., 3]
    dl = p.dp_laminar
    pos = u_e >= 0.0
    q1 = u_e * np.where(pos, c1 * signed_root(p.P_s - P1, dl), c2 * signed_root(P1 - p.P_r, dl))  # eq. (4.9)
    q2 = -u_e * np.where(pos, c3 * signed_root(P2 - p.P_r, dl), c4 * signed_root(p.P_s - P2, dl))  # eq. (4.10)
    return q1, q2


# ---------------------------------------------------------------- chambers and force


def chamber_volumes(x, p: StewartParams):
    """(V1, V2) [m^3]: V1 = V_10 + x A_1 (eq. (4.14)), V2 = V_20 + (c - x) A_2 (eq. (4.15))."""
    x = np.asarray(x, dtype=float)
    return p.V_10 + x * p.A_1, p.V_20 + (p.c - x) * p.A_2


def leak_flow(P1, P2, p: StewartParams):
    """Internal leakage across the piston [m^3/s], from chamber 1 into chamber 2:
    q_leak = leak_coefficient (P1 - P2) (docs/models/stewart-hydraulics.md#leakage; the thesis
    has no such term, and the default leak_coefficient = 0 leaves it out)."""
    return p.leak_coefficient * (np.asarray(P1, dtype=float) - np.asarray(P2, dtype=float))


def pressure_rates(u_e, P1, P2, x, x_d, p: StewartParams):
    """(P1_d, P2_d) [Pa/s] (eqs. (4.12) .. (4.17), with the internal leakage q_leak of ``leak_flow``).

    P1_d = beta_c / (V_10 + x A_1) (q1 - A_1 x_d - q_leak),
    P2_d = beta_c / (V_20 + (c - x) A_2) (q2 + A_2 x_d + q_leak).
    """
    x_d = np.asarray(x_d, dtype=float)
    q1, q2 = flows(u_e, P1, P2, x_d, p)
    q_leak = leak_flow(P1, P2, p)
    V1, V2 = chamber_volumes(x, p)
    P1_d = p.beta_c / V1 * (q1 - p.A_1 * x_d - q_leak)  # eqs. (4.12), (4.14), (4.16)
    P2_d = p.beta_c / V2 * (q2 + p.A_2 * x_d + q_leak)  # eqs. (4.13), (4.15), (4.17)
    return P1_d, P2_d


def hydraulic_force(P1, P2, p: StewartParams):
    """F_h = P1 A_1 - P2 A_2 [N] (eq. (4.18)), positive extending."""
    return np.asarray(P1, dtype=float) * p.A_1 - np.asarray(P2, dtype=float) * p.A_2


# ---------------------------------------------------------------- friction and end stops


def friction_force(x_d, p: StewartParams, speed=None):
    """Rod friction F_a [N], same sign as x_d (it enters the leg balance as -F_a).

    friction_model 1 (Stribeck, eq. (6.3)), regularised by tanh(x_d / v_stick) (no true stiction):
      x_d >= 0: (F_c_pos + (F_s_pos - F_c_pos) exp(-s/v_stribeck)) tanh(x_d/v_stick)
      x_d <  0: (F_c_neg + (F_s_neg - F_c_neg) exp(-s/v_stribeck)) tanh(x_d/v_stick)
    with s = ``speed``, the rod speed remembered by the Stribeck level (plant state
    friction_speed, a lag of |x_d| by tau_friction); s = |x_d| when ``speed`` is None
    (memoryless, the steady-state curve).
    model 2 (Coulomb, eq. (6.4)): F_coulomb tanh(x_d/v_stick); model 3 (viscous): b_viscous x_d.
    """
    x_d = np.asarray(x_d, dtype=float)
    model = p.friction_model
    if model == FrictionModel.VISCOUS:
        return p.b_viscous * x_d
    if model == FrictionModel.COULOMB:
        return p.F_coulomb * np.tanh(x_d / p.v_stick)
    s = np.abs(x_d) if speed is None else np.asarray(speed, dtype=float)
    return stribeck_friction(x_d, s, (p.F_c_pos, p.F_s_pos, p.F_c_neg, p.F_s_neg), p.v_stribeck, p.v_stick)


def stribeck_friction(x_d, speed, levels, v_stribeck, v_stick):
    """The Stribeck friction of eq. (6.3) [N] (``friction_force``, model 1) for the ``levels``
    (F_c_pos, F_s_pos, F_c_neg, F_s_neg) [N]: the level at ``speed`` times tanh(x_d / v_stick).

    The one Python form of the curve: the plant's ``friction_force``, stewart-ct's friction
    compensation and the composite law's regressor evaluate it; its C twin is friction.c's
    ``stribeck_friction``, shared by the FMU and the compiled CT tick."""
    return stribeck_level(x_d, speed, *levels, v_stribeck) * np.tanh(x_d / v_stick)


def stribeck_level(x_d, speed, F_c_pos, F_s_pos, F_c_neg, F_s_neg, v_stribeck):
    """The Stribeck level of eq. (6.3) [N] (a magnitude): F_c + (F_s - F_c) exp(-|speed| / v_stribeck)
    with the levels of the sign of x_d (F_c_pos, F_s_pos for x_d >= 0, else F_c_neg, F_s_neg)."""
    e = np.exp(-np.abs(speed) / v_stribeck)
    return np.where(x_d >= 0.0, F_c_pos + (F_s_pos - F_c_pos) * e, F_c_neg + (F_s_neg - F_c_neg) * e)


def friction_speed_rate(x_d, speed, p: StewartParams):
    """d/dt of the speed s remembered by the Stribeck level [m/s^2]: (|x_d| - s) / tau_friction.

    Zero when there is no memory: friction_model is not Stribeck, or tau_friction <= 0.
    """
    x_d = np.asarray(x_d, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if p.friction_model != FrictionModel.STRIBECK or p.tau_friction <= 0.0:
        return np.zeros(np.broadcast(x_d, speed).shape)
    return (np.abs(x_d) - speed) / p.tau_friction


def end_stop_force(x, x_d, p: StewartParams):
    """(F_stop [N], contact [bool]) of the spring-damper end stops at x = 0 and x = c.

    x < 0: k_stop (-x) - d_stop x_d; x > c: -k_stop (x - c) - d_stop x_d; else 0.
    """
    x = np.asarray(x, dtype=float)
    x_d = np.asarray(x_d, dtype=float)
    c = p.c
    below = x < 0.0
    above = x > c
    F = np.where(
        below,
        -p.k_stop * x - p.d_stop * x_d,
        np.where(above, -p.k_stop * (x - c) - p.d_stop * x_d, 0.0),
    )
    return F, below | above


# ---------------------------------------------------------------- inverse actuator model (eqs. (4.20) .. (4.26))


def _f12(P1, P2, x_d, p: StewartParams):
    """f1, f2 of eqs. (4.21), (4.22), branches on the sign of the rod velocity x_d (as the thesis)."""
    P1 = np.asarray(P1, dtype=float)
    P2 = np.asarray(P2, dtype=float)
    x_d = np.asarray(x_d, dtype=float)
    c = flow_coefficients(x_d, p)
    dl = p.dp_laminar
    pos = x_d >= 0.0
    f1 = np.where(pos, c[..., 0] * signed_root(p.P_s - P1, dl), c[..., 1] * signed_root(P1 - p.P_r, dl))
    f2 = -np.where(pos, c[..., 2] * signed_root(P2 - p.P_r, dl), c[..., 3] * signed_root(p.P_s - P2, dl))
    return f1, f2


def u_hat(P1, P2, x, x_d, p: StewartParams):
    """u_hat [N/(s V)] of F_h_dot = u_hat u + h_hat (eq. (4.24)), velocity-dependent c_i.

    u_hat = beta_c (A_1 f1 / V1 - A_2 f2 / V2), f1, f2 from eqs. (4.21), (4.22) (sign of x_d).
    """
    f1, f2 = _f12(P1, P2, x_d, p)
    V1, V2 = chamber_volumes(x, p)
    return p.beta_c * (p.A_1 * f1 / V1 - p.A_2 * f2 / V2)  # eq. (4.24)


def h_hat(x, x_d, p: StewartParams):
    """h_hat [N/s] of F_h_dot = u_hat u + h_hat (eq. (4.25)): -beta_c (A_1^2/V1 + A_2^2/V2) x_d."""
    V1, V2 = chamber_volumes(x, p)
    return -p.beta_c * (p.A_1**2 / V1 + p.A_2**2 / V2) * np.asarray(x_d, dtype=float)  # eq. (4.25)
