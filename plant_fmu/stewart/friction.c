/* The rod friction's Stribeck curve, shared by the plant FMU and the CT controller's compiled
 * tick (see friction.h). */
#include <math.h>
#include <stddef.h>

#include "friction.h"

double stribeck_friction(double v, double speed, const StribeckLevels *levels, double v_stribeck, double v_stick,
                         double *level) {
    /* 1 + expm1, not exp: glibc's exp (2.29) would raise the glibc the FMU needs */
    const double decay = 1.0 + expm1(-fabs(speed) / v_stribeck);
    const double F = v >= 0.0 ? levels->F_c_pos + (levels->F_s_pos - levels->F_c_pos) * decay
                              : levels->F_c_neg + (levels->F_s_neg - levels->F_c_neg) * decay;
    if (level != NULL) *level = F;
    return F * tanh(v / v_stick);
}
