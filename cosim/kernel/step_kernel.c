/*
 * step_kernel.c -- whole communication steps of the co-simulation master (see step_kernel.h).
 *
 * Every conversion mirrors cosim/value_io.py exactly (bit-identical results):
 *   set: double bus value -> float (C cast), integers rint() (round half to even, as Python's
 *        round()) then the C type's width, Booleans x != 0.0, 64-bit integers from bus64;
 *   get: the C value -> double (correctly rounded), 64-bit integers also to bus64.
 * The FMI 2 / FMI 3 status conventions follow cosim/instance.py: status > fmiWarning fails the
 * call, except fmi2Discard with fmi2Terminated (a termination request); FMI 3 terminateSimulation
 * is a termination request, earlyReturn without it a failure (early return is never allowed).
 */
#include "step_kernel.h"

#include <math.h>
#include <stdbool.h>
#include <stddef.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define FMI2_LAST_SUCCESSFUL_TIME 2
#define FMI2_TERMINATED 3

typedef int32_t (*set_fn2)(void *, const uint32_t *, size_t, const void *);
typedef int32_t (*set_fn3)(void *, const uint32_t *, size_t, const void *, size_t);
typedef int32_t (*get_fn2)(void *, const uint32_t *, size_t, void *);
typedef int32_t (*get_fn3)(void *, const uint32_t *, size_t, void *, size_t);

int64_t flx_sizeof_op(void) { return (int64_t)sizeof(flx_op); }
int64_t flx_sizeof_kernel(void) { return (int64_t)sizeof(flx_kernel); }

#define OP_FIELDS(X) X(flx_op, kind) X(flx_op, fmi) X(flx_op, ctype) X(flx_op, wide) X(flx_op, fn) \
    X(flx_op, component) X(flx_op, vrs) X(flx_op, n_vr) X(flx_op, buf) X(flx_op, n_values) X(flx_op, slots) \
    X(flx_op, step) X(flx_op, substeps) X(flx_op, status_bool) X(flx_op, status_real) X(flx_op, in_place)
#define KERNEL_FIELDS(X) X(flx_kernel, bus) X(flx_kernel, bus64) X(flx_kernel, ops) \
    X(flx_kernel, first_before_start) X(flx_kernel, first_before_end) X(flx_kernel, first_after_start) \
    X(flx_kernel, first_after_end) X(flx_kernel, before_start) X(flx_kernel, before_end) \
    X(flx_kernel, after_start) X(flx_kernel, after_end) X(flx_kernel, step_start) X(flx_kernel, step_end) \
    X(flx_kernel, has_port) X(flx_kernel, meas_slots) X(flx_kernel, n_meas) X(flx_kernel, measured) \
    X(flx_kernel, cmd_slots) X(flx_kernel, n_cmd) X(flx_kernel, commands) X(flx_kernel, rec) X(flx_kernel, n_cols) \
    X(flx_kernel, rec_slots) X(flx_kernel, rec64) X(flx_kernel, n_cols64) X(flx_kernel, rec64_slots) \
    X(flx_kernel, every) X(flx_kernel, row) X(flx_kernel, t0) X(flx_kernel, h) X(flx_kernel, n_steps) \
    X(flx_kernel, max_steps) X(flx_kernel, k) X(flx_kernel, phase) X(flx_kernel, t) X(flx_kernel, failed_op) \
    X(flx_kernel, status) X(flx_kernel, early_return) X(flx_kernel, term_op) X(flx_kernel, term_time) \
    X(flx_kernel, n_outputs) X(flx_kernel, nan_check) X(flx_kernel, nan_slot) X(flx_kernel, current_op)

int64_t flx_layout(int64_t *out, int64_t n) {
    int64_t i = 0;
#define PUT(type, field) if (i < n) out[i] = (int64_t)offsetof(type, field); i++;
    OP_FIELDS(PUT)
    KERNEL_FIELDS(PUT)
#undef PUT
    return i;
}

