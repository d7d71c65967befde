/*
 * values.c -- get/set by value reference for the FMI runtime: lookup in the generated table,
 * type, causality and variability checks per mode, validation of every value set by the
 * master (finite, within [min, max] with exclusive bounds, enum membership, the range of the
 * integer type), array sizes (FMI 3 nValues counts elements, row-major) and lazy output
 * updates before a get of an output. Binary values are in values_fmi3.c.
 */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "instance.h"

#define FLX_TIME_VR 0u /* the independent variable "time" (value reference 0) */

static const char *causality_name(FlxCausality c) {
    switch (c) {
    case FLX_PARAMETER: return "parameter";
    case FLX_STRUCTURAL_PARAMETER: return "structuralParameter";
    case FLX_INPUT: return "input";
    case FLX_OUTPUT: return "output";
    case FLX_LOCAL: return "local";
    }
    return "unknown";
}

static const char *type_name(FlxType t) {
    static const char *const names[] = {"Float64", "Float32", "Int8",   "UInt8",  "Int16",
                                        "UInt16",  "Int32",   "UInt32", "Int64",  "UInt64",
                                        "Boolean", "String",  "Binary", "Enumeration"};
    return (unsigned)t < sizeof names / sizeof names[0] ? names[t] : "unknown";
}

/* ---- lookup, dimensions -------------------------------------------------------------------- */

