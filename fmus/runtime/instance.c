/*
 * instance.c -- version-neutral core of the FMI runtime: instance lifecycle, mode state
 * machine, get/set by value reference with type, causality, variability and range checks,
 * lazy output updates, FMU state copies and logging.
 *
 * Error policy (FMI 2.0 sec. 2.1.3 / FMI 3.0 sec. 2.2.3): every call that returns an
 * error leaves the instance in the error state (only get, reset and free allowed until
 * reset); a fatal status leaves it in the fatal state (only free). A failing model call
 * restores the data from before the call, so that no non-finite value is ever visible.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

#define FLX_TIME_VR 0u /* the independent variable "time" (declared in the XML) */

/* Masks of the modes in which a kind of call is allowed. */
#define MODES_GET (FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED | FLX_MODE_ERROR)
#define MODES_ANY_BUT_FATAL                                                                       \
    (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED |      \
     FLX_MODE_ERROR)

/* ---- small helpers ------------------------------------------------------------------- */

static char *copy_string(const char *s) {
    size_t len = strlen(s ? s : "");
    char *copy = (char *)malloc(len + 1);
    if (copy) {
        memcpy(copy, s ? s : "", len + 1);
    }
    return copy;
}

const char *flx_mode_name(FlxMode mode) {
    switch (mode) {
    case FLX_MODE_INSTANTIATED: return "Instantiated";
    case FLX_MODE_INITIALIZATION: return "Initialization";
    case FLX_MODE_STEP: return "Step";
    case FLX_MODE_TERMINATED: return "Terminated";
    case FLX_MODE_ERROR: return "Error";
    case FLX_MODE_FATAL: return "Fatal";
    }
    return "unknown";
}

static const char *causality_name(FlxCausality c) {
    switch (c) {
    case FLX_PARAMETER: return "parameter";
    case FLX_INPUT: return "input";
    case FLX_OUTPUT: return "output";
    case FLX_LOCAL: return "local";
    }
    return "unknown";
}

static const char *type_name(FlxType t) {
    switch (t) {
    case FLX_FLOAT64: return "Float64";
    case FLX_INT32: return "Int32";
    case FLX_BOOLEAN: return "Boolean";
    case FLX_STRING: return "String";
    }
    return "unknown";
}

/* ---- logging ------------------------------------------------------------------------- */

static unsigned category_bit(FlxStatus status) {
    switch (status) {
    case FLX_OK: return FLX_LOG_EVENTS;
    case FLX_WARNING: return FLX_LOG_WARNING;
    case FLX_DISCARD: return FLX_LOG_DISCARD;
    case FLX_ERROR: return FLX_LOG_ERROR;
    case FLX_FATAL: return FLX_LOG_FATAL;
    }
    return FLX_LOG_EVENTS;
}

static const char *category_name(FlxStatus status) {
    switch (status) {
    case FLX_OK: return "logEvents";
    case FLX_WARNING: return "logStatusWarning";
    case FLX_DISCARD: return "logStatusDiscard";
    case FLX_ERROR: return "logStatusError";
    case FLX_FATAL: return "logStatusFatal";
    }
    return "logEvents";
}

static void vlog(ModelInstance *inst, FlxStatus status, const char *fmt, va_list args) {
    if (!inst || !inst->log_sink) {
        return;
    }
    /* Errors and fatal errors are always reported; the rest only with logging on and the
     * category enabled. */
    if (status < FLX_ERROR && !(inst->logging_on && (inst->log_categories & category_bit(status)))) {
        return;
    }
    vsnprintf(inst->message, sizeof inst->message, fmt, args);
    inst->log_sink(inst, status, category_name(status), inst->message);
}

static void log_status(ModelInstance *inst, FlxStatus status, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vlog(inst, status, fmt, args);
    va_end(args);
}

void flx_log_error(ModelInstance *inst, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vlog(inst, FLX_ERROR, fmt, args);
    va_end(args);
}

void flx_log_warning(ModelInstance *inst, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vlog(inst, FLX_WARNING, fmt, args);
    va_end(args);
}

void flx_log_info(ModelInstance *inst, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vlog(inst, FLX_OK, fmt, args);
    va_end(args);
}

