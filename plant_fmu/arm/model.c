/* PlanarArm2DOF: two links with point masses at their tips, gravity along -y
 * (SPEC section 3; arm seed A-1..A-3 and A-22..A-33).
 *   M(theta) theta_dd + v(theta, omega) + g(theta) + f(omega) = tau
 * The Coulomb term c sgn(omega) is regularised as c tanh(omega / w_stick) so that the
 * fixed-step solver and Model Exchange integrators see a continuous right-hand side. */
#include <math.h>
#include <stdio.h>

#include "model.h"

#define P(name) (m->real[VR_##name])
#define P_AT(name, i) (m->real[VR_##name + (i)])

struct ModelData {
    int unused; /* the arm needs no derived constants */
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
    if (!(P(step_size) > 0)) return reject(m, VR_step_size, "must be positive (s)");
    return 0;
}

void model_initialize(Model *m) {
    P_AT(theta, 0) = P_AT(theta_start, 0);
    P_AT(theta, 1) = P_AT(theta_start, 1);
    P_AT(omega, 0) = 0.0;
    P_AT(omega, 1) = 0.0;
}

int model_evaluate(Model *m) {
    const double l1 = P(l1), l2 = P(l2), m1 = P(m1), m2 = P(m2), ag = P(a_g);
    const double th1 = P_AT(theta, 0), th2 = P_AT(theta, 1);
    const double w1 = P_AT(omega, 0), w2 = P_AT(omega, 1);
    const double c1 = cos(th1), s1 = sin(th1), c2 = cos(th2), s2 = sin(th2);
    const double c12 = cos(th1 + th2), s12 = sin(th1 + th2);
    const double h = m2 * l1 * l2;
    /* A-22..A-33 */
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
    P_AT(tip, 0) = l1 * c1 + l2 * c12; /* */
    P_AT(tip, 1) = y2;                  /* */
    P(energy) = 0.5 * (M11 * w1 * w1 + 2.0 * M12 * w1 * w2 + M22 * w2 * w2) + ag * (m1 * y1 + m2 * y2);
    if (!isfinite(P_AT(alpha, 0)) || !isfinite(P_AT(alpha, 1))) {
        snprintf(m->message, MESSAGE_SIZE, "joint acceleration is not finite at t = %g s", m->time);
        return 1;
    }
    return 0;
}