const FlxVariable *flx_find_variable(uint32_t vr) {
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

size_t flx_element_count(const ModelData *data, const FlxVariable *v) {
    size_t n = 1, k;
    for (k = 0; k < v->n_dims; k++) {
        const FlxDimension *dim = &v->dims[k];
        n *= dim->parameter < 0 ? (size_t)dim->size : (size_t)data->u64[dim->parameter];
    }
    return n;
}

#if FLX_HAS_ARRAYS
/* "[2, 3]": the current dimensions of an array. */
static void dims_text(const ModelData *d, const FlxVariable *v, char *buf, size_t size) {
    size_t k, used = 0;
    buf[0] = '\0';
    for (k = 0; k < v->n_dims && used < size; k++) {
        const FlxDimension *dim = &v->dims[k];
        uint64_t n = dim->parameter < 0 ? dim->size : d->u64[dim->parameter];
        used += (size_t)snprintf(buf + used, size - used, "%s%" PRIu64 "%s", k ? ", " : "[", n,
                                 k + 1 == v->n_dims ? "]" : "");
    }
}
#endif

/* "" for scalars, "[i,j]" (1-based, as in FMI structured names) for array elements. */
static void element_label(const ModelData *d, const FlxVariable *v, size_t element, char *buf,
                          size_t size) {
    size_t k, used = 0, stride = flx_element_count(d, v);
    buf[0] = '\0';
    for (k = 0; k < v->n_dims && used < size; k++) {
        const FlxDimension *dim = &v->dims[k];
        size_t n = dim->parameter < 0 ? (size_t)dim->size : (size_t)d->u64[dim->parameter];
        stride = n ? stride / n : 1;
        used += (size_t)snprintf(buf + used, size - used, "%s%u%s", k ? "," : "[",
                                 (unsigned)(stride ? element / stride % (n ? n : 1) + 1 : 1),
                                 k + 1 == v->n_dims ? "]" : "");
    }
}

/* The API type reaches variables of that type; FMI 2 Integer and FMI 3 Int64 also reach
 * Enumeration variables (as the standards say). */
static bool type_matches(const ModelInstance *inst, FlxType api, FlxType var) {
    if (api == var) {
        return true;
    }
    return var == FLX_ENUMERATION && ((api == FLX_INT32 && inst->fmi_version == 2) ||
                                      (api == FLX_INT64 && inst->fmi_version == 3));
}

/* Look up `vr`, check its type. Logs, enters the error state and returns NULL when wrong. */
static const FlxVariable *lookup(ModelInstance *inst, const char *function, uint32_t vr,
                                 FlxType type) {
    const FlxVariable *v = flx_find_variable(vr);
    if (!v) {
        flx_fail(inst, "%s: unknown value reference %u in %s (see modelDescription.xml)", function,
                 (unsigned)vr, MODEL_NAME);
        return NULL;
    }
    if (!type_matches(inst, type, v->type)) {
        flx_fail(inst, "%s: %s.%s (value reference %u) is a %s variable, not %s", function,
                 MODEL_NAME, v->name, (unsigned)vr, type_name(v->type), type_name(type));
        return NULL;
    }
    return v;
}

/* ---- modes ------------------------------------------------------------------------------------ */

bool flx_settable(ModelInstance *inst, const char *function, const FlxVariable *v) {
    unsigned modes = 0;
    if (inst->mode == FLX_MODE_CONFIGURATION) {
        if (v->causality == FLX_STRUCTURAL_PARAMETER) {
            return true;
        }
        flx_fail(inst, "%s: %s.%s cannot be set in Configuration mode: only structural parameters "
                 "can (call fmi3ExitConfigurationMode first)", function, MODEL_NAME, v->name);
        return false;
    }
    switch (v->causality) {
    case FLX_STRUCTURAL_PARAMETER:
        flx_fail(inst, "%s: %s.%s is a structural parameter: it can be set only in Configuration "
                 "mode (call fmi3EnterConfigurationMode first), not in %s mode",
                 function, MODEL_NAME, v->name, flx_mode_name(inst->mode));
        return false;
    case FLX_PARAMETER:
        modes = FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION;
        if (v->variability == FLX_TUNABLE) {
            modes |= FLX_MODE_STEP | FLX_MODE_EVENT;
        }
        break;
    case FLX_INPUT:
        modes = FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_EVENT;
        if (v->variability == FLX_CONTINUOUS) {
            modes |= FLX_MODE_CONTINUOUS_TIME;
        }
        break;
    case FLX_OUTPUT:
    case FLX_LOCAL:
        if (v->flags & FLX_VAR_EXACT_START) { /* a state with a start value */
            modes |= FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION;
        }
        if ((v->flags & FLX_VAR_STATE) && inst->fmi_version == 3) { /* FMI 3: states in CT mode */
            modes |= FLX_MODE_CONTINUOUS_TIME;
        }
        if (!modes) {
            flx_fail(inst, "%s: %s.%s has causality %s and cannot be set", function, MODEL_NAME,
                     v->name, causality_name(v->causality));
            return false;
        }
        break;
    }
    if (!(inst->mode & modes)) {
        flx_fail(inst, "%s: %s.%s (%s, %s) cannot be set in %s mode", function, MODEL_NAME, v->name,
                 causality_name(v->causality),
                 v->variability == FLX_TUNABLE ? "tunable"
                 : v->variability == FLX_FIXED ? "fixed"
                                               : "time-varying",
                 flx_mode_name(inst->mode));
        return false;
    }
    return true;
}

/* ---- value checks ------------------------------------------------------------------------------- */

static bool in_range(const FlxVariable *v, double x) {
    if (v->has_min && (v->min_exclusive ? !(x > v->min) : !(x >= v->min))) {
        return false;
    }
    if (v->has_max && (v->max_exclusive ? !(x < v->max) : !(x <= v->max))) {
        return false;
    }
    return true;
}

bool flx_check_float64(ModelInstance *inst, const char *function, const FlxVariable *v, size_t element,
                       double x) {
    char label[64];
    element_label(&inst->data, v, element, label, sizeof label);
    if (!isfinite(x)) {
        flx_fail(inst, "%s: %s.%s%s = %g is not finite: expected %s", function, MODEL_NAME, v->name,
                 label, x, v->range);
        return false;
    }
    if (!in_range(v, x)) {
        flx_fail(inst, "%s.%s%s = %.*g is out of range: expected %s", MODEL_NAME, v->name, label,
                 v->type == FLX_FLOAT32 ? 9 : 16, x, v->range);
        return false;
    }
    return true;
}

static bool check_signed(ModelInstance *inst, const FlxVariable *v, size_t element, int64_t x) {
    char label[64];
    bool ok = true;
    element_label(&inst->data, v, element, label, sizeof label);
    if (v->enum_values) {
        size_t i;
        for (i = 0; i < v->n_enum_values; i++) {
            if (v->enum_values[i] == x) {
                return true;
            }
        }
        flx_fail(inst, "%s.%s%s = %" PRId64 " is not one of the allowed values: expected %s",
                 MODEL_NAME, v->name, label, x, v->range);
        return false;
    }
    if (v->min_exclusive ? !(x > v->imin) : !(x >= v->imin)) {
        ok = false;
    }
    if (v->max_exclusive ? !(x < v->imax) : !(x <= v->imax)) {
        ok = false;
    }
    if (!ok) {
        flx_fail(inst, "%s.%s%s = %" PRId64 " is out of range: expected %s", MODEL_NAME, v->name,
                 label, x, v->range);
    }
    return ok;
}

static bool check_unsigned(ModelInstance *inst, const FlxVariable *v, size_t element, uint64_t x) {
    char label[64];
    bool ok = !(v->min_exclusive ? !(x > v->umin) : !(x >= v->umin)) &&
              !(v->max_exclusive ? !(x < v->umax) : !(x <= v->umax));
    if (!ok) {
        element_label(&inst->data, v, element, label, sizeof label);
        flx_fail(inst, "%s.%s%s = %" PRIu64 " is out of range: expected %s", MODEL_NAME, v->name,
                 label, x, v->range);
    }
    return ok;
}

static bool check_string(ModelInstance *inst, const char *function, const FlxVariable *v,
                         const char *x) {
    size_t len;
    if (!x) {
        flx_fail(inst, "%s: %s.%s: value is NULL: expected a string", function, MODEL_NAME, v->name);
        return false;
    }
    len = strlen(x);
    if (len >= FLX_STRING_MAX) {
        flx_fail(inst, "%s: %s.%s is %u characters long: expected at most %u", function, MODEL_NAME,
                 v->name, (unsigned)len, (unsigned)(FLX_STRING_MAX - 1));
        return false;
    }
    return true;
}

/* ---- element copies ----------------------------------------------------------------------------- */

/* values[k] := element j of v (values is an array of the C type of `api`). */
static bool store_element(ModelInstance *inst, const char *function, const FlxVariable *v, size_t j,
                          FlxType api, void *values, size_t k) {
    const ModelData *d = &inst->data;
    const int i = v->index + (int)j;
    switch (api) {
    case FLX_FLOAT64:
        if (!isfinite(d->f64[i])) { /* cannot happen (values are checked on the way in) */
            ((double *)values)[k] = 0.0;
            flx_fail(inst, "%s: %s.%s is not finite", function, MODEL_NAME, v->name);
            return false;
        }
        ((double *)values)[k] = d->f64[i];
        return true;
    case FLX_FLOAT32: ((float *)values)[k] = d->f32[i]; return true;
    case FLX_INT8: ((int8_t *)values)[k] = d->i8[i]; return true;
    case FLX_UINT8: ((uint8_t *)values)[k] = d->u8[i]; return true;
    case FLX_INT16: ((int16_t *)values)[k] = d->i16[i]; return true;
    case FLX_UINT16: ((uint16_t *)values)[k] = d->u16[i]; return true;
    case FLX_INT32:
        ((int32_t *)values)[k] = v->type == FLX_ENUMERATION ? (int32_t)d->enm[i] : d->i32[i];
        return true;
    case FLX_UINT32: ((uint32_t *)values)[k] = d->u32[i]; return true;
    case FLX_INT64:
        ((int64_t *)values)[k] = v->type == FLX_ENUMERATION ? d->enm[i] : d->i64[i];
        return true;
    case FLX_UINT64: ((uint64_t *)values)[k] = d->u64[i]; return true;
    case FLX_BOOLEAN: ((bool *)values)[k] = d->b[i]; return true;
    case FLX_STRING: ((const char **)values)[k] = d->str[i]; return true;
    case FLX_BINARY:
    case FLX_ENUMERATION: break; /* not API types of this path */
    }
    return false;
}

/* Check values[k] against v and write it to element j of v. */
static bool load_element(ModelInstance *inst, const char *function, const FlxVariable *v, size_t j,
                         FlxType api, const void *values, size_t k) {
    ModelData *d = &inst->data;
    const int i = v->index + (int)j;
    int64_t s = 0;
    uint64_t u = 0;
    switch (api) {
    case FLX_FLOAT64: {
        double x = ((const double *)values)[k];
        if (!flx_check_float64(inst, function, v, j, x)) return false;
        d->f64[i] = x;
        return true;
    }
    case FLX_FLOAT32: {
        float x = ((const float *)values)[k];
        if (!flx_check_float64(inst, function, v, j, (double)x)) return false;
        d->f32[i] = x;
        return true;
    }
    case FLX_INT8: s = ((const int8_t *)values)[k]; break;
    case FLX_INT16: s = ((const int16_t *)values)[k]; break;
    case FLX_INT32: s = ((const int32_t *)values)[k]; break;
    case FLX_INT64: s = ((const int64_t *)values)[k]; break;
    case FLX_UINT8: u = ((const uint8_t *)values)[k]; break;
    case FLX_UINT16: u = ((const uint16_t *)values)[k]; break;
    case FLX_UINT32: u = ((const uint32_t *)values)[k]; break;
    case FLX_UINT64: u = ((const uint64_t *)values)[k]; break;
    case FLX_BOOLEAN: d->b[i] = ((const bool *)values)[k]; return true;
    case FLX_STRING: {
        const char *x = ((const char *const *)values)[k];
        if (!check_string(inst, function, v, x)) return false;
        memcpy(d->str[i], x, strlen(x) + 1);
        return true;
    }
    case FLX_BINARY:
    case FLX_ENUMERATION: return false; /* not API types of this path */
    }
    switch (api) {
    case FLX_INT8: case FLX_INT16: case FLX_INT32: case FLX_INT64:
        if (!check_signed(inst, v, j, s)) return false;
        break;
    default:
        if (!check_unsigned(inst, v, j, u)) return false;
        break;
    }
    switch (v->type) {
    case FLX_INT8: d->i8[i] = (int8_t)s; break;
    case FLX_INT16: d->i16[i] = (int16_t)s; break;
    case FLX_INT32: d->i32[i] = (int32_t)s; break;
    case FLX_INT64: d->i64[i] = s; break;
    case FLX_ENUMERATION: d->enm[i] = s; break;
    case FLX_UINT8: d->u8[i] = (uint8_t)u; break;
    case FLX_UINT16: d->u16[i] = (uint16_t)u; break;
    case FLX_UINT32: d->u32[i] = (uint32_t)u; break;
    case FLX_UINT64: d->u64[i] = u; break;
    default: return false;
    }
    return true;
}

/* ---- counts ------------------------------------------------------------------------------------- */

/* The value references need exactly n_values values (arrays count their elements). */
static bool check_count(ModelInstance *inst, const char *function, FlxType api, const uint32_t vr[],
                        size_t nvr, size_t n_values) {
#if FLX_HAS_ARRAYS
    char list[512], dims[64];
    size_t i, total = 0, used = 0;
    const FlxVariable *first = NULL;
    list[0] = '\0';
    for (i = 0; i < nvr; i++) {
        const FlxVariable *v;
        size_t n = 1;
        if (!(vr[i] == FLX_TIME_VR && api == FLX_FLOAT64)) {
            v = lookup(inst, function, vr[i], api);
            if (!v) {
                return false;
            }
            n = v->n_dims ? flx_element_count(&inst->data, v) : 1;
            first = first ? first : v;
            if (used < sizeof list) {
                used += (size_t)snprintf(list + used, sizeof list - used, "%s%s: %u", i ? ", " : "",
                                         v->name, (unsigned)n);
            }
        }
        total += n;
    }
    if (total == n_values) {
        return true;
    }
    if (nvr == 1 && first) {
        dims_text(&inst->data, first, dims, sizeof dims);
        flx_fail(inst, "%s: %s.%s has %u values%s%s but nValues = %u: expected nValues = %u",
                 function, MODEL_NAME, first->name, (unsigned)total,
                 first->n_dims ? " at dimensions " : "", dims, (unsigned)n_values, (unsigned)total);
    } else {
        flx_fail(inst, "%s: the %u value references of %s need %u values (%s) but nValues = %u",
                 function, (unsigned)nvr, MODEL_NAME, (unsigned)total, list, (unsigned)n_values);
    }
    return false;
#else
    (void)api, (void)vr;
    if (nvr == n_values) {
        return true;
    }
    flx_fail(inst, "%s: nValues = %u but nValueReferences = %u: expected equal counts (all variables "
             "of %s are scalars)", function, (unsigned)n_values, (unsigned)nvr, MODEL_NAME);
    return false;
#endif
}

/* ---- before get / set ----------------------------------------------------------------------------- */

static FlxStatus before_get(ModelInstance *inst, const char *function, const uint32_t vr[],
                            size_t n) {
    size_t i;
    if (!flx_allowed(inst, function, FLX_MODES_GET)) {
        return FLX_ERROR;
    }
    if (n > 0 && !vr) {
        return flx_fail(inst, "%s: valueReferences is NULL for %u values", function, (unsigned)n);
    }
    if (inst->data.outputs_stale && (inst->mode & (FLX_MODE_STEP | FLX_MODE_INITIALIZATION |
                                                   FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME))) {
        for (i = 0; i < n; i++) {
            const FlxVariable *v = flx_find_variable(vr[i]);
            if (v && (v->causality == FLX_OUTPUT || v->causality == FLX_LOCAL)) {
                return flx_refresh_outputs(inst, function);
            }
        }
    }
    return FLX_OK;
}

/* The checks every set shares: a mode that allows setting, and non-NULL arrays. */
static bool before_set(ModelInstance *inst, const char *function, const uint32_t vr[],
                       const void *values, size_t nvr, size_t n_values) {
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_EVENT |
                         FLX_MODE_CONTINUOUS_TIME | FLX_MODE_CONFIGURATION)) {
        return false;
    }
    if ((nvr > 0 && !vr) || (n_values > 0 && !values)) {
        flx_fail(inst, "%s: NULL array for %u values", function,
                 (unsigned)(nvr > n_values ? nvr : n_values));
        return false;
    }
    return true;
}

