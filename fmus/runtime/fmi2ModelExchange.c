/*
 * fmi2ModelExchange.c -- FMI 2.0 model-exchange functions: a thin wrapper over
 * model_exchange.c. Compiled only for models with model exchange (FLX_MODEL_EXCHANGE);
 * fmi2Functions.c has the common and co-simulation functions.
 */
#include <stdbool.h>

#include "fmi2Functions.h" /* from fmpy's c-code folder; never copied into the repository */
#include "instance.h"

#ifndef FLX_MODEL_EXCHANGE
#error "fmi2ModelExchange.c is for models with [model] interfaces = [..., \"model-exchange\"]"
#endif

#define INST ((ModelInstance *)c)
#define CHECK_INSTANCE()                                                                           \
    do {                                                                                           \
        if (!c) {                                                                                  \
            return fmi2Error;                                                                      \
        }                                                                                          \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_enter_event_mode(INST, "fmi2EnterEventMode");
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    FlxEventInfo info;
    FlxStatus status;
    CHECK_INSTANCE();
    if (!eventInfo) {
        return (fmi2Status)flx_fail(INST, "fmi2NewDiscreteStates: fmi2eventInfo is NULL");
    }
    status = flx_me_update_discrete_states(INST, "fmi2NewDiscreteStates", &info);
    eventInfo->newDiscreteStatesNeeded = info.new_discrete_states_needed ? fmi2True : fmi2False;
    eventInfo->terminateSimulation = info.terminate_simulation ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = info.nominals_changed ? fmi2True : fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = info.values_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = info.next_event_time_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = info.next_event_time;
    return (fmi2Status)status;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_enter_continuous_time_mode(INST, "fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    bool enter = false, terminate = false;
    FlxStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE();
    if (!enterEventMode || !terminateSimulation) {
        return (fmi2Status)flx_fail(INST, "fmi2CompletedIntegratorStep: enterEventMode or "
                                          "terminateSimulation is NULL");
    }
    status = flx_me_completed_integrator_step(INST, "fmi2CompletedIntegratorStep", &enter, &terminate);
    *enterEventMode = enter ? fmi2True : fmi2False;
    *terminateSimulation = terminate ? fmi2True : fmi2False;
    return (fmi2Status)status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_set_time(INST, "fmi2SetTime", time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_set_states(INST, "fmi2SetContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_get_derivatives(INST, "fmi2GetDerivatives", derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_get_event_indicators(INST, "fmi2GetEventIndicators", eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_get_states(INST, "fmi2GetContinuousStates", x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK_INSTANCE();
    return (fmi2Status)flx_me_get_nominals(INST, "fmi2GetNominalsOfContinuousStates", x_nominal, nx);
}
