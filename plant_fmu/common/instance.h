/* One FMU instance, whatever the FMI version (instance.c): the model, its phase in the FMI
 * state machine, the checks of inputs and parameters, the Co-Simulation step, the Model
 * Exchange states and the saved FMU states.  The FMI 2.0 and 3.0 wrappers (fmu_wrapper.c,
 * fmi3_wrapper.c) only translate their API to these functions.  Every function that can
 * fail logs why and returns STATUS_ERROR. */
#ifndef INSTANCE_H
#define INSTANCE_H

#include "model.h"

#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

typedef enum { STATUS_OK, STATUS_WARNING, STATUS_DISCARD, STATUS_ERROR, STATUS_FATAL } Status; /* as fmi2/fmi3Status */
typedef enum { INSTANTIATED, INITIALIZATION, RUNNING, TERMINATED, FAILED } Phase;

typedef struct Instance Instance;

/* The wrapper's route to its importer's logger. */
typedef void LogFunction(const Instance *c, Status status, const char *category, const char *message);

struct Instance {
    Model model;
    Phase phase;
    int logging_on;
    int initialized; /* initial states computed from the current parameters */
    int evaluated;   /* derivatives and outputs are up to date */
    char name[128];
    LogFunction *log;
};

/* A saved FMU state (fmi2FMUstate, fmi3FMUState). */
typedef struct Snapshot Snapshot;

/* Allocate an instance of `size` bytes (a wrapper's struct that begins with an Instance),
 * with the start values; NULL if out of memory. */
Instance *instance_new(size_t size, const char *name, LogFunction *log);
void instance_free(Instance *c);

/* Is `token` this binary's GUID (instantiation token)?  Logged if not. */
Status instance_check_token(Instance *c, const char *token);

/* Log through the wrapper (errors always, the rest when logging is on); returns `status`. */
Status instance_log(const Instance *c, Status status, const char *fmt, const char *detail);

void instance_reset(Instance *c);
Status instance_enter_initialization(Instance *c, double start_time);
Status instance_exit_initialization(Instance *c);

/* Before reading variables: derivatives and outputs up to date. */
Status instance_prepare_read(Instance *c);
/* Set element `index` of Model.real / .integer / .boolean, with the checks of its causality
 * and variability (after initialization only a tunable Real parameter, between steps). */
Status instance_set_real(Instance *c, unsigned index, double value);
Status instance_set_integer(Instance *c, unsigned index, int value);
Status instance_set_boolean(Instance *c, unsigned index, int value);

/* Co-Simulation: advance from t by h [s]. */
Status instance_do_step(Instance *c, double t, double h);

/* Model Exchange. */
Status instance_set_time(Instance *c, double time);
Status instance_set_states(Instance *c, const double *x, size_t n);
Status instance_get_states(Instance *c, double *x, size_t n);
Status instance_get_derivatives(Instance *c, double *dx, size_t n);
Status instance_get_nominals(Instance *c, double *nominals, size_t n);
/* The model's next time event [s] (model_time_event), or INFINITY. */
double instance_next_time_event(const Instance *c);

/* Saved states: get (into *state, allocated if NULL), set, free, and serialize to bytes
 * that this binary can read back (on the same platform). */
Status instance_get_state(Instance *c, Snapshot **state);
Status instance_set_state(Instance *c, const Snapshot *state);
void instance_free_state(Snapshot *state);
size_t instance_serialized_size(void);
Status instance_serialize(Instance *c, const Snapshot *state, unsigned char *bytes, size_t size);
Status instance_deserialize(Instance *c, const unsigned char *bytes, size_t size, Snapshot **state);

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
