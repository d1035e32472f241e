/* StewartHydraulic: the rigid top of a Stewart platform driven by six valve-controlled
 * hydraulic cylinders (docs/models/stewart-dynamics.md and stewart-hydraulics.md; equation,
 * table and section numbers are those of Vargas (2021), chapters 3, 4 and 6).
 *
 * The top is integrated in task space, state X = [p_x, p_y, p_z, alpha, beta, gamma]
 * (base frame, m and rad, R = Rx(alpha) Ry(beta) Rz(gamma)), so no forward kinematics
 * runs inside the FMU (docs/models/stewart-dynamics.md#plant-ode):
 *   (M + m_p J^T J) X_dd = J^T (F_h - F_a - F_g + F_stop) - C X_d - m_p J^T (J_dot X_d) - G
 * Each leg adds two chamber pressures (eqs. (4.12) .. (4.17)), with an internal leakage across
 * the piston that the thesis does not have (leak_coefficient, 0 by default), and, with
 * valve_dynamics, a second-order spool (eq. (4.1)).  Friction: Stribeck with a regularised
 * stick region, F = F_stribeck(v) tanh(v / v_stick) (eq. (6.3); see plant_fmu/README.md for
 * the choice).
 *
 * Test bench (test_bench_leg = N > 0, section 6.2.4, eq. (6.3)): leg N alone is an unloaded
 * vertical piston, m_p x_dd = F_h - F_a - m_p g + F_stop; the other legs are held at rest
 * (their valve inputs are ignored: no oil passes their valves).  The top carries no load and
 * follows the legs kinematically: J X_dd = q_dd - J_dot X_d. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "friction.h"
#include "model.h"
#include "platform.h"

#define P(name) (m->real[VR_##name])
#define AT(name, i) (m->real[VR_##name + (i)])
#define DEG 0.017453292519943295 /* rad per degree */

enum { FLOW_VARIABLE = 1, FLOW_CONSTANT = 2 };
enum { FRICTION_STRIBECK = 1, FRICTION_COULOMB = 2, FRICTION_VISCOUS = 3 };

/* The stiff terms of the last model_evaluate, per leg, for the linearly implicit solver:
 * the rod friction and end stops (stiff in the stick region and in contact) and the oil
 * columns (the 80 Hz mode) with their orifices. */
typedef struct {
    double jac[LEGS][6];    /* J */
    double mass[6][6];      /* M + m_p J^T J (platform) */
    double velocity[LEGS], acceleration[LEGS]; /* rod velocity [m/s] and acceleration [m/s2] */
    double stick[LEGS];     /* slope of the regularised friction at zero velocity [N s/m] */
    double damping[LEGS];   /* -d(leg force)/d(rod velocity) apart from stick: viscous + end-stop [N s/m] */
    double stiffness[LEGS]; /* -d(leg force)/d(piston position): end-stop stiffness [N/m] */
    /* chambers 1 and 2: P rate = bulk (q -+ A v -+ q_leak) (eqs. (4.16), (4.17) and the leak) */
    double bulk[2][LEGS];       /* beta_c / V [Pa/m3] */
    double flow_slope[2][LEGS]; /* d(q -+ q_leak) / d P of the chamber [m3/(s Pa)], <= 0 */
    double coupling[2][LEGS];   /* d q / d v -+ A: volume rate per rod velocity [m2] */
} StiffTerms;

/* W = I - g T, reduced to the six pose-rate components (see model_stiff_prepare). */
typedef struct {
    double g;                   /* step times gamma [s] */
    double lu[6][6];            /* LU factors of the reduced matrix */
    int pivot[6];
    double gain[2][LEGS];       /* 1 / (1 - g d(P rate)/dP) of chambers 1 and 2 */
    double mix[2][2][LEGS];     /* the leak's part of the inverse pressure block (zero without a leak) */
    double mixed_area[2][LEGS]; /* sum_k a_k mix[k][j]: the leak's part of chamber j's area in the leg force [m2] */
    double bench_gain;          /* 1 / (1 + w_N / m_p) of the bench leg N */
} StiffFactor;

struct ModelData {
    double base[LEGS][3]; /* B_i, base frame (eq. (3.1)) */
    double top[LEGS][3];  /* T_i, top frame (eq. (3.2) with theta_t, see stewart-kinematics.md#geometry) */
    double stroke;        /* c = l_max - l_min */
    StiffTerms stiff;     /* of the last model_evaluate */
    StiffFactor w;        /* of the last model_stiff_prepare */
};

size_t model_data_size(void) { return sizeof(ModelData); }

/* ---- small linear algebra ---- */

