/* The rod friction's Stribeck curve (Vargas (2021), eq. (6.3);
 * docs/models/stewart-hydraulics.md#friction), shared by the plant FMU (model.c) and the
 * computed-torque controller's compiled tick (controller_service/controllers/native/ct.c);
 * the Python twin is plant_fmu/stewart/actuator.py's stribeck_friction.  Forces [N],
 * velocities [m/s], positive extending.  Plain C99, compiled into both binaries. */
#ifndef STEWART_FRICTION_H
#define STEWART_FRICTION_H

/* Neither binary exports it (see platform.h). */
#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

/* The four levels of the curve [N]: Coulomb and static, extending and retracting. */
typedef struct {
    double F_c_pos, F_s_pos, F_c_neg, F_s_neg;
} StribeckLevels;

/* The Stribeck friction of eq. (6.3) [N] at rod velocity v: the level
 * F_c + (F_s - F_c) exp(-|speed| / v_stribeck), with the levels of the sign of v, times
 * tanh(v / v_stick) (the stick region regularised, no true stiction).  speed is |v| for the
 * steady curve, or a remembered speed (the plant's frictional memory).  The level goes to
 * *level unless it is NULL. */
double stribeck_friction(double v, double speed, const StribeckLevels *levels, double v_stribeck, double v_stick,
                         double *level);

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
