/*
 * model.h -- the contract between one model folder (fmus/models/<Name>/) and the
 * shared FMI 2.0 / FMI 3.0 co-simulation and model-exchange runtime (fmus/runtime/).
 *
 * A model folder contains only
 *   variables.toml   the variable table (the single definition; see fmus/VARIABLES.md)
 *   model_state.h    `typedef struct ModelState {...} ModelState;` -- the model's private,
 *                    plain-old-data continuous/discrete state (memcpy-able: FMU state get/set
 *                    copies it bit for bit). No pointers in it: data loaded at initialization
 *                    (e.g. a recorded disturbance table) hangs off flx_model_resources().
 *   model.c          the equations: the functions declared at the end of this file
 *                    (model_do_step with co-simulation, model_derivatives,
 *                    model_event_indicators and model_event_update with model exchange)
 *   METHOD.md        the integration / event method of the model, for users
 *
 * The build generates, per model, into the build directory:
 *   variables.h        MODEL_IDENTIFIER, MODEL_NAME, INSTANTIATION_TOKEN, FLX_CO_SIMULATION /
 *                      FLX_MODEL_EXCHANGE (the interfaces), the storage sizes N_FLOAT64 ...,
 *                      and one storage index per variable (dots in names become underscores,
 *                      der(x) becomes der_x):
 *                        F_ Float64 (f64)  F32_ Float32 (f32)  I8_/U8_/I16_/U16_ (i8/u8/i16/u16)
 *                        I_ Int32 (i32)    U32_ UInt32 (u32)   I64_/U64_ Int64/UInt64 (i64/u64)
 *                        B_ Boolean (b)    S_ String (str)     E_ Enumeration (enm, int64_t)
 *                        BIN_ Binary (bin_size[], bytes at FLX_BINARY(d, name))
 *                      CAP_<name> (storage capacity of arrays and Binary variables), plus
 *                      VR_<name> value references.
 *   variables_table.c  the value-reference table used by the runtime (type, storage index,
 *                      causality, variability, min, max, name) and flx_set_start_values().
 *   modelDescription.xml for FMI 2.0 and for FMI 3.0.
 *
 * Model code reads and writes variables only through the storage arrays, e.g.
 *     double kappa = m->f64[F_kappa];     m->f64[F_Gamma_coup1] = ...;
 * The runtime has already checked every value set by the master against the table
 * (finite, min <= v <= max, causality/variability allowed in the current mode) and logged
 * a message naming the variable and its allowed range otherwise. The model checks only the
 * relations the table cannot express (e.g. breakaway >= Coulomb level) in model_initialize().
 */
#ifndef FLX_MODEL_H
#define FLX_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "variables.h"   /* generated */
#include "model_state.h" /* model folder */

#define FLX_STRING_MAX 1024

typedef enum {
    MODEL_OK = 0,
    MODEL_WARNING = 1,
    MODEL_DISCARD = 2,
    MODEL_ERROR = 3,
    MODEL_FATAL = 4
} ModelStatus;

#define FLX_STORAGE(n) ((n) > 0 ? (n) : 1)

/* Everything that constitutes the FMU state (copied by get/setFMUState) lives in
 * ModelData; the runtime bookkeeping (callbacks, names, mode) lives in ModelInstance.
 * One storage array per type; an array variable occupies CAP_<name> consecutive elements
 * (row-major at its current dimensions, e.g. A[i][j] = m->f64[F_A + i * n + j]). */
typedef struct ModelData {
    double   f64[FLX_STORAGE(N_FLOAT64)];
    float    f32[FLX_STORAGE(N_FLOAT32)];
    int8_t   i8[FLX_STORAGE(N_INT8)];
    uint8_t  u8[FLX_STORAGE(N_UINT8)];
    int16_t  i16[FLX_STORAGE(N_INT16)];
    uint16_t u16[FLX_STORAGE(N_UINT16)];
    int32_t  i32[FLX_STORAGE(N_INT32)];
    uint32_t u32[FLX_STORAGE(N_UINT32)];
    int64_t  i64[FLX_STORAGE(N_INT64)];
    uint64_t u64[FLX_STORAGE(N_UINT64)];   /* structural parameters live here too */
    bool     b[FLX_STORAGE(N_BOOLEAN)];
    int64_t  enm[FLX_STORAGE(N_ENUMERATION)];
    char     str[FLX_STORAGE(N_STRING)][FLX_STRING_MAX];
    uint8_t  bin[FLX_STORAGE(N_BINARY_BYTES)]; /* Binary bytes: FLX_BINARY(d, name) */
    size_t   bin_size[FLX_STORAGE(N_BINARY)];  /* Binary lengths: FLX_BINARY_SIZE(d, name) */
    double  time;            /* current communication point / model-exchange time */
    bool    outputs_stale;   /* an input (or, in model exchange, time or a state) changed */
    bool    terminate_requested; /* the model called flx_request_terminate() */
    double  event_time;      /* model exchange: time of the last event (SetTime may not go before) */
    double  cis_time[2];     /* model exchange: times of the last two completed integrator steps */
    ModelState state;        /* the model's own state */
} ModelData;

