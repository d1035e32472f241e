/* StewartHydraulic: the rigid top of a Stewart platform driven by six valve-controlled
 * hydraulic cylinders (SPEC sections 2.1-2.3, Stewart seed chapters 3 and 4).
 *
 * The top is integrated in task space, state X = [p_x, p_y, p_z, alpha, beta, gamma]
 * (base frame, m and rad, R = Rx(alpha) Ry(beta) Rz(gamma)), so no forward kinematics
 * runs inside the FMU (SPEC 2.2):
 *   (M + m_p J^T J) X_dd = J^T (F_h - F_a - F_g + F_stop) - C X_d - m_p J^T (J_dot X_d) - G
 * Each leg adds two chamber pressures (S-4.12..S-4.17) and, with valve_dynamics, a
 * second-order spool (S-4.1).  Friction: Stribeck with a regularised stick region,
 * F = F_stribeck(v) tanh(v / v_stick) (S-6.3; see plant_fmu/README.md for the choice).
 *
 * Test bench (test_bench_leg = N > 0, S-6.2.4, S-6.3): leg N alone is an unloaded vertical
 * piston, m_p x_dd = F_h - F_a - m_p g + F_stop; the other legs are held at rest (their valve
 * inputs are ignored, so their chambers stay sealed).  The top carries no load and follows
 * the legs kinematically: J X_dd = q_dd - J_dot X_d. */
#include <math.h>
#include <stdio.h>

#include "model.h"

#define LEGS 6
#define P(name) (m->real[VR_##name])
#define AT(name, i) (m->real[VR_##name + (i)])
#define DEG 0.017453292519943295 /* rad per degree */

enum { FLOW_VARIABLE = 1, FLOW_CONSTANT = 2 };
enum { FRICTION_STRIBECK = 1, FRICTION_COULOMB = 2, FRICTION_VISCOUS = 3 };

struct ModelData {
    double base[LEGS][3]; /* B_i, base frame (S-3.1) */
    double top[LEGS][3];  /* T_i, top frame (S-3.2 with erratum, SPEC 7) */
    double mass;          /* m + payload_mass */
    double stroke;        /* c = l_max - l_min */
};

size_t model_data_size(void) { return sizeof(ModelData); }

/* ---- small linear algebra ---- */

static void mat3_mul(const double a[3][3], const double b[3][3], double out[3][3]) {
    int i, j;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) out[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
}

static void mat3_mul3(const double a[3][3], const double b[3][3], const double c[3][3], double out[3][3]) {
    double ab[3][3];
    mat3_mul(a, b, ab);
    mat3_mul(ab, c, out);
}

static void mat3_vec(const double a[3][3], const double v[3], double out[3]) {
    int i;
    for (i = 0; i < 3; i++) out[i] = a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2];
}

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* Solve a x = b for 6x6 a by Gaussian elimination with partial pivoting (a, b destroyed).
 * Returns nonzero if a is singular. */
static int solve6(double a[6][6], double b[6], double x[6]) {
    int i, j, k, p;
    for (k = 0; k < 6; k++) {
        p = k;
        for (i = k + 1; i < 6; i++)
            if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0.0) return 1;
        if (p != k) {
            double t;
            for (j = 0; j < 6; j++) {
                t = a[k][j];
                a[k][j] = a[p][j];
                a[p][j] = t;
            }
            t = b[k];
            b[k] = b[p];
            b[p] = t;
        }
        for (i = k + 1; i < 6; i++) {
            const double f = a[i][k] / a[k][k];
            for (j = k; j < 6; j++) a[i][j] -= f * a[k][j];
            b[i] -= f * b[k];
        }
    }
    for (i = 5; i >= 0; i--) {
        double s = b[i];
        for (j = i + 1; j < 6; j++) s -= a[i][j] * x[j];
        x[i] = s / a[i][i];
    }
    return 0;
}

/* ---- kinematics (S-3.1..S-3.32) ---- */

