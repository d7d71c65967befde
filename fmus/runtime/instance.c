/*
 * instance.c -- version-neutral core of the FMI runtime: instance lifecycle, mode state
 * machine, logging, and running the model functions (with backup/restore on failure),
 * termination and discard requests of the model. values.c holds get/set by value reference,
 * values_fmi3.c Binary values and configuration mode, model_exchange.c the model-exchange
 * state machine, fmu_state.c the FMU state copies.
 *
 * Error policy (FMI 2.0 sec. 2.1.3 / FMI 3.0 sec. 2.2.3): every call that returns an
 * error leaves the instance in the error state (only get, reset and free allowed until
 * reset); a fatal status leaves it in the fatal state (only free). A failing model call
 * restores the data from before the call, so that no non-finite value is ever visible.
 */
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

/* Modes in which a kind of call is allowed. */
#define MODES_ANY_BUT_FATAL                                                                       \
    (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED |      \
     FLX_MODE_ERROR | FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME | FLX_MODE_CONFIGURATION)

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
    case FLX_MODE_EVENT: return "Event";
    case FLX_MODE_CONTINUOUS_TIME: return "Continuous-Time";
    case FLX_MODE_CONFIGURATION: return "Configuration";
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

void flx_log_status(ModelInstance *inst, FlxStatus status, const char *fmt, ...) {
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
        flx_log_status(inst, FLX_ERROR,
                       "%s must not be called after a fatal error: only free the instance", function);
        return false;
    }
    if (inst->mode == FLX_MODE_ERROR) {
        flx_log_status(inst, FLX_ERROR,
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

void flx_request_terminate(ModelInstance *inst, const char *reason) {
    if (!inst->data.terminate_requested) {
        snprintf(inst->terminate_reason, sizeof inst->terminate_reason, "%s", reason ? reason : "");
    }
    inst->data.terminate_requested = true;
}

ModelStatus flx_discard(ModelInstance *inst, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    vsnprintf(inst->reason, sizeof inst->reason, fmt, args);
    va_end(args);
    return MODEL_DISCARD;
}

/* Before a model call: no reason yet; remember whether termination was already requested. */
static bool begin_model_call(ModelInstance *inst) {
    inst->reason[0] = '\0';
    return inst->data.terminate_requested;
}

/* After a successful model call: log a new termination request (logEvents). */
static void log_new_termination(ModelInstance *inst, const char *function, bool was_requested) {
    if (inst->data.terminate_requested && !was_requested) {
        flx_log_status(inst, FLX_OK, "%s: %s requests to terminate the simulation at t = %.16g: %s",
                       function, MODEL_NAME, inst->data.time, inst->terminate_reason);
    }
}

/* ---- running model functions ---------------------------------------------------------- */

/* Non-finite Float64 values must never leave the FMU: check what the model computed. */
FlxStatus flx_check_model_values(ModelInstance *inst, const char *function) {
    size_t i, k;
    for (i = 0; i < flx_n_variables; i++) {
        const FlxVariable *v = &flx_variables[i];
        size_t n;
        if (v->type != FLX_FLOAT64 && v->type != FLX_FLOAT32 && v->type != FLX_BINARY) {
            continue;
        }
        if (v->type == FLX_BINARY) {
            if (inst->data.bin_size[v->index] > v->capacity) {
                return flx_fail(inst, "%s: the model set %s.%s to %u bytes: expected at most %u",
                                function, MODEL_NAME, v->name, (unsigned)inst->data.bin_size[v->index],
                                (unsigned)v->capacity);
            }
            continue;
        }
        n = v->n_dims ? flx_element_count(&inst->data, v) : 1;
        for (k = 0; k < n; k++) {
            double x = v->type == FLX_FLOAT64 ? inst->data.f64[v->index + (int)k]
                                              : (double)inst->data.f32[v->index + (int)k];
            if (!isfinite(x)) {
                return flx_fail(inst,
                                "%s: the model computed a non-finite value %s.%s = %g (expected a "
                                "finite number; this is a bug or an unchecked singularity of the "
                                "model)%s",
                                function, MODEL_NAME, v->name, x, v->n_dims ? " (array element)" : "");
            }
        }
    }
    return FLX_OK;
}

/* Run a model function with backup/restore of the data; maps the model status. */
FlxStatus flx_run_model(ModelInstance *inst, const char *function, ModelStatus (*fn)(ModelInstance *)) {
    ModelStatus ms;
    FlxStatus status;
    bool was_requested = begin_model_call(inst);
    memcpy(&inst->step_backup, &inst->data, sizeof inst->data);
    ms = fn(inst);
    status = (FlxStatus)ms;
    if (status <= FLX_WARNING) {
        if (flx_check_model_values(inst, function) != FLX_OK) {
            memcpy(&inst->data, &inst->step_backup, sizeof inst->data);
            return FLX_ERROR;
        }
        inst->data.outputs_stale = false;
        log_new_termination(inst, function, was_requested);
        return status;
    }
    memcpy(&inst->data, &inst->step_backup, sizeof inst->data);
    if (status == FLX_DISCARD) {
        flx_log_status(inst, FLX_DISCARD, "%s: %s discarded the call%s%s", function, MODEL_NAME,
                       inst->reason[0] ? ": " : "", inst->reason);
        return status;
    }
    if (status != FLX_FATAL) {
        status = FLX_ERROR;
    }
    flx_log_status(inst, status, "%s: %s failed (see the messages above)", function, MODEL_NAME);
    enter_error(inst, status);
    return status;
}

/* Bring outputs up to date before a get of an output or local. */
FlxStatus flx_refresh_outputs(ModelInstance *inst, const char *function) {
    if (!inst->data.outputs_stale) {
        return FLX_OK;
    }
#ifdef FLX_MODEL_EXCHANGE
    if (inst->interface == FLX_MODEL_EXCHANGE_INSTANCE) {
        if (inst->mode & (FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME)) {
            return flx_run_model(inst, function, flx_me_evaluate);
        }
        if (inst->mode == FLX_MODE_INITIALIZATION) {
            return flx_run_model(inst, function, flx_me_initialize);
        }
        return FLX_OK;
    }
#endif
    if (inst->mode == FLX_MODE_STEP) {
        return flx_run_model(inst, function, model_update_outputs);
    }
    if (inst->mode == FLX_MODE_INITIALIZATION) {
        /* Outputs in initialization mode follow from the parameters set so far. */
        return flx_run_model(inst, function, model_initialize);
    }
    return FLX_OK; /* terminated / error: report the last values */
}


/* ---- lifecycle ----------------------------------------------------------------------------- */

static void load_start_values(ModelInstance *inst) {
    memset(&inst->data, 0, sizeof inst->data);
    flx_set_start_values(&inst->data);
    inst->data.time = 0.0;
    inst->data.outputs_stale = true;
}

/* ---- the live instances of this library ----------------------------------------------------
 * FMI forbids calling fmiFreeInstance twice, but a master's bug must not crash the host: every
 * instance this library created is listed here, and freeing a pointer that is not listed (already
 * freed, or not ours) does nothing. */
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;
static ModelInstance **live = NULL;
static size_t n_live = 0;
static size_t cap_live = 0;

static bool track_instance(ModelInstance *inst) {
    bool ok = true;
    pthread_mutex_lock(&live_lock);
    if (n_live == cap_live) {
        size_t cap = cap_live ? 2 * cap_live : 16;
        ModelInstance **grown = (ModelInstance **)realloc(live, cap * sizeof(ModelInstance *));
        if (grown) {
            live = grown;
            cap_live = cap;
        } else {
            ok = false;
        }
    }
    if (ok) {
        live[n_live++] = inst;
    }
    pthread_mutex_unlock(&live_lock);
    return ok;
}

bool flx_untrack_instance(ModelInstance *inst) {
    bool found = false;
    size_t i;
    pthread_mutex_lock(&live_lock);
    for (i = 0; i < n_live; i++) {
        if (live[i] == inst) {
            live[i] = live[--n_live];
            found = true;
            break;
        }
    }
    pthread_mutex_unlock(&live_lock);
    return found;
}

ModelInstance *flx_instantiate(int fmi_version, FlxInterface interface, const char *instance_name,
                               const char *token, const char *resource_dir, bool logging_on,
                               FlxLogSink sink, void *wrapper_context) {
    ModelInstance *inst = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!inst) {
        return NULL;
    }
    inst->fmi_version = fmi_version;
    inst->interface = interface;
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
        flx_log_status(inst, FLX_ERROR,
                       "instantiation token mismatch for %s: expected %s, got %s (the "
                       "modelDescription.xml does not belong to this binary; rebuild the FMU)",
                       MODEL_NAME, INSTANTIATION_TOKEN, token ? token : "(null)");
        free(inst->instance_name);
        free(inst->resource_dir);
        free(inst);
        return NULL;
    }
    load_start_values(inst);
    if (!track_instance(inst)) {
        free(inst->instance_name);
        free(inst->resource_dir);
        free(inst);
        return NULL;
    }
    flx_log_status(inst, FLX_OK, "instantiated %s (FMI %d, %s) with resources at '%s'", MODEL_NAME,
                   fmi_version,
                   interface == FLX_MODEL_EXCHANGE_INSTANCE ? "model exchange" : "co-simulation",
                   inst->resource_dir);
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
    ModelStatus (*initialize)(ModelInstance *) = model_initialize;
    FlxMode next = FLX_MODE_STEP;
    if (!flx_allowed(inst, function, FLX_MODE_INITIALIZATION)) {
        return FLX_ERROR;
    }
#ifdef FLX_MODEL_EXCHANGE
    if (inst->interface == FLX_MODEL_EXCHANGE_INSTANCE) {
        initialize = flx_me_initialize; /* outputs, derivatives and event indicators too */
        next = FLX_MODE_EVENT;
    }
#endif
    inst->data.time = inst->start_time;
    status = flx_run_model(inst, function, initialize);
    if (status == FLX_DISCARD) {
        return flx_fail(inst, "%s: %s could not be initialized", function, MODEL_NAME);
    }
    if (status <= FLX_WARNING) {
        inst->mode = next;
        inst->data.event_time = inst->start_time;
        inst->data.cis_time[0] = inst->data.cis_time[1] = inst->start_time;
    }
    return status;
}

