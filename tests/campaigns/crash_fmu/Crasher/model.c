/* Crasher: y = u, and abort() in doStep once t >= crash_time >= 0 (a deliberate worker crash), or an
 * endless loop once t >= hang_time >= 0 (a stuck FMU). */
#include <stdlib.h>
#include <time.h>

#include "model.h"

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    double crash = d->f64[F_crash_time];
    double hang = d->f64[F_hang_time];
    if (crash >= 0.0 && d->time + h >= crash) {
        abort();
    }
    if (hang >= 0.0 && d->time + h >= hang) {
        struct timespec nap = {0, 10000000L};
        for (;;) {
            nanosleep(&nap, NULL); /* stuck for good: only a kill ends it */
        }
    }
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    d->f64[F_y] = d->f64[F_u];
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