static void fill(const flx_op *op, const double *bus, const int64_t *bus64) {
    const int64_t n = op->n_values;
    const int64_t *s = op->slots;
    int64_t i;
    if (op->wide) {
        int64_t *dst = (int64_t *)op->buf; /* int64 and uint64 share the bits */
        for (i = 0; i < n; i++) dst[i] = bus64[s[i]];
        return;
    }
    switch (op->ctype) {
    case FLX_C_DOUBLE: { double *d = (double *)op->buf; for (i = 0; i < n; i++) d[i] = bus[s[i]]; break; }
    case FLX_C_FLOAT: { float *d = (float *)op->buf; for (i = 0; i < n; i++) d[i] = (float)bus[s[i]]; break; }
    case FLX_C_INT8: { int8_t *d = (int8_t *)op->buf; for (i = 0; i < n; i++) d[i] = (int8_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_UINT8: { uint8_t *d = (uint8_t *)op->buf; for (i = 0; i < n; i++) d[i] = (uint8_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_INT16: { int16_t *d = (int16_t *)op->buf; for (i = 0; i < n; i++) d[i] = (int16_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_UINT16: { uint16_t *d = (uint16_t *)op->buf; for (i = 0; i < n; i++) d[i] = (uint16_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_INT32: { int32_t *d = (int32_t *)op->buf; for (i = 0; i < n; i++) d[i] = (int32_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_UINT32: { uint32_t *d = (uint32_t *)op->buf; for (i = 0; i < n; i++) d[i] = (uint32_t)(int64_t)rint(bus[s[i]]); break; }
    case FLX_C_INT64: { int64_t *d = (int64_t *)op->buf; for (i = 0; i < n; i++) d[i] = (int64_t)rint(bus[s[i]]); break; }
    case FLX_C_UINT64: { uint64_t *d = (uint64_t *)op->buf; for (i = 0; i < n; i++) d[i] = (uint64_t)rint(bus[s[i]]); break; }
    case FLX_C_BOOL_INT: { int *d = (int *)op->buf; for (i = 0; i < n; i++) d[i] = bus[s[i]] != 0.0; break; }
    case FLX_C_BOOL: { bool *d = (bool *)op->buf; for (i = 0; i < n; i++) d[i] = bus[s[i]] != 0.0; break; }
    default: break;
    }
}

static void spread(const flx_op *op, double *bus, int64_t *bus64) {
    const int64_t n = op->n_values;
    const int64_t *s = op->slots;
    int64_t i;
    switch (op->ctype) {
    case FLX_C_DOUBLE: { const double *v = (const double *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = v[i]; break; }
    case FLX_C_FLOAT: { const float *v = (const float *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_INT8: { const int8_t *v = (const int8_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_UINT8: { const uint8_t *v = (const uint8_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_INT16: { const int16_t *v = (const int16_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_UINT16: { const uint16_t *v = (const uint16_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_INT32: { const int32_t *v = (const int32_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_UINT32: { const uint32_t *v = (const uint32_t *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_INT64: {
        const int64_t *v = (const int64_t *)op->buf;
        for (i = 0; i < n; i++) { bus[s[i]] = (double)v[i]; if (op->wide) bus64[s[i]] = v[i]; }
        break;
    }
    case FLX_C_UINT64: {
        const uint64_t *v = (const uint64_t *)op->buf;
        for (i = 0; i < n; i++) { bus[s[i]] = (double)v[i]; if (op->wide) bus64[s[i]] = (int64_t)v[i]; }
        break;
    }
    case FLX_C_BOOL_INT: { const int *v = (const int *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = (double)v[i]; break; }
    case FLX_C_BOOL: { const bool *v = (const bool *)op->buf; for (i = 0; i < n; i++) bus[s[i]] = v[i] ? 1.0 : 0.0; break; }
    default: break;
    }
}

/* One fmiDoStep op (FMI 2 or 3, with substeps). Returns the status to report (0: go on). */
static int32_t do_step(flx_kernel *K, const flx_op *op, int64_t index, double t) {
    const int64_t n = op->substeps > 0 ? op->substeps : 1;
    const double hs = n == 1 ? op->step : op->step / (double)n;
    int64_t i;
    for (i = 0; i < n; i++) {
        const double ti = n == 1 ? t : t + (double)i * hs;
        if (op->fmi == 2) {
            int32_t st = ((fmi2DoStepTYPE *)op->fn)(op->component, ti, hs, fmi2True);
            if (st <= fmi2Warning) continue;
            if (st == fmi2Discard) {
                fmi2Boolean terminated = fmi2False;
                if (((fmi2GetBooleanStatusTYPE *)op->status_bool)(op->component, FMI2_TERMINATED, &terminated) <= fmi2Warning
                    && terminated) {
                    fmi2Real last = ti + hs;
                    fmi2Real reached = 0.0;
                    if (((fmi2GetRealStatusTYPE *)op->status_real)(op->component, FMI2_LAST_SUCCESSFUL_TIME, &reached)
                        <= fmi2Warning) {
                        last = reached;
                    }
                    if (K->term_op < 0) { K->term_op = index; K->term_time = last; }
                    return 0;
                }
            }
            return st;
        } else {
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            fmi3Float64 last = 0.0;
            int32_t st = ((fmi3DoStepTYPE *)op->fn)(op->component, ti, hs, fmi3True, &event, &terminate, &early, &last);
            if (st > fmi3Warning) return st;
            if (terminate) {
                if (K->term_op < 0) { K->term_op = index; K->term_time = early ? last : ti + hs; }
                return 0;
            }
            if (early) {
                K->early_return = 1;
                K->term_time = last;
                return fmi3Error;
            }
        }
    }
    return 0;
}

/* Run ops [start, end) at time t; 0 on success, else K->failed_op / K->status are set. */
static int run_ops(flx_kernel *K, int64_t start, int64_t end, double t) {
    int64_t j;
    for (j = start; j < end; j++) {
        const flx_op *op = &K->ops[j];
        int32_t st = 0;
        ((volatile flx_kernel *)K)->current_op = j; /* visible to a watching parent after a crash */
        switch (op->kind) {
        case FLX_OP_SET:
            fill(op, K->bus, K->bus64);
            st = op->fmi == 2 ? ((set_fn2)op->fn)(op->component, op->vrs, (size_t)op->n_vr, op->buf)
                              : ((set_fn3)op->fn)(op->component, op->vrs, (size_t)op->n_vr, op->buf, (size_t)op->n_values);
            break;
        case FLX_OP_GET:
            st = op->fmi == 2 ? ((get_fn2)op->fn)(op->component, op->vrs, (size_t)op->n_vr, op->buf)
                              : ((get_fn3)op->fn)(op->component, op->vrs, (size_t)op->n_vr, op->buf, (size_t)op->n_values);
            if (st <= 1 && !op->in_place) spread(op, K->bus, K->bus64);
            break;
        case FLX_OP_DOSTEP:
            st = do_step(K, op, j, t);
            break;
        case FLX_OP_CALL: {
            int32_t r = ((flx_callback)op->fn)(t);
            if (r == 2) {
                if (K->term_op < 0) { K->term_op = j; K->term_time = NAN; }
            } else if (r != 0) {
                st = -1; /* the callback raised: Python re-raises its exception */
            }
            break;
        }
        default:
            st = fmi2Fatal;
            break;
        }
        if (st > 1 || st < 0) {
            K->failed_op = j;
            K->status = st;
            return 1;
        }
    }
    return 0;
}

int32_t flx_advance(flx_kernel *K) {
    int64_t made = 0;
    for (;;) {
        const int64_t k = K->k;
        if (K->phase == 0) {
            K->t = K->t0 + (double)k * K->h;
            if (k == 0 ? run_ops(K, K->first_before_start, K->first_before_end, K->t)
                       : run_ops(K, K->before_start, K->before_end, K->t)) {
                return FLX_FAILED;
            }
            if (K->has_port) {
                int64_t i;
                for (i = 0; i < K->n_meas; i++) K->measured[i] = K->bus[K->meas_slots[i]];
                K->phase = 1;
                return FLX_EXCHANGE;
            }
        } else {
            int64_t i;
            for (i = 0; i < K->n_cmd; i++) K->bus[K->cmd_slots[i]] = K->commands[i];
            K->phase = 0;
            if (k == 0 ? run_ops(K, K->first_after_start, K->first_after_end, K->t)
                       : run_ops(K, K->after_start, K->after_end, K->t)) {
                return FLX_FAILED;
            }
        }
        if (K->nan_check) {
            int64_t i;
            for (i = 0; i < K->n_outputs; i++) {
                if (!isfinite(K->bus[i])) {
                    K->nan_slot = i;
                    return FLX_NONFINITE;
                }
            }
        }
        if (k % K->every == 0) {
            double *row = K->rec + K->row * K->n_cols;
            int64_t i;
            for (i = 0; i < K->n_cols; i++) row[i] = K->bus[K->rec_slots[i]];
            if (K->n_cols64) {
                int64_t *row64 = K->rec64 + K->row * K->n_cols64;
                for (i = 0; i < K->n_cols64; i++) row64[i] = K->bus64[K->rec64_slots[i]];
            }
            K->row++;
        }
        if (k >= K->n_steps) return FLX_DONE;
        if (run_ops(K, K->step_start, K->step_end, K->t)) return FLX_FAILED;
        K->k = k + 1;
        if (K->term_op >= 0) return FLX_TERMINATED;
        if (!K->has_port && K->max_steps > 0 && ++made >= K->max_steps) return FLX_CHUNK;
    }
}
