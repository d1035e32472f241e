/* The computed-torque controller's tick compiled (docs/models/stewart-control.md#computed-torque;
 * equation numbers are those of Vargas (2021)).  The reference is the numpy code
 * of controller_service/controllers/stewart_ct.py, whose docstring gives the laws.  The tick
 * is the same stages, under the same names (ct_ prefixed here), in the same order, each one
 * function that the tests call on its own:
 *
 *   readings_valid          the legs within their admitted range, rates and pressures finite
 *   pose_estimate           X by Newton-Raphson on eq. (3.41), X_dot = J^-1 q_dot, J, J^-1, J_dot
 *   mass_coriolis           M (eq. (3.67)) and C (eq. (3.51)) of the top at the pose
 *   unloaded_dynamics       Mbar0, Cbar0 q_dot + Gbar0, for the observer and the composite law
 *   sliding_variable        nu, nu_dot and s (eqs. (5.15) .. (5.20))
 *   task_motion             the top's X_dd = a and X_dot = b along nu_dot, nu
 *   joint_dynamics          Mbar nu_dot + Cbar nu + Gbar (eqs. (5.11) .. (5.14)), as matrix-vector products
 *   payload_regressor       Y, the payload's part of eq. (5.19) (payload = "adaptive")
 *   friction_compensation   F_a_hat: B q_dot, or the Stribeck curve (eq. (6.3))
 *   mechanical_law          tau_d (eq. (5.19))
 *   tau_d_rate              tau_d_dot, the filtered backward difference
 *   hydraulic_law           F_h (eq. (4.18)) and F_h_dot_des (eq. (5.23))
 *   inverse_valve_model     u_hat, h_hat (eqs. (4.21) .. (4.25))
 *   valve_command           u_d (eq. (5.26))
 *   dead_zone_compensation  eq. (4.30)
 *   saturation              +-u_limit
 *
 * The geometry, J and the inertia are plant_fmu/stewart/platform.c and the friction curve is
 * friction.c: the FMU's own.  Units SI; frames as platform.h. */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "friction.h"
#include "platform.h"

#define EXPORT __attribute__((visibility("default")))

#define MAX_POSE_RATE 50.0 /* m/s or rad/s: beyond, J is (near) singular */
#define MAX_JINV 100.0     /* max |(J^-1)_ij|: beyond, near singular */

/* ---- parameters, set once: the dataclasses of the same names in stewart_ct.py ---- */

/* The fields of the controller's model (StewartParams) that the tick uses. */
typedef struct {
    double base[LEGS][3], top[LEGS][3]; /* joints B_i (base frame), T_i (top frame) [m] */
    double mass;                        /* the top with the fixed payload [kg] */
    double inertia[3];                  /* I_x, I_y, I_z [kg m2] */
    double m_p, g;                      /* each piston rod [kg]; gravity [m/s2] */
    double home[6];                     /* pose_start [m, rad], the last start of FK */
} CtModel;

typedef struct {
    double low, high; /* the admitted leg readings [m] */
} LegRange;

typedef struct {
    double tol;        /* max |L - q| [m] at convergence */
    int max_iter, pad; /* Newton steps */
} FkSettings;

typedef struct {
    double k_d[LEGS], k_t[LEGS], k_a[LEGS], lam[LEGS]; /* K_D [N s/m], K_T [N/m], K_A [1/s], Lambda [1/s] */
} CtGains;

typedef struct {
    int stribeck, pad;            /* 1: the Stribeck curve, 0: viscous */
    double b_friction;            /* B [N s/m] */
    double v_stribeck, v_stick;   /* the curve's shape [m/s] */
} FrictionCompensation;

typedef struct {
    int filtered, pad; /* 0: the plain backward difference */
    double fa, fb;     /* y_k = fa y_{k-1} + fb (d_k + d_{k-1}) */
    double inv_dt;     /* 1/h [1/s] */
} TauDotFilter;

