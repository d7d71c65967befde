/*
 * model_exchange.c -- the version-neutral model-exchange core (compiled only for models with
 * [model] interfaces = [..., "model-exchange"], i.e. FLX_MODEL_EXCHANGE).
 *
 * State machine (FMI 2.0 sec. 3.2.3, FMI 3.0 sec. 3.2): Instantiated -> Initialization ->
 * (exit) Event <-> Continuous-Time -> Terminated. The continuous states are the variables named
 * by a `derivative` (arrays element by element, row-major), in the order of the derivatives;
 * the event indicators the variables with `event_indicator = true`. Whenever time, a state or
 * an input changed, the runtime calls model_update_outputs, model_derivatives and
 * model_event_indicators (lazily, before the next get) with the same backup/restore and NaN
 * rules as every model call (instance.c).
 */
#include <math.h>
#include <string.h>

#include "instance.h"

#define ME_GET_MODES                                                                               \
    (FLX_MODE_INITIALIZATION | FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME | FLX_MODE_TERMINATED |  \
     FLX_MODE_ERROR)

/* ---- model functions as the runtime runs them ------------------------------------------------- */

static ModelStatus worst(ModelStatus a, ModelStatus b) { return a > b ? a : b; }

ModelStatus flx_me_evaluate(ModelInstance *inst) {
    ModelStatus status = model_update_outputs(inst);
    if (status > MODEL_WARNING) {
        return status;
    }
    status = worst(status, model_derivatives(inst));
    if (status > MODEL_WARNING) {
        return status;
    }
    return worst(status, model_event_indicators(inst));
}

ModelStatus flx_me_initialize(ModelInstance *inst) {
    ModelStatus status = model_initialize(inst);
    if (status > MODEL_WARNING) {
        return status;
    }
    status = worst(status, model_derivatives(inst));
    if (status > MODEL_WARNING) {
        return status;
    }
    return worst(status, model_event_indicators(inst));
}

/* ---- sizes ----------------------------------------------------------------------------------- */

size_t flx_me_number_of_states(const ModelInstance *inst) {
    size_t i, n = 0;
    for (i = 0; i < flx_n_states; i++) {
        n += flx_element_count(&inst->data, &flx_variables[flx_states[i].state]);
    }
    return n;
}

size_t flx_me_number_of_event_indicators(const ModelInstance *inst) {
    size_t i, n = 0;
    for (i = 0; i < flx_n_event_indicator_variables; i++) {
        n += flx_element_count(&inst->data, &flx_variables[flx_event_indicator_variables[i]]);
    }
    return n;
}

/* The state vector has n elements and the array is not NULL (if n > 0). */
static bool check_vector(ModelInstance *inst, const char *function, const void *array, size_t n,
                         size_t expected, const char *what) {
    if (n != expected) {
        flx_fail(inst, "%s: %s = %u but %s has %u %s", function,
                 strcmp(what, "event indicators") == 0 ? "nEventIndicators" : "nContinuousStates",
                 (unsigned)n, MODEL_NAME, (unsigned)expected, what);
        return false;
    }
    if (n > 0 && !array) {
        flx_fail(inst, "%s: the array of %u %s is NULL", function, (unsigned)n, what);
        return false;
    }
    return true;
}

static bool is_me(ModelInstance *inst, const char *function) {
    if (inst->interface != FLX_MODEL_EXCHANGE_INSTANCE) {
        flx_unsupported(inst, function, "this instance was instantiated for co-simulation");
        return false;
    }
    return true;
}

/* ---- mode changes ----------------------------------------------------------------------------- */

FlxStatus flx_me_enter_event_mode(ModelInstance *inst, const char *function) {
    if (!is_me(inst, function) || !flx_allowed(inst, function, FLX_MODE_CONTINUOUS_TIME)) {
        return FLX_ERROR;
    }
    inst->mode = FLX_MODE_EVENT;
    inst->data.event_time = inst->data.time;
    return FLX_OK;
}

