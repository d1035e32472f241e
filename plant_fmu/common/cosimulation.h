/* The solvers of Co-Simulation (cosimulation.c), shared by both FMI wrappers. */
#ifndef COSIMULATION_H
#define COSIMULATION_H

#include "model.h"

#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

/* Check the solver parameters (solver, step_size, tolerance); on failure write a message naming the
 * parameter into m->message and return nonzero. */
int cosimulation_check_parameters(Model *m);

/* Advance the model from m->time by h [s] with the solver the parameter `solver` names,
 * its internal steps ended exactly at the model's time events.  On entry the derivatives
 * belong to the current state (model_evaluate was called); on exit states, derivatives and
 * outputs belong to the new state.  Return nonzero with m->message on failure. */
int cosimulation_advance(Model *m, double h);

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