typedef struct {
    double jac[LEGS][6];     /* J: q_dot = J X_dot */
    double length[LEGS];     /* L_i */
    double rate[LEGS];       /* L_i dot = J X_dot */
    double jdot_xdot[LEGS];  /* J_dot X_dot: leg acceleration at X_dd = 0 */
    double up[LEGS];         /* u_i,z: vertical direction cosine of each leg */
} Kinematics;

/* Elementary rotation about `axis` (0 x, 1 y, 2 z) by angle a, and its first and second
 * derivatives with respect to a. */
static void rotations(double a, int axis, double rx[3][3], double drx[3][3], double ddrx[3][3]) {
    const double c = cos(a), s = sin(a);
    int i, j;
    const int p = (axis + 1) % 3, q = (axis + 2) % 3;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) rx[i][j] = drx[i][j] = ddrx[i][j] = 0.0;
    rx[axis][axis] = 1.0;
    rx[p][p] = c;
    rx[p][q] = -s;
    rx[q][p] = s;
    rx[q][q] = c;
    drx[p][p] = -s;
    drx[p][q] = -c;
    drx[q][p] = c;
    drx[q][q] = -s;
    ddrx[p][p] = -c;
    ddrx[p][q] = s;
    ddrx[q][p] = -s;
    ddrx[q][q] = -c;
}

static void kinematics(const ModelData *d, const double X[6], const double Xd[6], Kinematics *k) {
    double rx[3][3], ry[3][3], rz[3][3], drx[3][3], dry[3][3], drz[3][3], ddrx[3][3], ddry[3][3], ddrz[3][3];
    double R[3][3], Ra[3][3], Rb[3][3], Rg[3][3], Rquad[3][3], t1[3][3], t2[3][3], t3[3][3];
    const double wa = Xd[3], wb = Xd[4], wg = Xd[5];
    int i, r, c;
    rotations(X[3], 0, rx, drx, ddrx);
    rotations(X[4], 1, ry, dry, ddry);
    rotations(X[5], 2, rz, drz, ddrz);
    mat3_mul3(rx, ry, rz, R);
    mat3_mul3(drx, ry, rz, Ra);
    mat3_mul3(rx, dry, rz, Rb);
    mat3_mul3(rx, ry, drz, Rg);
    /* R_ddot at zero angular accelerations: sum_jk (d2R / dth_j dth_k) w_j w_k */
    mat3_mul3(ddrx, ry, rz, t1);
    mat3_mul3(rx, ddry, rz, t2);
    mat3_mul3(rx, ry, ddrz, t3);
    for (r = 0; r < 3; r++)
        for (c = 0; c < 3; c++) Rquad[r][c] = t1[r][c] * wa * wa + t2[r][c] * wb * wb + t3[r][c] * wg * wg;
    mat3_mul3(drx, dry, rz, t1);
    mat3_mul3(drx, ry, drz, t2);
    mat3_mul3(rx, dry, drz, t3);
    for (r = 0; r < 3; r++)
        for (c = 0; c < 3; c++)
            Rquad[r][c] += 2.0 * (t1[r][c] * wa * wb + t2[r][c] * wa * wg + t3[r][c] * wb * wg);

    for (i = 0; i < LEGS; i++) {
        double rt[3], rat[3], rbt[3], rgt[3], rqt[3], s[3], sd[3], u[3], len, ud;
        mat3_vec(R, d->top[i], rt);
        mat3_vec(Ra, d->top[i], rat);
        mat3_vec(Rb, d->top[i], rbt);
        mat3_vec(Rg, d->top[i], rgt);
        mat3_vec(Rquad, d->top[i], rqt);
        for (r = 0; r < 3; r++) {
            s[r] = rt[r] + X[r] - d->base[i][r];                                /* S-3.12 */
            sd[r] = Xd[r] + rat[r] * wa + rbt[r] * wb + rgt[r] * wg;            /* S_i dot */
        }
        len = sqrt(dot3(s, s));                                                 /* S-3.13 */
        for (r = 0; r < 3; r++) u[r] = s[r] / len;
        k->length[i] = len;
        k->up[i] = u[2];
        k->jac[i][0] = u[0];
        k->jac[i][1] = u[1];
        k->jac[i][2] = u[2];
        k->jac[i][3] = dot3(u, rat);
        k->jac[i][4] = dot3(u, rbt);
        k->jac[i][5] = dot3(u, rgt);
        ud = dot3(u, sd);
        k->rate[i] = ud;
        /* L_dd = u . S_dd + (|S_d|^2 - (u . S_d)^2) / L, with S_dd = R_quad T at X_dd = 0 */
        k->jdot_xdot[i] = dot3(u, rqt) + (dot3(sd, sd) - ud * ud) / len;
    }
}