typedef struct {
    double slope, v_sat, zero; /* c_i = slope min(|x_d|, v_sat) + zero [m3/(s V Pa^0.5)] */
} FlowCoefficient;

typedef struct {
    double A1, A2;               /* piston areas [m2] */
    double Ps, Pr, dl2;          /* supply, return pressure [Pa]; dp_laminar^2 [Pa2] */
    double bA1, bA2, bA11, bA22; /* beta_c A_1, beta_c A_2 [N/m]; beta_c A_1^2, beta_c A_2^2 [N m] */
    double V10, V20;             /* V1 = V10 + A1 q, V2 = V20 - A2 q at leg length q [m3] */
    FlowCoefficient c1, c2, c3, c4;
} ActuatorModel;

typedef struct {
    double inv_me, zme;           /* u_d <= -l_c: u = u_d / me - zme [1, V] */
    double slope_neg, slope_pos;  /* inside the band: u = slope u_d [1] */
    double inv_md, zmd;           /* u_d >= l_c: u = u_d / md + zmd [1, V] */
    double l_c;                   /* the band [V] */
} DeadZoneCompensation;

/* ---- state between ticks ---- */

typedef struct {
    double pose[6], Ji[6][6], q[LEGS]; /* the last good pose, its J^-1 and legs */
    int locked, pad;                   /* 1: the last tick had a good pose */
} LastPose;

typedef struct {
    double tau_d[LEGS], difference[LEGS], tau_d_dot[LEGS]; /* the last good tick's [N, N/s, N/s] */
    int has_prev, pad;                                     /* 0: no previous tau_d */
} TauDotMemory;

/* ---- one tick's inputs and its stages' outputs ---- */

typedef struct {
    double q[LEGS], q_dot[LEGS], P1[LEGS], P2[LEGS]; /* legs [m], leg rates [m/s], pressures [Pa] */
    double ref_leg[LEGS], ref_rate[LEGS], ref_accel[LEGS], ref_pose[6]; /* the reference */
} CtInputs;

typedef struct {
    double X[6], X_dot[6], J[6][6], Ji[6][6], J_dot[6][6];
    int steps, pad; /* Newton steps */
} PoseEstimate;

typedef struct {
    double M[6][6], C[6][6];
} MassCoriolis;

typedef struct {
    double mass[6][6], load[LEGS]; /* Mbar0 [kg], Cbar0 q_dot + Gbar0 [N] */
} UnloadedDynamics;

typedef struct {
    double nu[LEGS], nu_dot[LEGS], s[LEGS];
} SlidingVariable;

typedef struct {
    double a[6], b[6]; /* X_dd, X_dot */
} TaskMotion;

typedef struct {
    double difference[LEGS], tau_d_dot[LEGS]; /* [N/s] */
} TauDotRate;

typedef struct {
    double F_h[LEGS], F_h_dot_des[LEGS]; /* [N], [N/s] */
} HydraulicForces;

typedef struct {
    double u_hat[LEGS], h_hat[LEGS]; /* F_h_dot = u_hat u + h_hat: [N/(s V)], [N/s] */
} ForceRateModel;

/* Every stage's outputs of the last tick, in stage order. */
typedef struct {
    PoseEstimate pose;
    MassCoriolis body;
    UnloadedDynamics unloaded;
    SlidingVariable sliding;
    TaskMotion motion;
    double dynamics[LEGS], Y[LEGS], F_a[LEGS], tau_d[LEGS]; /* [N], [N/kg], [N], [N] */
    TauDotRate rate;
    HydraulicForces hydraulic;
    ForceRateModel valve;
    double u_d[LEGS], u_compensated[LEGS], u[LEGS]; /* [V]; u: the valve command */
} CtStages;

