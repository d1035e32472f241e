/* The computed-torque controller's tick compiled (SPEC 2.4; the reference is the numpy code
 * of controller_service/controllers/stewart_ct.py, whose docstring gives the laws): FK by
 * Newton-Raphson on S-3.41, X_dot = J^-1 q_dot, J_dot, M, C, G (S-3.51, S-3.66, S-3.67), the
 * Slotine-Li law (S-5.15..S-5.20) with Mbar nu_dot + Cbar nu + Gbar formed as matrix-vector
 * products, McDonell's law (S-5.23), the inverse actuator model (S-4.21..S-4.25, S-5.26), the
 * dead-zone compensation (S-4.30) and the saturation.  The geometry, J and the inertia are
 * plant_fmu/stewart/platform.c, the FMU's own.  Units SI; frames as platform.h. */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "friction.h"
#include "platform.h"

#define EXPORT __attribute__((visibility("default")))

#define MAX_POSE_RATE 50.0 /* m/s or rad/s: beyond, J is (near) singular */
#define MAX_JINV 100.0     /* max |(J^-1)_ij|: beyond, near singular */

/* Everything of one controller: its model and gains (set once), its state between ticks,
 * this tick's inputs and outputs.  Mirrored field by field by stewart_native.CtWork. */
typedef struct {
    /* model: geometry [m], top mass [kg] with the fixed payload, inertias [kg m2], rod mass
     * [kg], g [m/s2], home pose, admitted leg range [m] */
    double base[LEGS][3], top[LEGS][3], mass, inertia[3], m_p, g, home[6], leg_lo, leg_hi;
    /* gains: K_D [N s/m], K_T [N/m], K_A [1/s], Lambda [1/s]; viscous B [N s/m]; Stribeck
     * F_c_pos, F_s_pos, F_c_neg, F_s_neg [N], v_stribeck, v_stick [m/s] */
    double k_d[LEGS], k_t[LEGS], k_a[LEGS], lam[LEGS], b_friction, stribeck[6];
    /* tau_d_dot filter (y = fa y' + fb (d + d')), 1/h [1/s]; inverse actuator constants */
    double fa, fb, inv_dt, A1, A2, Ps, Pr, dl2, bA1, bA2, bA11, bA22, V10, V20;
    double c_slope[4], c_vsat[4], c_zero[4], dz[6], l_c, u_limit, u_hat_min, fk_tol;
    /* state: last good pose, its J^-1 and legs, the tau_d filter's memory */
    double pose[6], Ji[6][6], q_last[LEGS], tau_prev[LEGS], diff_prev[LEGS], tau_dot[LEGS];
    /* inputs: legs [m], leg rates [m/s], pressures [Pa], reference legs, rates, accelerations,
     * reference pose; m_hat [kg] (payload = "adaptive") */
    double q[LEGS], q_dot[LEGS], P1[LEGS], P2[LEGS], ref_leg[LEGS], ref_rate[LEGS], ref_accel[LEGS], ref_pose[6];
    double m_hat;
    /* outputs: valve volts, pose, pose rate, J, J^-1, J_dot, tau_d [N], s [m/s], Y [N/kg],
     * tau_d_dot [N/s], F_h [N], u_hat, h_hat, u_d; the observer's Mbar and Cbar q_dot + Gbar */
    double u[LEGS], X[6], X_dot[6], J[6][6], Jinv[6][6], J_dot[6][6], tau_d[LEGS], s[LEGS], Y[LEGS];
    double tdot[LEGS], F_h[LEGS], u_hat[LEGS], h_hat[LEGS], u_d[LEGS], obs_mass[6][6], obs_load[LEGS];
    int fk_max_iter, use_stribeck, filtered, reference_velocity, observer, adaptive;
    int locked, has_prev, steps, pad;
} CtWork;

EXPORT size_t ct_work_size(void) { return sizeof(CtWork); }
EXPORT size_t ct_offset_pad(void) { return offsetof(CtWork, pad); }
EXPORT size_t ct_offset_u(void) { return offsetof(CtWork, u); }

static int plausible(const double X[6]) { return X[2] > 0.0 && fabs(X[3]) < 1.5 && fabs(X[4]) < 1.5; }

