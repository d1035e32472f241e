/* The MicroLabBox I/O chains of both plants (SPEC 2.6, seed S-6.1.3 and S-7.2), every
 * channel of one tick in one call: the compiled twin of the numpy reference in
 * controller_service/microlabbox/{signals,stewart,arm}.py, which sets up these structs
 * (controller_service/microlabbox/compiled.py) and which the tests compare this against.
 *
 * Each operation is the reference's, in its order, on doubles (built with
 * -ffp-contract=off: no fused multiply-adds, as numpy has none), so the results are the
 * same bit for bit.  Noise comes from the reference's seeded generator, drawn by Python a
 * block of ticks at a time; a sense call takes one row of it.
 */

#include <math.h>

#define EXPORT __attribute__((visibility("default"))) /* built with -fvisibility=hidden */

#define N_LEGS 6
#define N_SENSORS (3 * N_LEGS) /* 6 leg lengths, 6 p1, 6 p2 */
#define N_JOINTS 2

/* numpy's maximum/minimum on x86: NaN propagates; on a tie the second operand */
static double np_maximum(double a, double b) { return (isnan(a) || a > b) ? a : b; }
static double np_minimum(double a, double b) { return (isnan(a) || a < b) ? a : b; }

/* Mid-tread quantizer (signals.Quantizer): code = rint((v - lo) / lsb) clipped, out = lo + code lsb.
 * relative: lo is a whole number of lsb and the codes count from 0 V, from code_min to
 * code_max (the reference's _k0 path); else from 0 to code_max. */
typedef struct {
    int on;
    int relative;
    double lo, lsb, inv_lsb, code_min, code_max;
} Quantizer;

static double quantize(const Quantizer *q, double v) {
    double c;
    if (q->relative) {
        c = rint(v * q->inv_lsb);
        c = np_minimum(np_maximum(c, q->code_min), q->code_max);
        return c * q->lsb;
    }
    c = rint((v - q->lo) * q->inv_lsb);
    c = np_minimum(np_maximum(c, 0.0), q->code_max);
    return c * q->lsb + q->lo;
}

/* First-order Butterworth low-pass per channel (signals.LowPass), transposed direct form II:
 * y = b0 x + z,  z <- b1 x - a1 y */
typedef struct {
    int on;
    double b0[N_SENSORS], b1[N_SENSORS], a1[N_SENSORS], z[N_SENSORS];
} LowPass;

static double low_pass(LowPass *f, int i, double x) {
    double y = f->b0[i] * x + f->z[i];
    f->z[i] = f->b1[i] * x - f->a1[i] * y;
    return y;
}

/* steady state at v: the next output for input v is v */
static void low_pass_reset(LowPass *f, int i, double v) { f->z[i] = (f->b1[i] - f->a1[i]) * v; }

/* symmetric clamp (signals.Saturation) */
static double saturate(int on, double limit, double x) {
    return on ? np_minimum(np_maximum(x, -limit), limit) : x;
}

/* the next row of a noise block, or NULL when there is no noise */
typedef struct {
    const double *row;
    int rows_left;
} NoiseBlock;

/* ---------------------------------------------------------------- Stewart (stewart.StewartIO) */

typedef struct {
    /* sensor volts = gain * (L, p1, p2) + bias_sensor (+ noise), then the 14-bit ADC */
    double gain[N_SENSORS], bias_sensor[N_SENSORS];
    NoiseBlock noise;
    Quantizer adc;
    /* channels [conv_lo, conv_hi) are read back from the raw volts, (raw - bias) inv_gain;
     * the others pass the plant's value through */
    int conv_lo, conv_hi;
    double bias[N_SENSORS], inv_gain[N_SENSORS];
    /* position and pressure low-pass on channels [filt_lo, filt_hi) */
    int filt_lo, filt_hi;
    LowPass lp;
    /* the velocity estimator (Fig. S-7.5) on the filtered positions, or the plant's velocity */
    int estimator;
    double inv_dt, deadband;
    LowPass lp1, lp2;
    double previous[N_LEGS];
    /* command chain: low-pass, saturation, 16-bit DAC */
    LowPass command_lp;
    int saturation;
    double saturation_limit;
    Quantizer dac;
    int started;
} StewartChain;

static double dead_band(const StewartChain *c, double v) {
    return c->deadband > 0.0 ? v * (fabs(v) >= c->deadband ? 1.0 : 0.0) : v;
}

/* volts of the plant's values eng (18), with one row of noise if noisy; returns the raw reading */
static void stewart_volts(StewartChain *c, const double *eng, int noisy, double *raw) {
    const double *noise = noisy ? c->noise.row : 0;
    for (int i = 0; i < N_SENSORS; i++) {
        double v = eng[i] * c->gain[i] + c->bias_sensor[i];
        if (noise) v += noise[i];
        raw[i] = c->adc.on ? quantize(&c->adc, v) : v;
    }
    if (noise) {
        c->noise.row += N_SENSORS;
        c->noise.rows_left -= 1;
    }
}

static void stewart_measure(const StewartChain *c, const double *eng, const double *raw, double *meas) {
    for (int i = 0; i < N_SENSORS; i++)
        meas[i] = (i >= c->conv_lo && i < c->conv_hi) ? (raw[i] - c->bias[i]) * c->inv_gain[i] : eng[i];
}

