/*
 * fmi3Functions.c -- FMI 3.0 common and co-simulation interface: a thin wrapper over
 * instance.c, values.c and values_fmi3.c. Every FMI 3.0 function is exported (masters resolve
 * all symbols): model exchange is in fmi3ModelExchange.c (models with model exchange) or
 * fmi3Unsupported.c, which also has the functions outside our feature set (clocks, ...).
 *
 * Symbols are not prefixed: fmi3Functions.h prefixes them only when FMI3_FUNCTION_PREFIX is
 * defined, which we do only for static linking (FLX_ENABLE_PREFIX without DISABLE_PREFIX).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3_prelude.h"

typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmi3Context;

static void fmi3_log_sink(ModelInstance *inst, FlxStatus status, const char *category,
                          const char *message) {
    Fmi3Context *ctx = (Fmi3Context *)inst->wrapper_context;
    if (ctx && ctx->log_message) {
        ctx->log_message(ctx->environment, (fmi3Status)status, category, message);
    }
}

/* Shared by fmi3InstantiateCoSimulation and fmi3InstantiateModelExchange. */
fmi3Instance flx_fmi3_instantiate(FlxInterface interface, const char *function,
                                  fmi3String instanceName, fmi3String instantiationToken,
                                  fmi3String resourcePath, fmi3Boolean loggingOn,
                                  fmi3InstanceEnvironment instanceEnvironment,
                                  fmi3LogMessageCallback logMessage) {
    Fmi3Context *ctx = (Fmi3Context *)calloc(1, sizeof *ctx);
    ModelInstance *inst;
    if (!ctx) {
        return NULL;
    }
    ctx->environment = instanceEnvironment;
    ctx->log_message = logMessage;
    inst = flx_instantiate(3, interface, instanceName, instantiationToken, resourcePath, loggingOn,
                           fmi3_log_sink, ctx);
    if (!inst) {
        if (logMessage && (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN))) {
            char message[512];
            snprintf(message, sizeof message,
                     "%s: instantiationToken mismatch for " MODEL_NAME
                     ": expected " INSTANTIATION_TOKEN " (rebuild the FMU)", function);
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", message);
        }
        free(ctx);
        return NULL;
    }
    return inst;
}

/* ---- inquire version, logging ---------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_set_debug_logging(INST, "fmi3SetDebugLogging", loggingOn, nCategories,
                                             categories);
}

/* ---- instantiation ------------------------------------------------------------------------ */

#ifndef FLX_MODEL_EXCHANGE /* else in fmi3ModelExchange.c */
fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible,
        (void)loggingOn;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: " MODEL_NAME
                   " supports co-simulation only (use fmi3InstantiateCoSimulation)");
    }
    return NULL;
}
#endif

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables,
        (void)intermediateUpdate;
#ifndef FLX_CO_SIMULATION
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)loggingOn,
        (void)eventModeUsed, (void)nRequiredIntermediateVariables;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateCoSimulation: " MODEL_NAME
                   " supports model exchange only (use fmi3InstantiateModelExchange)");
    }
    return NULL;
#else
    if (eventModeUsed) {
        if (logMessage) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: " MODEL_NAME
                       " has no event mode (hasEventMode=false): pass eventModeUsed=false");
        }
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        if (logMessage) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: " MODEL_NAME
                       " provides no intermediate updates: pass no requiredIntermediateVariables");
        }
        return NULL;
    }
    return flx_fmi3_instantiate(FLX_CO_SIMULATION_INSTANCE, "fmi3InstantiateCoSimulation",
                                instanceName, instantiationToken, resourcePath, loggingOn,
                                instanceEnvironment, logMessage);
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible,
        (void)loggingOn, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: " MODEL_NAME
                   " supports co-simulation only (use fmi3InstantiateCoSimulation)");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    ModelInstance *inst = INST;
    void *ctx;
    if (!inst || !flx_untrack_instance(inst)) {
        return; /* NULL, already freed, or not an instance of this FMU: nothing to free */
    }
    ctx = inst->wrapper_context;
    flx_free_instance(inst);
    free(ctx);
}

