/* FMI 3.0 Co-Simulation and Model Exchange over one model.c: the FMI 3.0 API translated to
 * the version-independent instance (instance.h).  An FMI 3.0 value reference names a whole
 * array (fmi3_variables.h: its type, first element and size in Model.real, .integer or
 * .boolean); 0 is the time.  Clocks, Scheduled Execution, event mode in Co-Simulation and
 * intermediate updates are not offered. */
#include <math.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi3_variables.h"
#include "instance.h"

typedef struct {
    Instance core; /* first, so that an fmi3Instance is also an Instance */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmi3Instance;

static void log_fmi3(const Instance *core, Status status, const char *category, const char *message) {
    const Fmi3Instance *c = (const Fmi3Instance *)core;
    if (c->log_message) c->log_message(c->environment, (fmi3Status)status, category, message);
}

static fmi3Status fail(fmi3Instance instance, const char *what) {
    return (fmi3Status)instance_log(instance, STATUS_ERROR, "%s", what);
}

static fmi3Instance instantiate(fmi3String name, fmi3String token, fmi3Boolean logging_on,
                                fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message) {
    Fmi3Instance *c = (Fmi3Instance *)instance_new(sizeof(Fmi3Instance), name, log_fmi3);
    if (!c) return NULL;
    c->environment = environment;
    c->log_message = log_message;
    c->core.logging_on = logging_on;
    if (instance_check_token(&c->core, token) != STATUS_OK) {
        instance_free(&c->core);
        return NULL;
    }
    return c;
}

/* ---- common functions ---- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n, const fmi3String categories[]) {
    (void)n;
    (void)categories;
    ((Instance *)instance)->logging_on = on;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean logging_on,
                                          fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message) {
    (void)resources;
    (void)visible;
    return instantiate(name, token, logging_on, environment, log_message);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging_on, fmi3Boolean event_mode_used,
                                         fmi3Boolean early_return_allowed, const fmi3ValueReference required[],
                                         size_t n_required, fmi3InstanceEnvironment environment,
                                         fmi3LogMessageCallback log_message,
                                         fmi3IntermediateUpdateCallback intermediate_update) {
    fmi3Instance c;
    (void)resources;
    (void)visible;
    (void)early_return_allowed;
    (void)required;
    (void)n_required;
    (void)intermediate_update;
    c = instantiate(name, token, logging_on, environment, log_message);
    if (c && event_mode_used) {
        fail(c, "Co-Simulation with event mode is not offered (hasEventMode is false)");
        instance_free(c);
        return NULL;
    }
    return c;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging_on,
                                               fmi3InstanceEnvironment environment,
                                               fmi3LogMessageCallback log_message, fmi3ClockUpdateCallback clock_update,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)name;
    (void)token;
    (void)resources;
    (void)visible;
    (void)logging_on;
    (void)clock_update;
    (void)lock;
    (void)unlock;
    if (log_message) log_message(environment, fmi3Error, "logStatusError", "Scheduled Execution is not offered");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { instance_free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tolerance_defined, fmi3Float64 tolerance,
                                       fmi3Float64 start_time, fmi3Boolean stop_time_defined, fmi3Float64 stop_time) {
    (void)tolerance_defined;
    (void)tolerance;
    (void)stop_time_defined;
    (void)stop_time;
    return (fmi3Status)instance_enter_initialization(instance, start_time);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)instance_exit_initialization(instance);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    (void)instance;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ((Instance *)instance)->phase = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    instance_reset(instance);
    return fmi3OK;
}

/* ---- getters and setters: one value reference, all elements of its array ---- */

/* The variable of value reference vr, if it has the given type. */
static const Variable3 *variable(Instance *c, fmi3ValueReference vr, int type) {
    if (vr >= N_VARIABLES3 || VARIABLES3[vr].type != type) {
        fail(c, "unknown value reference, or one of another type");
        return NULL;
    }
    return &VARIABLES3[vr];
}

/* The number of values the value references hold, or -1 (logged) if one is unknown. */
static long count_values(Instance *c, const fmi3ValueReference vr[], size_t n, int type, size_t n_values) {
    size_t i, total = 0;
    for (i = 0; i < n; i++) {
        const Variable3 *v = (type == TYPE_FLOAT64 && vr[i] == 0) ? &VARIABLES3[0] : variable(c, vr[i], type);
        if (!v) return -1;
        total += v->size;
    }
    if (total != n_values) {
        fail(c, "nValues does not match the sizes of the variables");
        return -1;
    }
    return (long)total;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 values[],
                          size_t n_values) {
    Instance *c = instance;
    size_t i, j, k = 0;
    if (count_values(c, vr, n, TYPE_FLOAT64, n_values) < 0 || instance_prepare_read(c) != STATUS_OK) return fmi3Error;
    for (i = 0; i < n; i++) {
        if (vr[i] == 0) {
            values[k++] = c->model.time;
            continue;
        }
        for (j = 0; j < VARIABLES3[vr[i]].size; j++) values[k++] = c->model.real[VARIABLES3[vr[i]].first + j];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 values[],
                          size_t n_values) {
    Instance *c = instance;
    size_t i, j, k = 0;
    for (i = 0; i < n; i++)
        if (vr[i] == 0) return fail(c, "the time is set with fmi3SetTime or fmi3DoStep");
    if (count_values(c, vr, n, TYPE_FLOAT64, n_values) < 0) return fmi3Error;
    for (i = 0; i < n; i++)
        for (j = 0; j < VARIABLES3[vr[i]].size; j++)
            if (instance_set_real(c, VARIABLES3[vr[i]].first + j, values[k++]) != STATUS_OK) return fmi3Error;
    return fmi3OK;
}

/* Integers (Int32), Enumerations (Int64) and Booleans: read from or written to the model's
 * int arrays through `get` and `set` of one element. */
#define INT_ACCESS(NAME, C_TYPE, TYPE_CODE, ARRAY, SETTER)                                                          \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, C_TYPE values[],      \
                             size_t n_values) {                                                                     \
        Instance *c = instance;                                                                                    \
        size_t i, j, k = 0;                                                                                        \
        if (count_values(c, vr, n, TYPE_CODE, n_values) < 0) return fmi3Error;                                     \
        for (i = 0; i < n; i++)                                                                                    \
            for (j = 0; j < VARIABLES3[vr[i]].size; j++) values[k++] = (C_TYPE)c->model.ARRAY[VARIABLES3[vr[i]].first + j]; \
        return fmi3OK;                                                                                             \
    }                                                                                                              \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const C_TYPE values[], \
                             size_t n_values) {                                                                     \
        Instance *c = instance;                                                                                    \
        size_t i, j, k = 0;                                                                                        \
        if (count_values(c, vr, n, TYPE_CODE, n_values) < 0) return fmi3Error;                                     \
        for (i = 0; i < n; i++)                                                                                    \
            for (j = 0; j < VARIABLES3[vr[i]].size; j++)                                                           \
                if (SETTER(c, VARIABLES3[vr[i]].first + j, (int)values[k++]) != STATUS_OK) return fmi3Error;       \
        return fmi3OK;                                                                                             \
    }