FlxStatus flx_me_enter_continuous_time_mode(ModelInstance *inst, const char *function) {
    if (!is_me(inst, function) || !flx_allowed(inst, function, FLX_MODE_EVENT)) {
        return FLX_ERROR;
    }
    inst->mode = FLX_MODE_CONTINUOUS_TIME;
    return FLX_OK;
}

/* model_event_update with the FlxEventUpdate of the running call (flx_run_model passes only inst). */
static ModelStatus run_event_update(ModelInstance *inst) {
    return model_event_update(inst, (FlxEventUpdate *)inst->call_argument);
}

FlxStatus flx_me_update_discrete_states(ModelInstance *inst, const char *function, FlxEventInfo *info) {
    FlxEventUpdate e;
    FlxStatus status;
    memset(info, 0, sizeof *info);
    if (!is_me(inst, function) || !flx_allowed(inst, function, FLX_MODE_EVENT)) {
        return FLX_ERROR;
    }
    memset(&e, 0, sizeof e);
    inst->call_argument = &e;
    status = flx_run_model(inst, function, run_event_update);
    inst->call_argument = NULL;
    if (status > FLX_WARNING) {
        return status;
    }
    if (e.next_time_event_defined &&
        !(isfinite(e.next_time_event) && e.next_time_event > inst->data.time)) {
        return flx_fail(inst, "%s: %s scheduled the next time event at t = %.16g: expected a finite "
                        "time after the current time t = %.16g", function, MODEL_NAME,
                        e.next_time_event, inst->data.time);
    }
    inst->data.outputs_stale = true; /* discrete states changed: outputs, derivatives, indicators */
    info->new_discrete_states_needed = e.new_discrete_states_needed;
    info->terminate_simulation = inst->data.terminate_requested;
    info->values_changed = e.values_of_states_changed;
    info->next_event_time_defined = e.next_time_event_defined;
    info->next_event_time = e.next_time_event_defined ? e.next_time_event : 0.0;
    return status;
}

FlxStatus flx_me_completed_integrator_step(ModelInstance *inst, const char *function,
                                           bool *enter_event_mode, bool *terminate_simulation) {
    if (!is_me(inst, function) || !flx_allowed(inst, function, FLX_MODE_CONTINUOUS_TIME)) {
        return FLX_ERROR;
    }
    if (!enter_event_mode || !terminate_simulation) {
        return flx_fail(inst, "%s: enterEventMode or terminateSimulation is NULL", function);
    }
    inst->data.cis_time[0] = inst->data.cis_time[1];
    inst->data.cis_time[1] = inst->data.time;
    *enter_event_mode = false;
    *terminate_simulation = inst->data.terminate_requested;
    return FLX_OK;
}

/* ---- time and states ---------------------------------------------------------------------------- */