/* ---- enter and exit initialization mode, terminate and reset ----------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance;
    CHECK_INSTANCE();
    return (fmi3Status)flx_enter_initialization(INST, "fmi3EnterInitializationMode", startTime,
                                                stopTimeDefined, stopTime);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_exit_initialization(INST, "fmi3ExitInitializationMode");
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    CHECK_INSTANCE();
#ifdef FLX_MODEL_EXCHANGE
    if (INST->interface == FLX_MODEL_EXCHANGE_INSTANCE) {
        return (fmi3Status)flx_me_enter_event_mode(INST, "fmi3EnterEventMode");
    }
#endif
    return (fmi3Status)flx_unsupported(INST, "fmi3EnterEventMode", "hasEventMode is false");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_terminate(INST, "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_reset(INST, "fmi3Reset");
}

/* ---- getting and setting variable values ------------------------------------------------------ */

/* nValues counts array elements (row-major); Enumeration variables use fmi3Get/SetInt64. */
#define FMI3_GETTER(fn, T, flx_type)                                                               \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],               \
                  size_t nValueReferences, T values[], size_t nValues) {                           \
        CHECK_INSTANCE();                                                                          \
        return (fmi3Status)flx_get_values(INST, #fn, flx_type, valueReferences, nValueReferences,  \
                                          (void *)values, nValues);                                \
    }
#define FMI3_SETTER(fn, T, flx_type)                                                               \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],               \
                  size_t nValueReferences, const T values[], size_t nValues) {                     \
        CHECK_INSTANCE();                                                                          \
        return (fmi3Status)flx_set_values(INST, #fn, flx_type, valueReferences, nValueReferences,  \
                                          (const void *)values, nValues);                          \
    }

/* fmi3Boolean is C99 bool, fmi3ValueReference uint32_t: the core takes them as they are. */
typedef char fmi3_boolean_is_bool[sizeof(fmi3Boolean) == sizeof(bool) ? 1 : -1];

FMI3_GETTER(fmi3GetFloat32, fmi3Float32, FLX_FLOAT32)
FMI3_GETTER(fmi3GetFloat64, fmi3Float64, FLX_FLOAT64)
FMI3_GETTER(fmi3GetInt8, fmi3Int8, FLX_INT8)
FMI3_GETTER(fmi3GetUInt8, fmi3UInt8, FLX_UINT8)
FMI3_GETTER(fmi3GetInt16, fmi3Int16, FLX_INT16)
FMI3_GETTER(fmi3GetUInt16, fmi3UInt16, FLX_UINT16)
FMI3_GETTER(fmi3GetInt32, fmi3Int32, FLX_INT32)
FMI3_GETTER(fmi3GetUInt32, fmi3UInt32, FLX_UINT32)
FMI3_GETTER(fmi3GetInt64, fmi3Int64, FLX_INT64)
FMI3_GETTER(fmi3GetUInt64, fmi3UInt64, FLX_UINT64)
FMI3_GETTER(fmi3GetBoolean, fmi3Boolean, FLX_BOOLEAN)
FMI3_GETTER(fmi3GetString, fmi3String, FLX_STRING)
FMI3_SETTER(fmi3SetFloat32, fmi3Float32, FLX_FLOAT32)
FMI3_SETTER(fmi3SetFloat64, fmi3Float64, FLX_FLOAT64)
FMI3_SETTER(fmi3SetInt8, fmi3Int8, FLX_INT8)
FMI3_SETTER(fmi3SetUInt8, fmi3UInt8, FLX_UINT8)
FMI3_SETTER(fmi3SetInt16, fmi3Int16, FLX_INT16)
FMI3_SETTER(fmi3SetUInt16, fmi3UInt16, FLX_UINT16)
FMI3_SETTER(fmi3SetInt32, fmi3Int32, FLX_INT32)
FMI3_SETTER(fmi3SetUInt32, fmi3UInt32, FLX_UINT32)
FMI3_SETTER(fmi3SetInt64, fmi3Int64, FLX_INT64)
FMI3_SETTER(fmi3SetUInt64, fmi3UInt64, FLX_UINT64)
FMI3_SETTER(fmi3SetBoolean, fmi3Boolean, FLX_BOOLEAN)
FMI3_SETTER(fmi3SetString, fmi3String, FLX_STRING)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_get_binary(INST, "fmi3GetBinary", valueReferences, nValueReferences,
                                      valueSizes, values, nValues);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_set_binary(INST, "fmi3SetBinary", valueReferences, nValueReferences,
                                      valueSizes, values, nValues);
}