static void enter_error(ModelInstance *inst, FlxStatus status) {
    if (status == FLX_FATAL) {
        inst->mode = FLX_MODE_FATAL;
    } else if (status == FLX_ERROR && inst->mode != FLX_MODE_FATAL) {
        inst->mode = FLX_MODE_ERROR;
    }
}

FlxStatus flx_fail(ModelInstance *inst, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vlog(inst, FLX_ERROR, fmt, args);
    va_end(args);
    enter_error(inst, FLX_ERROR);
    return FLX_ERROR;
}

FlxStatus flx_unsupported(ModelInstance *inst, const char *function, const char *reason) {
    return flx_fail(inst, "%s is not supported by %s (%s)", function, MODEL_NAME, reason);
}

bool flx_allowed(ModelInstance *inst, const char *function, unsigned mode_mask) {
    if (inst->mode & mode_mask) {
        return true;
    }
    if (inst->mode == FLX_MODE_FATAL) {
        log_status(inst, FLX_ERROR,
                   "%s must not be called after a fatal error: only free the instance", function);
        return false;
    }
    if (inst->mode == FLX_MODE_ERROR) {
        log_status(inst, FLX_ERROR,
                   "%s must not be called in the error state: reset or free the instance first",
                   function);
        return false;
    }
    flx_fail(inst, "%s must not be called in %s mode", function, flx_mode_name(inst->mode));
    return false;
}

/* ---- model accessors (model.h) -------------------------------------------------------- */

ModelData *flx_data(ModelInstance *inst) { return &inst->data; }

void **flx_model_resources(ModelInstance *inst) { return &inst->model_resources; }

const char *flx_resource_dir(ModelInstance *inst) {
    return inst->resource_dir ? inst->resource_dir : "";
}

/* ---- lookup and validation -------------------------------------------------------------- */

static const FlxVariable *find_variable(uint32_t vr) {
    size_t lo = 0, hi = flx_n_variables;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (flx_variables[mid].vr == vr) {
            return &flx_variables[mid];
        }
        if (flx_variables[mid].vr < vr) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    return NULL;
}

/* Look up `vr`, check its type. Logs, enters the error state and returns NULL when wrong. */
static const FlxVariable *lookup(ModelInstance *inst, const char *function, uint32_t vr,
                                 FlxType type) {
    const FlxVariable *v = find_variable(vr);
    if (!v) {
        flx_fail(inst, "%s: unknown value reference %u in %s (see modelDescription.xml)", function,
                 (unsigned)vr, MODEL_NAME);
        return NULL;
    }
    if (v->type != type) {
        flx_fail(inst, "%s: %s.%s (value reference %u) is a %s variable, not %s", function,
                 MODEL_NAME, v->name, (unsigned)vr, type_name(v->type), type_name(type));
        return NULL;
    }
    return v;
}

/* May variable v be set in the current mode? */
static bool settable(ModelInstance *inst, const char *function, const FlxVariable *v) {
    bool ok = false;
    switch (v->causality) {
    case FLX_PARAMETER:
        if (v->variability == FLX_TUNABLE) {
            ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) != 0;
        } else {
            ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION)) != 0;
        }
        break;
    case FLX_INPUT:
        ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) != 0;
        break;
    case FLX_OUTPUT:
    case FLX_LOCAL:
        flx_fail(inst, "%s: %s.%s has causality %s and cannot be set", function, MODEL_NAME,
                 v->name, causality_name(v->causality));
        return false;
    }
    if (!ok) {
        flx_fail(inst, "%s: %s.%s (%s, %s) cannot be set in %s mode", function, MODEL_NAME, v->name,
                 causality_name(v->causality),
                 v->variability == FLX_TUNABLE ? "tunable"
                 : v->variability == FLX_FIXED ? "fixed"
                                               : "time-varying",
                 flx_mode_name(inst->mode));
    }
    return ok;
}

static bool in_range(const FlxVariable *v, double x) {
    if (v->has_min && (v->min_exclusive ? !(x > v->min) : !(x >= v->min))) {
        return false;
    }
    if (v->has_max && (v->max_exclusive ? !(x < v->max) : !(x <= v->max))) {
        return false;
    }
    return true;
}