static void stewart_start(StewartChain *c, const double *meas, const double *velocity, const double *command) {
    for (int i = c->filt_lo; i < c->filt_hi; i++) low_pass_reset(&c->lp, i - c->filt_lo, meas[i]);
    if (c->estimator) {
        for (int i = 0; i < N_LEGS; i++) {
            c->previous[i] = meas[i];
            if (c->lp1.on) low_pass_reset(&c->lp1, i, velocity[i]);
            if (c->lp2.on) low_pass_reset(&c->lp2, i, dead_band(c, velocity[i]));
        }
    }
    if (c->command_lp.on)
        for (int i = 0; i < N_LEGS; i++) low_pass_reset(&c->command_lp, i, command[i]);
    c->started = 1;
}

/* in: L, leg velocity, p1, p2 (6 each) of the plant; every filter in steady state at their
 * noiseless measurement, the estimator at that velocity, the command filter at command (6) [V] */
EXPORT void stewart_reset(StewartChain *c, const double *in, const double *command) {
    double eng[N_SENSORS], raw[N_SENSORS], meas[N_SENSORS];
    for (int i = 0; i < N_LEGS; i++) {
        eng[i] = in[i];
        eng[N_LEGS + i] = in[2 * N_LEGS + i];
        eng[2 * N_LEGS + i] = in[3 * N_LEGS + i];
    }
    stewart_volts(c, eng, 0, raw);
    stewart_measure(c, eng, raw, meas);
    stewart_start(c, meas, in + N_LEGS, command);
}

/* in: L [m], leg velocity [m/s], p1, p2 [Pa] (6 each); out: measured L, leg velocity, p1,
 * p2 (6 each, SI), then the raw ADC volts (18).  Returns 1 when the noise block is used up
 * (a new one is due before the next call), else 0. */
EXPORT int stewart_sense(StewartChain *c, const double *in, double *out) {
    double eng[N_SENSORS];
    double *meas = out, *velocity = out + N_LEGS, *pressures = out + 2 * N_LEGS, *raw = out + 4 * N_LEGS;
    for (int i = 0; i < N_LEGS; i++) {
        eng[i] = in[i];
        eng[N_LEGS + i] = in[2 * N_LEGS + i];
        eng[2 * N_LEGS + i] = in[3 * N_LEGS + i];
    }
    stewart_volts(c, eng, c->noise.row != 0, raw);
    double m[N_SENSORS];
    stewart_measure(c, eng, raw, m);
    static const double zero_volts[N_LEGS] = {0.0}; /* the command filter starts at 0 V */
    if (!c->started) stewart_start(c, m, in + N_LEGS, zero_volts);
    for (int i = c->filt_lo; i < c->filt_hi; i++) m[i] = low_pass(&c->lp, i - c->filt_lo, m[i]);
    for (int i = 0; i < N_LEGS; i++) {
        meas[i] = m[i];
        pressures[i] = m[N_LEGS + i];
        pressures[N_LEGS + i] = m[2 * N_LEGS + i];
        if (!c->estimator) {
            velocity[i] = in[N_LEGS + i];
            continue;
        }
        double v = m[i] - c->previous[i];
        v *= c->inv_dt;
        c->previous[i] = m[i];
        if (c->lp1.on) v = low_pass(&c->lp1, i, v);
        v = dead_band(c, v);
        if (c->lp2.on) v = low_pass(&c->lp2, i, v);
        velocity[i] = v;
    }
    return c->noise.row != 0 && c->noise.rows_left == 0;
}

/* valve command volts (6) -> volts applied to the valves (6) */
EXPORT void stewart_actuate(StewartChain *c, const double *volts, double *out) {
    for (int i = 0; i < N_LEGS; i++) {
        double u = volts[i];
        if (c->command_lp.on) u = low_pass(&c->command_lp, i, u);
        u = saturate(c->saturation, c->saturation_limit, u);
        out[i] = c->dac.on ? quantize(&c->dac, u) : u;
    }
}

/* -------------------------------------------------------------------- arm (arm.ArmIO) */

typedef struct {
    int encoder;
    double counts_per_rad, rad_per_count;
    NoiseBlock noise;
    double tacho_gain;
    Quantizer adc;
    int saturation;
    double saturation_limit;
    Quantizer dac;
    double amplifier_gain;
} ArmChain;

/* in: theta [rad], theta_dot [rad/s] (2 each); out: measured theta, theta_dot (2 each),
 * then raw: encoder counts (2), velocity volts (2).  Returns as stewart_sense. */
EXPORT int arm_sense(ArmChain *c, const double *in, double *out) {
    const double *noise = c->noise.row;
    for (int i = 0; i < N_JOINTS; i++) {
        double counts = in[i] * c->counts_per_rad, theta = in[i];
        if (c->encoder) {
            counts = rint(counts);
            theta = counts * c->rad_per_count;
        }
        double w = in[N_JOINTS + i];
        if (noise) w += noise[i];
        double volts = w * c->tacho_gain;
        if (c->adc.on) {
            volts = quantize(&c->adc, volts);
            w = volts / c->tacho_gain;
        }
        out[i] = theta;
        out[N_JOINTS + i] = w;
        out[2 * N_JOINTS + i] = counts;
        out[3 * N_JOINTS + i] = volts;
    }
    if (noise) {
        c->noise.row += N_JOINTS;
        c->noise.rows_left -= 1;
    }
    return noise != 0 && c->noise.rows_left == 0;
}

/* command volts (2) -> joint torques [N m] (2): saturation, DAC, amplifier gain */
EXPORT void arm_actuate(ArmChain *c, const double *volts, double *torque) {
    for (int i = 0; i < N_JOINTS; i++) {
        double u = saturate(c->saturation, c->saturation_limit, volts[i]);
        if (c->dac.on) u = quantize(&c->dac, u);
        torque[i] = u * c->amplifier_gain;
    }
}
