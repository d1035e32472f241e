/* Cost of one communication step of a plant FMU, the C compute alone: loads the FMU's
 * shared library, instantiates it for Co-Simulation and times each fmi2DoStep of a loop.
 *   step_bench LIBRARY GUID N_STEPS STEP INPUT_VRS [REALS [INTEGERS]]
 * INPUT_VRS "0,1,2" (inputs driven by phase-shifted sines), REALS and INTEGERS "vr=value,..."
 * (Real and Integer or Enumeration parameters set before initialization).  Prints the median
 * and the mean nanoseconds per fmi2DoStep. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    (void)name;
    (void)status;
    (void)category;
    fprintf(stderr, "%s\n", message);
}

static int by_value(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    void *lib;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    long n, k;
    int i, n_inputs;
    double h, t0, elapsed;
    fmi2ValueReference vr[16];
    fmi2Real u[16];
    double *cost, total = 0.0;
    char *p;
    if (argc < 6) {
        fprintf(stderr, "usage: %s LIBRARY GUID N_STEPS STEP INPUT_VRS [PARAMETERS]\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2SetIntegerTYPE *set_integer = (fmi2SetIntegerTYPE *)dlsym(lib, "fmi2SetInteger");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    n = atol(argv[3]);
    h = atof(argv[4]);
    for (n_inputs = 0, p = argv[5]; *p && n_inputs < 16; n_inputs++) {
        vr[n_inputs] = (fmi2ValueReference)strtoul(p, &p, 10);
        if (*p == ',') p++;
    }
    c = instantiate("bench", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
    if (!c) return 1;
    for (p = argc > 6 ? argv[6] : ""; *p;) {
        fmi2ValueReference pvr = (fmi2ValueReference)strtoul(p, &p, 10);
        fmi2Real value = strtod(p + 1, &p);
        if (set_real(c, &pvr, 1, &value) != fmi2OK) return 1;
        if (*p == ',') p++;
    }
    for (p = argc > 7 ? argv[7] : ""; *p;) {
        fmi2ValueReference pvr = (fmi2ValueReference)strtoul(p, &p, 10);
        fmi2Integer value = (fmi2Integer)strtol(p + 1, &p, 10);
        if (set_integer(c, &pvr, 1, &value) != fmi2OK) return 1;
        if (*p == ',') p++;
    }
    if (enter(c) != fmi2OK || exit_init(c) != fmi2OK) return 1;
    cost = malloc(n * sizeof *cost);
    if (!cost) return 1;
    for (k = 0; k < n; k++) {
        for (i = 0; i < n_inputs; i++) u[i] = 1.5 * sin(3.1 * k * h + i); /* keeps the plant moving */
        if (set_real(c, vr, n_inputs, u) != fmi2OK) return 1;
        t0 = now();
        if (do_step(c, k * h, h, fmi2True) != fmi2OK) return 1;
        elapsed = now() - t0;
        cost[k] = elapsed;
        total += elapsed;
    }
    qsort(cost, n, sizeof *cost, by_value);
    printf("%.1f %.1f\n", 1e9 * cost[n / 2], 1e9 * total / n);
    free(cost);
    free_instance(c);
    dlclose(lib);
    return 0;
}
