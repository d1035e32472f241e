/* The interface between the shared FMI 2.0 wrapper (fmu_wrapper.c) and one plant model
 * (model.c).  All variables live in arrays indexed by value reference; the generated
 * model_variables.h names them (VR_* for Reals, VI_* for Integers and Enumerations,
 * VB_* for Booleans) and lists which Reals are the continuous states and their
 * derivatives.  The wrapper owns the FMI state machine, input checks and the fixed-step
 * Runge-Kutta solver of Co-Simulation; the model only evaluates its equations. */
#ifndef MODEL_H
#define MODEL_H

#include <stddef.h>

#include "model_variables.h"

#define MESSAGE_SIZE 512

typedef struct ModelData ModelData; /* the model's own derived constants, defined in model.c */

typedef struct {
    double real[N_REAL];
    int integer[N_INTEGER];
    int boolean[N_BOOLEAN];
    double time;         /* s */
    ModelData *data;
    char message[MESSAGE_SIZE]; /* set by the model to explain a failure or a warning */
} Model;

/* Size of ModelData, so that the wrapper can allocate it. */
size_t model_data_size(void);

/* Check the parameters; on failure write a message naming the parameter into
 * m->message and return nonzero. */
int model_check_parameters(Model *m);

/* Compute derived constants from the parameters and set the initial states. */
void model_initialize(Model *m);

/* From time, parameters, inputs and states: compute every derivative and output in
 * m->real.  Return nonzero (with m->message) if the result is not finite. */
int model_evaluate(Model *m);

#endif