static bool check_float64(ModelInstance *inst, const char *function, const FlxVariable *v,
                          double x) {
    if (!isfinite(x)) {
        flx_fail(inst, "%s: %s.%s = %g is not finite: expected %s", function, MODEL_NAME, v->name,
                 x, v->range);
        return false;
    }
    if (!in_range(v, x)) {
        flx_fail(inst, "%s.%s = %.16g is out of range: expected %s", MODEL_NAME, v->name, x,
                 v->range);
        return false;
    }
    return true;
}

static bool check_int32(ModelInstance *inst, const FlxVariable *v, int32_t x) {
    if (v->enum_values) {
        size_t i;
        for (i = 0; i < v->n_enum_values; i++) {
            if (v->enum_values[i] == x) {
                return true;
            }
        }
        flx_fail(inst, "%s.%s = %ld is not one of the allowed values: expected %s", MODEL_NAME,
                 v->name, (long)x, v->range);
        return false;
    }
    if (!in_range(v, (double)x)) {
        flx_fail(inst, "%s.%s = %ld is out of range: expected %s", MODEL_NAME, v->name, (long)x,
                 v->range);
        return false;
    }
    return true;
}

/* Non-finite Float64 values must never leave the FMU: check what the model computed. */
static FlxStatus check_model_values(ModelInstance *inst, const char *function) {
    size_t i;
    for (i = 0; i < flx_n_variables; i++) {
        const FlxVariable *v = &flx_variables[i];
        if (v->type == FLX_FLOAT64 && !isfinite(inst->data.f64[v->index])) {
            return flx_fail(inst,
                            "%s: the model computed a non-finite value %s.%s = %g (expected a "
                            "finite number; this is a bug or an unchecked singularity of the model)",
                            function, MODEL_NAME, v->name, inst->data.f64[v->index]);
        }
    }
    return FLX_OK;
}

/* Run a model function with backup/restore of the data; maps the model status. */
static FlxStatus run_model(ModelInstance *inst, const char *function, ModelStatus (*fn)(ModelInstance *)) {
    ModelStatus ms;
    FlxStatus status;
    memcpy(&inst->step_backup, &inst->data, sizeof inst->data);
    ms = fn(inst);
    status = (FlxStatus)ms;
    if (status <= FLX_WARNING) {
        if (check_model_values(inst, function) != FLX_OK) {
            memcpy(&inst->data, &inst->step_backup, sizeof inst->data);
            return FLX_ERROR;
        }
        inst->data.outputs_stale = false;
        return status;
    }
    memcpy(&inst->data, &inst->step_backup, sizeof inst->data);
    if (status == FLX_DISCARD) {
        return status;
    }
    if (status != FLX_FATAL) {
        status = FLX_ERROR;
    }
    log_status(inst, status, "%s: %s failed (see the messages above)", function, MODEL_NAME);
    enter_error(inst, status);
    return status;
}

/* Bring outputs up to date before a get of an output or local. */
static FlxStatus refresh_outputs(ModelInstance *inst, const char *function) {
    if (!inst->data.outputs_stale) {
        return FLX_OK;
    }
    if (inst->mode == FLX_MODE_STEP) {
        return run_model(inst, function, model_update_outputs);
    }
    if (inst->mode == FLX_MODE_INITIALIZATION) {
        /* Outputs in initialization mode follow from the parameters set so far. */
        return run_model(inst, function, model_initialize);
    }
    return FLX_OK; /* terminated / error: report the last values */
}

static FlxStatus before_get(ModelInstance *inst, const char *function, const uint32_t vr[],
                            size_t n) {
    size_t i;
    if (!flx_allowed(inst, function, MODES_GET)) {
        return FLX_ERROR;
    }
    if (n > 0 && !vr) {
        return flx_fail(inst, "%s: valueReferences is NULL for %u values", function, (unsigned)n);
    }
    if (inst->data.outputs_stale && (inst->mode & (FLX_MODE_STEP | FLX_MODE_INITIALIZATION))) {
        for (i = 0; i < n; i++) {
            const FlxVariable *v = find_variable(vr[i]);
            if (v && (v->causality == FLX_OUTPUT || v->causality == FLX_LOCAL)) {
                return refresh_outputs(inst, function);
            }
        }
    }
    return FLX_OK;
}

/* ---- lifecycle ----------------------------------------------------------------------------- */