/* a += J^T diag(weight) J for the leg Jacobian J (rows: legs) and a symmetric a. */
static void add_leg_weights(const double jac[6][6], const double weight[6], double a[6][6]) {
    double wj[6][6];
    int r, i, j;
    for (r = 0; r < 6; r++)
        for (i = 0; i < 6; i++) wj[r][i] = weight[r] * jac[r][i];
    for (i = 0; i < 6; i++)
        for (j = i; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += wj[r][i] * jac[r][j];
            a[i][j] += s;
            a[j][i] = a[i][j];
        }
}

/* Solve a x = b for 6x6 a (a destroyed).  Returns nonzero if a is singular. */
static int solve6(double a[6][6], const double b[6], double x[6]) {
    int pivot[6];
    if (lu6(a, pivot)) return 1;
    lu6_solve(a, pivot, b, x);
    return 0;
}

/* Kinematics (eqs. (3.1) .. (3.32)), the rotational inertia (eq. (3.67)) and lu6: platform.c,
 * shared with the CT controller's compiled tick. */

/* ---- actuator (section 4.3) ---- */

/* Sign-preserving orifice root, linear below dp_laminar so that the flow stays smooth and
 * finite when a chamber passes the supply or return pressure; *slope is its derivative with
 * respect to dp. */
static double orifice_root(double dp, double dp_laminar, double *slope) {
    const double r2 = dp * dp + dp_laminar * dp_laminar, r4 = sqrt(sqrt(r2));
    *slope = (0.5 * dp * dp + dp_laminar * dp_laminar) / (r2 * r4);
    return dp / r4;
}

/* A leg the test bench holds: its valve is ignored. */
static int is_held(const Model *m, int i) { return m->integer[VI_test_bench_leg] > 0 && i != m->integer[VI_test_bench_leg] - 1; }

/* The voltage that opens the valve of leg i: the spool with valve_dynamics, else the input. */
static double valve_input(const Model *m, int i) {
    if (is_held(m, i)) return 0.0;
    return m->boolean[VB_valve_dynamics] ? AT(spool, i) : AT(valve_voltage, i);
}

static double dead_zone(const Model *m, double u) { /* section 4.3.7 */
    if (u > P(zmd)) return P(md) * (u - P(zmd));
    if (u < -P(zme)) return P(me) * (u + P(zme));
    return 0.0;
}

/* Flow coefficient c_(j+1) at rod speed |v| (eqs. (6.11) .. (6.14), Table 6.5), and its slope
 * d c / d|v|. */
static double flow_coefficient(const Model *m, int j, double speed, double *slope) {
    *slope = 0.0;
    if (m->integer[VI_flow_model] == FLOW_CONSTANT) return AT(c_const, j);
    if (speed < AT(c_vsat, j)) *slope = AT(c_slope, j);
    return AT(c_slope, j) * fmin(speed, AT(c_vsat, j)) + AT(c_zero, j);
}

/* Flow into a chamber through its orifice, q = c_(j+1)(|v|) ue root(dp) (eqs. (4.9), (4.10)), with
 * ue the dead-zoned valve voltage as it opens this chamber (chamber 2 takes -ue), v the rod
 * velocity and dp the drop across the orifice, d dp / d P_chamber = dp_dchamber (+-1).
 * Also d q / d P_chamber (<= 0) and d q / d v. */
static double orifice_flow(const Model *m, int j, double ue, double v, double dp, double dp_dchamber,
                           double *dq_dp, double *dq_dv) {
    double dc, root_slope;
    const double cu = flow_coefficient(m, j, fabs(v), &dc) * ue;
    const double root = orifice_root(dp, P(dp_laminar), &root_slope);
    *dq_dp = cu * root_slope * dp_dchamber;
    *dq_dv = (v > 0.0 ? dc : v < 0.0 ? -dc : 0.0) * ue * root;
    return cu * root;
}

/* Friction on rod i at rod velocity v (eqs. (6.3), (6.4)).  The Stribeck level is taken at the
 * remembered speed friction_speed[i], which lags |v| by tau_friction (frictional memory),
 * so that the falling branch cannot feed the 80 Hz oil-column mode.  The slope is
 * dF/dv = stick sech^2(v / v_stick) + viscous.  The Stribeck curve is friction.c's, shared with
 * the CT controller. */
