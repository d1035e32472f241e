/* The solvers of Co-Simulation.  Both depend on the states and inputs only, never on
 * timing or on the machine's load, so a run is bit-identical run to run.
 *
 * - rk4: the classical fourth-order Runge-Kutta method; a communication step h is split
 *   into ceil(h / step_size) equal internal steps.
 * - rosenbrock: ROS34PW2 (Rang & Angermann, BIT 45, 2005), a four-stage linearly implicit
 *   Rosenbrock-W method of order 3, L-stable and stiffly accurate.  Being a W-method it
 *   keeps its order whatever matrix T stands in for the Jacobian, so the model supplies T
 *   for its stiff terms only (model_stiff_prepare, model_stiff_solve) and every other term
 *   is integrated explicitly.  The inputs are held over a step, so the models are
 *   autonomous within it and no time derivative enters the stages.  Its embedded
 *   second-order solution sets the step (at most step_size) for the tolerance, and a step
 *   ends where one of the model's switching functions changes sign: at a kink of the
 *   equations the method would lose its order. */
#include <math.h>
#include <stdio.h>

#include "cosimulation.h"

enum { SOLVER_RK4 = 1, SOLVER_ROSENBROCK = 2 };

/* One classical Runge-Kutta step of length dt. */
static int rk4_step(Model *m, double dt) {
    double x0[N_STATES], x[N_STATES], k[N_STATES], sum[N_STATES];
    const double t0 = m->time;
    int i;
    model_get_states(m, x0);
    model_get_derivatives(m, k); /* k1 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] = k[i];
        x[i] = x0[i] + 0.5 * dt * k[i];
    }
    model_set_states(m, x);
    m->time = t0 + 0.5 * dt;
    if (model_evaluate(m)) return 1;
    model_get_derivatives(m, k); /* k2 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] += 2.0 * k[i];
        x[i] = x0[i] + 0.5 * dt * k[i];
    }
    model_set_states(m, x);
    if (model_evaluate(m)) return 1;
    model_get_derivatives(m, k); /* k3 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] += 2.0 * k[i];
        x[i] = x0[i] + dt * k[i];
    }
    model_set_states(m, x);
    m->time = t0 + dt;
    if (model_evaluate(m)) return 1;
    model_get_derivatives(m, k); /* k4 */
    for (i = 0; i < N_STATES; i++) x[i] = x0[i] + dt / 6.0 * (sum[i] + k[i]);
    model_set_states(m, x);
    return model_evaluate(m);
}

/* ROS34PW2 in the transformed form of Hairer & Wanner (IV.7.25) that needs no products
 * with T: with W = I - h gamma T,
 *   W U_i = h gamma (f(y + sum_j A_ij U_j) + sum_j C_ij U_j / h),  y_new = y + sum_i M_i U_i,
 * A = alpha Gamma^-1, C = diag(1 / gamma) - Gamma^-1, M = b Gamma^-1 from the published
 * alpha, Gamma, b; E = (b - b_hat) Gamma^-1 estimates the local error against the embedded
 * second-order solution. */
#define STAGES 4
static const double GAMMA = 0.435866521508459;
static const double STAGE_TIME[STAGES] = {0.0, 0.87173304301691801, 0.73157995778885238, 1.0};
static const double A[STAGES][STAGES] = {{0.0},
                                         {2.0},
                                         {1.4192173174557647, -0.25923221167296971},
                                         {4.1847604823191607, -0.28519201735549591, 2.2942803602790417}};
static const double C[STAGES][STAGES] = {{0.0},
                                         {-4.5885607205580835},
                                         {-4.1847604823191607, 0.28519201735549591},
                                         {-6.3681792001283578, -6.7956209444668362, 2.8700986043310561}};
static const double M[STAGES] = {4.1847604823191607, -0.28519201735549591, 2.2942803602790417, 1.0};
static const double E[STAGES] = {0.27774994764796811, -1.403239895175999, 1.7726301276675507, 0.5};

/* One ROS34PW2 step of length dt from the current state y0 (derivatives up to date) to
 * y_new; returns the local error in units of the tolerance (max over states of
 * |error| / (tolerance (nominal + |y|))), or a negative number on failure.  The model is
 * left at the last stage. */
static double rosenbrock_step(Model *m, double dt, const double *y0, double *y_new) {
    double y[N_STATES], r[N_STATES], u[STAGES][N_STATES], error = 0.0;
    const double t0 = m->time, g = dt * GAMMA, tol = m->real[VR_tolerance];
    int s, j, i;
    if (model_stiff_prepare(m, g)) return -1.0;
    for (s = 0; s < STAGES; s++) {
        if (s > 0) {
            for (i = 0; i < N_STATES; i++) y[i] = y0[i];
            for (j = 0; j < s; j++)
                for (i = 0; i < N_STATES; i++) y[i] += A[s][j] * u[j][i];
            model_set_states(m, y);
            m->time = t0 + STAGE_TIME[s] * dt;
            if (model_evaluate(m)) return -1.0;
        }
        model_get_derivatives(m, r);
        for (i = 0; i < N_STATES; i++) r[i] *= g;
        for (j = 0; j < s; j++)
            for (i = 0; i < N_STATES; i++) r[i] += GAMMA * C[s][j] * u[j][i];
        model_stiff_solve(m, r, u[s]);
    }
    for (i = 0; i < N_STATES; i++) {
        double e = 0.0;
        y_new[i] = y0[i];
        for (s = 0; s < STAGES; s++) {
            y_new[i] += M[s] * u[s][i];
            e += E[s] * u[s][i];
        }
        e = fabs(e) / (tol * (STATE_NOMINAL[i] + fabs(y_new[i])));
        if (e > error) error = e;
    }
    m->time = t0;
    return error;
}