/* Everything of one controller, mirrored member by member by ctwork.CtWork. */
typedef struct {
    CtModel model;
    LegRange legs;
    FkSettings fk;
    CtGains gains;
    FrictionCompensation friction;
    TauDotFilter tau_filter;
    ActuatorModel actuator;
    DeadZoneCompensation dead_zone;
    double u_hat_min, u_limit; /* [N/(s V)], [V] */
    /* options: x_d of the inverse valve model is ref_rate; unloaded_dynamics (observer or
     * composite law); Y m_hat in tau_d (payload = "adaptive") */
    int reference_velocity, unloaded, payload_adaptive, pad;
    StribeckLevels levels; /* [N], the model's or the composite law's, written before each tick */
    double m_hat;          /* [kg], written before each tick (payload = "adaptive") */
    LastPose last;
    TauDotMemory memory;
    CtInputs in;
    CtStages out;
} CtWork;

#define LAYOUT_OFFSETS 17

/* The layout that ctwork checks: returns the size of CtWork, and gives the offset of each of
 * its members in order, then that of out.u. */
EXPORT size_t ct_layout(size_t offsets[LAYOUT_OFFSETS]) {
    const size_t o[LAYOUT_OFFSETS] = {offsetof(CtWork, model), offsetof(CtWork, legs), offsetof(CtWork, fk),
                          offsetof(CtWork, gains), offsetof(CtWork, friction), offsetof(CtWork, tau_filter),
                          offsetof(CtWork, actuator), offsetof(CtWork, dead_zone), offsetof(CtWork, u_hat_min),
                          offsetof(CtWork, reference_velocity), offsetof(CtWork, levels), offsetof(CtWork, m_hat),
                          offsetof(CtWork, last), offsetof(CtWork, memory), offsetof(CtWork, in),
                          offsetof(CtWork, out), offsetof(CtWork, out.u)};
    memcpy(offsets, o, sizeof o);
    return sizeof(CtWork);
}

/* ---- small linear algebra ---- */

static void mat6_vec(const double a[6][6], const double v[6], double out[6]) {
    int i, j;
    for (i = 0; i < 6; i++) {
        double s = 0.0;
        for (j = 0; j < 6; j++) s += a[i][j] * v[j];
        out[i] = s;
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

/* ---- pose_estimate ---- */

static int plausible(const double X[6]) { return X[2] > 0.0 && fabs(X[3]) < 1.5 && fabs(X[4]) < 1.5; }

/* Forward kinematics (eq. (3.41)), as kinematics.forward_kinematics: Newton-Raphson from start;
 * returns 1 when max |L - Lm| < tol, with X and J of the last iterate and *iterations. */
EXPORT int ct_forward_kinematics(const CtModel *model, const double Lm[LEGS], const double start[6], double tol,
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
        platform_kinematics(model->base, model->top, X, zero, &k);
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
        for (i = 0; i < 6; i++) X[i] -= dX[i]; /* Newton step on eq. (3.41) */
        it++;
    }
}

/* While tracking: X = X_last + J_last^-1 (q - q_last), and L, J, J_dot there along
 * J_last^-1 q_dot in one pass; 1 if that X has converged (max |L - q| < tol) and is plausible. */
static int tracking_step(const CtModel *model, const FkSettings *fk, const LastPose *last, const double q[LEGS],
                         const double q_dot[LEGS], PoseEstimate *out) {
    double dq[6], step[6], rate_guess[6], L[6], res = 0.0;
    int i, finite = 1;
    for (i = 0; i < 6; i++) dq[i] = q[i] - last->q[i];
    mat6_vec(last->Ji, dq, step);
    for (i = 0; i < 6; i++) out->X[i] = last->pose[i] + step[i];
    mat6_vec(last->Ji, q_dot, rate_guess);
    platform_jacobian_dot(model->base, model->top, out->X, rate_guess, L, out->J, out->J_dot);
    for (i = 0; i < 6; i++) {
        const double f = fabs(L[i] - q[i]);
        if (!(f == f)) finite = 0;
        else if (f > res) res = f;
    }
    if (!(finite && res < fk->tol && plausible(out->X))) return 0;
    out->steps = 1;
    return 1;
}

/* The pose, its rate, J, J^-1 and J_dot of the measured legs q [m] at rates q_dot [m/s], as
 * stewart_ct.pose_estimate: the tracking step, else Newton-Raphson to convergence from the
 * last pose, the reference pose, the home pose.  0 on failure: no plausible converged pose,
 * or J near singular (|J^-1| or |X_dot| too large, or NaN). */
EXPORT int ct_pose_estimate(const CtModel *model, const FkSettings *fk, const LastPose *last, const double q[LEGS],
                            const double q_dot[LEGS], const double ref_pose[6], PoseEstimate *out) {
    const int tracked = last->locked && tracking_step(model, fk, last, q, q_dot, out);
    int i, j;
    if (!tracked) {
        const double *starts[3] = {last->pose, ref_pose, model->home};
        int found = 0, s;
        for (s = 0; s < 3 && !found; s++)
            found = ct_forward_kinematics(model, q, starts[s], fk->tol, fk->max_iter, out->X, out->J, &out->steps) &&
                    plausible(out->X);
        if (!found) return 0;
    }
    if (inverse6(out->J, out->Ji)) return 0;
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++)
            if (!(fabs(out->Ji[i][j]) < MAX_JINV)) return 0; /* near a singularity, or NaN */
    mat6_vec(out->Ji, q_dot, out->X_dot);
    for (i = 0; i < 6; i++)
        if (!(fabs(out->X_dot[i]) < MAX_POSE_RATE)) return 0;
    if (!tracked) platform_jacobian_dot(model->base, model->top, out->X, out->X_dot, NULL, NULL, out->J_dot);
    return 1;
}

