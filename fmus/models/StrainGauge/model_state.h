/* StrainGauge private state (plain old data; copied bit for bit by FMU get/set state).
 * The playback table is not state: it hangs off flx_model_resources() (see model.c). */
#ifndef STRAIN_GAUGE_MODEL_STATE_H
#define STRAIN_GAUGE_MODEL_STATE_H

#include <stdint.h>

typedef struct ModelState {
    uint64_t rng_key;     /* stream key derived from `seed` */
    uint64_t noise_index; /* index of the noise sample currently held */
    double noise;         /* current noise value (disturbance_unit) */
    double disturbance;   /* offset + ramp + noise + playback at the current time (disturbance_unit) */
    double lowpass;       /* state of the measurement low-pass [N.m] */
} ModelState;

#endif
