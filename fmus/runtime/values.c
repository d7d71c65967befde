/*
 * values.c -- get/set by value reference for the FMI runtime: lookup in the generated table,
 * type, causality and variability checks per mode, validation of every value set by the
 * master (finite, within [min, max] with exclusive bounds, enum membership), and lazy output
 * updates before a get of an output.
 */
#include <math.h>
#include <string.h>

#include "instance.h"

#define FLX_TIME_VR 0u /* the independent variable "time" (value reference 0) */

/* Modes in which values may be read. */
#define MODES_GET (FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_TERMINATED | FLX_MODE_ERROR)

static const char *causality_name(FlxCausality c) {
    switch (c) {
    case FLX_PARAMETER: return "parameter";
    case FLX_INPUT: return "input";
    case FLX_OUTPUT: return "output";
    case FLX_LOCAL: return "local";
    }
    return "unknown";
}

static const char *type_name(FlxType t) {
    switch (t) {
    case FLX_FLOAT64: return "Float64";
    case FLX_INT32: return "Int32";
    case FLX_BOOLEAN: return "Boolean";
    case FLX_STRING: return "String";
    }
    return "unknown";
}

/* ---- lookup and validation -------------------------------------------------------------- */

static const FlxVariable *find_variable(uint32_t vr) {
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

/* Look up `vr`, check its type. Logs, enters the error state and returns NULL when wrong. */
static const FlxVariable *lookup(ModelInstance *inst, const char *function, uint32_t vr,
                                 FlxType type) {
    const FlxVariable *v = find_variable(vr);
    if (!v) {
        flx_fail(inst, "%s: unknown value reference %u in %s (see modelDescription.xml)", function,
                 (unsigned)vr, MODEL_NAME);
        return NULL;
    }
    if (v->type != type) {
        flx_fail(inst, "%s: %s.%s (value reference %u) is a %s variable, not %s", function,
                 MODEL_NAME, v->name, (unsigned)vr, type_name(v->type), type_name(type));
        return NULL;
    }
    return v;
}

/* May variable v be set in the current mode? */
static bool settable(ModelInstance *inst, const char *function, const FlxVariable *v) {
    bool ok = false;
    switch (v->causality) {
    case FLX_PARAMETER:
        if (v->variability == FLX_TUNABLE) {
            ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) != 0;
        } else {
            ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION)) != 0;
        }
        break;
    case FLX_INPUT:
        ok = (inst->mode & (FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) != 0;
        break;
    case FLX_OUTPUT:
    case FLX_LOCAL:
        flx_fail(inst, "%s: %s.%s has causality %s and cannot be set", function, MODEL_NAME,
                 v->name, causality_name(v->causality));
        return false;
    }
    if (!ok) {
        flx_fail(inst, "%s: %s.%s (%s, %s) cannot be set in %s mode", function, MODEL_NAME, v->name,
                 causality_name(v->causality),
                 v->variability == FLX_TUNABLE ? "tunable"
                 : v->variability == FLX_FIXED ? "fixed"
                                               : "time-varying",
                 flx_mode_name(inst->mode));
    }
    return ok;
}

static bool in_range(const FlxVariable *v, double x) {
    if (v->has_min && (v->min_exclusive ? !(x > v->min) : !(x >= v->min))) {
        return false;
    }
    if (v->has_max && (v->max_exclusive ? !(x < v->max) : !(x <= v->max))) {
        return false;
    }
    return true;
}

static bool check_float64(ModelInstance *inst, const char *function, const FlxVariable *v,
                          double x) {
    if (!isfinite(x)) {
        flx_fail(inst, "%s: %s.%s = %g is not finite: expected %s", function, MODEL_NAME, v->name,
                 x, v->range);
        return false;
    }
    if (!in_range(v, x)) {
        flx_fail(inst, "%s.%s = %.16g is out of range: expected %s", MODEL_NAME, v->name, x,
                 v->range);
        return false;
    }
    return true;
}

static bool check_int32(ModelInstance *inst, const FlxVariable *v, int32_t x) {
    if (v->enum_values) {
        size_t i;
        for (i = 0; i < v->n_enum_values; i++) {
            if (v->enum_values[i] == x) {
                return true;
            }
        }
        flx_fail(inst, "%s.%s = %ld is not one of the allowed values: expected %s", MODEL_NAME,
                 v->name, (long)x, v->range);
        return false;
    }
    if (!in_range(v, (double)x)) {
        flx_fail(inst, "%s.%s = %ld is out of range: expected %s", MODEL_NAME, v->name, (long)x,
                 v->range);
        return false;
    }
    return true;
}