/* ---- the stages ---- */

/* 1 if every leg reading q [m] lies within the admitted range (NaN does not) and the rates
 * and pressures are finite.  A non-finite reference reaches u, which ct_step checks. */
EXPORT int ct_readings_valid(const LegRange *legs, const double q[LEGS], const double q_dot[LEGS],
                             const double P1[LEGS], const double P2[LEGS]) {
    double sum = 0.0;
    int i;
    for (i = 0; i < LEGS; i++) {
        if (!(q[i] >= legs->low && q[i] <= legs->high)) return 0;
        sum += q_dot[i] + P1[i] + P2[i];
    }
    return isfinite(sum);
}

/* M (eq. (3.67)) and C (eq. (3.51)) of pose X moving at X_dot, full 6x6 [kg, kg m2; kg/s, kg m2/s]. */
EXPORT void ct_mass_coriolis(const CtModel *model, const double X[6], const double X_dot[6], MassCoriolis *out) {
    double mr[3][3], db[3][3], dg[3][3], c[3][3];
    int i, j;
    platform_rotational_inertia(model->inertia[0], model->inertia[1], model->inertia[2], X[4], X[5], mr, db, dg);
    platform_coriolis(db, dg, &X_dot[3], c);
    memset(out, 0, sizeof *out);
    for (i = 0; i < 3; i++) {
        out->M[i][i] = model->mass;
        for (j = 0; j < 3; j++) {
            out->M[3 + i][3 + j] = mr[i][j];
            out->C[3 + i][3 + j] = c[i][j];
        }
    }
}

/* The top's motion for leg rates q_d [m/s] and accelerations q_dd [m/s2]: b = X_dot = J^-1 q_d,
 * a = X_dd = J^-1 (q_dd - J_dot b) (eq. (3.14) and its rate). */
EXPORT void ct_task_motion(const double Ji[6][6], const double J_dot[6][6], const double q_dd[LEGS],
                           const double q_d[LEGS], TaskMotion *out) {
    double jb[6], r[6];
    int i;
    mat6_vec(Ji, q_d, out->b);
    mat6_vec(J_dot, out->b, jb);
    for (i = 0; i < 6; i++) r[i] = q_dd[i] - jb[i];
    mat6_vec(Ji, r, out->a);
}