static void load_start_values(ModelInstance *inst) {
    memset(&inst->data, 0, sizeof inst->data);
    flx_set_start_values(&inst->data);
    inst->data.time = 0.0;
    inst->data.outputs_stale = true;
}

ModelInstance *flx_instantiate(int fmi_version, const char *instance_name, const char *token,
                               const char *resource_dir, bool logging_on, FlxLogSink sink,
                               void *wrapper_context) {
    ModelInstance *inst = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!inst) {
        return NULL;
    }
    inst->fmi_version = fmi_version;
    inst->log_sink = sink;
    inst->wrapper_context = wrapper_context;
    inst->logging_on = logging_on;
    inst->log_categories = FLX_LOG_ALL_CATEGORIES;
    inst->instance_name = copy_string(instance_name ? instance_name : MODEL_NAME);
    inst->resource_dir = copy_string(resource_dir ? resource_dir : "");
    inst->mode = FLX_MODE_INSTANTIATED;
    if (!inst->instance_name || !inst->resource_dir) {
        free(inst->instance_name);
        free(inst->resource_dir);
        free(inst);
        return NULL;
    }
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        log_status(inst, FLX_ERROR,
                   "instantiation token mismatch for %s: expected %s, got %s (the "
                   "modelDescription.xml does not belong to this binary; rebuild the FMU)",
                   MODEL_NAME, INSTANTIATION_TOKEN, token ? token : "(null)");
        free(inst->instance_name);
        free(inst->resource_dir);
        free(inst);
        return NULL;
    }
    load_start_values(inst);
    log_status(inst, FLX_OK, "instantiated %s (FMI %d) with resources at '%s'", MODEL_NAME,
               fmi_version, inst->resource_dir);
    return inst;
}

void flx_free_instance(ModelInstance *inst) {
    if (!inst) {
        return;
    }
    model_free(inst);
    free(inst->instance_name);
    free(inst->resource_dir);
    free(inst);
}

static const char *const category_names[] = {"logEvents", "logStatusWarning", "logStatusDiscard",
                                             "logStatusError", "logStatusFatal", "logAll"};

FlxStatus flx_set_debug_logging(ModelInstance *inst, const char *function, bool logging_on,
                                size_t n_categories, const char *const categories[]) {
    size_t i, k;
    unsigned mask = 0;
    if (!flx_allowed(inst, function, MODES_ANY_BUT_FATAL)) {
        return FLX_ERROR;
    }
    if (n_categories == 0) {
        mask = FLX_LOG_ALL_CATEGORIES;
    }
    for (i = 0; i < n_categories; i++) {
        const char *name = categories ? categories[i] : NULL;
        bool known = false;
        for (k = 0; name && k < sizeof category_names / sizeof category_names[0]; k++) {
            if (strcmp(name, category_names[k]) == 0) {
                mask |= (k == 5) ? (unsigned)FLX_LOG_ALL_CATEGORIES : (1u << k);
                known = true;
            }
        }
        if (!known) {
            return flx_fail(inst,
                            "%s: unknown log category '%s': expected one of logEvents, "
                            "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, "
                            "logAll",
                            function, name ? name : "(null)");
        }
    }
    inst->logging_on = logging_on;
    if (logging_on) {
        inst->log_categories = mask;
    } else if (n_categories > 0) {
        inst->log_categories &= ~mask;
        inst->logging_on = inst->log_categories != 0;
    }
    return FLX_OK;
}

FlxStatus flx_enter_initialization(ModelInstance *inst, const char *function, double start_time,
                                   bool stop_time_defined, double stop_time) {
    if (!flx_allowed(inst, function, FLX_MODE_INSTANTIATED)) {
        return FLX_ERROR;
    }
    if (!isfinite(start_time)) {
        return flx_fail(inst, "%s: startTime = %g is not finite", function, start_time);
    }
    if (stop_time_defined && !(isfinite(stop_time) && stop_time >= start_time)) {
        return flx_fail(inst, "%s: stopTime = %g must be finite and >= startTime = %g", function,
                        stop_time, start_time);
    }
    inst->start_time = start_time;
    inst->stop_time_defined = stop_time_defined;
    inst->stop_time = stop_time;
    inst->data.time = start_time;
    inst->data.outputs_stale = true;
    inst->mode = FLX_MODE_INITIALIZATION;
    return FLX_OK;
}

