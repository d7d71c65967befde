/* Threshold: a comparator on a continuous input and an integrator of its state.
 * level = 1 while u > threshold, else 0 (changed only at events); x' = level.
 * Model exchange: one event indicator z = u - threshold, so a step of u across the threshold is a
 * state event at the time of the step. Co-simulation: level follows u at the start of each step. */
#include "model.h"

static void derivatives(ModelData *d) { d->f64[F_der_x] = d->f64[F_level]; }

static void indicators(ModelData *d) { d->f64[F_z] = d->f64[F_u] - d->f64[F_threshold]; }

static bool compare(ModelData *d) {
    const double level = d->f64[F_u] > d->f64[F_threshold] ? 1.0 : 0.0;
    const bool changed = level != d->f64[F_level];
    d->f64[F_level] = level;
    return changed;
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    compare(d);
    derivatives(d);
    indicators(d);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    compare(d);
    d->f64[F_x] += d->f64[F_level] * h;
    derivatives(d);
    indicators(d);
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    derivatives(d);
    indicators(d);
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
    ModelData *d = flx_data(inst);
    compare(d);
    derivatives(d);
    e->values_of_states_changed = false;
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
