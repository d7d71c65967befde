/* StateSpace: x' = A x + B u, y = C x + D u with n states, m inputs, r outputs (structural
 * parameters, arrays row-major in the storage). Co-simulation: fixed-step RK4. */
#include "model.h"

#define N_MAX CAP_x

typedef struct { size_t n, m, r; } Sizes;

static Sizes sizes(const ModelData *d) {
    Sizes s = {(size_t)d->u64[U64_n], (size_t)d->u64[U64_m], (size_t)d->u64[U64_r]};
    return s;
}

/* dx = A x + B u */
static void rhs(const ModelData *d, Sizes s, const double *x, double *dx) {
    size_t i, j;
    for (i = 0; i < s.n; i++) {
        double sum = 0.0;
        for (j = 0; j < s.n; j++) sum += d->f64[F_A + i * s.n + j] * x[j];
        for (j = 0; j < s.m; j++) sum += d->f64[F_B + i * s.m + j] * d->f64[F_u + j];
        dx[i] = sum;
    }
}

static void outputs(ModelData *d) {
    Sizes s = sizes(d);
    size_t i, j;
    for (i = 0; i < s.r; i++) {
        double sum = 0.0;
        for (j = 0; j < s.n; j++) sum += d->f64[F_C + i * s.n + j] * d->f64[F_x + j];
        for (j = 0; j < s.m; j++) sum += d->f64[F_D + i * s.m + j] * d->f64[F_u + j];
        d->f64[F_y + i] = sum;
    }
    rhs(d, s, &d->f64[F_x], &d->f64[F_der_x]);
}

static void rk4(const ModelData *d, Sizes s, double *x, double tau) {
    double k1[N_MAX] = {0.0}, k2[N_MAX] = {0.0}, k3[N_MAX] = {0.0}, k4[N_MAX] = {0.0}, tmp[N_MAX] = {0.0};
    size_t i;
    rhs(d, s, x, k1);
    for (i = 0; i < s.n; i++) tmp[i] = x[i] + 0.5 * tau * k1[i];
    rhs(d, s, tmp, k2);
    for (i = 0; i < s.n; i++) tmp[i] = x[i] + 0.5 * tau * k2[i];
    rhs(d, s, tmp, k3);
    for (i = 0; i < s.n; i++) tmp[i] = x[i] + tau * k3[i];
    rhs(d, s, tmp, k4);
    for (i = 0; i < s.n; i++) x[i] += tau / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    size_t i;
    for (i = 0; i < sizes(d).n; i++) d->f64[F_x + i] = d->f64[F_x0 + i];
    outputs(d);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    const double dt = d->f64[F_sub_step];
    double done = 0.0;
    while (done < h) {
        double tau = h - done < dt * (1.0 + 1e-9) ? h - done : dt;
        rk4(d, sizes(d), &d->f64[F_x], tau);
        done += tau;
    }
    outputs(d);
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    rhs(d, sizes(d), &d->f64[F_x], &d->f64[F_der_x]);
    return MODEL_OK;
}

ModelStatus model_event_indicators(ModelInstance *inst) {
    (void)inst; /* no state events */
    return MODEL_OK;
}

ModelStatus model_event_update(ModelInstance *inst, FlxEventUpdate *e) {
    (void)inst, (void)e; /* no discrete states */
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