FlxStatus flx_terminate(ModelInstance *inst, const char *function) {
    unsigned modes = inst->interface == FLX_MODEL_EXCHANGE_INSTANCE
                         ? (FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME)
                         : FLX_MODE_STEP;
    if (!flx_allowed(inst, function, modes)) {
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
    bool was_requested;
    if (!flx_allowed(inst, function, FLX_MODE_STEP)) {
        return FLX_ERROR;
    }
    if (d->terminate_requested) {
        return flx_fail(inst,
                        "%s: %s requested to terminate the simulation at t = %.16g (%s): call "
                        "fmi%dTerminate instead of another step",
                        function, MODEL_NAME, d->time, inst->terminate_reason, inst->fmi_version);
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
        return flx_refresh_outputs(inst, function);
    }
    was_requested = begin_model_call(inst);
    memcpy(&inst->step_backup, d, sizeof *d);
#ifdef FLX_CO_SIMULATION
    ms = model_do_step(inst, step_size);
#else
    ms = MODEL_ERROR; /* unreachable: no co-simulation instance without co-simulation */
#endif
    status = (FlxStatus)ms;
    if (status <= FLX_WARNING) {
        if (flx_check_model_values(inst, function) != FLX_OK) {
            memcpy(d, &inst->step_backup, sizeof *d);
            return FLX_ERROR;
        }
        d->time = current_point + step_size;
        d->outputs_stale = false;
        log_new_termination(inst, function, was_requested);
        return status;
    }
    memcpy(d, &inst->step_backup, sizeof *d);
    if (status == FLX_DISCARD) {
        flx_log_status(inst, FLX_DISCARD, "%s: %s discarded the step from t = %.16g by %.16g%s%s",
                       function, MODEL_NAME, current_point, step_size, inst->reason[0] ? ": " : "",
                       inst->reason);
        return FLX_DISCARD;
    }
    if (status != FLX_FATAL) {
        status = FLX_ERROR;
    }
    flx_log_status(inst, status, "%s: %s failed in the step from t = %.16g by %.16g", function,
                   MODEL_NAME, current_point, step_size);
    enter_error(inst, status);
    return status;
}