/* A switch this close to a step's start (fraction of the step) does not end the step. */
#define SWITCH_MARGIN 0.01

/* The fraction of the last step at which the first switching function changed sign beyond
 * SWITCH_MARGIN (the secant's zero between z0, at the step's start, and the current
 * switches), or 1.  A switch within the margin, such as the velocity of a rod at rest
 * hovering about zero, hides none further in. */
static double first_switch(const Model *m, const double *z0, int n0) {
    double z1[MAX_SWITCHES], theta = 1.0;
    const int n1 = model_switches(m, z1);
    int i;
    for (i = 0; i < n0 && i < n1; i++) {
        if (z0[i] != 0.0 && (z0[i] < 0.0) != (z1[i] < 0.0)) {
            const double at = z0[i] / (z0[i] - z1[i]);
            if (at > SWITCH_MARGIN && at < theta) theta = at;
        }
    }
    return theta;
}

/* The factor for the next step after a step with this error (in units of the tolerance). */
static double step_factor(double error) { return fmin(4.0, fmax(0.2, 0.9 / cbrt(fmax(error, 1e-10)))); }

/* Put the model at state y (derivatives, outputs and stiff terms evaluated). */
static int move_to(Model *m, const double *y) {
    model_set_states(m, y);
    return model_evaluate(m);
}

/* Advance by h with ROS34PW2 steps of at most step_size, each short enough for the
 * tolerance (a step that is not is repeated shorter) and ended at the first switch inside
 * it (the rest of the step follows).  The step carries over to the next call in
 * m->solver_step. */
static int rosenbrock_advance(Model *m, double h) {
    double y0[N_STATES], y1[N_STATES], z0[MAX_SWITCHES];
    const double t_end = m->time + h, h_max = m->real[VR_step_size];
    double dt = m->solver_step > 0.0 && m->solver_step < h_max ? m->solver_step : h_max;
    while (m->time < t_end) {
        const double t0 = m->time, remaining = t_end - t0;
        const int last = dt >= remaining * (1.0 - 1e-9), n0 = model_switches(m, z0);
        double step = last ? remaining : fmin(dt, 0.5 * remaining), error, theta;
        model_get_states(m, y0);
        error = rosenbrock_step(m, step, y0, y1);
        if (error < 0.0) return 1;
        if (error > 1.0) { /* rejected: again, shorter */
            dt = step * step_factor(error);
            if (dt < 1e-9 * h_max) {
                snprintf(m->message, MESSAGE_SIZE, "rosenbrock: the step the tolerance needs fell below %g s at t = %g s",
                         1e-9 * h_max, t0);
                return 1;
            }
            if (move_to(m, y0)) return 1;
            continue;
        }
        m->time = last ? t_end : t0 + step;
        if (move_to(m, y1)) return 1;
        theta = first_switch(m, z0, n0);
        if (theta < 1.0) { /* a kink inside: end the step there */
            step *= theta;
            m->time = t0;
            if (move_to(m, y0) || rosenbrock_step(m, step, y0, y1) < 0.0) return 1;
            m->time = t0 + step;
            if (move_to(m, y1)) return 1;
        } else {
            dt = fmin(last ? dt : h_max, step * step_factor(error));
        }
    }
    m->solver_step = dt;
    return 0;
}

int cosimulation_check_parameters(Model *m) {
    if (m->integer[VI_solver] != SOLVER_RK4 && m->integer[VI_solver] != SOLVER_ROSENBROCK) {
        snprintf(m->message, MESSAGE_SIZE, "solver = %d must be 1 (rk4) or 2 (rosenbrock)", m->integer[VI_solver]);
        return 1;
    }
    if (!(m->real[VR_step_size] > 0.0)) {
        snprintf(m->message, MESSAGE_SIZE, "step_size = %g must be positive", m->real[VR_step_size]);
        return 1;
    }
    if (!(m->real[VR_tolerance] > 0.0)) {
        snprintf(m->message, MESSAGE_SIZE, "tolerance = %g must be positive", m->real[VR_tolerance]);
        return 1;
    }
    return 0;
}

int cosimulation_advance(Model *m, double h) {
    const double t0 = m->time;
    int n, i;
    double dt;
    if (m->integer[VI_solver] == SOLVER_ROSENBROCK) return rosenbrock_advance(m, h);
    n = (int)ceil(h / m->real[VR_step_size] - 1e-9);
    if (n < 1) n = 1;
    dt = h / n;
    for (i = 0; i < n; i++)
        if (rk4_step(m, dt)) return 1;
    m->time = t0 + h;
    return 0;
}