FlxStatus flx_exit_initialization(ModelInstance *inst, const char *function) {
    FlxStatus status;
    if (!flx_allowed(inst, function, FLX_MODE_INITIALIZATION)) {
        return FLX_ERROR;
    }
    inst->data.time = inst->start_time;
    status = run_model(inst, function, model_initialize);
    if (status == FLX_DISCARD) {
        return flx_fail(inst, "%s: %s could not be initialized", function, MODEL_NAME);
    }
    if (status <= FLX_WARNING) {
        inst->mode = FLX_MODE_STEP;
    }
    return status;
}

FlxStatus flx_terminate(ModelInstance *inst, const char *function) {
    if (!flx_allowed(inst, function, FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    inst->mode = FLX_MODE_TERMINATED;
    return FLX_OK;
}

FlxStatus flx_reset(ModelInstance *inst, const char *function) {
    if (!flx_allowed(inst, function, MODES_ANY_BUT_FATAL)) {
        return FLX_ERROR;
    }
    model_free(inst);
    load_start_values(inst);
    inst->start_time = 0.0;
    inst->stop_time_defined = false;
    inst->stop_time = 0.0;
    inst->mode = FLX_MODE_INSTANTIATED;
    return FLX_OK;
}

FlxStatus flx_do_step(ModelInstance *inst, const char *function, double current_point,
                      double step_size) {
    ModelData *d = &inst->data;
    double tolerance;
    ModelStatus ms;
    FlxStatus status;
    if (!flx_allowed(inst, function, FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (!isfinite(current_point) || !isfinite(step_size) || step_size < 0.0) {
        return flx_fail(inst,
                        "%s: currentCommunicationPoint = %g, communicationStepSize = %g: expected "
                        "finite values and communicationStepSize >= 0",
                        function, current_point, step_size);
    }
    tolerance = 1e-9 * (fabs(d->time) > 1.0 ? fabs(d->time) : 1.0);
    if (fabs(current_point - d->time) > tolerance) {
        return flx_fail(inst,
                        "%s: currentCommunicationPoint = %.16g but %s is at time %.16g: expected "
                        "equal values (set the FMU state first to go back in time)",
                        function, current_point, MODEL_NAME, d->time);
    }
    if (inst->stop_time_defined && current_point + step_size > inst->stop_time + tolerance) {
        return flx_fail(inst,
                        "%s: a step from %.16g by %.16g passes stopTime = %.16g: expected "
                        "currentCommunicationPoint + communicationStepSize <= stopTime",
                        function, current_point, step_size, inst->stop_time);
    }
    if (step_size == 0.0) {
        return refresh_outputs(inst, function);
    }
    memcpy(&inst->step_backup, d, sizeof *d);
    ms = model_do_step(inst, step_size);
    status = (FlxStatus)ms;
    if (status <= FLX_WARNING) {
        if (check_model_values(inst, function) != FLX_OK) {
            memcpy(d, &inst->step_backup, sizeof *d);
            return FLX_ERROR;
        }
        d->time = current_point + step_size;
        d->outputs_stale = false;
        return status;
    }
    memcpy(d, &inst->step_backup, sizeof *d);
    if (status == FLX_DISCARD) {
        log_status(inst, FLX_DISCARD, "%s: %s discarded the step from t = %.16g by %.16g", function,
                   MODEL_NAME, current_point, step_size);
        return FLX_DISCARD;
    }
    if (status != FLX_FATAL) {
        status = FLX_ERROR;
    }
    log_status(inst, status, "%s: %s failed in the step from t = %.16g by %.16g", function,
               MODEL_NAME, current_point, step_size);
    enter_error(inst, status);
    return status;
}

/* ---- values ------------------------------------------------------------------------------ */

FlxStatus flx_get_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, double values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v;
        double x;
        if (vr[i] == FLX_TIME_VR) {
            values[i] = inst->data.time;
            continue;
        }
        v = lookup(inst, function, vr[i], FLX_FLOAT64);
        if (!v) {
            return FLX_ERROR;
        }
        x = inst->data.f64[v->index];
        if (!isfinite(x)) { /* cannot happen (values are checked on the way in); never leak it */
            values[i] = 0.0;
            return flx_fail(inst, "%s: %s.%s is not finite", function, MODEL_NAME, v->name);
        }
        values[i] = x;
    }
    return status;
}

FlxStatus flx_set_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const double values[]) {
    size_t i;
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (n > 0 && (!vr || !values)) {
        return flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)n);
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v;
        if (vr[i] == FLX_TIME_VR) {
            return flx_fail(inst, "%s: %s.time is the independent variable and cannot be set",
                            function, MODEL_NAME);
        }
        v = lookup(inst, function, vr[i], FLX_FLOAT64);
        if (!v || !settable(inst, function, v) || !check_float64(inst, function, v, values[i])) {
            return FLX_ERROR;
        }
        inst->data.f64[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        int32_t values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_INT32);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.i32[v->index];
    }
    return status;
}

