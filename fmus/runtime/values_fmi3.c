/*
 * values_fmi3.c -- what only FMI 3.0 has: Binary values (bounded storage of CAP_<name> bytes,
 * sizes passed with the values) and Configuration Mode for structural parameters.
 *
 * Structural parameters (causality structuralParameter, UInt64) size arrays. They can be set
 * only in Configuration Mode, entered from Instantiated (fmi3EnterConfigurationMode); on
 * fmi3ExitConfigurationMode every array dimensioned by a changed parameter takes its new size:
 * elements that exist in both shapes keep their values (same multi-index), new elements are 0.
 * Reconfiguration Mode (tunable structural parameters from Step or Event mode) is refused.
 */
#include <string.h>

#include "instance.h"

/* ---- Binary --------------------------------------------------------------------------------- */

static const FlxVariable *lookup_binary(ModelInstance *inst, const char *function, uint32_t vr) {
    const FlxVariable *v = flx_find_variable(vr);
    if (!v) {
        flx_fail(inst, "%s: unknown value reference %u in %s (see modelDescription.xml)", function,
                 (unsigned)vr, MODEL_NAME);
        return NULL;
    }
    if (v->type != FLX_BINARY) {
        flx_fail(inst, "%s: %s.%s (value reference %u) is not a Binary variable", function, MODEL_NAME,
                 v->name, (unsigned)vr);
        return NULL;
    }
    return v;
}

static bool binary_counts(ModelInstance *inst, const char *function, const uint32_t vr[], size_t nvr,
                          const void *sizes, const void *values, size_t n_values) {
    if (nvr > 0 && (!vr || !sizes || !values)) {
        flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)nvr);
        return false;
    }
    if (n_values != nvr) {
        flx_fail(inst, "%s: nValues = %u but nValueReferences = %u: expected equal counts (Binary "
                 "variables of %s are scalars)",
                 function, (unsigned)n_values, (unsigned)nvr, MODEL_NAME);
        return false;
    }
    return true;
}

FlxStatus flx_get_binary(ModelInstance *inst, const char *function, const uint32_t vr[], size_t nvr,
                         size_t sizes[], const uint8_t *values[], size_t n_values) {
    size_t i;
    if (!flx_allowed(inst, function, FLX_MODES_GET) ||
        !binary_counts(inst, function, vr, nvr, sizes, values, n_values)) {
        return FLX_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        const FlxVariable *v = lookup_binary(inst, function, vr[i]);
        if (!v) {
            return FLX_ERROR;
        }
        if (inst->data.outputs_stale && (v->causality == FLX_OUTPUT || v->causality == FLX_LOCAL) &&
            flx_refresh_outputs(inst, function) > FLX_WARNING) {
            return FLX_ERROR;
        }
        sizes[i] = inst->data.bin_size[v->index];
        values[i] = inst->data.bin + v->offset;
    }
    return FLX_OK;
}

