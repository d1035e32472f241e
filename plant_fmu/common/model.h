/* The interface between the shared FMI wrappers (fmu_wrapper.c for FMI 2.0, fmi3_wrapper.c
 * for FMI 3.0) and one plant model (model.c).  All variables live in arrays indexed by
 * their FMI 2.0 value reference; the generated model_variables.h names them (VR_* for Reals,
 * VI_* for Integers and Enumerations, VB_* for Booleans), lists which Reals are the
 * continuous states and their derivatives and which parameters are tunable (REAL_TUNABLE),
 * and gives each state's position (STATE_*).
 * The wrappers own the FMI state machine and input checks, cosimulation.c the solvers of
 * Co-Simulation; the model only evaluates its equations, says where they have kinks and
 * jumps and, for the linearly implicit solver, solves with the Jacobian of its stiff terms. */
#ifndef MODEL_H
#define MODEL_H

#include <stddef.h>

#include "model_variables.h"

/* Nothing but the FMI functions leaves the shared library, whatever the build flags: two
 * FMUs loaded into one process must not call into each other's model_* functions. */
#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

#define MESSAGE_SIZE 512

typedef struct ModelData ModelData; /* the model's own derived constants, defined in model.c */

typedef struct {
    double real[N_REAL];
    int integer[N_INTEGER];
    int boolean[N_BOOLEAN];
    double time;         /* s */
    double solver_step;  /* the adaptive Co-Simulation solver's next internal step, s (0: none yet) */
    ModelData *data;
    char message[MESSAGE_SIZE]; /* set by the model to explain a failure or a warning */
} Model;

/* Size of ModelData, so that the wrapper can allocate (and copy) it. */
size_t model_data_size(void);

/* Check the parameters; on failure write a message naming the parameter into
 * m->message and return nonzero.  Called when initialization ends, and again while the
 * model runs whenever a tunable parameter is set (between steps). */
int model_check_parameters(Model *m);

/* Compute derived constants from the parameters and set the initial states.  A tunable
 * parameter (REAL_TUNABLE) enters no derived constant: model_evaluate reads it each time,
 * so that a value set between steps holds from the next evaluation on. */
void model_initialize(Model *m);

/* From time, parameters, inputs and states: compute every derivative and output in
 * m->real.  Return nonzero (with m->message) if the result is not finite. */
int model_evaluate(Model *m);

/* The linearly implicit solver's matrix W = I - g T, where T is the model's Jacobian of its
 * stiff terms (d derivatives / d states) at the state of the last model_evaluate and g is
 * the solver's step times its gamma [s].  Prepare (build and factor) W; return nonzero
 * (with m->message) if it is singular. */
int model_stiff_prepare(Model *m, double g);

/* x = W^-1 r for the W of the last model_stiff_prepare; r, x in state order (N_STATES). */
void model_stiff_solve(const Model *m, const double r[N_STATES], double x[N_STATES]);

/* The local error each state may take on the adaptive solver's next step from the state of
 * the last model_evaluate, in units of (its nominal + |value|): the solver's tolerance, or
 * tighter where the model needs it. */
void model_tolerances(const Model *m, double tolerance[N_STATES]);

/* The switching functions of the last model_evaluate: where one changes sign between two
 * states, the equations have a kink or a jump in between, and the solver ends its step
 * there.  Returns their number (at most MAX_SWITCHES). */
#define MAX_SWITCHES 64
int model_switches(const Model *m, double z[MAX_SWITCHES]);

/* The first time after m->time [s] at which the equations jump by time alone (a time event,
 * e.g. a load that lands at a set time), or INFINITY.  The Co-Simulation solvers end a step
 * exactly there; Model Exchange importers are told it as the next event time. */
double model_time_event(const Model *m);

/* The continuous states and their derivatives, copied to or from x in state order. */
static inline void model_get_states(const Model *m, double *x) {
    int i;
    for (i = 0; i < N_STATES; i++) x[i] = m->real[STATE_VR[i]];
}

static inline void model_set_states(Model *m, const double *x) {
    int i;
    for (i = 0; i < N_STATES; i++) m->real[STATE_VR[i]] = x[i];
}

static inline void model_get_derivatives(const Model *m, double *dx) {
    int i;
    for (i = 0; i < N_STATES; i++) dx[i] = m->real[DERIVATIVE_VR[i]];
}

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