/* Forward kinematics (S-3.41), as kinematics.forward_kinematics: Newton-Raphson from start;
 * returns 1 when max |L - Lm| < tol, with X and J of the last iterate and *iterations. */
EXPORT int ct_forward_kinematics(const CtWork *w, const double Lm[LEGS], const double start[6], double tol,
                                 int max_iter, double X[6], double J[6][6], int *iterations) {
    static const double zero[6] = {0};
    double sum = 0.0;
    int i, it = 0;
    for (i = 0; i < 6; i++) sum += fabs(Lm[i]) + fabs(start[i]);
    memcpy(X, start, 6 * sizeof(double));
    *iterations = 0;
    if (!isfinite(sum)) return 0;
    for (;;) {
        Kinematics k;
        double f[6], dX[6], lu[6][6], res = 0.0, dsum = 0.0;
        int pivot[6], finite = 1;
        platform_kinematics(w->base, w->top, X, zero, &k);
        memcpy(J, k.jac, sizeof k.jac);
        *iterations = it;
        for (i = 0; i < 6; i++) {
            f[i] = k.length[i] - Lm[i];
            if (!isfinite(f[i])) finite = 0;
            else if (fabs(f[i]) > res) res = fabs(f[i]);
        }
        if (!finite) return 0;
        if (res < tol) return 1;
        if (it >= max_iter) return 0;
        memcpy(lu, k.jac, sizeof lu);
        if (lu6(lu, pivot)) return 0;
        lu6_solve(lu, pivot, f, dX);
        for (i = 0; i < 6; i++) dsum += fabs(dX[i]);
        if (!isfinite(dsum)) return 0;
        for (i = 0; i < 6; i++) X[i] -= dX[i]; /* Newton step on S-3.41 */
        it++;
    }
}

/* The inverse of J [6][6] by LU (columns of the identity); 1 if J is singular. */
static int inverse6(const double J[6][6], double Ji[6][6]) {
    double lu[6][6], e[6], x[6];
    int pivot[6], i, j;
    memcpy(lu, J, sizeof lu);
    if (lu6(lu, pivot)) return 1;
    for (j = 0; j < 6; j++) {
        for (i = 0; i < 6; i++) e[i] = i == j;
        lu6_solve(lu, pivot, e, x);
        for (i = 0; i < 6; i++) Ji[i][j] = x[i];
    }
    return 0;
}

static void mat6_vec(const double a[6][6], const double v[6], double out[6]) {
    int i, j;
    for (i = 0; i < 6; i++) {
        double s = 0.0;
        for (j = 0; j < 6; j++) s += a[i][j] * v[j];
        out[i] = s;
    }
}

/* M (S-3.67) and C (S-3.51) of pose X moving at X_dot, full 6x6 [kg, kg m2; kg/s, kg m2/s]. */
EXPORT void ct_mass_coriolis(const CtWork *w, const double X[6], const double X_dot[6], double M[6][6],
                             double C[6][6]) {
    double mr[3][3], db[3][3], dg[3][3], c[3][3];
    int i, j;
    platform_rotational_inertia(w->inertia[0], w->inertia[1], w->inertia[2], X[4], X[5], mr, db, dg);
    platform_coriolis(db, dg, &X_dot[3], c);
    memset(M, 0, 36 * sizeof(double));
    memset(C, 0, 36 * sizeof(double));
    for (i = 0; i < 3; i++) {
        M[i][i] = w->mass;
        for (j = 0; j < 3; j++) {
            M[3 + i][3 + j] = mr[i][j];
            C[3 + i][3 + j] = c[i][j];
        }
    }
}

/* J X_dd for leg motion: (a, b) = (J^-1 (q_dd - J_dot b), J^-1 q_d) (S-3.14 and its rate). */
static void task_motion(const double Ji[6][6], const double J_dot[6][6], const double q_dd[6], const double q_d[6],
                        double a[6], double b[6]) {
    double jb[6], r[6];
    int i;
    mat6_vec(Ji, q_d, b);
    mat6_vec(J_dot, b, jb);
    for (i = 0; i < 6; i++) r[i] = q_dd[i] - jb[i];
    mat6_vec(Ji, r, a);
}