static FlxStatus before_get(ModelInstance *inst, const char *function, const uint32_t vr[],
                            size_t n) {
    size_t i;
    if (!flx_allowed(inst, function, MODES_GET)) {
        return FLX_ERROR;
    }
    if (n > 0 && !vr) {
        return flx_fail(inst, "%s: valueReferences is NULL for %u values", function, (unsigned)n);
    }
    if (inst->data.outputs_stale && (inst->mode & (FLX_MODE_STEP | FLX_MODE_INITIALIZATION))) {
        for (i = 0; i < n; i++) {
            const FlxVariable *v = find_variable(vr[i]);
            if (v && (v->causality == FLX_OUTPUT || v->causality == FLX_LOCAL)) {
                return flx_refresh_outputs(inst, function);
            }
        }
    }
    return FLX_OK;
}

/* The checks every set shares: a mode that allows setting, and non-NULL arrays. */
static bool before_set(ModelInstance *inst, const char *function, const uint32_t vr[],
                       const void *values, size_t n) {
    if (!flx_allowed(inst, function,
                     FLX_MODE_INSTANTIATED | FLX_MODE_INITIALIZATION | FLX_MODE_STEP)) {
        return false;
    }
    if (n > 0 && (!vr || !values)) {
        flx_fail(inst, "%s: NULL array for %u values", function, (unsigned)n);
        return false;
    }
    return true;
}

/* ---- values ------------------------------------------------------------------------------ */

FlxStatus flx_get_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, double values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v;
        double x;
        if (vr[i] == FLX_TIME_VR) {
            values[i] = inst->data.time;
            continue;
        }
        v = lookup(inst, function, vr[i], FLX_FLOAT64);
        if (!v) {
            return FLX_ERROR;
        }
        x = inst->data.f64[v->index];
        if (!isfinite(x)) { /* cannot happen (values are checked on the way in); never leak it */
            values[i] = 0.0;
            return flx_fail(inst, "%s: %s.%s is not finite", function, MODEL_NAME, v->name);
        }
        values[i] = x;
    }
    return status;
}

FlxStatus flx_set_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const double values[]) {
    size_t i;
    if (!before_set(inst, function, vr, values, n)) {
        return FLX_ERROR;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v;
        if (vr[i] == FLX_TIME_VR) {
            return flx_fail(inst, "%s: %s.time is the independent variable and cannot be set",
                            function, MODEL_NAME);
        }
        v = lookup(inst, function, vr[i], FLX_FLOAT64);
        if (!v || !settable(inst, function, v) || !check_float64(inst, function, v, values[i])) {
            return FLX_ERROR;
        }
        inst->data.f64[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        int32_t values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_INT32);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.i32[v->index];
    }
    return status;
}

FlxStatus flx_set_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        const int32_t values[]) {
    size_t i;
    if (!before_set(inst, function, vr, values, n)) {
        return FLX_ERROR;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_INT32);
        if (!v || !settable(inst, function, v) || !check_int32(inst, v, values[i])) {
            return FLX_ERROR;
        }
        inst->data.i32[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, bool values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_BOOLEAN);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.b[v->index];
    }
    return status;
}

FlxStatus flx_set_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const bool values[]) {
    size_t i;
    if (!before_set(inst, function, vr, values, n)) {
        return FLX_ERROR;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_BOOLEAN);
        if (!v || !settable(inst, function, v)) {
            return FLX_ERROR;
        }
        inst->data.b[v->index] = values[i];
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}

FlxStatus flx_get_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *values[]) {
    size_t i;
    FlxStatus status = before_get(inst, function, vr, n);
    if (status > FLX_WARNING) {
        return status;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_STRING);
        if (!v) {
            return FLX_ERROR;
        }
        values[i] = inst->data.str[v->index];
    }
    return status;
}

FlxStatus flx_set_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *const values[]) {
    size_t i;
    if (!before_set(inst, function, vr, values, n)) {
        return FLX_ERROR;
    }
    for (i = 0; i < n; i++) {
        const FlxVariable *v = lookup(inst, function, vr[i], FLX_STRING);
        size_t len;
        if (!v || !settable(inst, function, v)) {
            return FLX_ERROR;
        }
        if (!values[i]) {
            return flx_fail(inst, "%s: %s.%s: value is NULL: expected a string", function,
                            MODEL_NAME, v->name);
        }
        len = strlen(values[i]);
        if (len >= FLX_STRING_MAX) {
            return flx_fail(inst, "%s: %s.%s is %u characters long: expected at most %u", function,
                            MODEL_NAME, v->name, (unsigned)len, (unsigned)(FLX_STRING_MAX - 1));
        }
        memcpy(inst->data.str[v->index], values[i], len + 1);
        inst->data.outputs_stale = true;
    }
    return FLX_OK;
}
