/*
 * fmi3ModelExchange.c -- FMI 3.0 model-exchange functions: a thin wrapper over
 * model_exchange.c. Compiled only for models with model exchange (FLX_MODEL_EXCHANGE);
 * fmi3EnterEventMode (shared with co-simulation) is in fmi3Functions.c.
 *
 * Symbols are not prefixed: fmi3Functions.h prefixes them only when FMI3_FUNCTION_PREFIX is
 * defined, which we do only for static linking (FLX_ENABLE_PREFIX without DISABLE_PREFIX).
 */
#include "fmi3_prelude.h"

#ifndef FLX_MODEL_EXCHANGE
#error "fmi3ModelExchange.c is for models with [model] interfaces = [..., \"model-exchange\"]"
#endif

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)visible;
    return flx_fmi3_instantiate(FLX_MODEL_EXCHANGE_INSTANCE, "fmi3InstantiateModelExchange",
                                instanceName, instantiationToken, resourcePath, loggingOn,
                                instanceEnvironment, logMessage);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    FlxEventInfo info;
    FlxStatus status;
    CHECK_INSTANCE();
    status = flx_me_update_discrete_states(INST, "fmi3UpdateDiscreteStates", &info);
    /* all outputs are optional in FMI 3 (NULL: not wanted) */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = info.new_discrete_states_needed;
    if (terminateSimulation) *terminateSimulation = info.terminate_simulation;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = info.nominals_changed;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = info.values_changed;
    if (nextEventTimeDefined) *nextEventTimeDefined = info.next_event_time_defined;
    if (nextEventTime) *nextEventTime = info.next_event_time;
    return (fmi3Status)status;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_enter_continuous_time_mode(INST, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_completed_integrator_step(INST, "fmi3CompletedIntegratorStep",
                                                        enterEventMode, terminateSimulation);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_set_time(INST, "fmi3SetTime", time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_set_states(INST, "fmi3SetContinuousStates", continuousStates,
                                         nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_get_derivatives(INST, "fmi3GetContinuousStateDerivatives", derivatives,
                                              nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_get_event_indicators(INST, "fmi3GetEventIndicators", eventIndicators,
                                                   nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_get_states(INST, "fmi3GetContinuousStates", continuousStates,
                                         nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    CHECK_INSTANCE();
    return (fmi3Status)flx_me_get_nominals(INST, "fmi3GetNominalsOfContinuousStates", nominals,
                                           nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    CHECK_INSTANCE();
    if (!flx_allowed(INST, "fmi3GetNumberOfEventIndicators", ~(unsigned)FLX_MODE_FATAL)) {
        return fmi3Error;
    }
    if (!nEventIndicators) {
        return (fmi3Status)flx_fail(INST, "fmi3GetNumberOfEventIndicators: nEventIndicators is NULL");
    }
    *nEventIndicators = flx_me_number_of_event_indicators(INST);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    CHECK_INSTANCE();
    if (!flx_allowed(INST, "fmi3GetNumberOfContinuousStates", ~(unsigned)FLX_MODE_FATAL)) {
        return fmi3Error;
    }
    if (!nContinuousStates) {
        return (fmi3Status)flx_fail(INST, "fmi3GetNumberOfContinuousStates: nContinuousStates is NULL");
    }
    *nContinuousStates = flx_me_number_of_states(INST);
    return fmi3OK;
}