static double friction(Model *m, int i, double v, double *stick, double *viscous) {
    AT(der_friction_speed, i) = 0.0;
    *stick = *viscous = 0.0;
    switch (m->integer[VI_friction_model]) {
    case FRICTION_COULOMB:
        *stick = P(F_coulomb) / P(v_stick);
        return P(F_coulomb) * tanh(v / P(v_stick));
    case FRICTION_VISCOUS:
        *viscous = P(b_viscous);
        return P(b_viscous) * v;
    default: {
        const StribeckLevels levels = {P(F_c_pos), P(F_s_pos), P(F_c_neg), P(F_s_neg)};
        double level;
        const double F = stribeck_friction(v, AT(friction_speed, i), &levels, P(v_stribeck), P(v_stick), &level);
        AT(der_friction_speed, i) = (fabs(v) - AT(friction_speed, i)) / P(tau_friction);
        *stick = level / P(v_stick);
        return F;
    }
    }
}

/* ---- single-actuator test bench ---- */

static int bench_leg(const Model *m) { return m->integer[VI_test_bench_leg]; }

/* Leg accelerations of the bench: leg N moves under its leg force (gravity already along
 * the rod), every other leg is held; X_dd then follows from J X_dd = q_dd - J_dot X_d. */
static int bench_acceleration(Model *m, const Kinematics *k, const double leg_force[LEGS]) {
    double jac[6][6], rhs[6];
    int i, j;
    for (i = 0; i < LEGS; i++) {
        const double q_dd = (i == bench_leg(m) - 1) ? leg_force[i] / P(m_p) : 0.0;
        for (j = 0; j < 6; j++) jac[i][j] = k->jac[i][j];
        rhs[i] = q_dd - k->jdot_xdot[i];
    }
    return solve6(jac, rhs, &AT(pose_acceleration, 0));
}

/* ---- FMI model interface ---- */

static int reject(Model *m, unsigned vr, const char *rule) {
    snprintf(m->message, MESSAGE_SIZE, "%s = %g %s", REAL_NAME[vr], m->real[vr], rule);
    return 1;
}

/* Mass of the top without the payload step: m + payload_mass (both read at each call, as
 * payload_mass is tunable). */
static double resting_mass(const Model *m) { return P(m) + P(payload_mass); }

/* Mass of the top at the model's time: resting_mass, and payload_step_mass from
 * payload_step_time on. */
static double top_mass(const Model *m) {
    const double mass = resting_mass(m);
    return m->time >= P(payload_step_time) ? mass + P(payload_step_mass) : mass;
}

static void setup(Model *m) {
    ModelData *d = m->data;
    const double tb = P(theta_b) * DEG, tt = P(theta_t) * DEG;
    int i;
    for (i = 0; i < LEGS; i++) {
        const int n = i + 1; /* 1-based leg number of the seed */
        const double eta = (n % 2) ? 60.0 * DEG * (n - 1) + tb : 60.0 * DEG * n - tb;  /* eq. (3.1) */
        const double lam = (n % 2) ? 60.0 * DEG * n - tt : 60.0 * DEG * (n - 1) + tt;  /* eq. (3.2) with theta_t */
        d->base[i][0] = P(r_b) * cos(eta);
        d->base[i][1] = P(r_b) * sin(eta);
        d->base[i][2] = P(z_b);
        d->top[i][0] = P(r_t) * cos(lam);
        d->top[i][1] = P(r_t) * sin(lam);
        d->top[i][2] = -P(z_t);
    }
    d->stroke = P(l_max) - P(l_min);
}

/* Leg forces f that hold the top at rest in pose X: J^T (f - F_g) = G (eq. (5.14)). */
static int static_leg_forces(Model *m, const double X[6], double f[LEGS]) {
    const ModelData *d = m->data;
    const double zero[6] = {0};
    double jt[6][6], rhs[6] = {0, 0, 0, 0, 0, 0};
    Kinematics k;
    int i, j;
    platform_kinematics(d->base, d->top, X, zero, &k);
    if (bench_leg(m) > 0) { /* every piston holds its own rod, vertical */
        for (i = 0; i < LEGS; i++) f[i] = P(m_p) * P(g);
        return 0;
    }
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++) jt[i][j] = k.jac[j][i];
    rhs[2] = resting_mass(m) * P(g);
    if (solve6(jt, rhs, f)) return 1;
    for (i = 0; i < LEGS; i++) f[i] += P(m_p) * P(g) * k.up[i];
    return 0;
}