FlxStatus flx_set_binary(ModelInstance *inst, const char *function, const uint32_t vr[], size_t nvr,
                         const size_t sizes[], const uint8_t *const values[], size_t n_values) {
    size_t i;
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_EVENT |
                         FLX_MODE_CONTINUOUS_TIME | FLX_MODE_CONFIGURATION) ||
        !binary_counts(inst, function, vr, nvr, sizes, values, n_values)) {
        return FLX_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        const FlxVariable *v = lookup_binary(inst, function, vr[i]);
        if (!v || !flx_settable(inst, function, v)) {
            return FLX_ERROR;
        }
        if (sizes[i] > v->capacity) {
            return flx_fail(inst, "%s: %s.%s is %u bytes long: expected at most %u bytes (max_size)",
                            function, MODEL_NAME, v->name, (unsigned)sizes[i], (unsigned)v->capacity);
        }
        if (sizes[i] > 0 && !values[i]) {
            return flx_fail(inst, "%s: %s.%s: value is NULL for %u bytes", function, MODEL_NAME,
                            v->name, (unsigned)sizes[i]);
        }
        if (sizes[i] > 0) {
            memcpy(inst->data.bin + v->offset, values[i], sizes[i]);
        }
        inst->data.bin_size[v->index] = sizes[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

/* ---- configuration mode ----------------------------------------------------------------------- */

#if N_STRUCTURAL_PARAMETERS > 0

/* Base of the storage array of type t and the size of one element. */
static unsigned char *storage(ModelData *d, FlxType t, size_t *size) {
    switch (t) {
    case FLX_FLOAT64: *size = sizeof d->f64[0]; return (unsigned char *)d->f64;
    case FLX_FLOAT32: *size = sizeof d->f32[0]; return (unsigned char *)d->f32;
    case FLX_INT8: *size = sizeof d->i8[0]; return (unsigned char *)d->i8;
    case FLX_UINT8: *size = sizeof d->u8[0]; return (unsigned char *)d->u8;
    case FLX_INT16: *size = sizeof d->i16[0]; return (unsigned char *)d->i16;
    case FLX_UINT16: *size = sizeof d->u16[0]; return (unsigned char *)d->u16;
    case FLX_INT32: *size = sizeof d->i32[0]; return (unsigned char *)d->i32;
    case FLX_UINT32: *size = sizeof d->u32[0]; return (unsigned char *)d->u32;
    case FLX_INT64: *size = sizeof d->i64[0]; return (unsigned char *)d->i64;
    case FLX_UINT64: *size = sizeof d->u64[0]; return (unsigned char *)d->u64;
    case FLX_BOOLEAN: *size = sizeof d->b[0]; return (unsigned char *)d->b;
    case FLX_ENUMERATION: *size = sizeof d->enm[0]; return (unsigned char *)d->enm;
    case FLX_STRING:
    case FLX_BINARY: break; /* never arrays */
    }
    *size = 0;
    return NULL;
}

#define FLX_MAX_DIMS 16

static size_t dimension(const FlxDimension *dim, const uint64_t u64[]) {
    return dim->parameter < 0 ? (size_t)dim->size : (size_t)u64[dim->parameter];
}

/* Re-lay out array v from the old dimensions (old_u64, data in `old`) to the current ones. */
static void reshape(ModelData *d, ModelData *old, const uint64_t old_u64[], const FlxVariable *v) {
    size_t old_n[FLX_MAX_DIMS], new_n[FLX_MAX_DIMS];
    size_t k, j, count = 1, size;
    bool same = true;
    unsigned char *dst = storage(d, v->type, &size);
    const unsigned char *src = storage(old, v->type, &size);
    if (!dst || v->n_dims > FLX_MAX_DIMS) {
        return;
    }
    for (k = 0; k < v->n_dims; k++) {
        old_n[k] = dimension(&v->dims[k], old_u64);
        new_n[k] = dimension(&v->dims[k], d->u64);
        same = same && old_n[k] == new_n[k];
        count *= new_n[k];
    }
    if (same) {
        return;
    }
    dst += (size_t)v->index * size;
    src += (size_t)v->index * size;
    for (j = 0; j < v->capacity; j++) {
        size_t rest = j, old_offset = 0, new_stride = count;
        bool inside = j < count;
        for (k = 0; inside && k < v->n_dims; k++) {
            size_t index;
            new_stride = new_n[k] ? new_stride / new_n[k] : 1;
            index = new_stride ? rest / new_stride : 0;
            rest -= index * new_stride;
            inside = index < old_n[k];
            old_offset = old_offset * old_n[k] + index;
        }
        if (inside) {
            memcpy(dst + j * size, src + old_offset * size, size);
        } else {
            memset(dst + j * size, 0, size);
        }
    }
}

FlxStatus flx_enter_configuration(ModelInstance *inst, const char *function) {
    if (inst->mode & (FLX_MODE_STEP | FLX_MODE_EVENT)) {
        return flx_fail(inst, "%s: Reconfiguration Mode (from %s mode, for tunable structural "
                        "parameters) is not supported by %s: set structural parameters in "
                        "Configuration Mode, entered from Instantiated (after instantiation or reset)",
                        function, flx_mode_name(inst->mode), MODEL_NAME);
    }
    if (!flx_allowed(inst, function, FLX_MODE_INSTANTIATED)) {
        return FLX_ERROR;
    }
    memcpy(inst->config_u64, inst->data.u64, sizeof inst->config_u64);
    inst->mode = FLX_MODE_CONFIGURATION;
    return FLX_OK;
}

FlxStatus flx_exit_configuration(ModelInstance *inst, const char *function) {
    size_t i;
    if (!flx_allowed(inst, function, FLX_MODE_CONFIGURATION)) {
        return FLX_ERROR;
    }
    memcpy(&inst->step_backup, &inst->data, sizeof inst->data);
    for (i = 0; i < flx_n_variables; i++) {
        if (flx_variables[i].n_dims > 0) {
            reshape(&inst->data, &inst->step_backup, inst->config_u64, &flx_variables[i]);
        }
    }
    inst->data.outputs_stale = true;
    inst->mode = FLX_MODE_INSTANTIATED;
    return FLX_OK;
}

#else

FlxStatus flx_enter_configuration(ModelInstance *inst, const char *function) {
    return flx_unsupported(inst, function, "the FMU has no structural parameters");
}

FlxStatus flx_exit_configuration(ModelInstance *inst, const char *function) {
    return flx_unsupported(inst, function, "the FMU has no structural parameters");
}

#endif
