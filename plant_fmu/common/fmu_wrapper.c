/* FMI 2.0 Co-Simulation and Model Exchange over one model.c (see model.h).
 *
 * Co-Simulation integrates with the classical fourth-order Runge-Kutta method at the fixed
 * internal step `step_size` (a parameter): a communication step h is split into
 * ceil(h / step_size) equal sub-steps, so the result depends only on the inputs and h,
 * never on timing or on the machine's load.  Inputs and parameters must be finite;
 * parameters are checked by the model when initialization ends. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

typedef enum { INSTANTIATED, INITIALIZATION, RUNNING, TERMINATED, FAILED } Phase;

typedef struct {
    Model model;
    fmi2Type type;
    fmi2CallbackFunctions callbacks;
    char name[128];
    Phase phase;
    fmi2Boolean logging_on;
    int initialized; /* initial states computed from the current parameters */
    int evaluated;   /* derivatives and outputs are up to date */
} Instance;

static void log_message(Instance *c, fmi2Status status, const char *category, const char *fmt, ...) {
    char text[MESSAGE_SIZE + 128], escaped[2 * (MESSAGE_SIZE + 128)];
    va_list args;
    size_t i, j;
    if (!c->callbacks.logger || (!c->logging_on && status < fmi2Error)) return;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    /* the message goes out as the format string (importers such as FMPy do not expand
     * variadic arguments), so a literal '%' is doubled */
    for (i = j = 0; text[i] && j + 2 < sizeof escaped; i++) {
        escaped[j++] = text[i];
        if (text[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status, category, escaped);
}

static fmi2Status fail(Instance *c, const char *fmt, const char *detail) {
    log_message(c, fmi2Error, "logStatusError", fmt, detail);
    return fmi2Error;
}

static void load_start_values(Instance *c) {
    memcpy(c->model.real, REAL_START, sizeof REAL_START);
    memcpy(c->model.integer, INTEGER_START, sizeof INTEGER_START);
    memcpy(c->model.boolean, BOOLEAN_START, sizeof BOOLEAN_START);
    c->model.time = 0.0;
    c->initialized = 0;
    c->evaluated = 0;
}

/* Check parameters and compute the initial state, once per initialization. */
static fmi2Status ensure_initialized(Instance *c) {
    if (c->initialized) return fmi2OK;
    c->model.message[0] = '\0';
    if (model_check_parameters(&c->model)) {
        c->phase = FAILED;
        return fail(c, "invalid parameter: %s", c->model.message);
    }
    model_initialize(&c->model);
    c->initialized = 1;
    c->evaluated = 0;
    return fmi2OK;
}

static fmi2Status ensure_evaluated(Instance *c) {
    if (c->evaluated) return fmi2OK;
    if (ensure_initialized(c) != fmi2OK) return fmi2Error;
    if (model_evaluate(&c->model)) {
        c->phase = FAILED;
        return fail(c, "%s", c->model.message);
    }
    c->evaluated = 1;
    return fmi2OK;
}

/* ---- common functions ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)n;
    (void)categories;
    ((Instance *)comp)->logging_on = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                              fmi2Boolean logging_on) {
    Instance *c;
    (void)location;
    (void)visible;
    if (!callbacks) return NULL;
    c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->model.data = calloc(1, model_data_size());
    c->callbacks = *callbacks;
    c->type = type;
    c->logging_on = logging_on;
    snprintf(c->name, sizeof c->name, "%s", name ? name : MODEL_NAME);
    if (!c->model.data) {
        free(c);
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        fail(c, "GUID mismatch: this binary is %s", MODEL_GUID);
        free(c->model.data);
        free(c);
        return NULL;
    }
    load_start_values(c);
    c->phase = INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return;
    free(c->model.data);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start_time, fmi2Boolean stop_time_defined, fmi2Real stop_time) {
    Instance *c = comp;
    (void)tolerance_defined;
    (void)tolerance;
    (void)stop_time_defined;
    (void)stop_time;
    c->model.time = start_time;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    if (c->phase != INSTANTIATED) return fail(c, "%s", "fmi2EnterInitializationMode called twice");
    c->phase = INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    if (c->phase != INITIALIZATION) return fail(c, "%s", "fmi2ExitInitializationMode outside initialization");
    if (ensure_evaluated(c) != fmi2OK) return fmi2Error;
    c->phase = RUNNING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ((Instance *)comp)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Instance *c = comp;
    load_start_values(c);
    c->phase = INSTANTIATED;
    return fmi2OK;
}

/* ---- getters and setters ---- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *c = comp;
    size_t i;
    if (c->phase == INITIALIZATION || c->phase == RUNNING) {
        if (ensure_evaluated(c) != fmi2OK) return fmi2Error;
    }
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REAL) return fail(c, "%s", "fmi2GetReal: unknown value reference");
        value[i] = c->model.real[vr[i]];
    }
    return fmi2OK;
}

static fmi2Status get_ints(Instance *c, const int *array, size_t size, const fmi2ValueReference vr[], size_t n,
                           fmi2Integer value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= size) return fail(c, "%s", "unknown value reference");
        value[i] = array[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Instance *c = comp;
    return get_ints(c, c->model.integer, N_INTEGER, vr, n, value);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Instance *c = comp;
    return get_ints(c, c->model.boolean, N_BOOLEAN, vr, n, value);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail(comp, "%s", "this FMU has no String variables") : fmi2OK;
}

static int parameters_fixed(const Instance *c) { return c->phase != INSTANTIATED && c->phase != INITIALIZATION; }

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *c = comp;
    size_t i;
    char detail[160];
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REAL) return fail(c, "%s", "fmi2SetReal: unknown value reference");
        if (!isfinite(value[i])) {
            snprintf(detail, sizeof detail, "%s = %g is not finite; value rejected", REAL_NAME[vr[i]], value[i]);
            return fail(c, "%s", detail);
        }
        if (REAL_CAUSALITY[vr[i]] == CAUSALITY_PARAMETER) {
            if (parameters_fixed(c)) {
                snprintf(detail, sizeof detail, "parameter %s is fixed after initialization", REAL_NAME[vr[i]]);
                return fail(c, "%s", detail);
            }
            c->initialized = 0;
        } else if (REAL_CAUSALITY[vr[i]] != CAUSALITY_INPUT) {
            snprintf(detail, sizeof detail, "%s is computed by the FMU and cannot be set", REAL_NAME[vr[i]]);
            return fail(c, "%s", detail);
        }
        c->model.real[vr[i]] = value[i];
        c->evaluated = 0;
    }
    return fmi2OK;
}

static fmi2Status set_ints(Instance *c, int *array, size_t size, const fmi2ValueReference vr[], size_t n,
                           const fmi2Integer value[]) {
    size_t i;
    if (parameters_fixed(c) && n) return fail(c, "%s", "Integer and Boolean parameters are fixed after initialization");
    for (i = 0; i < n; i++) {
        if (vr[i] >= size) return fail(c, "%s", "unknown value reference");
        array[vr[i]] = value[i];
    }
    c->initialized = 0;
    c->evaluated = 0;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Instance *c = comp;
    return set_ints(c, c->model.integer, N_INTEGER, vr, n, value);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Instance *c = comp;
    return set_ints(c, c->model.boolean, N_BOOLEAN, vr, n, value);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail(comp, "%s", "this FMU has no String variables") : fmi2OK;
}

/* ---- FMU state and directional derivatives: not supported (see modelDescription) ---- */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)state;
    return fail(comp, "%s", "fmi2GetFMUstate is not supported");
}
fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    (void)state;
    return fail(comp, "%s", "fmi2SetFMUstate is not supported");
}
fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)state;
    return fail(comp, "%s", "fmi2FreeFMUstate is not supported");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    (void)state;
    (void)size;
    return fail(comp, "%s", "fmi2SerializedFMUstateSize is not supported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    (void)state;
    (void)bytes;
    (void)size;
    return fail(comp, "%s", "fmi2SerializeFMUstate is not supported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    (void)bytes;
    (void)size;
    (void)state;
    return fail(comp, "%s", "fmi2DeSerializeFMUstate is not supported");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference unknown[], size_t n_unknown,
                                        const fmi2ValueReference known[], size_t n_known, const fmi2Real dknown[],
                                        fmi2Real dunknown[]) {
    (void)unknown;
    (void)n_unknown;
    (void)known;
    (void)n_known;
    (void)dknown;
    (void)dunknown;
    return fail(comp, "%s", "fmi2GetDirectionalDerivative is not supported");
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    (void)comp;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    (void)comp;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    (void)comp;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean no_set_state_prior, fmi2Boolean *enter_event,
                                       fmi2Boolean *terminate) {
    (void)comp;
    (void)no_set_state_prior;
    *enter_event = fmi2False;
    *terminate = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    Instance *c = comp;
    c->model.time = time;
    c->evaluated = 0;
    return fmi2OK;
}

static void set_states(Model *m, const double *x) {
    int i;
    for (i = 0; i < N_STATES; i++) m->real[STATE_VR[i]] = x[i];
}

static void get_states(const Model *m, double *x) {
    int i;
    for (i = 0; i < N_STATES; i++) x[i] = m->real[STATE_VR[i]];
}

static void get_derivatives(const Model *m, double *dx) {
    int i;
    for (i = 0; i < N_STATES; i++) dx[i] = m->real[DERIVATIVE_VR[i]];
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t n) {
    Instance *c = comp;
    size_t i;
    if (n != N_STATES) return fail(c, "%s", "fmi2SetContinuousStates: wrong number of states");
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return fail(c, "%s", "fmi2SetContinuousStates: state is not finite");
    if (ensure_initialized(c) != fmi2OK) return fmi2Error;
    set_states(&c->model, x);
    c->evaluated = 0;
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t n) {
    Instance *c = comp;
    if (n != N_STATES) return fail(c, "%s", "fmi2GetContinuousStates: wrong number of states");
    if (ensure_initialized(c) != fmi2OK) return fmi2Error;
    get_states(&c->model, x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t n) {
    Instance *c = comp;
    if (n != N_STATES) return fail(c, "%s", "fmi2GetDerivatives: wrong number of states");
    if (ensure_evaluated(c) != fmi2OK) return fmi2Error;
    get_derivatives(&c->model, dx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real indicators[], size_t n) {
    (void)indicators;
    return n ? fail(comp, "%s", "this FMU has no event indicators") : fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real nominals[], size_t n) {
    size_t i;
    (void)comp;
    for (i = 0; i < n; i++) nominals[i] = 1.0;
    return fmi2OK;
}

/* ---- Co-Simulation ---- */

/* One classical Runge-Kutta step of length dt.  On entry the derivatives in m->real belong
 * to the current state; on exit states, derivatives and outputs belong to the new state. */
static int rk4_step(Model *m, double dt) {
    double x0[N_STATES], x[N_STATES], k[N_STATES], sum[N_STATES];
    const double t0 = m->time;
    int i;
    get_states(m, x0);
    get_derivatives(m, k); /* k1 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] = k[i];
        x[i] = x0[i] + 0.5 * dt * k[i];
    }
    set_states(m, x);
    m->time = t0 + 0.5 * dt;
    if (model_evaluate(m)) return 1;
    get_derivatives(m, k); /* k2 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] += 2.0 * k[i];
        x[i] = x0[i] + 0.5 * dt * k[i];
    }
    set_states(m, x);
    if (model_evaluate(m)) return 1;
    get_derivatives(m, k); /* k3 */
    for (i = 0; i < N_STATES; i++) {
        sum[i] += 2.0 * k[i];
        x[i] = x0[i] + dt * k[i];
    }
    set_states(m, x);
    m->time = t0 + dt;
    if (model_evaluate(m)) return 1;
    get_derivatives(m, k); /* k4 */
    for (i = 0; i < N_STATES; i++) x[i] = x0[i] + dt / 6.0 * (sum[i] + k[i]);
    set_states(m, x);
    return model_evaluate(m);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    Instance *c = comp;
    Model *m = &c->model;
    int n, i;
    double dt;
    (void)no_set_prior;
    if (c->phase != RUNNING) return fail(c, "%s", "fmi2DoStep: the FMU is not initialized or has failed");
    if (!(h > 0.0) || !isfinite(h)) return fail(c, "%s", "fmi2DoStep: the step size must be positive and finite");
    if (ensure_evaluated(c) != fmi2OK) return fmi2Error;
    n = (int)ceil(h / m->real[VR_step_size] - 1e-9);
    if (n < 1) n = 1;
    dt = h / n;
    m->time = t;
    for (i = 0; i < n; i++) {
        if (rk4_step(m, dt)) {
            c->phase = FAILED;
            return fail(c, "%s", m->message);
        }
    }
    m->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    (void)comp;
    return fmi2OK;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return n ? fail(comp, "%s", "input derivatives are not supported") : fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return n ? fail(comp, "%s", "output derivatives are not supported") : fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)comp;
    (void)s;
    *value = fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Instance *c = comp;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = c->model.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)comp;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)comp;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)comp;
    (void)s;
    (void)value;
    return fmi2Discard;
}
