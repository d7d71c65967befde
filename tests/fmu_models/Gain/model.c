/* Gain: y = k u + b, direct feedthrough, no state. */
#include "model.h"

static void outputs(ModelData *d) { d->f64[F_y] = d->f64[F_k] * d->f64[F_u] + d->f64[F_b]; }

ModelStatus model_initialize(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    (void)h;
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