/* J^-T (M a + C b + G) + M_p q_dd + F_g [N], F_g = m_p g u_z (S-5.11..S-5.14). */
static void leg_forces(const CtWork *w, const double M[6][6], const double C[6][6], const double J[6][6],
                       const double Ji[6][6], const double a[6], const double b[6], const double q_dd[6],
                       double out[6]) {
    double ma[6], cb[6], v[6];
    int i, j;
    mat6_vec(M, a, ma);
    mat6_vec(C, b, cb);
    for (i = 0; i < 6; i++) v[i] = ma[i] + cb[i];
    v[2] += w->mass * w->g; /* G (S-3.66) */
    for (j = 0; j < 6; j++) {
        double s = 0.0;
        for (i = 0; i < 6; i++) s += v[i] * Ji[i][j];
        out[j] = s + w->m_p * q_dd[j] + w->m_p * w->g * J[j][2];
    }
}

/* Mbar, Cbar, Gbar of S-5.11..S-5.13 at pose X moving at X_dot, given J, J_dot there. */
EXPORT int ct_joint_space(const CtWork *w, const double X[6], const double X_dot[6], const double J[6][6],
                          const double J_dot[6][6], double Mbar[6][6], double Cbar[6][6], double Gbar[6]) {
    double Ji[6][6], M[6][6], C[6][6], T[6][6], TJ[6][6], mij[6][6];
    int i, j, r;
    if (inverse6(J, Ji)) return 1;
    ct_mass_coriolis(w, X, X_dot, M, C);
    for (i = 0; i < 6; i++) /* mij = M J^-1 */
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += M[i][r] * Ji[r][j];
            mij[i][j] = s;
        }
    for (i = 0; i < 6; i++) /* T = C - M J^-1 J_dot */
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += mij[i][r] * J_dot[r][j];
            T[i][j] = C[i][j] - s;
        }
    for (i = 0; i < 6; i++) /* TJ = T J^-1 */
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += T[i][r] * Ji[r][j];
            TJ[i][j] = s;
        }
    for (i = 0; i < 6; i++) /* Mbar = J^-T M J^-1 + m_p I, Cbar = J^-T T J^-1 */
        for (j = 0; j < 6; j++) {
            double sm = 0.0, sc = 0.0;
            for (r = 0; r < 6; r++) {
                sm += Ji[r][i] * mij[r][j];
                sc += Ji[r][i] * TJ[r][j];
            }
            Mbar[i][j] = sm + (i == j ? w->m_p : 0.0);
            Cbar[i][j] = sc;
        }
    for (i = 0; i < 6; i++) Gbar[i] = Ji[2][i] * w->mass * w->g + w->m_p * w->g * J[i][2];
    return 0;
}

/* Pose, rates, J, J^-1, J_dot of the measured legs, as StewartCT._kinematics; 0 on failure. */
static int kinematics(CtWork *w) {
    const double *q = w->q, *q_dot = w->q_dot;
    int known = 0, i, j;
    if (w->locked) {
        double dq[6], step[6], xdg[6];
        for (i = 0; i < 6; i++) dq[i] = q[i] - w->q_last[i];
        mat6_vec(w->Ji, dq, step);
        for (i = 0; i < 6; i++) w->X[i] = w->pose[i] + step[i];
        mat6_vec(w->Ji, q_dot, xdg);
        {
            double L[6], res = 0.0;
            int finite = 1;
            platform_jacobian_dot(w->base, w->top, w->X, xdg, L, w->J, w->J_dot);
            for (i = 0; i < 6; i++) {
                const double f = fabs(L[i] - q[i]);
                if (!(f == f)) finite = 0;
                else if (f > res) res = f;
            }
            if (finite && res < w->fk_tol && plausible(w->X)) {
                w->steps = 1;
                known = 1;
            }
        }
    }
    if (!known) { /* from the last pose, the reference pose, the home pose */
        const double *starts[3] = {w->pose, w->ref_pose, w->home};
        int found = 0, s;
        for (s = 0; s < 3 && !found; s++)
            found = ct_forward_kinematics(w, q, starts[s], w->fk_tol, w->fk_max_iter, w->X, w->J, &w->steps) &&
                    plausible(w->X);
        if (!found) return 0;
    }
    if (inverse6(w->J, w->Jinv)) return 0;
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++)
            if (!(fabs(w->Jinv[i][j]) < MAX_JINV)) return 0; /* near a singularity, or NaN */
    mat6_vec(w->Jinv, q_dot, w->X_dot);
    for (i = 0; i < 6; i++)
        if (!(fabs(w->X_dot[i]) < MAX_POSE_RATE)) return 0;
    if (!known) platform_jacobian_dot(w->base, w->top, w->X, w->X_dot, NULL, NULL, w->J_dot);
    return 1;
}

