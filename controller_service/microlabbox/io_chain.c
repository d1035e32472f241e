/* The MicroLabBox I/O chain of any channel map, every channel of one tick in one call: the
 * compiled twin of the numpy reference in controller_service/microlabbox/chain.py, which sets
 * up these structs (controller_service/microlabbox/compiled.py) and which the tests compare
 * this against (model page docs/models/microlabbox.md).
 *
 * Each operation is the reference's, in its order, on doubles (built with -ffp-contract=off:
 * no fused multiply-adds, as numpy has none), so the results are the same bit for bit.  Noise
 * comes from the reference's seeded generator, drawn by Python a block of ticks at a time; a
 * sense call takes one row of it.
 */

#include <math.h>

#define EXPORT __attribute__((visibility("default"))) /* built with -fvisibility=hidden */

/* numpy's maximum/minimum on x86: NaN propagates; on a tie the second operand */
static double np_maximum(double a, double b) { return (isnan(a) || a > b) ? a : b; }
static double np_minimum(double a, double b) { return (isnan(a) || a < b) ? a : b; }

/* Mid-tread quantizer (signals.Quantizer): code = rint((v - lo) / lsb) clipped, out = lo + code lsb.
 * relative: lo is a whole number of lsb and the codes count from 0 V, from code_min to
 * code_max (the reference's _k0 path; an encoder's counter is this with lsb 1 and no bounds);
 * else from 0 to code_max. */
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

/* First-order Butterworth low-pass (signals.LowPass), transposed direct form II:
 * y = b0 x + z,  z <- b1 x - a1 y */
typedef struct {
    int on;
    double b0, b1, a1, z;
} LowPass;

static double low_pass(LowPass *f, double x) {
    double y = f->b0 * x + f->z;
    f->z = f->b1 * x - f->a1 * y;
    return y;
}

/* steady state at v: the next output for input v is v */
static void low_pass_reset(LowPass *f, double v) { f->z = (f->b1 - f->a1) * v; }

/* the next row of a noise block, or NULL when there is no noise */
typedef struct {
    const double *row;
    int rows_left;
    int width;
} NoiseBlock;

/* One sensor channel (channels.SensorChannel, as chain.IOChain sets it up). */
typedef struct {
    int source;       /* index in the plant's values: the value read, or the rate a derived channel starts at (-1: 0) */
    int derived_from; /* -1: a measured channel; else the index of the channel it differentiates */
    int raw;          /* measured channels: the index of its raw reading */
    int convert;      /* 1: the value is read back from the converter's reading; 0: the plant's passes */
    int noise_column; /* the column of the noise row added to its volts, -1: none */
    double gain, bias_sensor, bias, inv_gain; /* volts = value gain + bias_sensor; back: (raw - bias) inv_gain */
    Quantizer converter;
    LowPass filter;
    /* derived channels: (x_k - x_{k-1}) / dt, low-pass, dead band, low-pass */
    double inv_dt, deadband, previous;
    LowPass rate_filter, rate_filter_2;
} Sensor;

/* One actuator channel: low-pass, saturation, DAC, then scale and offset to the plant's unit. */
typedef struct {
    LowPass filter;
    int saturation;
    double limit;
    Quantizer dac;
    double scale, offset;
} Actuator;

typedef struct {
    int n_sensors, n_raw, n_actuators;
    Sensor *sensors;
    Actuator *actuators;
    NoiseBlock noise;
    int started;
} Chain;

static double dead_band(const Sensor *s, double v) {
    return s->deadband > 0.0 ? v * (fabs(v) >= s->deadband ? 1.0 : 0.0) : v;
}

/* the measured channels' values read back (meas) and raw readings (out + n_sensors), with one
 * row of noise if noisy */
static void read_measured(Chain *c, const double *plant, int noisy, double *meas, double *raw) {
    const double *noise = noisy ? c->noise.row : 0;
    for (int i = 0; i < c->n_sensors; i++) {
        Sensor *s = &c->sensors[i];
        if (s->derived_from >= 0) continue;
        double value = plant[s->source];
        double v = value * s->gain + s->bias_sensor;
        if (noise && s->noise_column >= 0) v += noise[s->noise_column];
        if (s->converter.on) v = quantize(&s->converter, v);
        raw[s->raw] = v;
        meas[i] = s->convert ? (v - s->bias) * s->inv_gain : value;
    }
    if (noise) {
        c->noise.row += c->noise.width;
        c->noise.rows_left -= 1;
    }
}

static void start(Chain *c, const double *meas, const double *plant, const double *command) {
    for (int i = 0; i < c->n_sensors; i++) {
        Sensor *s = &c->sensors[i];
        if (s->derived_from < 0) {
            if (s->filter.on) low_pass_reset(&s->filter, meas[i]);
            continue;
        }
        double rate = s->source >= 0 ? plant[s->source] : 0.0;
        s->previous = meas[s->derived_from];
        if (s->rate_filter.on) low_pass_reset(&s->rate_filter, rate);
        if (s->rate_filter_2.on) low_pass_reset(&s->rate_filter_2, dead_band(s, rate));
    }
    for (int j = 0; j < c->n_actuators; j++)
        if (c->actuators[j].filter.on) low_pass_reset(&c->actuators[j].filter, command[j]);
    c->started = 1;
}

/* plant: the plant's values; every filter in steady state at their noiseless measurement, each
 * estimator at its plant rate, the command filters at command [V] (one per actuator).
 * scratch: n_sensors + n_raw doubles. */
EXPORT void chain_reset(Chain *c, const double *plant, const double *command, double *scratch) {
    read_measured(c, plant, 0, scratch, scratch + c->n_sensors);
    start(c, scratch, plant, command);
}

/* plant: the plant's values; out: every sensor channel's value in its unit (n_sensors), then
 * the measured channels' raw readings (n_raw).  command_zero: n_actuators zeros (the command
 * filters start at 0 V).  Returns 1 when the noise block is used up (a new one is due before
 * the next call), else 0. */
EXPORT int chain_sense(Chain *c, const double *plant, double *out, const double *command_zero) {
    read_measured(c, plant, c->noise.row != 0, out, out + c->n_sensors);
    if (!c->started) start(c, out, plant, command_zero);
    for (int i = 0; i < c->n_sensors; i++) {
        Sensor *s = &c->sensors[i];
        if (s->derived_from < 0 && s->filter.on) out[i] = low_pass(&s->filter, out[i]);
    }
    for (int i = 0; i < c->n_sensors; i++) {
        Sensor *s = &c->sensors[i];
        if (s->derived_from < 0) continue;
        double x = out[s->derived_from];
        double v = x - s->previous;
        v *= s->inv_dt;
        s->previous = x;
        if (s->rate_filter.on) v = low_pass(&s->rate_filter, v);
        v = dead_band(s, v);
        if (s->rate_filter_2.on) v = low_pass(&s->rate_filter_2, v);
        out[i] = v;
    }
    return c->noise.row != 0 && c->noise.rows_left == 0;
}

/* command volts (one per actuator) -> the plant's inputs in their units */
EXPORT void chain_actuate(Chain *c, const double *volts, double *out) {
    for (int j = 0; j < c->n_actuators; j++) {
        Actuator *a = &c->actuators[j];
        double u = volts[j];
        if (a->filter.on) u = low_pass(&a->filter, u);
        if (a->saturation) u = np_minimum(np_maximum(u, -a->limit), a->limit);
        if (a->dac.on) u = quantize(&a->dac, u);
        out[j] = u * a->scale + a->offset;
    }
}
