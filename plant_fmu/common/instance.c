/* One FMU instance, whatever the FMI version (see instance.h).  Inputs and parameters must be
 * finite; parameters are checked by the solver and the model when initialization ends, and
 * a tunable one set between steps when it is set. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosimulation.h"
#include "instance.h"

Status instance_log(const Instance *c, Status status, const char *fmt, const char *detail) {
    char text[MESSAGE_SIZE + 128];
    if (c->log && (c->logging_on || status >= STATUS_ERROR)) {
        snprintf(text, sizeof text, fmt, detail);
        c->log(c, status, status >= STATUS_ERROR ? "logStatusError" : "logStatusWarning", text);
    }
    return status;
}

static Status fail(Instance *c, const char *fmt, const char *detail) {
    return instance_log(c, STATUS_ERROR, fmt, detail);
}

void instance_reset(Instance *c) {
    memcpy(c->model.real, REAL_START, sizeof REAL_START);
    memcpy(c->model.integer, INTEGER_START, sizeof INTEGER_START);
    memcpy(c->model.boolean, BOOLEAN_START, sizeof BOOLEAN_START);
    c->model.time = 0.0;
    c->model.solver_step = 0.0;
    c->phase = INSTANTIATED;
    c->initialized = 0;
    c->evaluated = 0;
}

Instance *instance_new(size_t size, const char *name, LogFunction *log) {
    Instance *c = calloc(1, size);
    if (!c) return NULL;
    c->model.data = calloc(1, model_data_size());
    if (!c->model.data) {
        free(c);
        return NULL;
    }
    snprintf(c->name, sizeof c->name, "%s", name ? name : MODEL_NAME);
    c->log = log;
    instance_reset(c);
    return c;
}

Status instance_check_token(Instance *c, const char *token) {
    if (token && strcmp(token, MODEL_GUID) == 0) return STATUS_OK;
    return fail(c, "GUID mismatch: this binary is %s", MODEL_GUID);
}

void instance_free(Instance *c) {
    if (!c) return;
    free(c->model.data);
    free(c);
}

/* Check parameters and compute the initial state, once per initialization. */
static Status ensure_initialized(Instance *c) {
    if (c->initialized) return STATUS_OK;
    c->model.message[0] = '\0';
    if (cosimulation_check_parameters(&c->model) || model_check_parameters(&c->model)) {
        c->phase = FAILED;
        return fail(c, "invalid parameter: %s", c->model.message);
    }
    model_initialize(&c->model);
    c->model.solver_step = 0.0;
    c->initialized = 1;
    c->evaluated = 0;
    return STATUS_OK;
}

static Status ensure_evaluated(Instance *c) {
    if (c->evaluated) return STATUS_OK;
    if (ensure_initialized(c) != STATUS_OK) return STATUS_ERROR;
    if (model_evaluate(&c->model)) {
        c->phase = FAILED;
        return fail(c, "%s", c->model.message);
    }
    c->evaluated = 1;
    return STATUS_OK;
}

Status instance_enter_initialization(Instance *c, double start_time) {
    if (c->phase != INSTANTIATED) return fail(c, "%s", "initialization entered twice");
    c->model.time = start_time;
    c->phase = INITIALIZATION;
    return STATUS_OK;
}

Status instance_exit_initialization(Instance *c) {
    if (c->phase != INITIALIZATION) return fail(c, "%s", "initialization left outside initialization");
    if (ensure_evaluated(c) != STATUS_OK) return STATUS_ERROR;
    c->phase = RUNNING;
    return STATUS_OK;
}

/* ---- variables ---- */

Status instance_prepare_read(Instance *c) {
    if (c->phase == INITIALIZATION || c->phase == RUNNING) return ensure_evaluated(c);
    return STATUS_OK;
}

static int parameters_fixed(const Instance *c) { return c->phase != INSTANTIATED && c->phase != INITIALIZATION; }

/* A tunable parameter set between steps (phase RUNNING): checked by the same rules as at
 * initialization, and refused, the old value kept, if it breaks one.  The states stay as
 * they are; the derivatives and outputs are evaluated anew with the value, and the adaptive
 * solver's next step starts at step_size again, as after initialization (its step size came
 * from the equations before the change).  The Rosenbrock solver's matrix is built from each
 * evaluation, so nothing else is cached. */