int model_check_parameters(Model *m) {
    const ModelData *d = m->data;
    double f[LEGS];
    Kinematics k;
    const double zero[6] = {0};
    int i;
    static const unsigned positive[] = {VR_r_b, VR_r_t, VR_l_min, VR_m, VR_I_x, VR_I_y, VR_I_z, VR_A_1, VR_A_2,
                                        VR_V_10, VR_V_20, VR_beta_c, VR_dp_laminar, VR_md, VR_me, VR_omega_v,
                                        VR_xi_v, VR_v_stribeck, VR_v_stick, VR_tau_friction, VR_k_stop,
                                        VR_stick_tolerance};
    static const unsigned non_negative[] = {VR_payload_mass, VR_payload_step_mass, VR_payload_step_time, VR_g,
                                            VR_m_p, VR_P_r, VR_zmd, VR_zme, VR_F_c_pos, VR_F_s_pos, VR_F_c_neg,
                                            VR_F_s_neg, VR_F_coulomb, VR_b_viscous, VR_d_stop, VR_stick_band,
                                            VR_leak_coefficient};
    for (i = 0; i < (int)(sizeof positive / sizeof *positive); i++)
        if (!(m->real[positive[i]] > 0.0)) return reject(m, positive[i], "must be positive");
    for (i = 0; i < (int)(sizeof non_negative / sizeof *non_negative); i++)
        if (!(m->real[non_negative[i]] >= 0.0)) return reject(m, non_negative[i], "must not be negative");
    for (i = 0; i < 4; i++) {
        if (!(AT(c_const, i) > 0.0)) return reject(m, VR_c_const + i, "must be positive");
        if (!(AT(c_slope, i) >= 0.0)) return reject(m, VR_c_slope + i, "must not be negative");
        if (!(AT(c_vsat, i) > 0.0)) return reject(m, VR_c_vsat + i, "must be positive");
        if (!(AT(c_zero, i) > 0.0)) return reject(m, VR_c_zero + i, "must be positive");
    }
    if (!(P(l_max) > P(l_min))) return reject(m, VR_l_max, "must be greater than l_min");
    if (!(P(P_s) > P(P_r))) return reject(m, VR_P_s, "must be greater than the return pressure P_r");
    if (m->integer[VI_flow_model] != FLOW_VARIABLE && m->integer[VI_flow_model] != FLOW_CONSTANT) {
        snprintf(m->message, MESSAGE_SIZE, "flow_model = %d must be 1 (variable) or 2 (constant)",
                 m->integer[VI_flow_model]);
        return 1;
    }
    if (m->integer[VI_friction_model] < FRICTION_STRIBECK || m->integer[VI_friction_model] > FRICTION_VISCOUS) {
        snprintf(m->message, MESSAGE_SIZE, "friction_model = %d must be 1 (stribeck), 2 (coulomb) or 3 (viscous)",
                 m->integer[VI_friction_model]);
        return 1;
    }
    if (bench_leg(m) < 0 || bench_leg(m) > LEGS) {
        snprintf(m->message, MESSAGE_SIZE, "test_bench_leg = %d must be 0 (the platform) or a leg 1..6",
                 bench_leg(m));
        return 1;
    }
    if (!(P(P2_start) >= P(P_r) && P(P2_start) <= P(P_s)))
        return reject(m, VR_P2_start, "must lie between P_r and P_s");
    setup(m);
    platform_kinematics(d->base, d->top, &AT(pose_start, 0), zero, &k);
    for (i = 0; i < LEGS; i++) {
        if (k.length[i] < P(l_min) || k.length[i] > P(l_max)) {
            snprintf(m->message, MESSAGE_SIZE, "pose_start puts leg %d at %.4f m, outside [l_min, l_max]", i + 1,
                     k.length[i]);
            return 1;
        }
    }
    if (static_leg_forces(m, &AT(pose_start, 0), f)) {
        snprintf(m->message, MESSAGE_SIZE, "pose_start is a singular pose (det J = 0)");
        return 1;
    }
    for (i = 0; i < LEGS; i++) {
        const double p1 = (f[i] + P(P2_start) * P(A_2)) / P(A_1);
        if (p1 > P(P_s) || p1 < P(P_r)) {
            snprintf(m->message, MESSAGE_SIZE,
                     "payload_mass = %g: leg %d would need %.1f bar in chamber 1 to hold the top, outside [P_r, P_s]",
                     P(payload_mass), i + 1, p1 / 1e5);
            return 1;
        }
    }
    return 0;
}

/* Initial state: pose_start at rest, chamber 2 at P2_start, chamber 1 at the pressure
 * that holds the top (static equilibrium, friction zero at rest), spool centred. */
void model_initialize(Model *m) {
    double f[LEGS];
    int i;
    static_leg_forces(m, &AT(pose_start, 0), f);
    for (i = 0; i < 6; i++) {
        AT(pose, i) = AT(pose_start, i);
        AT(pose_rate, i) = 0.0;
        AT(P2, i) = P(P2_start);
        AT(P1, i) = (f[i] + P(P2_start) * P(A_2)) / P(A_1);
        AT(spool, i) = 0.0;
        AT(spool_rate, i) = 0.0;
        AT(friction_speed, i) = 0.0;
    }
}

