/* Passthrough: y = u with direct feedthrough. The call floor of bench/fmu_step.py. */
#include "model.h"

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    (void)h;
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
