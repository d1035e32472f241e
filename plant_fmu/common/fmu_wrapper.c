/* FMI 2.0 Co-Simulation and Model Exchange over one model.c: the FMI 2.0 API translated to
 * the version-independent instance (instance.h).  Value references are the indices of
 * Model.real, .integer and .boolean. */
#include <math.h>

#include "fmi2Functions.h"
#include "instance.h"

typedef struct {
    Instance core; /* first, so that an fmi2Component is also an Instance */
    fmi2CallbackFunctions callbacks;
} Fmi2Instance;

/* The importer's logger takes the message as a format string (FMPy does not expand
 * variadic arguments), so a literal '%' is doubled. */
static void log_fmi2(const Instance *core, Status status, const char *category, const char *message) {
    const Fmi2Instance *c = (const Fmi2Instance *)core;
    char escaped[2 * (MESSAGE_SIZE + 128)];
    size_t i, j;
    if (!c->callbacks.logger) return;
    for (i = j = 0; message[i] && j + 2 < sizeof escaped; i++) {
        escaped[j++] = message[i];
        if (message[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    c->callbacks.logger(c->callbacks.componentEnvironment, core->name, (fmi2Status)status, category, escaped);
}

static fmi2Status fail(fmi2Component comp, const char *what) {
    return (fmi2Status)instance_log(comp, STATUS_ERROR, "%s", what);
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
    Fmi2Instance *c;
    (void)type;
    (void)location;
    (void)visible;
    if (!callbacks) return NULL;
    c = (Fmi2Instance *)instance_new(sizeof *c, name, log_fmi2);
    if (!c) return NULL;
    c->callbacks = *callbacks;
    c->core.logging_on = logging_on;
    if (instance_check_token(&c->core, guid) != STATUS_OK) {
        instance_free(&c->core);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component comp) { instance_free(comp); }

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start_time, fmi2Boolean stop_time_defined, fmi2Real stop_time) {
    (void)tolerance_defined;
    (void)tolerance;
    (void)stop_time_defined;
    (void)stop_time;
    ((Instance *)comp)->model.time = start_time;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    return (fmi2Status)instance_enter_initialization(c, c->model.time);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) { return (fmi2Status)instance_exit_initialization(comp); }

fmi2Status fmi2Terminate(fmi2Component comp) {
    ((Instance *)comp)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    instance_reset(comp);
    return fmi2OK;
}

/* ---- getters and setters ---- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *c = comp;
    size_t i;
    if (instance_prepare_read(c) != STATUS_OK) return fmi2Error;
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REAL) return fail(c, "fmi2GetReal: unknown value reference");
        value[i] = c->model.real[vr[i]];
    }
    return fmi2OK;
}

static fmi2Status get_ints(Instance *c, const int *array, size_t size, const fmi2ValueReference vr[], size_t n,
                           fmi2Integer value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= size) return fail(c, "unknown value reference");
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
    return n ? fail(comp, "this FMU has no String variables") : fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (instance_set_real(comp, vr[i], value[i]) != STATUS_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (instance_set_integer(comp, vr[i], value[i]) != STATUS_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (instance_set_boolean(comp, vr[i], value[i] != fmi2False) != STATUS_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail(comp, "this FMU has no String variables") : fmi2OK;
}

/* ---- FMU state ---- */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    return (fmi2Status)instance_get_state(comp, (Snapshot **)state);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    return (fmi2Status)instance_set_state(comp, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)comp;
    instance_free_state(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    (void)comp;
    (void)state;
    *size = instance_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    return (fmi2Status)instance_serialize(comp, state, (unsigned char *)bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    return (fmi2Status)instance_deserialize(comp, (const unsigned char *)bytes, size, (Snapshot **)state);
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
    return fail(comp, "fmi2GetDirectionalDerivative is not supported");
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    (void)comp;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    const double next = instance_next_time_event(comp);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = isfinite(next) ? fmi2True : fmi2False;
    info->nextEventTime = isfinite(next) ? next : 0.0;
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

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) { return (fmi2Status)instance_set_time(comp, time); }

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t n) {
    return (fmi2Status)instance_set_states(comp, x, n);
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t n) {
    return (fmi2Status)instance_get_states(comp, x, n);
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t n) {
    return (fmi2Status)instance_get_derivatives(comp, dx, n);
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real indicators[], size_t n) {
    (void)indicators;
    return n ? fail(comp, "this FMU has no event indicators") : fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real nominals[], size_t n) {
    return (fmi2Status)instance_get_nominals(comp, nominals, n);
}

/* ---- Co-Simulation ---- */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    (void)no_set_prior;
    return (fmi2Status)instance_do_step(comp, t, h);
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
    return n ? fail(comp, "input derivatives are not supported") : fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return n ? fail(comp, "output derivatives are not supported") : fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)comp;
    (void)s;
    *value = fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((Instance *)comp)->model.time;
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
