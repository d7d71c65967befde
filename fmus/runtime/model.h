/*
 * model.h -- the contract between one model folder (fmus/models/<Name>/) and the
 * shared FMI 2.0 / FMI 3.0 co-simulation runtime (fmus/runtime/).
 *
 * A model folder contains only
 *   variables.toml   the variable table (the single definition; see fmus/VARIABLES.md)
 *   model_state.h    `typedef struct ModelState {...} ModelState;` -- the model's private,
 *                    plain-old-data continuous/discrete state (memcpy-able: FMU state get/set
 *                    copies it bit for bit). No pointers in it: data loaded at initialization
 *                    (e.g. a recorded disturbance table) hangs off flx_model_resources().
 *   model.c          the equations: the five functions declared at the end of this file
 *   METHOD.md        the integration / event method of the model, for users
 *
 * The build generates, per model, into the build directory:
 *   variables.h        MODEL_IDENTIFIER, MODEL_NAME, INSTANTIATION_TOKEN, N_FLOAT64, N_INT32,
 *                      N_BOOLEAN, N_STRING, and one storage index per variable:
 *                      F_<name> (Float64), I_<name> (Int32), B_<name> (Boolean), S_<name> (String)
 *                      (dots in names become underscores), plus VR_<name> value references.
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

/* Everything that constitutes the FMU state (copied by get/setFMUState) lives in
 * ModelData; the runtime bookkeeping (callbacks, names, mode) lives in ModelInstance. */
typedef struct ModelData {
    double  f64[N_FLOAT64 > 0 ? N_FLOAT64 : 1];
    int32_t i32[N_INT32 > 0 ? N_INT32 : 1];
    bool    b[N_BOOLEAN > 0 ? N_BOOLEAN : 1];
    char    str[N_STRING > 0 ? N_STRING : 1][FLX_STRING_MAX];
    double  time;            /* current communication point */
    bool    outputs_stale;   /* an input changed since outputs were computed */
    ModelState state;        /* the model's own state */
} ModelData;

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

/* ---- implemented by each model (model.c) ------------------------------------------- */

/* Called when leaving initialization mode (and again after reset + re-initialization).
 * Validate relations between parameters, compute derived quantities, set the initial
 * state from the start values, compute all outputs. On failure log why (variable names,
 * expected vs actual) and return MODEL_ERROR. */
ModelStatus model_initialize(ModelInstance *inst);

/* Advance from d->time to d->time + h with the inputs held constant (zero-order hold)
 * and update all outputs at the new time. The runtime updates d->time on MODEL_OK /
 * MODEL_WARNING. Never produce NaN: detect the cause, log it, return MODEL_ERROR. */
ModelStatus model_do_step(ModelInstance *inst, double h);

/* Recompute outputs with direct feedthrough after inputs changed at the current time
 * (called lazily by the runtime before a get when d->outputs_stale is set). */
ModelStatus model_update_outputs(ModelInstance *inst);

/* Release anything model_initialize() allocated (safe to call more than once). */
void model_free(ModelInstance *inst);

#endif /* FLX_MODEL_H */