/* The FMU has no clocks: an empty request is fine, anything else is an error. */
#define NO_CLOCKS(fn)                                                                              \
    CHECK_INSTANCE();                                                                              \
    (void)values;                                                                                  \
    if (nValueReferences == 0) {                                                                   \
        return fmi3OK;                                                                             \
    }                                                                                              \
    return (fmi3Status)flx_fail(INST, "%s: %s has no Clock variables (value reference %u)", #fn,   \
                                MODEL_NAME, valueReferences ? (unsigned)valueReferences[0] : 0u)

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    NO_CLOCKS(fmi3GetClock);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    NO_CLOCKS(fmi3SetClock);
}

/* ---- configuration mode (structural parameters; see values_fmi3.c) ------------------------- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_enter_configuration(INST, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_exit_configuration(INST, "fmi3ExitConfigurationMode");
}

/* ---- variable dependencies ---------------------------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    CHECK_INSTANCE();
    return (fmi3Status)flx_unsupported(INST, "fmi3GetNumberOfVariableDependencies",
                                       "dependencies are declared in the modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents,
        (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    CHECK_INSTANCE();
    return (fmi3Status)flx_unsupported(INST, "fmi3GetVariableDependencies",
                                       "dependencies are declared in the modelDescription.xml");
}

/* ---- FMU state -------------------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_get_fmu_state(INST, "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_set_fmu_state(INST, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_free_fmu_state(INST, "fmi3FreeFMUState", FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    CHECK_INSTANCE();
    if (!size) {
        return (fmi3Status)flx_fail(INST, "fmi3SerializedFMUStateSize: size is NULL");
    }
    *size = flx_serialized_state_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_serialize_fmu_state(INST, "fmi3SerializeFMUState", FMUState,
                                               serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_deserialize_fmu_state(INST, "fmi3DeserializeFMUState",
                                                 serializedState, size, FMUState);
}

/* ---- partial derivatives --------------------------------------------------------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed,
        (void)sensitivity, (void)nSensitivity;
    CHECK_INSTANCE();
    return (fmi3Status)flx_unsupported(INST, "fmi3GetDirectionalDerivative",
                                       "providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed,
        (void)sensitivity, (void)nSensitivity;
    CHECK_INSTANCE();
    return (fmi3Status)flx_unsupported(INST, "fmi3GetAdjointDerivative",
                                       "providesAdjointDerivatives is false");
}

/* ---- co-simulation ------------------------------------------------------------------------------------ */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    NOT_PROVIDED(fmi3EnterStepMode, "hasEventMode is false: the FMU enters step mode on "
                                    "fmi3ExitInitializationMode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    NOT_PROVIDED(fmi3GetOutputDerivatives, "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    FlxStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE();
    status = flx_do_step(INST, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) {
        *eventHandlingNeeded = fmi3False;
    }
    if (terminateSimulation) { /* after a completed step in which the model requested it */
        *terminateSimulation = status <= FLX_WARNING && INST->data.terminate_requested;
    }
    if (earlyReturn) {
        *earlyReturn = fmi3False;
    }
    if (lastSuccessfulTime) {
        *lastSuccessfulTime = INST->data.time;
    }
    return (fmi3Status)status;
}
