/* BouncingBall: h' = v, v' = -g; at h = 0 with v < 0 the ball bounces (v := -e v) or, if the
 * speed after the bounce is below v_min, rests on the floor (h = v = 0 for good). Model exchange:
 * one event indicator z = h. Co-simulation: fixed RK4 sub-steps, impacts by bisection. */
#include <math.h>

#include "model.h"

#define T_TOL 1e-12 /* co-simulation: impact time tolerance [s] */

static void derivatives(ModelData *d) {
    d->f64[F_der_h] = d->state.resting ? 0.0 : d->f64[F_v];
    d->f64[F_der_v] = d->state.resting ? 0.0 : -d->f64[F_g];
}

static void indicators(ModelData *d) { d->f64[F_z] = d->state.resting ? 1.0 : d->f64[F_h]; }

/* At the floor and falling: bounce, or come to rest. True if the states changed. */
static bool bounce(ModelData *d) {
    if (d->state.resting || !(d->f64[F_h] <= 0.0 && d->f64[F_v] < 0.0)) {
        return false;
    }
    d->f64[F_h] = 0.0;
    d->f64[F_v] = -d->f64[F_e] * d->f64[F_v];
    if (d->f64[F_v] < d->f64[F_v_min]) {
        d->f64[F_v] = 0.0;
        d->state.resting = true;
    }
    return true;
}

/* One classical RK4 step of (h, v)' = (v, -g) by tau. */
static void rk4(double g, double h, double v, double tau, double *h1, double *v1) {
    double k1h = v, k1v = -g;
    double k2h = v + 0.5 * tau * k1v, k2v = -g;
    double k3h = v + 0.5 * tau * k2v, k3v = -g;
    double k4h = v + tau * k3v, k4v = -g;
    *h1 = h + tau / 6.0 * (k1h + 2.0 * k2h + 2.0 * k3h + k4h);
    *v1 = v + tau / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
}

/* Advance by tau (<= sub_step), locating an impact inside by bisection and bouncing there. */
static void advance(ModelData *d, double tau) {
    const double g = d->f64[F_g];
    while (tau > 0.0 && !d->state.resting) {
        double h1, v1, lo = 0.0, hi = tau;
        if (d->f64[F_h] <= 0.0 && d->f64[F_v] <= 0.0) { /* on the floor, not rising */
            if (d->f64[F_v] == 0.0) {
                d->f64[F_h] = 0.0;
                d->state.resting = true;
            } else {
                bounce(d);
            }
            continue;
        }
        rk4(g, d->f64[F_h], d->f64[F_v], tau, &h1, &v1);
        if (h1 > 0.0) {
            d->f64[F_h] = h1;
            d->f64[F_v] = v1;
            return;
        }
        while (hi - lo > T_TOL) { /* h > 0 on (lo, crossing), h <= 0 at hi */
            double mid = 0.5 * (lo + hi);
            rk4(g, d->f64[F_h], d->f64[F_v], mid, &h1, &v1);
            if (h1 > 0.0) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        rk4(g, d->f64[F_h], d->f64[F_v], hi, &h1, &v1);
        d->f64[F_h] = fmin(h1, 0.0);
        d->f64[F_v] = v1;
        bounce(d);
        tau -= hi;
    }
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    if (d->f64[F_h] < 0.0) {
        flx_log_error(inst, "BouncingBall.h = %g is below the floor: expected h >= 0 at the start",
                      d->f64[F_h]);
        return MODEL_ERROR;
    }
    d->state.resting = false;
    derivatives(d);
    indicators(d);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    const double dt = d->f64[F_sub_step];
    double done = 0.0;
    while (done < h) {
        double tau = h - done < dt * (1.0 + 1e-9) ? h - done : dt;
        advance(d, tau);
        done += tau;
    }
    derivatives(d);
    indicators(d);
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    derivatives(flx_data(inst)); /* the outputs are the states; keep the locals consistent */
    return MODEL_OK;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    derivatives(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_event_indicators(ModelInstance *inst) {
    indicators(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_event_update(ModelInstance *inst, FlxEventUpdate *e) {
    e->values_of_states_changed = bounce(flx_data(inst));
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