INT_ACCESS(Int32, fmi3Int32, TYPE_INT32, integer, instance_set_integer)
INT_ACCESS(Int64, fmi3Int64, TYPE_ENUMERATION, integer, instance_set_integer)
INT_ACCESS(Boolean, fmi3Boolean, TYPE_BOOLEAN, boolean, instance_set_boolean)

/* The types these FMUs have no variables of. */
#define NO_VARIABLES(NAME, C_TYPE)                                                                                 \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, C_TYPE values[],      \
                             size_t n_values) {                                                                     \
        (void)vr;                                                                                                  \
        (void)values;                                                                                              \
        (void)n_values;                                                                                            \
        return n ? fail(instance, "this FMU has no variables of type " #NAME) : fmi3OK;                            \
    }                                                                                                              \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const C_TYPE values[], \
                             size_t n_values) {                                                                     \
        (void)vr;                                                                                                  \
        (void)values;                                                                                              \
        (void)n_values;                                                                                            \
        return n ? fail(instance, "this FMU has no variables of type " #NAME) : fmi3OK;                            \
    }

NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(UInt64, fmi3UInt64)
NO_VARIABLES(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, size_t sizes[],
                         fmi3Binary values[], size_t n_values) {
    (void)vr;
    (void)sizes;
    (void)values;
    (void)n_values;
    return n ? fail(instance, "this FMU has no Binary variables") : fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary values[], size_t n_values) {
    (void)vr;
    (void)sizes;
    (void)values;
    (void)n_values;
    return n ? fail(instance, "this FMU has no Binary variables") : fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return n ? fail(instance, "this FMU has no clocks") : fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return n ? fail(instance, "this FMU has no clocks") : fmi3OK;
}

/* ---- dependencies, FMU state, derivatives ---- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr;
    (void)n;
    return fail(instance, "variable dependencies are declared in the model description only");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t element_dependent[],
                                       fmi3ValueReference independents[], size_t element_independents[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent;
    (void)element_dependent;
    (void)independents;
    (void)element_independents;
    (void)kinds;
    (void)n;
    return fail(instance, "variable dependencies are declared in the model description only");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    return (fmi3Status)instance_get_state(instance, (Snapshot **)state);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    return (fmi3Status)instance_set_state(instance, state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    (void)instance;
    instance_free_state(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    (void)instance;
    (void)state;
    *size = instance_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    return (fmi3Status)instance_serialize(instance, state, bytes, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    return (fmi3Status)instance_deserialize(instance, bytes, size, (Snapshot **)state);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t n_unknowns,
                                        const fmi3ValueReference knowns[], size_t n_knowns, const fmi3Float64 seed[],
                                        size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns;
    (void)n_unknowns;
    (void)knowns;
    (void)n_knowns;
    (void)seed;
    (void)n_seed;
    (void)sensitivity;
    (void)n_sensitivity;
    return fail(instance, "fmi3GetDirectionalDerivative is not supported");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t n_unknowns,
                                    const fmi3ValueReference knowns[], size_t n_knowns, const fmi3Float64 seed[],
                                    size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns;
    (void)n_unknowns;
    (void)knowns;
    (void)n_knowns;
    (void)seed;
    (void)n_seed;
    (void)sensitivity;
    (void)n_sensitivity;
    return fail(instance, "fmi3GetAdjointDerivative is not supported");
}

/* ---- configuration mode and clocks: not offered ---- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return fail(instance, "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return fail(instance, "this FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)n;
    (void)intervals;
    (void)qualifiers;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)n;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 shifts[]) {
    (void)vr;
    (void)n;
    (void)shifts;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)n;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr;
    (void)n;
    (void)intervals;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)n;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr;
    (void)n;
    (void)shifts;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)n;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    (void)instance;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *update_needed, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_time_defined, fmi3Float64 *next_time) {
    const double next = instance_next_time_event(instance);
    *update_needed = fmi3False;
    *terminate = fmi3False;
    *nominals_changed = fmi3False;
    *values_changed = fmi3False;
    *next_time_defined = isfinite(next) ? fmi3True : fmi3False;
    *next_time = isfinite(next) ? next : 0.0;
    return fmi3OK;
}

/* ---- Model Exchange ---- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    (void)instance;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean no_set_state_prior,
                                       fmi3Boolean *enter_event_mode, fmi3Boolean *terminate) {
    (void)instance;
    (void)no_set_state_prior;
    *enter_event_mode = fmi3False;
    *terminate = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { return (fmi3Status)instance_set_time(instance, time); }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) {
    return (fmi3Status)instance_set_states(instance, x, n);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t n) {
    return (fmi3Status)instance_get_derivatives(instance, dx, n);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 indicators[], size_t n) {
    (void)indicators;
    return n ? fail(instance, "this FMU has no event indicators") : fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    return (fmi3Status)instance_get_states(instance, x, n);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n) {
    return (fmi3Status)instance_get_nominals(instance, nominals, n);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    (void)instance;
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    (void)instance;
    *n = N_STATES;
    return fmi3OK;
}

/* ---- Co-Simulation ---- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    (void)instance;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t n_values) {
    (void)vr;
    (void)orders;
    (void)values;
    (void)n_values;
    return n ? fail(instance, "output derivatives are not supported") : fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set_state_prior,
                      fmi3Boolean *event_handling_needed, fmi3Boolean *terminate, fmi3Boolean *early_return,
                      fmi3Float64 *last_successful_time) {
    Instance *c = instance;
    const Status status = instance_do_step(c, t, h);
    (void)no_set_state_prior;
    *event_handling_needed = fmi3False;
    *terminate = fmi3False;
    *early_return = fmi3False;
    *last_successful_time = c->model.time;
    return (fmi3Status)status;
}

/* ---- Scheduled Execution: not offered ---- */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clock, fmi3Float64 time) {
    (void)clock;
    (void)time;
    return fail(instance, "Scheduled Execution is not offered");
}
