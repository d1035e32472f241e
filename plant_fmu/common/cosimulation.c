/* The solvers of Co-Simulation.  Both depend on the states and inputs only, never on
 * timing or on the machine's load, so a run is bit-identical run to run.
 *
 * - rk4: the classical fourth-order Runge-Kutta method; a communication step h is split
 *   into ceil(h / step_size) equal internal steps.
 * - rosenbrock: ROS34PW2 (Rang & Angermann, BIT 45, 2005), a four-stage linearly implicit
 *   Rosenbrock-W method of order 3, L-stable and stiffly accurate.  Being a W-method it
 *   keeps its order whatever matrix T stands in for the Jacobian, so the model supplies T
 *   for its stiff terms only (model_stiff_prepare, model_stiff_solve) and every other term
 *   is integrated explicitly.  Its embedded second-order solution sets the step (at most
 *   step_size) for the tolerance, and a step ends where one of the model's switching
 *   functions changes sign: at a kink of the equations the method would lose its order.
 *
 * Time enters a model only through jumps at known times, its time events (the Stewart
 * payload step): both solvers end a step exactly at the next one (as at the end of a
 * communication step), and the inputs and the time-dependent terms are held over a step
 * at their value at its start.  So the models are autonomous within a step, no time
 * derivative enters the stages, and a step that ends at a jump integrates the side before
 * it: its last stage, at the jump's time, does not see the other side. */
#include <math.h>
#include <stdio.h>

#include "cosimulation.h"

enum { SOLVER_RK4 = 1, SOLVER_ROSENBROCK = 2 };

/* One classical Runge-Kutta step of length dt, ending at time t1 [s]. */
static int rk4_step(Model *m, double dt, double t1) {
    double x0[N_STATES], x[N_STATES], k[N_STATES], sum[N_STATES];
    int i;
    model_get_states(m, x0);
    model_get_derivatives(m, k); /* k1 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] = k[i];
        x[i] = x0[i] + 0.5 * dt * k[i];
    }
    model_set_states(m, x);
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
    if (model_evaluate(m)) return 1;
    model_get_derivatives(m, k); /* k4 */
    for (i = 0; i < N_STATES; i++) x[i] = x0[i] + dt / 6.0 * (sum[i] + k[i]);
    model_set_states(m, x);
    m->time = t1;
    return model_evaluate(m);
}

/* Advance to t_end [s] in ceil((t_end - time) / step_size) equal RK4 steps. */
static int rk4_advance(Model *m, double t_end) {
    const double t0 = m->time, h = t_end - t0;
    int n = (int)ceil(h / m->real[VR_step_size] - 1e-9), i;
    double dt;
    if (n < 1) n = 1;
    dt = h / n;
    for (i = 0; i < n; i++)
        if (rk4_step(m, dt, i == n - 1 ? t_end : t0 + (i + 1) * dt)) return 1;
    return 0;
}

/* ROS34PW2 in the transformed form of Hairer & Wanner (IV.7.25) that needs no products
 * with T: with W = I - h gamma T,
 *   W U_i = h gamma (f(y + sum_j A_ij U_j) + sum_j C_ij U_j / h),  y_new = y + sum_i M_i U_i,
 * A = alpha Gamma^-1, C = diag(1 / gamma) - Gamma^-1, M = b Gamma^-1 from the published
 * alpha, Gamma, b; E = (b - b_hat) Gamma^-1 estimates the local error against the embedded
 * second-order solution. */
#define STAGES 4
static const double GAMMA = 0.435866521508459;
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
 * |error| / (tolerance (nominal + |y|)), each state's tolerance from model_tolerances), or a
 * negative number on failure.  The model is
 * left at the last stage. */
static double rosenbrock_step(Model *m, double dt, const double *y0, double *y_new) {
    double y[N_STATES], r[N_STATES], u[STAGES][N_STATES], tol[N_STATES], error = 0.0;
    const double g = dt * GAMMA;
    int s, j, i;
    model_tolerances(m, tol);
    if (model_stiff_prepare(m, g)) return -1.0;
    for (s = 0; s < STAGES; s++) {
        if (s > 0) {
            for (i = 0; i < N_STATES; i++) y[i] = y0[i];
            for (j = 0; j < s; j++)
                for (i = 0; i < N_STATES; i++) y[i] += A[s][j] * u[j][i];
            model_set_states(m, y);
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
        e = fabs(e) / (tol[i] * (STATE_NOMINAL[i] + fabs(y_new[i])));
        if (e > error) error = e;
    }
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

/* Advance to t_end [s] with ROS34PW2 steps of at most step_size, each short enough for the
 * tolerance (a step that is not is repeated shorter) and ended at the first switch inside
 * it (the rest of the step follows).  The step carries over to the next call in
 * m->solver_step. */
static int rosenbrock_advance(Model *m, double t_end) {
    double y0[N_STATES], y1[N_STATES], z0[MAX_SWITCHES];
    const double h_max = m->real[VR_step_size];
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
    const double t_end = m->time + h;
    while (m->time < t_end) { /* up to the next time event, then on */
        const double t_stop = fmin(t_end, model_time_event(m));
        if (m->integer[VI_solver] == SOLVER_ROSENBROCK ? rosenbrock_advance(m, t_stop) : rk4_advance(m, t_stop))
            return 1;
    }
    return 0;
}