static int finite_derivatives(Model *m) {
    int i;
    for (i = 0; i < 6; i++) {
        if (!isfinite(AT(pose_acceleration, i)) || !isfinite(AT(der_P1, i)) || !isfinite(AT(der_P2, i))) {
            snprintf(m->message, MESSAGE_SIZE, "the state derivative of leg %d is not finite at t = %g s", i + 1,
                     m->time);
            return 1;
        }
    }
    return 0;
}

/* Rod accelerations L_dd = J X_dd + J_dot X_d, kept for the stiff terms. */
static void keep_leg_accelerations(Model *m, const Kinematics *k) {
    int i, j;
    for (i = 0; i < LEGS; i++) {
        double a = k->jdot_xdot[i];
        for (j = 0; j < 6; j++) a += k->jac[i][j] * AT(pose_acceleration, j);
        m->data->stiff.acceleration[i] = a;
    }
}

int model_evaluate(Model *m) {
    ModelData *d = m->data;
    StiffTerms *st = &d->stiff;
    const double *X = &AT(pose, 0), *Xd = &AT(pose_rate, 0);
    const double c = d->stroke;
    double leg_force[LEGS], rod_mass[LEGS], a[6][6], rhs[6], mr[3][3], db[3][3], dg[3][3], mw[3], dbw[3], dgw[3];
    const double *w = &Xd[3];
    Kinematics k;
    int i, j, r;

    platform_kinematics(d->base, d->top, X, Xd, &k);
    memcpy(st->jac, k.jac, sizeof st->jac);
    for (i = 0; i < LEGS; i++) {
        const double x = k.length[i] - P(l_min), v = k.rate[i];
        const int held = is_held(m, i);
        const double ue = dead_zone(m, valve_input(m, i));
        const double v1 = P(V_10) + x * P(A_1), v2 = P(V_20) + (c - x) * P(A_2); /* eqs. (4.14), (4.15) */
        /* internal leakage across the piston, chamber 1 -> 2 (docs/models/stewart-hydraulics.md#leakage) */
        const double q_leak = P(leak_coefficient) * (AT(P1, i) - AT(P2, i));
        const int contact = x < 0.0 || x > c;
        double q1, q2, dq1_dv, dq2_dv, viscous, stop = 0.0;
        if (ue >= 0.0) { /* eqs. (4.9), (4.10): P_s -> chamber 1, chamber 2 -> P_r */
            q1 = orifice_flow(m, 0, ue, v, P(P_s) - AT(P1, i), -1.0, &st->flow_slope[0][i], &dq1_dv);
            q2 = orifice_flow(m, 2, -ue, v, AT(P2, i) - P(P_r), 1.0, &st->flow_slope[1][i], &dq2_dv);
        } else { /* chamber 1 -> P_r, P_s -> chamber 2 */
            q1 = orifice_flow(m, 1, ue, v, AT(P1, i) - P(P_r), 1.0, &st->flow_slope[0][i], &dq1_dv);
            q2 = orifice_flow(m, 3, -ue, v, P(P_s) - AT(P2, i), -1.0, &st->flow_slope[1][i], &dq2_dv);
        }
        AT(der_P1, i) = P(beta_c) / v1 * (q1 - P(A_1) * v - q_leak);  /* eqs. (4.12), (4.16) */
        AT(der_P2, i) = P(beta_c) / v2 * (q2 + P(A_2) * v + q_leak);  /* eqs. (4.13), (4.17) */
        st->flow_slope[0][i] -= P(leak_coefficient);
        st->flow_slope[1][i] -= P(leak_coefficient);
        if (x < 0.0) stop = -P(k_stop) * x - P(d_stop) * v;
        if (x > c) stop = -P(k_stop) * (x - c) - P(d_stop) * v;
        AT(hydraulic_force, i) = AT(P1, i) * P(A_1) - AT(P2, i) * P(A_2); /* eq. (4.18) */
        AT(friction_force, i) = friction(m, i, v, &st->stick[i], &viscous);
        AT(end_stop, i) = contact ? 1.0 : 0.0;
        st->velocity[i] = v;
        st->damping[i] = viscous + (contact ? P(d_stop) : 0.0);
        st->stiffness[i] = contact ? P(k_stop) : 0.0;
        st->bulk[0][i] = P(beta_c) / v1;
        st->bulk[1][i] = P(beta_c) / v2;
        st->coupling[0][i] = dq1_dv - P(A_1);
        st->coupling[1][i] = dq2_dv + P(A_2);
        AT(leg_length, i) = k.length[i];
        AT(leg_velocity, i) = v;
        leg_force[i] = AT(hydraulic_force, i) - AT(friction_force, i) -
                       P(m_p) * P(g) * (bench_leg(m) > 0 ? 1.0 : k.up[i]) + stop;
        if (m->boolean[VB_valve_dynamics] && !held) { /* eq. (4.1) with K_v = 1 V/V */
            AT(spool_acceleration, i) = P(omega_v) * P(omega_v) * (AT(valve_voltage, i) - AT(spool, i)) -
                                        2.0 * P(xi_v) * P(omega_v) * AT(spool_rate, i);
        } else {
            AT(spool_acceleration, i) = 0.0;
        }
    }

    if (bench_leg(m) > 0) {
        if (bench_acceleration(m, &k, leg_force)) {
            snprintf(m->message, MESSAGE_SIZE, "singular Jacobian on the test bench at t = %g s", m->time);
            return 1;
        }
        keep_leg_accelerations(m, &k);
        return finite_derivatives(m);
    }

    /* a = M + m_p J^T J;  rhs = J^T (leg force - m_p J_dot X_d) - C X_d - G */
    platform_rotational_inertia(P(I_x), P(I_y), P(I_z), X[4], X[5], mr, db, dg);
    for (i = 0; i < 6; i++) {
        double s = 0.0;
        for (j = 0; j < 6; j++) a[i][j] = 0.0;
        for (r = 0; r < LEGS; r++) s += k.jac[r][i] * (leg_force[r] - P(m_p) * k.jdot_xdot[r]);
        rhs[i] = s;
        rod_mass[i] = P(m_p);
    }
    for (i = 0; i < 3; i++) {
        a[i][i] = top_mass(m);
        for (j = 0; j < 3; j++) a[3 + i][3 + j] = mr[i][j];
    }
    add_leg_weights(k.jac, rod_mass, a);
    rhs[2] -= top_mass(m) * P(g);
    /* C X_d = M_dot X_d - 1/2 d(X_d^T M X_d)/dX, from the Christoffel symbols (eqs. (3.51), (3.52)) */
    mat3_vec(db, w, dbw);
    mat3_vec(dg, w, dgw);
    for (i = 0; i < 3; i++) mw[i] = dbw[i] * w[1] + dgw[i] * w[2];
    rhs[3] -= mw[0];
    rhs[4] -= mw[1] - 0.5 * dot3(w, dbw);
    rhs[5] -= mw[2] - 0.5 * dot3(w, dgw);

    memcpy(st->mass, a, sizeof st->mass);
    if (solve6(a, rhs, &AT(pose_acceleration, 0))) {
        snprintf(m->message, MESSAGE_SIZE, "singular mass matrix at t = %g s", m->time);
        return 1;
    }
    keep_leg_accelerations(m, &k);
    return finite_derivatives(m);
}