FlxStatus flx_set_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        const int32_t values[]) {
    size_t i;
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (n > 0 && (!vr || !values)) {
        return flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)n);
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_INT32);
        if (!v || !settable(inst, function, v) || !check_int32(inst, v, values[i])) {
            return FLX_ERROR;
        }
        inst->data.i32[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, bool values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_BOOLEAN);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.b[v->index];
    }
    return status;
}

FlxStatus flx_set_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const bool values[]) {
    size_t i;
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (n > 0 && (!vr || !values)) {
        return flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)n);
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_BOOLEAN);
        if (!v || !settable(inst, function, v)) {
            return FLX_ERROR;
        }
        inst->data.b[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_STRING);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.str[v->index];
    }
    return status;
}

FlxStatus flx_set_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *const values[]) {
    size_t i;
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (n > 0 && (!vr || !values)) {
        return flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)n);
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_STRING);
        size_t len;
        if (!v || !settable(inst, function, v)) {
            return FLX_ERROR;
        }
        if (!values[i]) {
            return flx_fail(inst, "%s: %s.%s: value is NULL: expected a string", function,
                            MODEL_NAME, v->name);
        }
        len = strlen(values[i]);
        if (len >= FLX_STRING_MAX) {
            return flx_fail(inst, "%s: %s.%s is %u characters long: expected at most %u", function,
                            MODEL_NAME, v->name, (unsigned)len, (unsigned)(FLX_STRING_MAX - 1));
        }
        memcpy(inst->data.str[v->index], values[i], len + 1);
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

/* ---- FMU state ----------------------------------------------------------------------------- */

#define FLX_STATE_MAGIC 0x464c5853u /* "FLXS" */

typedef struct {
    uint32_t magic;
    uint32_t size;                  /* sizeof(FlxSavedState): detects foreign layouts */
    uint64_t checksum;              /* FNV-1a of the serialized bytes (0 while computing) */
    char token[64];                 /* INSTANTIATION_TOKEN of the model that saved it */
    int32_t mode;                   /* FlxMode at the time of saving */
    double start_time;
    int32_t stop_time_defined;
    double stop_time;
    ModelData data;
} FlxSavedState;

#define STATE_MODES (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED)

static void fill_state(const ModelInstance *inst, FlxSavedState *s) {
    memset(s, 0, sizeof *s);
    s->magic = FLX_STATE_MAGIC;
    s->size = (uint32_t)sizeof *s;
    strncpy(s->token, INSTANTIATION_TOKEN, sizeof s->token - 1);
    s->mode = (int32_t)inst->mode;
    s->start_time = inst->start_time;
    s->stop_time_defined = inst->stop_time_defined ? 1 : 0;
    s->stop_time = inst->stop_time;
    memcpy(&s->data, &inst->data, sizeof s->data);
}

static bool state_valid(ModelInstance *inst, const char *function, const FlxSavedState *s) {
    if (!s) {
        flx_fail(inst, "%s: FMUState is NULL", function);
        return false;
    }
    if (s->magic != FLX_STATE_MAGIC || s->size != sizeof *s ||
        strncmp(s->token, INSTANTIATION_TOKEN, sizeof s->token - 1) != 0) {
        flx_fail(inst, "%s: the FMU state was not saved by this %s FMU (token mismatch)", function,
                 MODEL_NAME);
        return false;
    }
    if (!(s->mode & STATE_MODES)) {
        flx_fail(inst, "%s: the FMU state holds an invalid mode %ld", function, (long)s->mode);
        return false;
    }
    return true;
}