/* Mbar q_dd + Cbar q_d + Gbar (eqs. (5.11) .. (5.14)) [N] for the top moving as ``motion`` (of
 * q_dd, q_d): J^-T (M a + C b + G) + M_p q_dd + F_g, F_g = m_p g u_z (u_z = J[:, 2]). */
EXPORT void ct_joint_dynamics(const CtModel *model, const MassCoriolis *body, const double J[6][6],
                              const double Ji[6][6], const TaskMotion *motion, const double q_dd[LEGS],
                              double out[LEGS]) {
    double ma[6], cb[6], v[6];
    int i, j;
    mat6_vec(body->M, motion->a, ma);
    mat6_vec(body->C, motion->b, cb);
    for (i = 0; i < 6; i++) v[i] = ma[i] + cb[i];
    v[2] += model->mass * model->g; /* G (eq. (3.66)) */
    for (j = 0; j < 6; j++) {
        double s = 0.0;
        for (i = 0; i < 6; i++) s += v[i] * Ji[i][j];
        out[j] = s + model->m_p * q_dd[j] + model->m_p * model->g * J[j][2];
    }
}

/* J^-T M J^-1 [kg]: the top's inertia M seen from the legs. */
static void joint_inertia(const double M[6][6], const double Ji[6][6], double out[6][6]) {
    double mi[6][6];
    int i, j, r;
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += M[i][r] * Ji[r][j];
            mi[i][j] = s;
        }
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += Ji[r][i] * mi[r][j];
            out[i][j] = s;
        }
}

/* Mbar0 = J^-T M J^-1 + M_p [kg] and Cbar0 q_dot + Gbar0 [N] at the pose, without the payload
 * estimate: the observer's mechanics and the composite law's leg balance. */
EXPORT void ct_unloaded_dynamics(const CtModel *model, const MassCoriolis *body, const PoseEstimate *pose,
                                 const double q_dot[LEGS], UnloadedDynamics *out) {
    const double zero[6] = {0};
    TaskMotion motion;
    int i;
    joint_inertia(body->M, pose->Ji, out->mass);
    for (i = 0; i < 6; i++) out->mass[i][i] += model->m_p; /* + M_p (eq. (5.11)) */
    ct_task_motion(pose->Ji, pose->J_dot, zero, q_dot, &motion);
    ct_joint_dynamics(model, body, pose->J, pose->Ji, &motion, zero, out->load);
}

/* Slotine-Li (eqs. (5.15) .. (5.20)): e = q - q_d, nu = q_d_dot - Lambda e,
 * nu_dot = q_d_dd - Lambda (q_dot - q_d_dot), s = q_dot - nu. */
EXPORT void ct_sliding_variable(const CtGains *gains, const double q[LEGS], const double q_dot[LEGS],
                                const double ref_leg[LEGS], const double ref_rate[LEGS],
                                const double ref_accel[LEGS], SlidingVariable *out) {
    int i;
    for (i = 0; i < LEGS; i++) {
        out->nu[i] = ref_rate[i] - gains->lam[i] * (q[i] - ref_leg[i]);
        out->nu_dot[i] = ref_accel[i] - gains->lam[i] * (q_dot[i] - ref_rate[i]);
        out->s[i] = q_dot[i] - out->nu[i];
    }
}

/* Y = J^-T [a_x, a_y, a_z + g, 0, 0, 0] [N/kg]: the leg forces per kg of payload at the
 * top-frame origin moving at X_dd = a (payload_adaptation.payload_regressor). */
EXPORT void ct_payload_regressor(const double Ji[6][6], const double a[6], double g, double Y[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++) Y[i] = Ji[0][i] * a[0] + Ji[1][i] * a[1] + Ji[2][i] * (a[2] + g);
}

/* F_a_hat [N] at the leg rates q_dot: B q_dot, or the steady Stribeck curve (eq. (6.3)) of
 * ``levels``, tanh-regularised. */