/* ---- the stiff terms for the linearly implicit solver ---- */

/* T, the Jacobian of the stiff terms, lives in leg space.  With the leg force f_i (rod
 * friction, end stop, hydraulic force A_1 P1 - A_2 P2, eq. (4.18)), piston position x_i and rod
 * velocity v_i = (J X_d)_i of the last evaluation, and chamber k = 1, 2 with area
 * a_1 = A_1, a_2 = -A_2 in the leg force:
 *   df/dx = -stiffness, df/dv = -damping, df/dP_k = a_k,
 *   d(P_k rate)/dP_k = bulk_k flow_slope_k, d(P_k rate)/dv = bulk_k coupling_k (eqs. (4.16), (4.17)),
 *   d(P_k rate)/dP_l = bulk_k leak_coefficient for the other chamber l (the leak),
 * the pose acceleration is (M + m_p J^T J)^-1 J^T f (platform) or J^-1 e_N f_N / m_p (bench
 * leg N), and the friction memory (-1 / tau_friction) and the spool (eq. (4.1)) are linear.
 * A leg's two pressures form the block W_P = [[d_1, -c_1], [-c_2, d_2]] of W, with
 * d_k = 1 - g bulk_k flow_slope_k and c_k = g bulk_k leak_coefficient; its inverse is
 * diag(gain) + mix, gain_k = 1 / d_k and mix = [[c_1 c_2 gain_1, c_1], [c_2, c_1 c_2 gain_2]]
 * / (d_1 d_2 - c_1 c_2), which is zero without a leak.  Eliminating pose, pressures, memory
 * and spool from W k = r leaves six equations for the pose-rate part k_v, with each
 * chamber's area as the pressures pass it on, e_j = a_j gain_j + mixed_area_j
 * (mixed_area_j = sum_k a_k mix_kj), and the leg weights and loads
 *   w_i = g damping + g^2 stiffness - g^2 sum_j e_j bulk_j coupling_j,
 *   s_i = -g stiffness (J r_x)_i + g sum_j e_j r_P_j:
 *   platform: (M + m_p J^T J + J^T diag(w) J) k_v = (M + m_p J^T J) r_v + J^T s,
 *   bench:    J k_v = y, y_i = (J r_v)_i for a held leg, y_N = ((J r_v)_N + s_N / m_p) bench_gain;
 * then k_x = r_x + g k_v and k_P = (diag(gain) + mix) (r_P + g bulk coupling (J k_v)).
 * The leak's terms are added apart (mix, mixed_area), so that without a leak every number
 * is the one of the chambers alone. */