FlxStatus flx_get_fmu_state(ModelInstance *inst, const char *function, void **state) {
    FlxSavedState *s;
    if (!flx_allowed(inst, function, STATE_MODES)) {
        return FLX_ERROR;
    }
    if (!state) {
        return flx_fail(inst, "%s: the FMUState pointer is NULL", function);
    }
    s = (FlxSavedState *)*state;
    if (!s) {
        s = (FlxSavedState *)malloc(sizeof *s);
        if (!s) {
            return flx_fail(inst, "%s: out of memory (%u bytes)", function, (unsigned)sizeof *s);
        }
    } else if (!state_valid(inst, function, s)) {
        return FLX_ERROR;
    }
    fill_state(inst, s);
    *state = s;
    return FLX_OK;
}

FlxStatus flx_set_fmu_state(ModelInstance *inst, const char *function, const void *state) {
    const FlxSavedState *s = (const FlxSavedState *)state;
    if (!flx_allowed(inst, function, STATE_MODES)) {
        return FLX_ERROR;
    }
    if (!state_valid(inst, function, s)) {
        return FLX_ERROR;
    }
    memcpy(&inst->data, &s->data, sizeof inst->data);
    inst->mode = (FlxMode)s->mode;
    inst->start_time = s->start_time;
    inst->stop_time_defined = s->stop_time_defined != 0;
    inst->stop_time = s->stop_time;
    return FLX_OK;
}

FlxStatus flx_free_fmu_state(ModelInstance *inst, const char *function, void **state) {
    (void)function;
    (void)inst;
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
    return FLX_OK;
}

size_t flx_serialized_state_size(void) { return sizeof(FlxSavedState); }

/* FNV-1a over the state with the checksum field taken as 0: detects corrupted serialized data. */
static uint64_t state_checksum(const FlxSavedState *s) {
    const unsigned char *bytes = (const unsigned char *)s;
    const size_t skip_begin = offsetof(FlxSavedState, checksum);
    const size_t skip_end = skip_begin + sizeof s->checksum;
    uint64_t hash = 1469598103934665603ull;
    size_t i;
    for (i = 0; i < sizeof *s; i++) {
        hash ^= (i >= skip_begin && i < skip_end) ? 0u : bytes[i];
        hash *= 1099511628211ull;
    }
    return hash;
}

FlxStatus flx_serialize_fmu_state(ModelInstance *inst, const char *function, const void *state,
                                  unsigned char *buffer, size_t size) {
    if (!state_valid(inst, function, (const FlxSavedState *)state)) {
        return FLX_ERROR;
    }
    if (!buffer || size != sizeof(FlxSavedState)) {
        return flx_fail(inst, "%s: buffer of %u bytes: expected %u bytes", function,
                        (unsigned)size, (unsigned)sizeof(FlxSavedState));
    }
    memcpy(buffer, state, sizeof(FlxSavedState));
    {
        FlxSavedState copy;
        memcpy(&copy, state, sizeof copy);
        copy.checksum = state_checksum(&copy);
        memcpy(buffer, &copy, sizeof copy);
    }
    return FLX_OK;
}

FlxStatus flx_deserialize_fmu_state(ModelInstance *inst, const char *function,
                                    const unsigned char *buffer, size_t size, void **state) {
    FlxSavedState *s;
    if (!buffer || size != sizeof(FlxSavedState)) {
        return flx_fail(inst, "%s: serialized state of %u bytes: expected %u bytes", function,
                        (unsigned)size, (unsigned)sizeof(FlxSavedState));
    }
    if (!state) {
        return flx_fail(inst, "%s: the FMUState pointer is NULL", function);
    }
    s = (FlxSavedState *)malloc(sizeof *s);
    if (!s) {
        return flx_fail(inst, "%s: out of memory", function);
    }
    memcpy(s, buffer, sizeof *s);
    if (s->checksum != state_checksum(s)) {
        free(s);
        return flx_fail(inst, "%s: the serialized state of %s is corrupted (checksum mismatch)",
                        function, MODEL_NAME);
    }
    if (!state_valid(inst, function, s)) {
        free(s);
        return FLX_ERROR;
    }
    if (*state) {
        free(*state);
    }
    *state = s;
    return FLX_OK;
}
