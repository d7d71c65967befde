/*
 * fmi2Functions.c -- FMI 2.0 common and co-simulation interface: a thin wrapper over instance.c.
 * The model-exchange functions are in fmi2ModelExchange.c for models with model exchange;
 * otherwise they exist here (masters may resolve every symbol) and return fmi2Error.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h" /* from fmpy's c-code folder; never copied into the repository */
#include "instance.h"

#define INST ((ModelInstance *)c)
#define CHECK_INSTANCE(fn)                                                                         \
    do {                                                                                           \
        if (!c) {                                                                                  \
            return fmi2Error;                                                                      \
        }                                                                                          \
    } while (0)

typedef struct {
    fmi2CallbackFunctions callbacks;
} Fmi2Context;

static void fmi2_log_sink(ModelInstance *inst, FlxStatus status, const char *category,
                          const char *message) {
    Fmi2Context *ctx = (Fmi2Context *)inst->wrapper_context;
    char escaped[2 * sizeof inst->message];
    size_t i, k = 0;
    if (!ctx || !ctx->callbacks.logger) {
        return;
    }
    /* The FMI 2.0 logger takes a printf-style format: escape '%'. */
    for (i = 0; message[i] && k + 2 < sizeof escaped; i++) {
        if (message[i] == '%') {
            escaped[k++] = '%';
        }
        escaped[k++] = message[i];
    }
    escaped[k] = '\0';
    ctx->callbacks.logger(ctx->callbacks.componentEnvironment, inst->instance_name,
                          (fmi2Status)status, category, escaped);
}

static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* "file:///a/b%20c/" -> "/a/b c/" (local paths only; anything else -> ""). */
static void uri_to_path(const char *uri, char *path, size_t size) {
    const char *p = uri;
    size_t k = 0;
    path[0] = '\0';
    if (!uri) {
        return;
    }
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) {
            p += 9;
        }
    } else if (strncmp(p, "file:/", 6) == 0) {
        p += 5;
    } else {
        return;
    }
    while (*p && k + 1 < size) {
        if (p[0] == '%' && hex_value(p[1]) >= 0 && hex_value(p[2]) >= 0) {
            path[k++] = (char)(hex_value(p[1]) * 16 + hex_value(p[2]));
            p += 3;
        } else {
            path[k++] = *p++;
        }
    }
    path[k] = '\0';
}

/* ---- common functions --------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Fmi2Context *ctx;
    ModelInstance *inst;
    char path[4096];
    (void)visible;
    if (!functions || !functions->logger) {
        return NULL; /* FMI 2.0 requires a logger */
    }
#ifndef FLX_MODEL_EXCHANGE
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                          "logStatusError",
                          "%s supports co-simulation only: fmuType must be fmi2CoSimulation",
                          MODEL_NAME);
        return NULL;
    }
#endif
#ifndef FLX_CO_SIMULATION
    if (fmuType != fmi2ModelExchange) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                          "logStatusError",
                          "%s supports model exchange only: fmuType must be fmi2ModelExchange",
                          MODEL_NAME);
        return NULL;
    }