EXPORT void ct_friction_compensation(const FrictionCompensation *friction, const StribeckLevels *levels,
                                     const double q_dot[LEGS], double F_a[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++)
        F_a[i] = friction->stribeck ? stribeck_friction(q_dot[i], q_dot[i], levels, friction->v_stribeck,
                                                        friction->v_stick, NULL)
                                    : friction->b_friction * q_dot[i];
}

/* tau_d = Mbar nu_dot + Cbar nu + Gbar + F_a_hat - K_D s (eq. (5.19)) [N], + Y m_hat unless Y is
 * NULL (the fixed payload). */
EXPORT void ct_mechanical_law(const CtGains *gains, const double dynamics[LEGS], const double F_a[LEGS],
                              const double s[LEGS], const double *Y, double m_hat, double tau_d[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++) {
        tau_d[i] = dynamics[i] + F_a[i] - gains->k_d[i] * s[i];
        if (Y != NULL) tau_d[i] += m_hat * Y[i];
    }
}

/* tau_d_dot [N/s]: d = (tau_d - tau_d_prev) / h, then y = fa y' + fb (d + d') when filtered;
 * both 0 without a previous tau_d. */
EXPORT void ct_tau_d_rate(const TauDotFilter *filter, const TauDotMemory *memory, const double tau_d[LEGS],
                          TauDotRate *out) {
    int i;
    for (i = 0; i < LEGS; i++) {
        double d = 0.0, y = 0.0;
        if (memory->has_prev) {
            d = (tau_d[i] - memory->tau_d[i]) * filter->inv_dt;
            y = filter->filtered ? filter->fa * memory->tau_d_dot[i] + filter->fb * (d + memory->difference[i]) : d;
        }
        out->difference[i] = d;
        out->tau_d_dot[i] = y;
    }
}

/* McDonell (eq. (5.23)): F_h = P1 A_1 - P2 A_2 [N] (eq. (4.18)),
 * F_h_dot_des = tau_d_dot - K_T s - K_A (F_h - tau_d) [N/s]. */
EXPORT void ct_hydraulic_law(const CtGains *gains, const ActuatorModel *actuator, const double P1[LEGS],
                             const double P2[LEGS], const double s[LEGS], const double tau_d[LEGS],
                             const double tau_d_dot[LEGS], HydraulicForces *out) {
    int i;
    for (i = 0; i < LEGS; i++) {
        const double F_h = P1[i] * actuator->A1 - P2[i] * actuator->A2;
        out->F_h[i] = F_h;
        out->F_h_dot_des[i] = tau_d_dot[i] - gains->k_t[i] * s[i] - gains->k_a[i] * (F_h - tau_d[i]);
    }
}

static double flow_coefficient(const FlowCoefficient *c, double speed) {
    return c->slope * (speed < c->v_sat ? speed : c->v_sat) + c->zero;
}

/* u_hat [N/(s V)] and h_hat [N/s] of F_h_dot = u_hat u + h_hat (eqs. (4.21) .. (4.25)) at legs q [m],
 * rod velocities x_d [m/s] and pressures P1, P2 [Pa]: the flow branch by the sign of x_d,
 * velocity-dependent c_i, the signed orifice root dp / (dp^2 + dp_laminar^2)^(1/4). */