static void fail(CtWork *w) {
    w->locked = 0;
    w->has_prev = 0;
}

/* One tick from the inputs: 1 with w->u the valve volts; on failure (the caller sends the
 * safe command) the state is reset as StewartCT._safe and it returns 0, or -1 when it failed
 * after the pose (a non-finite command: obs_mass and obs_load are this tick's). */
EXPORT int ct_step(CtWork *w) {
    double M[6][6], C[6][6], nu[6], nu_dot[6], a[6], b[6], f_a[6], sum = 0.0;
    const double *q = w->q, *q_dot = w->q_dot;
    int i;
    for (i = 0; i < 6; i++) {
        if (!(q[i] >= w->leg_lo && q[i] <= w->leg_hi)) return fail(w), 0;
        sum += q_dot[i] + w->P1[i] + w->P2[i];
    }
    if (!isfinite(sum) || !kinematics(w)) return fail(w), 0;
    ct_mass_coriolis(w, w->X, w->X_dot, M, C);
    if (w->observer) { /* Mbar and Cbar q_dot + Gbar for the observer */
        static const double zero[6] = {0};
        double mi[6][6];
        int j, r;
        for (i = 0; i < 6; i++)
            for (j = 0; j < 6; j++) {
                double s = 0.0;
                for (r = 0; r < 6; r++) s += M[i][r] * w->Jinv[r][j];
                mi[i][j] = s;
            }
        for (i = 0; i < 6; i++)
            for (j = 0; j < 6; j++) {
                double s = 0.0;
                for (r = 0; r < 6; r++) s += w->Jinv[r][i] * mi[r][j];
                w->obs_mass[i][j] = s + (i == j ? w->m_p : 0.0);
            }
        task_motion(w->Jinv, w->J_dot, zero, q_dot, a, b);
        leg_forces(w, M, C, w->J, w->Jinv, a, b, zero, w->obs_load);
    }
    /* Slotine-Li (S-5.15..S-5.20) */
    for (i = 0; i < 6; i++) {
        nu[i] = w->ref_rate[i] - w->lam[i] * (q[i] - w->ref_leg[i]);
        nu_dot[i] = w->ref_accel[i] - w->lam[i] * (q_dot[i] - w->ref_rate[i]);
        w->s[i] = q_dot[i] - nu[i];
        if (w->use_stribeck) { /* the steady Stribeck curve (S-6.3), tanh-regularised */
            const double *st = w->stribeck;
            const StribeckLevels levels = {st[0], st[1], st[2], st[3]};
            f_a[i] = stribeck_friction(q_dot[i], q_dot[i], &levels, st[4], st[5], NULL);
        } else {
            f_a[i] = w->b_friction * q_dot[i];
        }
    }
    task_motion(w->Jinv, w->J_dot, nu_dot, nu, a, b);
    leg_forces(w, M, C, w->J, w->Jinv, a, b, nu_dot, w->tau_d);
    for (i = 0; i < 6; i++) w->tau_d[i] = w->tau_d[i] + f_a[i] - w->k_d[i] * w->s[i];
    if (w->adaptive) /* + Y m_hat, Y = J^-T [a_x, a_y, a_z + g, 0, 0, 0] */
        for (i = 0; i < 6; i++) {
            w->Y[i] = w->Jinv[0][i] * a[0] + w->Jinv[1][i] * a[1] + w->Jinv[2][i] * (a[2] + w->g);
            w->tau_d[i] += w->m_hat * w->Y[i];
        }

    /* per leg: tau_d_dot, McDonell, inverse actuator, dead zone, saturation */
    {
        const double *dz = w->dz;
        double diff[6], tdot[6], check = 0.0;
        for (i = 0; i < 6; i++) {
            const double p1 = w->P1[i], p2 = w->P2[i], x_d = w->reference_velocity ? w->ref_rate[i] : q_dot[i];
            double F_h, F_h_dot_des, speed, c_a, c_b, d1, d2, f1, f2, V1, V2, uh, hh, u_d, u;
            diff[i] = tdot[i] = 0.0;
            if (w->has_prev) { /* filtered backward difference */
                const double d = (w->tau_d[i] - w->tau_prev[i]) * w->inv_dt;
                diff[i] = d;
                tdot[i] = w->filtered ? w->fa * w->tau_dot[i] + w->fb * (d + w->diff_prev[i]) : d;
            }
            F_h = p1 * w->A1 - p2 * w->A2;
            F_h_dot_des = tdot[i] - w->k_t[i] * w->s[i] - w->k_a[i] * (F_h - w->tau_d[i]); /* S-5.23 */
            speed = x_d < 0.0 ? -x_d : x_d;
            if (x_d >= 0.0) {
                c_a = w->c_slope[0] * (speed < w->c_vsat[0] ? speed : w->c_vsat[0]) + w->c_zero[0];
                c_b = w->c_slope[2] * (speed < w->c_vsat[2] ? speed : w->c_vsat[2]) + w->c_zero[2];
                d1 = w->Ps - p1;
                d2 = p2 - w->Pr;
            } else {
                c_a = w->c_slope[1] * (speed < w->c_vsat[1] ? speed : w->c_vsat[1]) + w->c_zero[1];
                c_b = w->c_slope[3] * (speed < w->c_vsat[3] ? speed : w->c_vsat[3]) + w->c_zero[3];
                d1 = p1 - w->Pr;
                d2 = w->Ps - p2;
            }
            f1 = c_a * d1 / sqrt(sqrt(d1 * d1 + w->dl2));  /* S-4.21 */
            f2 = -c_b * d2 / sqrt(sqrt(d2 * d2 + w->dl2)); /* S-4.22 */
            V1 = w->V10 + w->A1 * q[i];
            V2 = w->V20 - w->A2 * q[i];
            uh = w->bA1 * f1 / V1 - w->bA2 * f2 / V2;  /* S-4.24 */
            hh = -(w->bA11 / V1 + w->bA22 / V2) * x_d; /* S-4.25 */
            u_d = (F_h_dot_des - hh) / (uh > w->u_hat_min ? uh : w->u_hat_min); /* S-5.26 */
            if (u_d <= -w->l_c) /* S-4.30: 1/me, zme, slope_neg, slope_pos, 1/md, zmd */
                u = u_d * dz[0] - dz[1];
            else if (u_d < 0.0)
                u = dz[2] * u_d;
            else if (u_d < w->l_c)
                u = dz[3] * u_d;
            else
                u = u_d * dz[4] + dz[5];
            w->F_h[i] = F_h;
            w->u_hat[i] = uh;
            w->h_hat[i] = hh;
            w->u_d[i] = u_d;
            w->u[i] = u > w->u_limit ? w->u_limit : (u < -w->u_limit ? -w->u_limit : u);
            check += w->u[i] + F_h;
        }
        if (!isfinite(check)) return fail(w), -1; /* the observer outputs are good */
        memcpy(w->tdot, tdot, sizeof tdot);
        memcpy(w->diff_prev, diff, sizeof diff);
        memcpy(w->tau_dot, tdot, sizeof tdot);
    }
    memcpy(w->pose, w->X, sizeof w->pose);
    memcpy(w->Ji, w->Jinv, sizeof w->Ji);
    memcpy(w->q_last, q, sizeof w->q_last);
    memcpy(w->tau_prev, w->tau_d, sizeof w->tau_prev);
    w->locked = w->has_prev = 1;
    return 1;
}

/* L, J and J_dot of pose X moving at X_dot (platform_jacobian_dot), for the tests. */
EXPORT void ct_leg_kinematics(const CtWork *w, const double X[6], const double X_dot[6], double L[LEGS],
                              double J[6][6], double J_dot[6][6]) {
    platform_jacobian_dot(w->base, w->top, X, X_dot, L, J, J_dot);
}