#endif
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                          "logStatusError", "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    ctx = (Fmi2Context *)calloc(1, sizeof *ctx);
    if (!ctx) {
        return NULL;
    }
    ctx->callbacks = *functions;
    uri_to_path(fmuResourceLocation, path, sizeof path);
    inst = flx_instantiate(2,
                           fmuType == fmi2ModelExchange ? FLX_MODEL_EXCHANGE_INSTANCE
                                                        : FLX_CO_SIMULATION_INSTANCE,
                           instanceName, fmuGUID, path, loggingOn != fmi2False, fmi2_log_sink, ctx);
    if (!inst) {
        if (fmuGUID == NULL || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError",
                              "fmi2Instantiate: GUID mismatch for %s: expected %s (rebuild the FMU)",
                              MODEL_NAME, INSTANTIATION_TOKEN);
        }
        free(ctx);
        return NULL;
    }
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *inst = INST;
    void *ctx;
    if (!inst || !flx_untrack_instance(inst)) {
        return; /* NULL, already freed, or not an instance of this FMU: nothing to free */
    }
    ctx = inst->wrapper_context;
    flx_free_instance(inst);
    free(ctx);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_INSTANCE(fmi2SetDebugLogging);
    return (fmi2Status)flx_set_debug_logging(INST, "fmi2SetDebugLogging", loggingOn != fmi2False,
                                             nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *inst = INST;
    (void)toleranceDefined;
    (void)tolerance;
    CHECK_INSTANCE(fmi2SetupExperiment);
    if (!flx_allowed(inst, "fmi2SetupExperiment", FLX_MODE_INSTANTIATED)) {
        return fmi2Error;
    }
    if (!isfinite(startTime) || (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))) {
        return (fmi2Status)flx_fail(inst,
                                    "fmi2SetupExperiment: startTime = %g, stopTime = %g: expected "
                                    "finite values with stopTime >= startTime",
                                    startTime, stopTime);
    }
    inst->start_time = startTime;
    inst->stop_time_defined = stopTimeDefined != fmi2False;
    inst->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *inst = INST;
    CHECK_INSTANCE(fmi2EnterInitializationMode);
    return (fmi2Status)flx_enter_initialization(inst, "fmi2EnterInitializationMode",
                                                inst->start_time, inst->stop_time_defined,
                                                inst->stop_time);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(fmi2ExitInitializationMode);
    return (fmi2Status)flx_exit_initialization(INST, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(fmi2Terminate);
    return (fmi2Status)flx_terminate(INST, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE(fmi2Reset);
    return (fmi2Status)flx_reset(INST, "fmi2Reset");
}

/* ---- values --------------------------------------------------------------------------- */

/* fmi2ValueReference is unsigned int; the core takes uint32_t (same size on our platforms). */
typedef char fmi2_vr_is_32_bit[sizeof(fmi2ValueReference) == sizeof(uint32_t) ? 1 : -1];
typedef char fmi2_integer_is_32_bit[sizeof(fmi2Integer) == sizeof(int32_t) ? 1 : -1];

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_INSTANCE(fmi2GetReal);
    return (fmi2Status)flx_get_float64(INST, "fmi2GetReal", (const uint32_t *)vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_INSTANCE(fmi2SetReal);
    return (fmi2Status)flx_set_float64(INST, "fmi2SetReal", (const uint32_t *)vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK_INSTANCE(fmi2GetInteger);
    return (fmi2Status)flx_get_int32(INST, "fmi2GetInteger", (const uint32_t *)vr, nvr,
                                     (int32_t *)value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK_INSTANCE(fmi2SetInteger);
    return (fmi2Status)flx_set_int32(INST, "fmi2SetInteger", (const uint32_t *)vr, nvr,
                                     (const int32_t *)value);
}

#define BOOL_CHUNK 64

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    bool buffer[BOOL_CHUNK] = {false};
    size_t done = 0;
    CHECK_INSTANCE(fmi2GetBoolean);
    if (nvr == 0) {
        return (fmi2Status)flx_get_boolean(INST, "fmi2GetBoolean", (const uint32_t *)vr, 0, buffer);
    }
    while (done < nvr) {
        size_t i, n = nvr - done < BOOL_CHUNK ? nvr - done : BOOL_CHUNK;
        FlxStatus status =
            flx_get_boolean(INST, "fmi2GetBoolean", (const uint32_t *)vr + done, n, buffer);
        if (status > FLX_WARNING) {
            return (fmi2Status)status;
        }
        for (i = 0; i < n; i++) {
            value[done + i] = buffer[i] ? fmi2True : fmi2False;
        }
        done += n;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    bool buffer[BOOL_CHUNK] = {false};
    size_t done = 0;
    CHECK_INSTANCE(fmi2SetBoolean);
    if (nvr == 0) {
        return (fmi2Status)flx_set_boolean(INST, "fmi2SetBoolean", (const uint32_t *)vr, 0, buffer);
    }
    if (!value) {
        return (fmi2Status)flx_fail(INST, "fmi2SetBoolean: value is NULL");
    }
    while (done < nvr) {
        size_t i, n = nvr - done < BOOL_CHUNK ? nvr - done : BOOL_CHUNK;
        FlxStatus status;
        for (i = 0; i < n; i++) {
            buffer[i] = value[done + i] != fmi2False;
        }
        status = flx_set_boolean(INST, "fmi2SetBoolean", (const uint32_t *)vr + done, n, buffer);
        if (status > FLX_WARNING) {
            return (fmi2Status)status;
        }
        done += n;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK_INSTANCE(fmi2GetString);
    return (fmi2Status)flx_get_string(INST, "fmi2GetString", (const uint32_t *)vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK_INSTANCE(fmi2SetString);
    return (fmi2Status)flx_set_string(INST, "fmi2SetString", (const uint32_t *)vr, nvr, value);
}

/* ---- FMU state ---------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(fmi2GetFMUstate);
    return (fmi2Status)flx_get_fmu_state(INST, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE(fmi2SetFMUstate);
    return (fmi2Status)flx_set_fmu_state(INST, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(fmi2FreeFMUstate);
    return (fmi2Status)flx_free_fmu_state(INST, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    CHECK_INSTANCE(fmi2SerializedFMUstateSize);
    if (!size) {
        return (fmi2Status)flx_fail(INST, "fmi2SerializedFMUstateSize: size is NULL");
    }
    *size = flx_serialized_state_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    CHECK_INSTANCE(fmi2SerializeFMUstate);
    return (fmi2Status)flx_serialize_fmu_state(INST, "fmi2SerializeFMUstate", FMUstate,
                                               (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(fmi2DeSerializeFMUstate);
    return (fmi2Status)flx_deserialize_fmu_state(INST, "fmi2DeSerializeFMUstate",
                                                 (const unsigned char *)serializedState, size,
                                                 FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    CHECK_INSTANCE(fmi2GetDirectionalDerivative);
    return (fmi2Status)flx_unsupported(INST, "fmi2GetDirectionalDerivative",
                                       "providesDirectionalDerivative is false");
}

/* ---- model exchange (not provided; see fmi2ModelExchange.c) ------------------------------ */
#ifndef FLX_MODEL_EXCHANGE

#define ME_ONLY(fn)                                                                                \
    CHECK_INSTANCE(fn);                                                                            \
    return (fmi2Status)flx_unsupported(INST, #fn, "the FMU provides co-simulation only")

fmi2Status fmi2EnterEventMode(fmi2Component c) { ME_ONLY(fmi2EnterEventMode); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    (void)fmi2eventInfo;
    ME_ONLY(fmi2NewDiscreteStates);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ME_ONLY(fmi2EnterContinuousTimeMode); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    ME_ONLY(fmi2CompletedIntegratorStep);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    ME_ONLY(fmi2SetTime);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    ME_ONLY(fmi2SetContinuousStates);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives, (void)nx;
    ME_ONLY(fmi2GetDerivatives);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators, (void)ni;
    ME_ONLY(fmi2GetEventIndicators);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    ME_ONLY(fmi2GetContinuousStates);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal, (void)nx;
    ME_ONLY(fmi2GetNominalsOfContinuousStates);
}
#endif

/* ---- co-simulation -------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    CHECK_INSTANCE(fmi2SetRealInputDerivatives);
    if (nvr == 0) {
        return fmi2OK;
    }
    return (fmi2Status)flx_unsupported(INST, "fmi2SetRealInputDerivatives",
                                       "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    CHECK_INSTANCE(fmi2GetRealOutputDerivatives);
    if (nvr == 0) {
        return fmi2OK;
    }
    return (fmi2Status)flx_unsupported(INST, "fmi2GetRealOutputDerivatives",
                                       "maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    FlxStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(fmi2DoStep);
    status = flx_do_step(INST, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
    /* A completed step after which the model requests termination: FMI 2 reports fmi2Discard,
     * fmi2GetBooleanStatus(fmi2Terminated) = fmi2True, fmi2LastSuccessfulTime = the time reached. */
    if (status <= FLX_WARNING && INST->data.terminate_requested) {
        return fmi2Discard;
    }
    return (fmi2Status)status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE(fmi2CancelStep);
    return (fmi2Status)flx_unsupported(INST, "fmi2CancelStep", "doStep never returns fmi2Pending");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    CHECK_INSTANCE(fmi2GetStatus);
    return (fmi2Status)flx_unsupported(INST, "fmi2GetStatus", "doStep never returns fmi2Pending");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *inst = INST;
    CHECK_INSTANCE(fmi2GetRealStatus);
    if (s == fmi2LastSuccessfulTime && value) {
        *value = inst->data.time;
        return fmi2OK;
    }
    return (fmi2Status)flx_unsupported(inst, "fmi2GetRealStatus",
                                       "only fmi2LastSuccessfulTime is available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    CHECK_INSTANCE(fmi2GetIntegerStatus);
    return (fmi2Status)flx_unsupported(INST, "fmi2GetIntegerStatus", "no integer status");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    CHECK_INSTANCE(fmi2GetBooleanStatus);
    if (s == fmi2Terminated && value) {
        *value = INST->data.terminate_requested ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return (fmi2Status)flx_unsupported(INST, "fmi2GetBooleanStatus",
                                       "only fmi2Terminated is available");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    CHECK_INSTANCE(fmi2GetStringStatus);
    return (fmi2Status)flx_unsupported(INST, "fmi2GetStringStatus", "doStep is synchronous");
}
