/*
 * StrainGauge -- one strain-gauge channel measuring a coupling torque (paper 1 Sec. V-A).
 *
 *   disturbance  w(t) = step(offset at offset_time) + ramp + noise + playback_scale * csv(t)
 *                (in disturbance_unit: torque [N.m] or tip angle [rad])
 *   torque unit  gamma = w,                       d_tip = -gamma / (kappa cos theta2)  (channel 1)
 *                                                 d_tip = -gamma / kappa              (channel 2)
 *   tip unit     d_tip = w,  gamma = -d kappa cos theta2 (channel 1),  -d kappa (channel 2)
 *                (paper 1 eq. (25) solved for gamma; (25) uses the estimate z2_hat of the
 *                 attitude, this FMU uses its input theta2, as the brief asks)
 *   measurement  Gamma_meas = ADC( lowpass( Gamma_true + gamma ) )
 *
 * Timing: the disturbance is evaluated at the end of each communication step (t + h) and
 * at initialization for t = start; one noise sample per communication step, held over
 * that step. The low-pass (-3 dB at lowpass_cutoff) sees Gamma_true + gamma held over the
 * step at its end-of-step value and is integrated exactly (exp(-h/T)); it starts in
 * equilibrium. The ramp is an additive term of amplitude (ramp_end - offset), so that
 * offset + ramp = ramp_end at the end of the ramp (paper 1 Fig. 9). See METHOD.md.
 */
#include <math.h>
#include <string.h>

#include "model.h"
#include "numerics/sensor_playback.h"
#include "numerics/sensor_rng.h"
#include "numerics/sensor_signal.h"

#define TWO_PI 6.283185307179586476925286766559
/* Channel-1 tip-angle conversion is singular at cos(theta2) = 0; refuse the last 0.1 rad
 * before the vertical configuration, as paper 1 Remark 1 and the plant FMU do. */
#define VERTICAL_MARGIN 0.1

enum { UNIT_TORQUE = 0, UNIT_TIP_ANGLE = 1 };
enum { NOISE_NONE = 0, NOISE_WHITE = 1, NOISE_BAND_LIMITED = 2 };

static FlxSensorTable *playback_table(ModelInstance *inst) {
    return (FlxSensorTable *)*flx_model_resources(inst);
}

static void release_playback(ModelInstance *inst) {
    void **slot = flx_model_resources(inst);
    flx_sensor_table_free((FlxSensorTable *)*slot);
    *slot = NULL;
}

/* Offset step + ramp at time t, in disturbance_unit. */
static double deterministic_part(const ModelData *d, double t) {
    double offset = d->f64[F_offset];
    double w = (t >= d->f64[F_offset_time]) ? offset : 0.0;
    if (d->b[B_ramp_enabled] && t >= d->f64[F_ramp_start]) {
        double amplitude = d->f64[F_ramp_end] - offset;
        double duration = d->f64[F_ramp_duration];
        double elapsed = t - d->f64[F_ramp_start];
        w += (duration <= 0.0 || elapsed >= duration) ? amplitude : amplitude * (elapsed / duration);
    }
    return w;
}

/* Draw noise sample `index`: for index 0 (initialization) the stationary distribution,
 * afterwards one step of length h. */
static void advance_noise(ModelData *d, uint64_t index, double h) {
    ModelState *s = &d->state;
    double sigma = d->f64[F_noise_sigma];
    s->noise_index = index;
    switch (d->i32[I_noise_type]) {
    case NOISE_WHITE:
        s->noise = sigma * flx_sensor_rng_normal(s->rng_key, index);
        break;
    case NOISE_BAND_LIMITED:
        if (index == 0) {
            s->noise = sigma * flx_sensor_rng_normal(s->rng_key, 0);
        } else {
            /* Exact sampling of the Ornstein-Uhlenbeck process dx = -x/T dt + ..., T = 1/(2 pi f_c),
             * whose stationary std is sigma: x+ = a x + sigma sqrt(1 - a^2) z, a = exp(-h/T). */
            double rate = h / flx_sensor_time_constant(d->f64[F_noise_cutoff]);
            double a = exp(-rate);
            double b = sqrt(-expm1(-2.0 * rate));
            s->noise = a * s->noise + sigma * b * flx_sensor_rng_normal(s->rng_key, index);
        }
        break;
    default:
        s->noise = 0.0;
        break;
    }
}

static ModelStatus evaluate_disturbance(ModelInstance *inst, double t) {
    ModelData *d = flx_data(inst);
    double w = deterministic_part(d, t) + d->state.noise;
    FlxSensorTable *table = playback_table(inst);
    if (table) w += d->f64[F_playback_scale] * flx_sensor_table_eval(table, t, d->b[B_playback_loop]);
    if (!isfinite(w)) {
        flx_log_error(inst, "StrainGauge: disturbance at t = %g is not finite (%g); check offset, ramp_end, "
                      "noise_sigma, playback_scale and the playback values", t, w);
        return MODEL_ERROR;
    }
    d->state.disturbance = w;
    return MODEL_OK;
}