/* The velocity of rod i nearest zero on the step ahead, along v + a t, 0 <= t <= step_size [m/s]. */
static double nearest_velocity(const Model *m, int i) {
    const StiffTerms *st = &m->data->stiff;
    const double v0 = st->velocity[i], v1 = v0 + st->acceleration[i] * P(step_size);
    return (v0 > 0.0) != (v1 > 0.0) ? 0.0 : fabs(v0) < fabs(v1) ? v0 : v1;
}

/* The slope of the regularised friction of rod i where it is steepest on the step ahead (at
 * its nearest_velocity).  A rod that slips into its stick region within the step is then
 * treated as stiff from the step's start. */
static double stick_slope(const Model *m, int i) {
    const double t = tanh(nearest_velocity(m, i) / P(v_stick));
    return m->data->stiff.stick[i] * (1.0 - t * t);
}

/* tolerance, and stick_tolerance for the chamber pressures and the friction memory of a leg
 * whose rod comes within stick_band of rest on the step ahead: where a rod sticks, its
 * pressures build until it breaks away, and their error sets the breakaway's time (against
 * RK4 at 1e-5 s, CT on Trajectory 1: 0.108 bar with tolerance alone, 0.025 bar so; see
 * plant_fmu/README.md). */
void model_tolerances(const Model *m, double tolerance[N_STATES]) {
    int i;
    for (i = 0; i < N_STATES; i++) tolerance[i] = P(tolerance);
    for (i = 0; i < LEGS; i++)
        if (fabs(nearest_velocity(m, i)) < P(stick_band))
            tolerance[STATE_P1 + i] = tolerance[STATE_P2 + i] = tolerance[STATE_friction_speed + i] = P(stick_tolerance);
}

int model_stiff_prepare(Model *m, double g) {
    ModelData *d = m->data;
    const StiffTerms *st = &d->stiff;
    StiffFactor *w = &d->w;
    const double area[2] = {P(A_1), -P(A_2)};
    double weight[LEGS];
    int i, j, k;
    w->g = g;
    for (i = 0; i < LEGS; i++) {
        double diagonal[2], cross[2], det;
        weight[i] = g * (st->damping[i] + stick_slope(m, i)) + g * g * st->stiffness[i];
        for (k = 0; k < 2; k++) {
            diagonal[k] = 1.0 - g * st->bulk[k][i] * st->flow_slope[k][i];
            cross[k] = g * st->bulk[k][i] * P(leak_coefficient);
            w->gain[k][i] = 1.0 / diagonal[k];
            weight[i] -= g * g * area[k] * st->bulk[k][i] * st->coupling[k][i] * w->gain[k][i];
        }
        det = diagonal[0] * diagonal[1] - cross[0] * cross[1]; /* >= 1 + c_1 + c_2, as d_k >= 1 + c_k */
        w->mix[0][0][i] = cross[0] * cross[1] * w->gain[0][i] / det;
        w->mix[0][1][i] = cross[0] / det;
        w->mix[1][0][i] = cross[1] / det;
        w->mix[1][1][i] = cross[0] * cross[1] * w->gain[1][i] / det;
        for (j = 0; j < 2; j++) {
            w->mixed_area[j][i] = area[0] * w->mix[0][j][i] + area[1] * w->mix[1][j][i];
            weight[i] -= g * g * w->mixed_area[j][i] * st->bulk[j][i] * st->coupling[j][i];
        }
    }
    if (bench_leg(m) > 0) {
        memcpy(w->lu, st->jac, sizeof w->lu);
        w->bench_gain = 1.0 / (1.0 + weight[bench_leg(m) - 1] / P(m_p));
    } else {
        memcpy(w->lu, st->mass, sizeof w->lu);
        add_leg_weights(st->jac, weight, w->lu);
    }
    if (lu6(w->lu, w->pivot)) {
        snprintf(m->message, MESSAGE_SIZE, "singular implicit solver matrix at t = %g s", m->time);
        return 1;
    }
    return 0;
}

