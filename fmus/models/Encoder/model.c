/*
 * Encoder -- incremental encoder on the motor shaft, reported at the joint (link side).
 *
 *   resolution r = 2 pi / (counts_per_rev * gear_ratio)            [rad, link side]
 *   counts     = floor((theta + offset) / r)                        (a real up/down counter)
 *   theta_meas = counts * r
 *
 * Floor (not round) quantisation: an incremental counter changes only when an edge is
 * crossed, so the reading lies in (theta + offset - r, theta + offset] and is biased by
 * -r/2 on average. Values within max(1e-9, 1e-12 |count|) counts of a boundary are
 * treated as on the boundary (round-off of theta / r) so that exact multiples of r read exactly. `counts` wraps
 * modulo 2^32 like a 32-bit hardware counter; theta_meas is computed from the unwrapped
 * count. counts_per_rev = 0: ideal encoder, theta_meas = theta + offset, counts = 0.
 */
#include <math.h>

#include "model.h"

#define TWO_PI 6.283185307179586476925286766559

/* Link-side resolution [rad] for counts_per_rev > 0. */
static double resolution(const ModelData *d) {
    return TWO_PI / ((double)d->i32[I_counts_per_rev] * d->f64[F_gear_ratio]);
}

static int32_t wrap_int32(double k) {
    /* k is an integral double; reduce modulo 2^32 into the int32 range. */
    double m = fmod(k, 4294967296.0);
    if (m < 0.0) m += 4294967296.0;
    uint32_t u = (uint32_t)m;
    return (int32_t)u; /* two's complement on every platform we build for */
}

static ModelStatus compute_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    double theta = d->f64[F_theta];
    if (!isfinite(theta)) {
        flx_log_error(inst, "Encoder: input theta must be finite, got %g", theta);
        return MODEL_ERROR;
    }
    double x = theta + d->f64[F_offset];
    int32_t cpr = d->i32[I_counts_per_rev];
    if (cpr <= 0) {
        d->f64[F_theta_meas] = x;
        d->i32[I_counts] = 0;
        return MODEL_OK;
    }
    double r = resolution(d);
    double c = x / r;
    if (fabs(c) > 9.0e15) {
        flx_log_error(inst,
                      "Encoder: theta + offset = %g rad is %g counts of %g rad; expected |counts| < 9e15 "
                      "(beyond it a double cannot count single increments)",
                      x, c, r);
        return MODEL_ERROR;
    }
    double k = floor(c);
    double nearest = round(c);
    if (fabs(c - nearest) <= fmax(1e-9, 1e-12 * fabs(c))) k = nearest;
    d->f64[F_theta_meas] = k * r;
    d->i32[I_counts] = wrap_int32(k);
    return MODEL_OK;
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    if (!(d->f64[F_gear_ratio] > 0.0)) {
        flx_log_error(inst, "Encoder: parameter gear_ratio must be > 0, got %g", d->f64[F_gear_ratio]);
        return MODEL_ERROR;
    }
    if (d->i32[I_counts_per_rev] > 0) {
        double r = resolution(d);
        if (!isfinite(r) || !(r > 0.0)) {
            flx_log_error(inst, "Encoder: resolution 2 pi / (counts_per_rev * gear_ratio) = %g rad is not a finite "
                          "positive number (counts_per_rev = %d, gear_ratio = %g); use a larger gear_ratio",
                          r, (int)d->i32[I_counts_per_rev], d->f64[F_gear_ratio]);
            return MODEL_ERROR;
        }
    }
    if (d->i32[I_counts_per_rev] < 0) {
        flx_log_error(inst, "Encoder: parameter counts_per_rev must be >= 0 (0 = ideal), got %d",
                      (int)d->i32[I_counts_per_rev]);
        return MODEL_ERROR;
    }
    return compute_outputs(inst);
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    (void)h; /* memoryless: the outputs at t + h follow the input held over the step */
    return compute_outputs(inst);
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    return compute_outputs(inst);
}

void model_free(ModelInstance *inst) {
    (void)inst;
}