/* ---- values ------------------------------------------------------------------------------------- */

FlxStatus flx_get_values(ModelInstance *inst, const char *function, FlxType api, const uint32_t vr[],
                         size_t nvr, void *values, size_t n_values) {
    size_t i, j, k = 0;
    FlxStatus status = before_get(inst, function, vr, nvr);
    if (status > FLX_WARNING) {
        return status;
    }
    if (n_values > 0 && !values) {
        return flx_fail(inst, "%s: values is NULL for %u values", function, (unsigned)n_values);
    }
    if (!check_count(inst, function, api, vr, nvr, n_values)) {
        return FLX_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        const FlxVariable *v;
        size_t n;
        if (vr[i] == FLX_TIME_VR && api == FLX_FLOAT64) {
            ((double *)values)[k++] = inst->data.time;
            continue;
        }
        v = lookup(inst, function, vr[i], api);
        if (!v) {
            return FLX_ERROR;
        }
        n = v->n_dims ? flx_element_count(&inst->data, v) : 1;
        for (j = 0; j < n; j++) {
            if (!store_element(inst, function, v, j, api, values, k++)) {
                return FLX_ERROR;
            }
        }
    }
    return status;
}

FlxStatus flx_set_values(ModelInstance *inst, const char *function, FlxType api, const uint32_t vr[],
                         size_t nvr, const void *values, size_t n_values) {
    size_t i, j, k = 0;
    if (!before_set(inst, function, vr, values, nvr, n_values)) {
        return FLX_ERROR;
    }
    if (!check_count(inst, function, api, vr, nvr, n_values)) {
        return FLX_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        const FlxVariable *v;
        size_t n;
        if (vr[i] == FLX_TIME_VR && api == FLX_FLOAT64) {
            return flx_fail(inst, "%s: %s.time is the independent variable and cannot be set",
                            function, MODEL_NAME);
        }
        v = lookup(inst, function, vr[i], api);
        if (!v || !flx_settable(inst, function, v)) {
            return FLX_ERROR;
        }
        n = v->n_dims ? flx_element_count(&inst->data, v) : 1;
        for (j = 0; j < n; j++) {
            if (!load_element(inst, function, v, j, api, values, k++)) {
                return FLX_ERROR;
            }
        }
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_float64(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                          double values[]) {
    return flx_get_values(inst, function, FLX_FLOAT64, vr, n, values, n);
}

FlxStatus flx_set_float64(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                          const double values[]) {
    return flx_set_values(inst, function, FLX_FLOAT64, vr, n, values, n);
}

FlxStatus flx_get_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        int32_t values[]) {
    return flx_get_values(inst, function, FLX_INT32, vr, n, values, n);
}

FlxStatus flx_set_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        const int32_t values[]) {
    return flx_set_values(inst, function, FLX_INT32, vr, n, values, n);
}

FlxStatus flx_get_boolean(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                          bool values[]) {
    return flx_get_values(inst, function, FLX_BOOLEAN, vr, n, values, n);
}

FlxStatus flx_set_boolean(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                          const bool values[]) {
    return flx_set_values(inst, function, FLX_BOOLEAN, vr, n, values, n);
}

FlxStatus flx_get_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *values[]) {
    return flx_get_values(inst, function, FLX_STRING, vr, n, (void *)values, n);
}

FlxStatus flx_set_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *const values[]) {
    return flx_set_values(inst, function, FLX_STRING, vr, n, (const void *)values, n);
}
