/* PlanarArm2DOF: two links with point masses at their tips, gravity along -y
 * (Costa (2016), eqs. (1) .. (3) and (22) .. (33); docs/models/arm.md).
 *   M(theta) theta_dd + v(theta, omega) + g(theta) + f(omega) = tau
 * The Coulomb term c sgn(omega) is regularised as c tanh(omega / w_stick) so that the
 * fixed-step solver and Model Exchange integrators see a continuous right-hand side.  The
 * masses and the friction coefficients are tunable: model_evaluate reads them, and builds
 * M(theta) from them, at every call. */
#include <math.h>
#include <stdio.h>

#include "model.h"

#define P(name) (m->real[VR_##name])
#define P_AT(name, i) (m->real[VR_##name + (i)])

/* The stiff terms of the last model_evaluate, for the linearly implicit solver: the joint
 * friction, stiff in its regularised stick region, T = -M^-1 diag(damping) on omega. */
struct ModelData {
    double mass[2][2];  /* M(theta) [kg m2] */
    double damping[2];  /* d f_i / d omega_i [N m s/rad] */
    double w[2][2];     /* M + g diag(damping) of the last model_stiff_prepare */
    double g;           /* step times gamma of the last model_stiff_prepare [s] */
};

size_t model_data_size(void) { return sizeof(ModelData); }

/* Refuse the Real parameter with value reference vr, naming it, its value and the rule. */
static int reject(Model *m, unsigned vr, const char *rule) {
    snprintf(m->message, MESSAGE_SIZE, "%s = %g %s", REAL_NAME[vr], m->real[vr], rule);
    return 1;
}

int model_check_parameters(Model *m) {
    int i;
    if (!(P(l1) > 0)) return reject(m, VR_l1, "must be positive (link length, m)");
    if (!(P(l2) > 0)) return reject(m, VR_l2, "must be positive (link length, m)");
    if (!(P(m1) > 0)) return reject(m, VR_m1, "must be positive (mass, kg)");
    if (!(P(m2) > 0)) return reject(m, VR_m2, "must be positive (mass, kg)");
    if (!(P(a_g) >= 0)) return reject(m, VR_a_g, "must not be negative (m/s2)");
    for (i = 0; i < 2; i++) {
        if (!(P_AT(c_coulomb, i) >= 0)) return reject(m, VR_c_coulomb + i, "must not be negative (N m)");
        if (!(P_AT(v_viscous, i) >= 0)) return reject(m, VR_v_viscous + i, "must not be negative (N m s/rad)");
    }
    if (!(P(w_stick) > 0)) return reject(m, VR_w_stick, "must be positive (rad/s)");
    return 0;
}

void model_initialize(Model *m) {
    P_AT(theta, 0) = P_AT(theta_start, 0);
    P_AT(theta, 1) = P_AT(theta_start, 1);
    P_AT(omega, 0) = 0.0;
    P_AT(omega, 1) = 0.0;
}

/* d(c tanh(w / w_stick) + v w)/dw */
static double friction_slope(const Model *m, int i, double w) {
    const double t = tanh(w / P(w_stick));
    return P_AT(v_viscous, i) + P_AT(c_coulomb, i) / P(w_stick) * (1.0 - t * t);
}