EXPORT void ct_inverse_valve_model(const ActuatorModel *actuator, const double q[LEGS], const double x_d[LEGS],
                                   const double P1[LEGS], const double P2[LEGS], ForceRateModel *out) {
    const ActuatorModel *m = actuator;
    int i;
    for (i = 0; i < LEGS; i++) {
        const double v = x_d[i], speed = v < 0.0 ? -v : v;
        double c_a, c_b, d1, d2, f1, f2, V1, V2;
        if (v >= 0.0) {
            c_a = flow_coefficient(&m->c1, speed);
            c_b = flow_coefficient(&m->c3, speed);
            d1 = m->Ps - P1[i];
            d2 = P2[i] - m->Pr;
        } else {
            c_a = flow_coefficient(&m->c2, speed);
            c_b = flow_coefficient(&m->c4, speed);
            d1 = P1[i] - m->Pr;
            d2 = m->Ps - P2[i];
        }
        f1 = c_a * d1 / sqrt(sqrt(d1 * d1 + m->dl2));  /* eq. (4.21) */
        f2 = -c_b * d2 / sqrt(sqrt(d2 * d2 + m->dl2)); /* eq. (4.22) */
        V1 = m->V10 + m->A1 * q[i];                    /* V_10 + x A_1 */
        V2 = m->V20 - m->A2 * q[i];                    /* V_20 + (c - x) A_2 */
        out->u_hat[i] = m->bA1 * f1 / V1 - m->bA2 * f2 / V2;  /* eq. (4.24) */
        out->h_hat[i] = -(m->bA11 / V1 + m->bA22 / V2) * v;   /* eq. (4.25) */
    }
}

/* u_d = (F_h_dot_des - h_hat) / max(u_hat, u_hat_min) [V] (eq. (5.26)). */
EXPORT void ct_valve_command(double u_hat_min, const double F_h_dot_des[LEGS], const double u_hat[LEGS],
                             const double h_hat[LEGS], double u_d[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++) u_d[i] = (F_h_dot_des[i] - h_hat[i]) / (u_hat[i] > u_hat_min ? u_hat[i] : u_hat_min);
}

/* The command [V] that the valve's dead zone turns into u_d (eq. (4.30)), linear across the band
 * |u_d| < l_c. */
EXPORT void ct_dead_zone_compensation(const DeadZoneCompensation *dz, const double u_d[LEGS], double u[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++) {
        const double v = u_d[i];
        if (v <= -dz->l_c)
            u[i] = v * dz->inv_me - dz->zme;
        else if (v < 0.0)
            u[i] = dz->slope_neg * v;
        else if (v < dz->l_c)
            u[i] = dz->slope_pos * v;
        else
            u[i] = v * dz->inv_md + dz->zmd;
    }
}

/* u clipped to +-u_limit [V]. */
EXPORT void ct_saturation(double u_limit, const double u[LEGS], double out[LEGS]) {
    int i;
    for (i = 0; i < LEGS; i++) out[i] = u[i] > u_limit ? u_limit : (u[i] < -u_limit ? -u_limit : u[i]);
}

/* ---- the tick ---- */

static void fail(CtWork *w) {
    w->last.locked = 0;
    w->memory.has_prev = 0;
}

/* After a good tick: its pose, J^-1 and legs, and its tau_d, difference and tau_d_dot. */
static void remember(CtWork *w) {
    const CtStages *o = &w->out;
    memcpy(w->last.pose, o->pose.X, sizeof w->last.pose);
    memcpy(w->last.Ji, o->pose.Ji, sizeof w->last.Ji);
    memcpy(w->last.q, w->in.q, sizeof w->last.q);
    w->last.locked = 1;
    memcpy(w->memory.tau_d, o->tau_d, sizeof w->memory.tau_d);
    memcpy(w->memory.difference, o->rate.difference, sizeof w->memory.difference);
    memcpy(w->memory.tau_d_dot, o->rate.tau_d_dot, sizeof w->memory.tau_d_dot);
    w->memory.has_prev = 1;
}

/* One tick from w->in, every stage's outputs into w->out: 1 with w->out.u the valve volts.  On
 * failure (the caller sends the safe command) the state is reset as StewartCT._safe and it
 * returns 0, or -1 when it failed after the pose (a non-finite command: out.unloaded is this
 * tick's). */
