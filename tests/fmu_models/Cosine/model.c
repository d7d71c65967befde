/* Cosine: y = cos(u), direct feedthrough, no state. */
#include <math.h>

#include "model.h"

static void outputs(ModelData *d) { d->f64[F_y] = cos(d->f64[F_u]); }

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