int model_evaluate(Model *m) {
    ModelData *d = m->data;
    const double l1 = P(l1), l2 = P(l2), m1 = P(m1), m2 = P(m2), ag = P(a_g);
    const double th1 = P_AT(theta, 0), th2 = P_AT(theta, 1);
    const double w1 = P_AT(omega, 0), w2 = P_AT(omega, 1);
    const double c1 = cos(th1), s1 = sin(th1), c2 = cos(th2), s2 = sin(th2);
    const double c12 = cos(th1 + th2), s12 = sin(th1 + th2);
    const double h = m2 * l1 * l2;
    /* eqs. (22) .. (33) */
    const double M11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * h * c2;
    const double M12 = m2 * l2 * l2 + h * c2;
    const double M22 = m2 * l2 * l2;
    const double v1 = -h * (2.0 * w1 * w2 + w2 * w2) * s2;
    const double v2 = h * w1 * w1 * s2;
    const double g1 = (m1 + m2) * ag * l1 * c1 + m2 * ag * l2 * c12;
    const double g2 = m2 * ag * l2 * c12;
    const double f1 = P_AT(v_viscous, 0) * w1 + P_AT(c_coulomb, 0) * tanh(w1 / P(w_stick));
    const double f2 = P_AT(v_viscous, 1) * w2 + P_AT(c_coulomb, 1) * tanh(w2 / P(w_stick));
    const double r1 = P_AT(torque, 0) - v1 - g1 - f1;
    const double r2 = P_AT(torque, 1) - v2 - g2 - f2;
    const double det = M11 * M22 - M12 * M12;
    const double y1 = l1 * s1, y2 = l1 * s1 + l2 * s12;

    P_AT(alpha, 0) = (M22 * r1 - M12 * r2) / det;
    P_AT(alpha, 1) = (M11 * r2 - M12 * r1) / det;
    P_AT(tip, 0) = l1 * c1 + l2 * c12; /* eq. (1) */
    P_AT(tip, 1) = y2;                  /* eq. (2) */
    d->mass[0][0] = M11;
    d->mass[0][1] = d->mass[1][0] = M12;
    d->mass[1][1] = M22;
    d->damping[0] = friction_slope(m, 0, w1);
    d->damping[1] = friction_slope(m, 1, w2);
    P(energy) = 0.5 * (M11 * w1 * w1 + 2.0 * M12 * w1 * w2 + M22 * w2 * w2) + ag * (m1 * y1 + m2 * y2);
    if (!isfinite(P_AT(alpha, 0)) || !isfinite(P_AT(alpha, 1))) {
        snprintf(m->message, MESSAGE_SIZE, "joint acceleration is not finite at t = %g s", m->time);
        return 1;
    }
    return 0;
}

/* W = I - g T with T = [[0, I], [0, -M^-1 diag(damping)]] (theta, omega): W k = r gives
 * (M + g diag(damping)) k_omega = M r_omega and k_theta = r_theta + g k_omega. */
int model_stiff_prepare(Model *m, double g) {
    ModelData *d = m->data;
    d->g = g;
    d->w[0][0] = d->mass[0][0] + g * d->damping[0];
    d->w[0][1] = d->w[1][0] = d->mass[0][1];
    d->w[1][1] = d->mass[1][1] + g * d->damping[1];
    if (d->w[0][0] * d->w[1][1] - d->w[0][1] * d->w[1][0] == 0.0) {
        snprintf(m->message, MESSAGE_SIZE, "singular implicit solver matrix at t = %g s", m->time);
        return 1;
    }
    return 0;
}

void model_stiff_solve(const Model *m, const double r[N_STATES], double x[N_STATES]) {
    const ModelData *d = m->data;
    const double *rt = r + STATE_theta, *rw = r + STATE_omega;
    const double b0 = d->mass[0][0] * rw[0] + d->mass[0][1] * rw[1], b1 = d->mass[1][0] * rw[0] + d->mass[1][1] * rw[1];
    const double det = d->w[0][0] * d->w[1][1] - d->w[0][1] * d->w[1][0];
    x[STATE_omega] = (d->w[1][1] * b0 - d->w[0][1] * b1) / det;
    x[STATE_omega + 1] = (d->w[0][0] * b1 - d->w[1][0] * b0) / det;
    x[STATE_theta] = rt[0] + d->g * x[STATE_omega];
    x[STATE_theta + 1] = rt[1] + d->g * x[STATE_omega + 1];
}

/* One tolerance for every state. */
void model_tolerances(const Model *m, double tolerance[N_STATES]) {
    int i;
    for (i = 0; i < N_STATES; i++) tolerance[i] = m->real[VR_tolerance];
}

/* The arm's equations are smooth (the Coulomb term is regularised): no switches. */
int model_switches(const Model *m, double z[MAX_SWITCHES]) {
    (void)m;
    (void)z;
    return 0;
}

/* Nothing of the arm depends on time: no time events. */
double model_time_event(const Model *m) {
    (void)m;
    return INFINITY;
}