EXPORT int ct_step(CtWork *w) {
    const CtInputs *in = &w->in;
    CtStages *o = &w->out;
    double check = 0.0;
    int i;
    if (!ct_readings_valid(&w->legs, in->q, in->q_dot, in->P1, in->P2) ||
        !ct_pose_estimate(&w->model, &w->fk, &w->last, in->q, in->q_dot, in->ref_pose, &o->pose))
        return fail(w), 0;
    ct_mass_coriolis(&w->model, o->pose.X, o->pose.X_dot, &o->body);
    if (w->unloaded) ct_unloaded_dynamics(&w->model, &o->body, &o->pose, in->q_dot, &o->unloaded);
    ct_sliding_variable(&w->gains, in->q, in->q_dot, in->ref_leg, in->ref_rate, in->ref_accel, &o->sliding);
    ct_task_motion(o->pose.Ji, o->pose.J_dot, o->sliding.nu_dot, o->sliding.nu, &o->motion);
    ct_joint_dynamics(&w->model, &o->body, o->pose.J, o->pose.Ji, &o->motion, o->sliding.nu_dot, o->dynamics);
    if (w->payload_adaptive) ct_payload_regressor(o->pose.Ji, o->motion.a, w->model.g, o->Y);
    ct_friction_compensation(&w->friction, &w->levels, in->q_dot, o->F_a);
    ct_mechanical_law(&w->gains, o->dynamics, o->F_a, o->sliding.s, w->payload_adaptive ? o->Y : NULL, w->m_hat,
                      o->tau_d);
    ct_tau_d_rate(&w->tau_filter, &w->memory, o->tau_d, &o->rate);
    ct_hydraulic_law(&w->gains, &w->actuator, in->P1, in->P2, o->sliding.s, o->tau_d, o->rate.tau_d_dot,
                     &o->hydraulic);
    ct_inverse_valve_model(&w->actuator, in->q, w->reference_velocity ? in->ref_rate : in->q_dot, in->P1, in->P2,
                           &o->valve);
    ct_valve_command(w->u_hat_min, o->hydraulic.F_h_dot_des, o->valve.u_hat, o->valve.h_hat, o->u_d);
    ct_dead_zone_compensation(&w->dead_zone, o->u_d, o->u_compensated);
    ct_saturation(w->u_limit, o->u_compensated, o->u);
    for (i = 0; i < LEGS; i++) check += o->u[i] + o->hydraulic.F_h[i];
    if (!isfinite(check)) return fail(w), -1; /* a non-finite reference got this far */
    remember(w);
    return 1;
}

/* ---- for the tests ---- */

/* L, J and J_dot of pose X moving at X_dot (platform_jacobian_dot). */
EXPORT void ct_leg_kinematics(const CtModel *model, const double X[6], const double X_dot[6], double L[LEGS],
                              double J[6][6], double J_dot[6][6]) {
    platform_jacobian_dot(model->base, model->top, X, X_dot, L, J, J_dot);
}

/* The matrices Mbar, Cbar, Gbar of eqs. (5.11) .. (5.13) at pose X moving at X_dot, given J, J_dot
 * there; 1 if J is singular. */
EXPORT int ct_joint_space(const CtModel *model, const double X[6], const double X_dot[6], const double J[6][6],
                          const double J_dot[6][6], double Mbar[6][6], double Cbar[6][6], double Gbar[6]) {
    double Ji[6][6], T[6][6], TJ[6][6], mij[6][6];
    MassCoriolis body;
    int i, j, r;
    if (inverse6(J, Ji)) return 1;
    ct_mass_coriolis(model, X, X_dot, &body);
    for (i = 0; i < 6; i++) /* mij = M J^-1 */
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += body.M[i][r] * Ji[r][j];
            mij[i][j] = s;
        }
    for (i = 0; i < 6; i++) /* T = C - M J^-1 J_dot */
        for (j = 0; j < 6; j++) {
            double s = 0.0;
            for (r = 0; r < 6; r++) s += mij[i][r] * J_dot[r][j];
            T[i][j] = body.C[i][j] - s;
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
            Mbar[i][j] = sm + (i == j ? model->m_p : 0.0);
            Cbar[i][j] = sc;
        }
    for (i = 0; i < 6; i++) Gbar[i] = Ji[2][i] * model->mass * model->g + model->m_p * model->g * J[i][2];
    return 0;
}
