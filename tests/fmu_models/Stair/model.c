/* Stair: counter += 1 at every t = k * period (time events in model exchange, counted at the
 * step ends in co-simulation), y = counter / 2; termination requested at terminate_time,
 * co-simulation steps ending past discard_time discarded. */
#include <math.h>

#include "model.h"

static double tolerance(double t) { return 1e-9 * (fabs(t) > 1.0 ? fabs(t) : 1.0); }

static void outputs(ModelData *d) { d->f64[F_y] = 0.5 * d->i32[I_counter]; }

/* Count every multiple of period reached at time t. */
static void count(ModelData *d, double t) {
    while (t >= d->state.next_k * d->f64[F_period] - tolerance(t)) {
        d->i32[I_counter] += 1;
        d->state.next_k += 1.0;
    }
    outputs(d);
}

static bool terminate_reached(const ModelData *d, double t) {
    return d->f64[F_terminate_time] >= 0.0 && t >= d->f64[F_terminate_time] - tolerance(t);
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    d->i32[I_counter] = 0;
    d->state.next_k = floor(d->time / d->f64[F_period] + 1e-9) + 1.0;
    outputs(d);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    const double t_end = d->time + h;
    if (d->f64[F_discard_time] >= 0.0 && t_end > d->f64[F_discard_time] + tolerance(t_end)) {
        return flx_discard(inst, "the step would end at t = %.16g, past discard_time = %.16g", t_end,
                           d->f64[F_discard_time]);
    }
    count(d, t_end);
    if (terminate_reached(d, t_end)) {
        flx_request_terminate(inst, "terminate_time reached");
    }
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    (void)inst; /* no continuous states */
    return MODEL_OK;
}

ModelStatus model_event_indicators(ModelInstance *inst) {
    (void)inst; /* no state events */
    return MODEL_OK;
}

ModelStatus model_event_update(ModelInstance *inst, FlxEventUpdate *e) {
    ModelData *d = flx_data(inst);
    const double tt = d->f64[F_terminate_time];
    count(d, d->time);
    if (terminate_reached(d, d->time)) {
        flx_request_terminate(inst, "terminate_time reached");
        return MODEL_OK;
    }
    e->next_time_event_defined = true;
    e->next_time_event = d->state.next_k * d->f64[F_period];
    if (tt >= 0.0 && tt < e->next_time_event) {
        e->next_time_event = tt;
    }
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