static Status tune(Instance *c, unsigned index, double value) {
    char detail[MESSAGE_SIZE + 96];
    const double old = c->model.real[index];
    c->model.real[index] = value;
    c->model.message[0] = '\0';
    if (cosimulation_check_parameters(&c->model) || model_check_parameters(&c->model)) {
        snprintf(detail, sizeof detail, "invalid parameter: %s; %s keeps %g", c->model.message, REAL_NAME[index], old);
        c->model.real[index] = old;
        return fail(c, "%s", detail);
    }
    c->model.solver_step = 0.0;
    c->evaluated = 0;
    return STATUS_OK;
}

Status instance_set_real(Instance *c, unsigned index, double value) {
    char detail[160];
    if (index >= N_REAL) return fail(c, "%s", "setting a Real: unknown value reference");
    if (!isfinite(value)) {
        snprintf(detail, sizeof detail, "%s = %g is not finite; value rejected", REAL_NAME[index], value);
        return fail(c, "%s", detail);
    }
    if (REAL_CAUSALITY[index] == CAUSALITY_PARAMETER) {
        if (parameters_fixed(c)) {
            if (REAL_TUNABLE[index] && c->phase == RUNNING) return tune(c, index, value);
            snprintf(detail, sizeof detail, REAL_TUNABLE[index] ? "parameter %s is tunable only between steps"
                                                                : "parameter %s is fixed after initialization",
                     REAL_NAME[index]);
            return fail(c, "%s", detail);
        }
        c->initialized = 0;
    } else if (REAL_CAUSALITY[index] != CAUSALITY_INPUT) {
        snprintf(detail, sizeof detail, "%s is computed by the FMU and cannot be set", REAL_NAME[index]);
        return fail(c, "%s", detail);
    }
    c->model.real[index] = value;
    c->evaluated = 0;
    return STATUS_OK;
}

/* Every Integer, Enumeration and Boolean of the models is a parameter. */
static Status set_parameter(Instance *c, int *array, unsigned size, unsigned index, int value) {
    if (parameters_fixed(c)) return fail(c, "%s", "Integer and Boolean parameters are fixed after initialization");
    if (index >= size) return fail(c, "%s", "setting an Integer or Boolean: unknown value reference");
    array[index] = value;
    c->initialized = 0;
    c->evaluated = 0;
    return STATUS_OK;
}

Status instance_set_integer(Instance *c, unsigned index, int value) {
    return set_parameter(c, c->model.integer, N_INTEGER, index, value);
}

Status instance_set_boolean(Instance *c, unsigned index, int value) {
    return set_parameter(c, c->model.boolean, N_BOOLEAN, index, value);
}

/* ---- Co-Simulation ---- */

Status instance_do_step(Instance *c, double t, double h) {
    if (c->phase != RUNNING) return fail(c, "%s", "doStep: the FMU is not initialized or has failed");
    if (!(h > 0.0) || !isfinite(h)) return fail(c, "%s", "doStep: the step size must be positive and finite");
    if (ensure_evaluated(c) != STATUS_OK) return STATUS_ERROR;
    c->model.time = t;
    if (cosimulation_advance(&c->model, h)) {
        c->phase = FAILED;
        return fail(c, "%s", c->model.message);
    }
    return STATUS_OK;
}

/* ---- Model Exchange ---- */

Status instance_set_time(Instance *c, double time) {
    c->model.time = time;
    c->evaluated = 0;
    return STATUS_OK;
}

Status instance_set_states(Instance *c, const double *x, size_t n) {
    size_t i;
    if (n != N_STATES) return fail(c, "%s", "setting the continuous states: wrong number of states");
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return fail(c, "%s", "setting the continuous states: a state is not finite");
    if (ensure_initialized(c) != STATUS_OK) return STATUS_ERROR;
    model_set_states(&c->model, x);
    c->evaluated = 0;
    return STATUS_OK;
}

Status instance_get_states(Instance *c, double *x, size_t n) {
    if (n != N_STATES) return fail(c, "%s", "getting the continuous states: wrong number of states");
    if (ensure_initialized(c) != STATUS_OK) return STATUS_ERROR;
    model_get_states(&c->model, x);
    return STATUS_OK;
}