/* Convert the current disturbance to gamma and d_tip with the current theta2; *y receives
 * Gamma_true + gamma (the signal entering the low-pass). */
static ModelStatus convert(ModelInstance *inst, double *y) {
    ModelData *d = flx_data(inst);
    double gt = d->f64[F_Gamma_true], theta2 = d->f64[F_theta2];
    if (!isfinite(gt) || !isfinite(theta2)) {
        flx_log_error(inst, "StrainGauge: inputs must be finite, got Gamma_true = %g, theta2 = %g", gt, theta2);
        return MODEL_ERROR;
    }
    double kappa = d->f64[F_kappa];
    double w = d->state.disturbance;
    double scale = kappa; /* torque per tip angle: gamma = -d * scale */
    if (d->i32[I_channel] == 1) {
        double c = cos(theta2);
        if (d->i32[I_disturbance_unit] == UNIT_TORQUE && fabs(c) < sin(VERTICAL_MARGIN)) {
            flx_log_error(inst, "StrainGauge: channel 1 (azimuth) d_tip = -gamma/(kappa cos theta2) is singular "
                          "near the vertical configuration; expected |cos(theta2)| >= %g (|theta2| <= pi/2 - %g), "
                          "got theta2 = %g", sin(VERTICAL_MARGIN), VERTICAL_MARGIN, theta2);
            return MODEL_ERROR;
        }
        scale = kappa * c;
    }
    double gamma, d_tip;
    if (d->i32[I_disturbance_unit] == UNIT_TIP_ANGLE) {
        d_tip = w;
        gamma = -w * scale;
    } else {
        gamma = w;
        d_tip = -w / scale;
    }
    double sum = gt + gamma;
    if (!isfinite(gamma) || !isfinite(d_tip) || !isfinite(sum)) {
        flx_log_error(inst, "StrainGauge: output not finite (gamma = %g, d_tip = %g, Gamma_true + gamma = %g)",
                      gamma, d_tip, sum);
        return MODEL_ERROR;
    }
    d->f64[F_gamma] = gamma;
    d->f64[F_d_tip] = d_tip;
    *y = sum;
    return MODEL_OK;
}

static void write_measurement(ModelData *d, double filtered) {
    d->f64[F_Gamma_meas] = flx_sensor_quantize_midtread(filtered, d->f64[F_adc_range], d->i32[I_adc_bits]);
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    release_playback(inst);
    const char *path = d->str[S_playback_file];
    if (path[0] != '\0') {
        char err[1400];
        FlxSensorTable *table = NULL;
        if (flx_sensor_table_load(path, &table, err, sizeof err) != 0) {
            flx_log_error(inst, "StrainGauge: parameter playback_file: %s", err);
            return MODEL_ERROR;
        }
        if (d->b[B_playback_loop] && table->n < 2) {
            flx_log_error(inst, "StrainGauge: playback_file '%s' has %zu sample(s) but playback_loop needs at "
                          "least 2 (the period is last time - first time)", path, table->n);
            flx_sensor_table_free(table);
            return MODEL_ERROR;
        }
        *flx_model_resources(inst) = table;
    }
    memset(&d->state, 0, sizeof d->state);
    d->state.rng_key = flx_sensor_rng_key(d->i32[I_seed]);
    advance_noise(d, 0, 0.0);
    if (evaluate_disturbance(inst, d->time) != MODEL_OK) return MODEL_ERROR;
    double y;
    if (convert(inst, &y) != MODEL_OK) return MODEL_ERROR;
    d->state.lowpass = y; /* the low-pass starts in equilibrium */
    write_measurement(d, y);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    advance_noise(d, d->state.noise_index + 1u, h);
    if (evaluate_disturbance(inst, d->time + h) != MODEL_OK) return MODEL_ERROR;
    double y;
    if (convert(inst, &y) != MODEL_OK) return MODEL_ERROR;
    double fc = d->f64[F_lowpass_cutoff];
    if (fc > 0.0) {
        d->state.lowpass = flx_sensor_first_order_step(d->state.lowpass, y, flx_sensor_time_constant(fc), h);
    } else {
        d->state.lowpass = y;
    }
    write_measurement(d, d->state.lowpass);
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    double y;
    if (convert(inst, &y) != MODEL_OK) return MODEL_ERROR;
    if (!(d->f64[F_lowpass_cutoff] > 0.0)) d->state.lowpass = y; /* with a low-pass: no feedthrough */
    write_measurement(d, d->state.lowpass);
    return MODEL_OK;
}

void model_free(ModelInstance *inst) {
    release_playback(inst);
}