void model_stiff_solve(const Model *m, const double r[N_STATES], double x[N_STATES]) {
    const ModelData *d = m->data;
    const StiffTerms *st = &d->stiff;
    const StiffFactor *w = &d->w;
    const double g = w->g, area[2] = {P(A_1), -P(A_2)};
    const double *rx = r + STATE_pose, *rv = r + STATE_pose_rate, *rp[2] = {r + STATE_P1, r + STATE_P2};
    double s[LEGS], b[6], jkv[LEGS], *kv = x + STATE_pose_rate, *kp[2] = {x + STATE_P1, x + STATE_P2};
    const int bench = bench_leg(m);
    int i, j, k;
    memcpy(x, r, N_STATES * sizeof *x); /* the terms outside T: explicit */
    for (i = 0; i < LEGS; i++) {
        double jrx = 0.0;
        for (j = 0; j < 6; j++) jrx += st->jac[i][j] * rx[j];
        s[i] = -g * st->stiffness[i] * jrx;
        for (k = 0; k < 2; k++) s[i] += g * area[k] * w->gain[k][i] * rp[k][i];
        for (k = 0; k < 2; k++) s[i] += g * w->mixed_area[k][i] * rp[k][i];
    }
    for (i = 0; i < 6; i++) {
        b[i] = 0.0;
        if (bench > 0)
            for (j = 0; j < 6; j++) b[i] += st->jac[i][j] * rv[j];
        else
            for (j = 0; j < 6; j++) b[i] += st->mass[i][j] * rv[j] + st->jac[j][i] * s[j];
    }
    if (bench > 0) b[bench - 1] = (b[bench - 1] + s[bench - 1] / P(m_p)) * w->bench_gain;
    lu6_solve(w->lu, w->pivot, b, kv);
    for (i = 0; i < LEGS; i++) {
        jkv[i] = 0.0;
        for (j = 0; j < 6; j++) jkv[i] += st->jac[i][j] * kv[j];
    }
    for (i = 0; i < 6; i++) {
        double bp[2];
        x[STATE_pose + i] = rx[i] + g * kv[i];
        for (k = 0; k < 2; k++) bp[k] = rp[k][i] + g * st->bulk[k][i] * st->coupling[k][i] * jkv[i];
        for (k = 0; k < 2; k++) kp[k][i] = w->gain[k][i] * bp[k] + (w->mix[k][0][i] * bp[0] + w->mix[k][1][i] * bp[1]);
        if (m->integer[VI_friction_model] == FRICTION_STRIBECK)
            x[STATE_friction_speed + i] = r[STATE_friction_speed + i] / (1.0 + g / P(tau_friction));
    }
    if (m->boolean[VB_valve_dynamics]) { /* spool'' = omega_v^2 (u - spool) - 2 xi_v omega_v spool' (eq. (4.1)) */
        const double om = P(omega_v), denominator = 1.0 + 2.0 * g * P(xi_v) * om + g * g * om * om;
        for (i = 0; i < LEGS; i++) {
            if (bench > 0 && i != bench - 1) continue; /* a held bench leg: no spool dynamics */
            x[STATE_spool_rate + i] = (r[STATE_spool_rate + i] - g * om * om * r[STATE_spool + i]) / denominator;
            x[STATE_spool + i] = r[STATE_spool + i] + g * x[STATE_spool_rate + i];
        }
    }
}

/* Where the equations have a kink or a jump, per leg: the rod velocity (|v| in the flow
 * coefficients, the friction branch), the piston at either end stop, the rod speed at the
 * saturation of the two flow coefficients in use, and, with valve_dynamics, the spool at the
 * edges of the dead zone. */
int model_switches(const Model *m, double z[MAX_SWITCHES]) {
    const ModelData *d = m->data;
    int i, n = 0;
    for (i = 0; i < LEGS; i++) {
        const double v = AT(leg_velocity, i), x = AT(leg_length, i) - P(l_min);
        z[n++] = v;
        z[n++] = x;
        z[n++] = x - d->stroke;
        if (m->integer[VI_flow_model] == FLOW_VARIABLE) {
            const int extending = dead_zone(m, valve_input(m, i)) >= 0.0;
            z[n++] = fabs(v) - AT(c_vsat, extending ? 0 : 1);
            z[n++] = fabs(v) - AT(c_vsat, extending ? 2 : 3);
        }
        if (m->boolean[VB_valve_dynamics] && !is_held(m, i)) {
            z[n++] = AT(spool, i) - P(zmd);
            z[n++] = AT(spool, i) + P(zme);
        }
    }
    return n;
}

/* The payload step is the one time event: the top's mass jumps at payload_step_time. */
double model_time_event(const Model *m) {
    return P(payload_step_mass) != 0.0 && m->time < P(payload_step_time) ? P(payload_step_time) : INFINITY;
}