Status instance_get_derivatives(Instance *c, double *dx, size_t n) {
    if (n != N_STATES) return fail(c, "%s", "getting the derivatives: wrong number of states");
    if (ensure_evaluated(c) != STATUS_OK) return STATUS_ERROR;
    model_get_derivatives(&c->model, dx);
    return STATUS_OK;
}

Status instance_get_nominals(Instance *c, double *nominals, size_t n) {
    if (n != N_STATES) return fail(c, "%s", "getting the nominals: wrong number of states");
    memcpy(nominals, STATE_NOMINAL, sizeof STATE_NOMINAL);
    return STATUS_OK;
}

double instance_next_time_event(const Instance *c) { return model_time_event(&c->model); }

/* ---- saved FMU states ---- */

struct Snapshot {
    Model model; /* model.data points to data[] */
    Phase phase;
    int initialized, evaluated;
    double data[]; /* the ModelData */
};

/* What a serialized state begins with: it must come from this very model and binary. */
typedef struct {
    char magic[8];
    char guid[48];
    unsigned long long size; /* of the snapshot that follows */
} Header;

static const char MAGIC[8] = "FMUSTAT1";

static size_t snapshot_size(void) {
    return sizeof(Snapshot) + (model_data_size() + sizeof(double) - 1) / sizeof(double) * sizeof(double);
}

static void copy_model(Model *to, const Model *from) {
    ModelData *own = to->data;
    memcpy(to, from, sizeof *to);
    to->data = own;
    memcpy(own, from->data, model_data_size());
}

Status instance_get_state(Instance *c, Snapshot **state) {
    Snapshot *s = *state;
    if (c->phase == FAILED) return fail(c, "%s", "getting the FMU state: the FMU has failed");
    if (!s) {
        s = calloc(1, snapshot_size());
        if (!s) return fail(c, "%s", "getting the FMU state: out of memory");
        s->model.data = (ModelData *)s->data;
    }
    copy_model(&s->model, &c->model);
    s->phase = c->phase;
    s->initialized = c->initialized;
    s->evaluated = c->evaluated;
    *state = s;
    return STATUS_OK;
}

Status instance_set_state(Instance *c, const Snapshot *s) {
    if (!s) return fail(c, "%s", "setting the FMU state: no state given");
    copy_model(&c->model, &s->model);
    c->phase = s->phase;
    c->initialized = s->initialized;
    c->evaluated = s->evaluated;
    return STATUS_OK;
}

void instance_free_state(Snapshot *s) { free(s); }

size_t instance_serialized_size(void) { return sizeof(Header) + snapshot_size(); }

Status instance_serialize(Instance *c, const Snapshot *s, unsigned char *bytes, size_t size) {
    Header h;
    if (!s || size != instance_serialized_size()) return fail(c, "%s", "serializing the FMU state: wrong size or no state");
    memset(&h, 0, sizeof h);
    memcpy(h.magic, MAGIC, sizeof h.magic);
    snprintf(h.guid, sizeof h.guid, "%s", MODEL_GUID);
    h.size = snapshot_size();
    memcpy(bytes, &h, sizeof h);
    memcpy(bytes + sizeof h, s, snapshot_size());
    return STATUS_OK;
}

Status instance_deserialize(Instance *c, const unsigned char *bytes, size_t size, Snapshot **state) {
    Header h;
    Snapshot *s = *state;
    if (size != instance_serialized_size()) return fail(c, "%s", "deserializing the FMU state: wrong size");
    memcpy(&h, bytes, sizeof h);
    if (memcmp(h.magic, MAGIC, sizeof h.magic) != 0 || strncmp(h.guid, MODEL_GUID, sizeof h.guid) != 0 ||
        h.size != snapshot_size())
        return fail(c, "%s", "deserializing the FMU state: the bytes are not a state of this FMU");
    if (!s) {
        s = calloc(1, snapshot_size());
        if (!s) return fail(c, "%s", "deserializing the FMU state: out of memory");
    }
    memcpy(s, bytes + sizeof h, snapshot_size());
    s->model.data = (ModelData *)s->data;
    *state = s;
    return STATUS_OK;
}