/* The bytes and the length of Binary variable `name` (e.g. FLX_BINARY(d, blob)). */
#define FLX_BINARY(d, name) ((d)->bin + BINOFF_##name)
#define FLX_BINARY_SIZE(d, name) ((d)->bin_size[BIN_##name])

typedef struct ModelInstance ModelInstance; /* opaque to models; see runtime/instance.h */

/* Access to the data of an instance (models use this, never the runtime internals). */
ModelData *flx_data(ModelInstance *inst);
/* Logging, printf-style; category "logStatusError", "logStatusWarning", "logEvents" ... */
void flx_log_error(ModelInstance *inst, const char *fmt, ...);
void flx_log_warning(ModelInstance *inst, const char *fmt, ...);
void flx_log_info(ModelInstance *inst, const char *fmt, ...);
/* A slot for immutable data a model loads in model_initialize() (tables read from files);
 * not part of the FMU state; the model frees it in model_free() and before re-loading. */
void **flx_model_resources(ModelInstance *inst);
/* Location of the FMU's resources folder as a local path ("" if unknown). */
const char *flx_resource_dir(ModelInstance *inst);

/* Ask the master to stop the simulation (e.g. an end condition was reached). Called from
 * model_do_step after the step was completed (the step itself succeeds: FMI 2 doStep returns
 * fmi2Discard with fmi2Terminated = true, FMI 3 fmi3DoStep returns fmi3OK with
 * terminateSimulation = true) or from model_event_update (terminateSimulation = true). The
 * reason is logged under logEvents. */
void flx_request_terminate(ModelInstance *inst, const char *reason);
/* Discard the current step without terminating: records the reason (logged under
 * logStatusDiscard with the step) and returns MODEL_DISCARD, so
 *     return flx_discard(inst, "the step would end at t = %g", t_end);
 * The runtime restores the data as for any failure; the master may retry a shorter step. */
ModelStatus flx_discard(ModelInstance *inst, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

/* ---- implemented by each model (model.c) ------------------------------------------- */

/* Called when leaving initialization mode (and again after reset + re-initialization).
 * Validate relations between parameters, compute derived quantities, set the initial
 * state from the start values, compute all outputs. On failure log why (variable names,
 * expected vs actual) and return MODEL_ERROR. */
ModelStatus model_initialize(ModelInstance *inst);

#ifdef FLX_CO_SIMULATION
/* Advance from d->time to d->time + h with the inputs held constant (zero-order hold)
 * and update all outputs at the new time. The runtime updates d->time on MODEL_OK /
 * MODEL_WARNING. Never produce NaN: detect the cause, log it, return MODEL_ERROR.
 * Return flx_discard(...) to refuse the step; call flx_request_terminate() after a
 * completed step to end the simulation. */
ModelStatus model_do_step(ModelInstance *inst, double h);
#endif

/* Recompute outputs with direct feedthrough after inputs changed at the current time
 * (called lazily by the runtime before a get when d->outputs_stale is set; in model
 * exchange also after time or states changed). */
ModelStatus model_update_outputs(ModelInstance *inst);

/* Release anything model_initialize() allocated (safe to call more than once). */
void model_free(ModelInstance *inst);

#ifdef FLX_MODEL_EXCHANGE
/* ---- model exchange (only with [model] interfaces = [..., "model-exchange"]) --------- */

/* What a discrete update at an event tells the master. */
typedef struct {
    bool new_discrete_states_needed; /* ask for another event iteration at the same time */
    bool values_of_states_changed;   /* a continuous state was re-initialized */
    bool next_time_event_defined;    /* the next time event is known ... */
    double next_time_event;          /* ... and happens at this time (> d->time) */
} FlxEventUpdate;

/* Fill the derivative variables (those with `derivative = "x"`) from the states, inputs and
 * parameters at d->time. In model exchange the runtime calls, whenever something changed,
 * model_update_outputs, model_derivatives and model_event_indicators in that order. */
ModelStatus model_derivatives(ModelInstance *inst);
/* Fill the event-indicator variables (`event_indicator = true`); a sign change is a state event. */
ModelStatus model_event_indicators(ModelInstance *inst);
/* The discrete update at an event (after initialization, at time, state and input events):
 * e arrives zeroed; set e->values_of_states_changed when a state was re-initialized,
 * e->next_time_event_defined / e->next_time_event for the next time event; may call
 * flx_request_terminate(). */
ModelStatus model_event_update(ModelInstance *inst, FlxEventUpdate *e);
#endif

#endif /* FLX_MODEL_H */
