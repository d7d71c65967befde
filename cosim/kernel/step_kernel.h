/*
 * step_kernel.h -- the co-simulation master's communication step in C (cosim/kernel.py drives it).
 *
 * The Python master computes the schedule (cosim/schedule.py): flat lists of FMI calls per phase
 * of a communication step. The kernel receives the same lists as `flx_op` records -- one fmiSet /
 * fmiGet / fmiDoStep through the function pointer fmpy loaded, or a callback into Python for what
 * stays in Python (model-exchange integrators, algebraic-loop solvers, inputs set in event mode) --
 * and runs whole communication steps: communication point, recording row, stepping. Values are
 * converted exactly as cosim/value_io.py converts them, so both paths give bit-identical results.
 *
 * No Python C-API: the layout of every struct below is mirrored by ctypes in cosim/kernel.py
 * (a test checks sizes and offsets).
 */
#ifndef FLX_STEP_KERNEL_H
#define FLX_STEP_KERNEL_H

#include <stdint.h>

/* op kinds */
enum { FLX_OP_SET = 1, FLX_OP_GET = 2, FLX_OP_DOSTEP = 3, FLX_OP_CALL = 4 };

/* element types of the value buffers (the C type fmiSet/Get<Type> takes) */
enum {
    FLX_C_DOUBLE = 0, FLX_C_FLOAT = 1,
    FLX_C_INT8 = 2, FLX_C_UINT8 = 3, FLX_C_INT16 = 4, FLX_C_UINT16 = 5,
    FLX_C_INT32 = 6, FLX_C_UINT32 = 7, FLX_C_INT64 = 8, FLX_C_UINT64 = 9,
    FLX_C_BOOL_INT = 10,  /* fmi2Boolean: int */
    FLX_C_BOOL = 11       /* fmi3Boolean: bool */
};

/* return codes of flx_advance */
enum {
    FLX_DONE = 0,         /* the last communication point is recorded */
    FLX_EXCHANGE = 1,     /* at a communication point: measured filled, waiting for commands */
    FLX_CHUNK = 2,        /* max_steps steps made (progress reports, Ctrl-C) */
    FLX_FAILED = 3,       /* an FMI call or a callback failed: failed_op, status */
    FLX_TERMINATED = 4,   /* an FMU asked to end the simulation during the last step */
    FLX_NONFINITE = 5     /* an FMU output is NaN or infinite at the current point: nan_slot */
};

/* callback into Python: 0 ok, 1 raised (the exception is kept in Python), 2 termination requested */
typedef int32_t (*flx_callback)(double t);

typedef struct {
    int32_t kind;
    int32_t fmi;          /* 2 or 3 */
    int32_t ctype;        /* FLX_C_* of buf */
    int32_t wide;         /* 1: the values live exactly in bus64 (64-bit integers) */
    void *fn;             /* fmiSet/Get<Type>, fmiDoStep or the callback */
    void *component;
    const uint32_t *vrs;
    int64_t n_vr;
    void *buf;            /* n_values elements of ctype (a Float64 get reads into the bus itself) */
    int64_t n_values;
    const int64_t *slots; /* bus slot of every value */
    double step;          /* DOSTEP: the communication step */
    int64_t substeps;     /* DOSTEP: doSteps per communication step */
    void *status_bool;    /* FMI 2 DOSTEP: fmi2GetBooleanStatus */
    void *status_real;    /* FMI 2 DOSTEP: fmi2GetRealStatus */
    int64_t in_place;     /* GET of doubles straight into the bus */
} flx_op;

typedef struct {
    double *bus;
    int64_t *bus64;
    const flx_op *ops;
    /* phases: [start, end) ranges into ops */
    int64_t first_before_start, first_before_end, first_after_start, first_after_end;
    int64_t before_start, before_end, after_start, after_end, step_start, step_end;
    /* the controller port (n_meas = n_cmd = 0 and has_port = 0 without one) */
    int64_t has_port;
    const int64_t *meas_slots;
    int64_t n_meas;
    double *measured;
    const int64_t *cmd_slots;
    int64_t n_cmd;
    const double *commands;
    /* recording */
    double *rec;
    int64_t n_cols;
    const int64_t *rec_slots;
    int64_t *rec64;
    int64_t n_cols64;
    const int64_t *rec64_slots;
    int64_t every;
    int64_t row;
    /* time grid */
    double t0;
    double h;
    int64_t n_steps;
    int64_t max_steps;    /* steps per flx_advance call without a port (0: all) */
    /* position */
    int64_t k;            /* communication point index */
    int64_t phase;        /* 0: before the point's first calls, 1: waiting for the exchange */
    double t;             /* t0 + k h of the current point */
    /* outcome */
    int64_t failed_op;
    int32_t status;
    int32_t early_return; /* FMI 3 doStep returned early without terminateSimulation */
    int64_t term_op;      /* the op that asked to terminate (-1: none) */
    double term_time;
    /* non-finite outputs: bus[0 .. n_outputs) checked at every point before recording when nan_check */
    int64_t n_outputs;
    int64_t nan_check;
    int64_t nan_slot;
    /* the op being executed (an isolated run's parent reads it after a crash) */
    int64_t current_op;
} flx_kernel;

int32_t flx_advance(flx_kernel *K);
int64_t flx_sizeof_op(void);
int64_t flx_sizeof_kernel(void);
/* offsetof every field of flx_op then of flx_kernel, in declaration order, into out[0 .. n-1];
 * returns the number of fields (checked against the ctypes mirror) */
int64_t flx_layout(int64_t *out, int64_t n);

#endif /* FLX_STEP_KERNEL_H */
