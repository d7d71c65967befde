/*
 * fmu_state.c -- FMU state of the FMI runtime: get/set/free copies of ModelData (plus the mode
 * and experiment setup) and their serialisation, guarded by magic, size, instantiation token
 * and a checksum so that a foreign or corrupted state is refused, never loaded.
 */
#include <stdlib.h>
#include <string.h>

#include "instance.h"

/* ---- FMU state ----------------------------------------------------------------------------- */

#define FLX_STATE_MAGIC 0x464c5853u /* "FLXS" */

typedef struct {
    uint32_t magic;
    uint32_t size;                  /* sizeof(FlxSavedState): detects foreign layouts */
    uint64_t checksum;              /* FNV-1a of the serialized bytes (0 while computing) */
    char token[64];                 /* INSTANTIATION_TOKEN of the model that saved it */
    int32_t mode;                   /* FlxMode at the time of saving */
    int32_t interface;              /* FlxInterface of the instance that saved it */
    double start_time;
    int32_t stop_time_defined;
    double stop_time;
    ModelData data;
} FlxSavedState;

#define STATE_MODES                                                                                \
    (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED |      \
     FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME)

static void fill_state(const ModelInstance *inst, FlxSavedState *s) {
    memset(s, 0, sizeof *s);
    s->magic = FLX_STATE_MAGIC;
    s->size = (uint32_t)sizeof *s;
    strncpy(s->token, INSTANTIATION_TOKEN, sizeof s->token - 1);
    s->mode = (int32_t)inst->mode;
    s->interface = (int32_t)inst->interface;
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
    if (s->interface != (int32_t)inst->interface) {
        flx_fail(inst, "%s: the FMU state was saved by a %s instance, this is a %s instance", function,
                 s->interface == FLX_MODEL_EXCHANGE_INSTANCE ? "model-exchange" : "co-simulation",
                 inst->interface == FLX_MODEL_EXCHANGE_INSTANCE ? "model-exchange" : "co-simulation");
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