/* ---- rigid body (S-3.53..S-3.75) ---- */

/* Rotational block of M (S-3.67) and its partial derivatives with respect to beta, gamma. */
static void rotational_inertia(const Model *m, double beta, double gamma, double mr[3][3], double db[3][3],
                               double dg[3][3]) {
    const double Ix = P(I_x), Iy = P(I_y), Iz = P(I_z);
    const double cb = cos(beta), sb = sin(beta), cg = cos(gamma), sg = sin(gamma);
    mr[0][0] = Ix * cb * cb * cg * cg + Iy * cb * cb * sg * sg + Iz * sb * sb;
    mr[0][1] = mr[1][0] = (Ix - Iy) * cb * cg * sg;
    mr[0][2] = mr[2][0] = Iz * sb;
    mr[1][1] = Ix * sg * sg + Iy * cg * cg;
    mr[1][2] = mr[2][1] = 0.0;
    mr[2][2] = Iz;
    db[0][0] = -2.0 * cb * sb * (Ix * cg * cg + Iy * sg * sg) + 2.0 * Iz * sb * cb;
    db[0][1] = db[1][0] = -(Ix - Iy) * sb * cg * sg;
    db[0][2] = db[2][0] = Iz * cb;
    db[1][1] = db[1][2] = db[2][1] = db[2][2] = 0.0;
    dg[0][0] = 2.0 * cb * cb * sg * cg * (Iy - Ix);
    dg[0][1] = dg[1][0] = (Ix - Iy) * cb * (cg * cg - sg * sg);
    dg[0][2] = dg[2][0] = 0.0;
    dg[1][1] = 2.0 * sg * cg * (Ix - Iy);
    dg[1][2] = dg[2][1] = dg[2][2] = 0.0;
}

/* ---- actuator (S-4.3) ---- */

/* Sign-preserving orifice root, linear below dp_laminar so that the flow stays smooth and
 * finite when a chamber passes the supply or return pressure (SPEC 2.3). */
static double orifice_root(double dp, double dp_laminar) { return dp / sqrt(sqrt(dp * dp + dp_laminar * dp_laminar)); }

static double dead_zone(const Model *m, double u) { /* S-4.3.7 */
    if (u > P(zmd)) return P(md) * (u - P(zmd));
    if (u < -P(zme)) return P(me) * (u + P(zme));
    return 0.0;
}

static double flow_coefficient(const Model *m, int j, double speed) { /* S-6.11..S-6.14, Table S-6.5 */
    if (m->integer[VI_flow_model] == FLOW_CONSTANT) return AT(c_const, j);
    return AT(c_slope, j) * fmin(speed, AT(c_vsat, j)) + AT(c_zero, j);
}

/* Friction on rod i at rod velocity v (S-6.3, S-6.4).  The Stribeck level is taken at the
 * remembered speed friction_speed[i], which lags |v| by tau_friction (frictional memory),
 * so that the falling branch cannot feed the 80 Hz oil-column mode. */
