/*
 * MotorAmplifier -- one servo-amplifier channel of a geared DC motor.
 *
 *   u --DAC(dac_bits over [-V_s, V_s])--> saturation +-V_s --> current-loop lag --> q
 *   tau = n K_m q                                   (paper 1 eq. (6), link-side torque)
 *
 * The saturation is applied first and the DAC then rounds the clipped command to its
 * mid-tread grid (a two's-complement DAC: the largest positive level is V_s - LSB);
 * `saturated` is true while |u| > V_s. With current_lag = T > 0 the applied voltage obeys
 * T dq/dt = q_cmd - q with q_cmd held over the communication step (the command of a
 * digital controller is a zero-order hold) and is integrated exactly (exp(-h/T)); q and
 * tau then have no direct feedthrough (they change only in doStep), while `saturated`
 * still follows u immediately. The table declares depends_on = ["u"] for all outputs,
 * which is exact for T = 0 and conservative for T > 0. See METHOD.md.
 */
#include <math.h>

#include "model.h"
#include "numerics/sensor_signal.h"

/* Clipped and DAC-quantised command voltage; sets *saturated. */
static double commanded_voltage(const ModelData *d, double u, bool *saturated) {
    double vs = d->f64[F_V_s];
    double clipped = u;
    *saturated = false;
    if (u > vs) {
        clipped = vs;
        *saturated = true;
    } else if (u < -vs) {
        clipped = -vs;
        *saturated = true;
    }
    return flx_sensor_quantize_midtread(clipped, vs, d->i32[I_dac_bits]);
}

static ModelStatus check_input(ModelInstance *inst, const ModelData *d) {
    double u = d->f64[F_u];
    if (!isfinite(u)) {
        flx_log_error(inst, "MotorAmplifier: input u (command voltage) must be finite, got %g", u);
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

static void write_outputs(ModelData *d, double q, bool saturated) {
    d->f64[F_q] = q;
    d->f64[F_tau] = d->f64[F_n] * d->f64[F_K_m] * q;
    d->b[B_saturated] = saturated;
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    /* The table enforces V_s > 0, n > 0, K_m > 0, current_lag >= 0, 0 <= dac_bits <= 32;
     * re-check V_s here because a zero saturation would make the DAC grid degenerate. */
    if (!(d->f64[F_V_s] > 0.0) || !isfinite(d->f64[F_V_s])) {
        flx_log_error(inst, "MotorAmplifier: parameter V_s must be finite and > 0 (saturation +-V_s), got %g",
                      d->f64[F_V_s]);
        return MODEL_ERROR;
    }
    if (check_input(inst, d) != MODEL_OK) return MODEL_ERROR;
    bool sat;
    double q_cmd = commanded_voltage(d, d->f64[F_u], &sat);
    /* The lag starts in equilibrium with the initial command. */
    d->state.q_lag = q_cmd;
    write_outputs(d, q_cmd, sat);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    if (check_input(inst, d) != MODEL_OK) return MODEL_ERROR;
    bool sat;
    double q_cmd = commanded_voltage(d, d->f64[F_u], &sat);
    double lag = d->f64[F_current_lag];
    if (lag > 0.0) {
        d->state.q_lag = flx_sensor_first_order_step(d->state.q_lag, q_cmd, lag, h);
        write_outputs(d, d->state.q_lag, sat);
    } else {
        d->state.q_lag = q_cmd;
        write_outputs(d, q_cmd, sat);
    }
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    if (check_input(inst, d) != MODEL_OK) return MODEL_ERROR;
    bool sat;
    double q_cmd = commanded_voltage(d, d->f64[F_u], &sat);
    if (d->f64[F_current_lag] > 0.0) {
        write_outputs(d, d->state.q_lag, sat); /* q, tau: state of the lag, no feedthrough */
    } else {
        d->state.q_lag = q_cmd;
        write_outputs(d, q_cmd, sat);
    }
    return MODEL_OK;
}

void model_free(ModelInstance *inst) {
    (void)inst; /* nothing allocated */
}