FlxStatus flx_me_set_time(ModelInstance *inst, const char *function, double time) {
    double earliest;
    unsigned modes = inst->fmi_version == 2 ? (FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME)
                                            : FLX_MODE_CONTINUOUS_TIME;
    if (!is_me(inst, function) || !flx_allowed(inst, function, modes)) {
        return FLX_ERROR;
    }
    /* FMI 3.0 sec. 3.2.1: not before the start, the last event or the second last completed
     * integrator step (FMI 2.0 says the same in prose). */
    earliest = inst->start_time;
    earliest = inst->data.event_time > earliest ? inst->data.event_time : earliest;
    earliest = inst->data.cis_time[0] > earliest ? inst->data.cis_time[0] : earliest;
    if (!isfinite(time) || time < earliest) {
        return flx_fail(inst, "%s: time = %.16g: expected a finite time >= %.16g (the start, the last "
                        "event or the second last completed integrator step)",
                        function, time, earliest);
    }
    if (time != inst->data.time) {
        inst->data.time = time;
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

/* Element k of the state vector: (state entry i, element j). Calls fn for each. */
#define FOR_EACH_STATE_ELEMENT(inst, body)                                                         \
    do {                                                                                           \
        size_t i_, j_, k_ = 0;                                                                     \
        for (i_ = 0; i_ < flx_n_states; i_++) {                                                    \
            const FlxVariable *state_ = &flx_variables[flx_states[i_].state];                      \
            const FlxVariable *der_ = &flx_variables[flx_states[i_].derivative];                   \
            size_t n_ = flx_element_count(&(inst)->data, state_);                                  \
            (void)der_;                                                                            \
            for (j_ = 0; j_ < n_; j_++, k_++) {                                                    \
                body;                                                                              \
            }                                                                                      \
        }                                                                                          \
    } while (0)

FlxStatus flx_me_set_states(ModelInstance *inst, const char *function, const double x[], size_t nx) {
    bool ok = true;
    if (!is_me(inst, function) || !flx_allowed(inst, function, FLX_MODE_CONTINUOUS_TIME) ||
        !check_vector(inst, function, x, nx, flx_me_number_of_states(inst), "continuous states")) {
        return FLX_ERROR;
    }
    FOR_EACH_STATE_ELEMENT(inst, if (ok) ok = flx_check_float64(inst, function, state_, j_, x[k_]));
    if (!ok) {
        return FLX_ERROR;
    }
    FOR_EACH_STATE_ELEMENT(inst, inst->data.f64[state_->index + (int)j_] = x[k_]);
    inst->data.outputs_stale = true;
    return FLX_OK;
}

FlxStatus flx_me_get_states(ModelInstance *inst, const char *function, double x[], size_t nx) {
    if (!is_me(inst, function) || !flx_allowed(inst, function, ME_GET_MODES) ||
        !check_vector(inst, function, x, nx, flx_me_number_of_states(inst), "continuous states") ||
        flx_refresh_outputs(inst, function) > FLX_WARNING) {
        return FLX_ERROR;
    }
    FOR_EACH_STATE_ELEMENT(inst, x[k_] = inst->data.f64[state_->index + (int)j_]);
    return FLX_OK;
}

FlxStatus flx_me_get_derivatives(ModelInstance *inst, const char *function, double dx[], size_t nx) {
    if (!is_me(inst, function) || !flx_allowed(inst, function, ME_GET_MODES) ||
        !check_vector(inst, function, dx, nx, flx_me_number_of_states(inst), "continuous states") ||
        flx_refresh_outputs(inst, function) > FLX_WARNING) {
        return FLX_ERROR;
    }
    FOR_EACH_STATE_ELEMENT(inst, dx[k_] = inst->data.f64[der_->index + (int)j_]);
    return FLX_OK;
}

FlxStatus flx_me_get_event_indicators(ModelInstance *inst, const char *function, double z[],
                                      size_t nz) {
    size_t i, j, k = 0;
    if (!is_me(inst, function) || !flx_allowed(inst, function, ME_GET_MODES) ||
        !check_vector(inst, function, z, nz, flx_me_number_of_event_indicators(inst),
                      "event indicators") ||
        flx_refresh_outputs(inst, function) > FLX_WARNING) {
        return FLX_ERROR;
    }
    for (i = 0; i < flx_n_event_indicator_variables; i++) {
        const FlxVariable *v = &flx_variables[flx_event_indicator_variables[i]];
        size_t n = flx_element_count(&inst->data, v);
        for (j = 0; j < n; j++) {
            z[k++] = inst->data.f64[v->index + (int)j];
        }
    }
    return FLX_OK;
}

FlxStatus flx_me_get_nominals(ModelInstance *inst, const char *function, double nominals[], size_t nx) {
    if (!is_me(inst, function) ||
        !flx_allowed(inst, function, ME_GET_MODES | FLX_MODE_INSTANTIATED) ||
        !check_vector(inst, function, nominals, nx, flx_me_number_of_states(inst),
                      "continuous states")) {
        return FLX_ERROR;
    }
    FOR_EACH_STATE_ELEMENT(inst, nominals[k_] = flx_states[i_].nominal);
    return FLX_OK;
}
