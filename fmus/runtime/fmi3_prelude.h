/*
 * fmi3_prelude.h -- what the FMI 3.0 translation units (fmi3Functions.c, fmi3Unsupported.c,
 * fmi3ModelExchange.c) need first: the model's generated identifiers, the FMI 3.0 declarations
 * with the symbol prefix decided once, and the instance-cast / argument-check macros.
 *
 * Symbols are not prefixed: fmi3Functions.h prefixes them only when FMI3_FUNCTION_PREFIX is
 * defined, which we do only for static linking (FLX_ENABLE_PREFIX without DISABLE_PREFIX).
 */
#ifndef FLX_FMI3_PRELUDE_H
#define FLX_FMI3_PRELUDE_H

#include "variables.h"

#if defined(FLX_ENABLE_PREFIX) && !defined(DISABLE_PREFIX)
#define FLX_PASTE2(a, b) a##b
#define FLX_PASTE(a, b) FLX_PASTE2(a, b)
#define FMI3_FUNCTION_PREFIX FLX_PASTE(MODEL_IDENTIFIER, _)
#endif

#include "fmi3Functions.h" /* from fmpy's c-code folder; never copied into the repository */
#include "instance.h"

#define INST ((ModelInstance *)instance)
#define CHECK_INSTANCE()                                                                           \
    do {                                                                                           \
        if (!instance) {                                                                           \
            return fmi3Error;                                                                      \
        }                                                                                          \
    } while (0)

/* fmi3InstantiateCoSimulation / fmi3InstantiateModelExchange (fmi3Functions.c). */
fmi3Instance flx_fmi3_instantiate(FlxInterface interface, const char *function,
                                  fmi3String instanceName, fmi3String instantiationToken,
                                  fmi3String resourcePath, fmi3Boolean loggingOn,
                                  fmi3InstanceEnvironment instanceEnvironment,
                                  fmi3LogMessageCallback logMessage);

#define NOT_PROVIDED(fn, reason)                                                                   \
    CHECK_INSTANCE();                                                                              \
    return (fmi3Status)flx_unsupported(INST, #fn, reason)

#endif /* FLX_FMI3_PRELUDE_H */