static double friction(Model *m, int i, double v) {
    AT(der_friction_speed, i) = 0.0;
    switch (m->integer[VI_friction_model]) {
    case FRICTION_COULOMB:
        return P(F_coulomb) * tanh(v / P(v_stick));
    case FRICTION_VISCOUS:
        return P(b_viscous) * v;
    default: {
        const double decay = exp(-fabs(AT(friction_speed, i)) / P(v_stribeck));
        const double level = v >= 0.0 ? P(F_c_pos) + (P(F_s_pos) - P(F_c_pos)) * decay
                                       : P(F_c_neg) + (P(F_s_neg) - P(F_c_neg)) * decay;
        AT(der_friction_speed, i) = (fabs(v) - AT(friction_speed, i)) / P(tau_friction);
        return level * tanh(v / P(v_stick));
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

/* Mass of the top at the model's time: m + payload_mass, and payload_step_mass from
 * payload_step_time on. */
static double top_mass(const Model *m) {
    const double mass = m->data->mass;
    return m->time >= P(payload_step_time) ? mass + P(payload_step_mass) : mass;
}

static void setup(Model *m) {
    ModelData *d = m->data;
    const double tb = P(theta_b) * DEG, tt = P(theta_t) * DEG;
    int i;
    for (i = 0; i < LEGS; i++) {
        const int n = i + 1; /* 1-based leg number of the seed */
        const double eta = (n % 2) ? 60.0 * DEG * (n - 1) + tb : 60.0 * DEG * n - tb;  /* S-3.1 */
        const double lam = (n % 2) ? 60.0 * DEG * n - tt : 60.0 * DEG * (n - 1) + tt;  /* S-3.2, SPEC 7 */
        d->base[i][0] = P(r_b) * cos(eta);
        d->base[i][1] = P(r_b) * sin(eta);
        d->base[i][2] = P(z_b);
        d->top[i][0] = P(r_t) * cos(lam);
        d->top[i][1] = P(r_t) * sin(lam);
        d->top[i][2] = -P(z_t);
    }
    d->mass = P(m) + P(payload_mass);
    d->stroke = P(l_max) - P(l_min);
}

/* Leg forces f that hold the top at rest in pose X: J^T (f - F_g) = G (S-5.14). */
static int static_leg_forces(Model *m, const double X[6], double f[LEGS]) {
    const ModelData *d = m->data;
    const double zero[6] = {0};
    double jt[6][6], rhs[6] = {0, 0, 0, 0, 0, 0};
    Kinematics k;
    int i, j;
    kinematics(d, X, zero, &k);
    if (bench_leg(m) > 0) { /* every piston holds its own rod, vertical */
        for (i = 0; i < LEGS; i++) f[i] = P(m_p) * P(g);
        return 0;
    }
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++) jt[i][j] = k.jac[j][i];
    rhs[2] = d->mass * P(g);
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
                                        VR_step_size};
    static const unsigned non_negative[] = {VR_payload_mass, VR_payload_step_mass, VR_payload_step_time, VR_g,
                                            VR_m_p, VR_P_r, VR_zmd, VR_zme, VR_F_c_pos, VR_F_s_pos, VR_F_c_neg,
                                            VR_F_s_neg, VR_F_coulomb, VR_b_viscous, VR_d_stop};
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
    kinematics(d, &AT(pose_start, 0), zero, &k);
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

int model_evaluate(Model *m) {
    const ModelData *d = m->data;
    const double *X = &AT(pose, 0), *Xd = &AT(pose_rate, 0);
    const double c = d->stroke;
    double leg_force[LEGS], a[6][6], rhs[6], mr[3][3], db[3][3], dg[3][3], mw[3], dbw[3], dgw[3];
    const double *w = &Xd[3];
    Kinematics k;
    int i, j, r;

    kinematics(d, X, Xd, &k);
    for (i = 0; i < LEGS; i++) {
        const double x = k.length[i] - P(l_min), v = k.rate[i], speed = fabs(v);
        const int held = bench_leg(m) > 0 && i != bench_leg(m) - 1; /* a held bench leg: valve ignored */
        const double u = held ? 0.0 : m->boolean[VB_valve_dynamics] ? AT(spool, i) : AT(valve_voltage, i);
        const double ue = dead_zone(m, u);
        const double v1 = P(V_10) + x * P(A_1), v2 = P(V_20) + (c - x) * P(A_2); /* S-4.14, S-4.15 */
        double q1, q2, stop = 0.0;
        if (ue >= 0.0) { /* S-4.9, S-4.10 */
            q1 = flow_coefficient(m, 0, speed) * ue * orifice_root(P(P_s) - AT(P1, i), P(dp_laminar));
            q2 = -flow_coefficient(m, 2, speed) * ue * orifice_root(AT(P2, i) - P(P_r), P(dp_laminar));
        } else {
            q1 = flow_coefficient(m, 1, speed) * ue * orifice_root(AT(P1, i) - P(P_r), P(dp_laminar));
            q2 = -flow_coefficient(m, 3, speed) * ue * orifice_root(P(P_s) - AT(P2, i), P(dp_laminar));
        }
        AT(der_P1, i) = P(beta_c) / v1 * (q1 - P(A_1) * v);  /* S-4.12, S-4.16 */
        AT(der_P2, i) = P(beta_c) / v2 * (q2 + P(A_2) * v);  /* S-4.13, S-4.17 */
        if (x < 0.0) stop = -P(k_stop) * x - P(d_stop) * v;
        if (x > c) stop = -P(k_stop) * (x - c) - P(d_stop) * v;
        AT(hydraulic_force, i) = AT(P1, i) * P(A_1) - AT(P2, i) * P(A_2); /* S-4.18 */
        AT(friction_force, i) = friction(m, i, v);
        AT(end_stop, i) = (x < 0.0 || x > c) ? 1.0 : 0.0;
        AT(leg_length, i) = k.length[i];
        AT(leg_velocity, i) = v;
        leg_force[i] = AT(hydraulic_force, i) - AT(friction_force, i) -
                       P(m_p) * P(g) * (bench_leg(m) > 0 ? 1.0 : k.up[i]) + stop;
        if (m->boolean[VB_valve_dynamics] && !held) { /* S-4.1 with K_v = 1 V/V */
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
        return finite_derivatives(m);
    }

    /* a = M + m_p J^T J;  rhs = J^T (leg force - m_p J_dot X_d) - C X_d - G */
    rotational_inertia(m, X[4], X[5], mr, db, dg);
    for (i = 0; i < 6; i++) {
        double s = 0.0;
        for (j = 0; j < 6; j++) {
            double jtj = 0.0;
            for (r = 0; r < LEGS; r++) jtj += k.jac[r][i] * k.jac[r][j];
            a[i][j] = P(m_p) * jtj;
        }
        for (r = 0; r < LEGS; r++) s += k.jac[r][i] * (leg_force[r] - P(m_p) * k.jdot_xdot[r]);
        rhs[i] = s;
    }
    for (i = 0; i < 3; i++) {
        a[i][i] += top_mass(m);
        for (j = 0; j < 3; j++) a[3 + i][3 + j] += mr[i][j];
    }
    rhs[2] -= top_mass(m) * P(g);
    /* C X_d = M_dot X_d - 1/2 d(X_d^T M X_d)/dX, from the Christoffel symbols (S-3.51, S-3.52) */
    mat3_vec(db, w, dbw);
    mat3_vec(dg, w, dgw);
    for (i = 0; i < 3; i++) mw[i] = dbw[i] * w[1] + dgw[i] * w[2];
    rhs[3] -= mw[0];
    rhs[4] -= mw[1] - 0.5 * dot3(w, dbw);
    rhs[5] -= mw[2] - 0.5 * dot3(w, dgw);

    if (solve6(a, rhs, &AT(pose_acceleration, 0))) {
        snprintf(m->message, MESSAGE_SIZE, "singular mass matrix at t = %g s", m->time);
        return 1;
    }
    return finite_derivatives(m);
}
