/*
 * variable_table.h -- the value-reference table generated from variables.toml
 * (fmus/codegen.py writes variables_table.c into the build directory).
 */
#ifndef FLX_VARIABLE_TABLE_H
#define FLX_VARIABLE_TABLE_H

#include <stddef.h>
#include <stdint.h>
#include <stdbool.h>

#include "model.h"

/* The order of the storage arrays in ModelData. */
typedef enum {
    FLX_FLOAT64, FLX_FLOAT32, FLX_INT8, FLX_UINT8, FLX_INT16, FLX_UINT16, FLX_INT32, FLX_UINT32,
    FLX_INT64, FLX_UINT64, FLX_BOOLEAN, FLX_STRING, FLX_BINARY, FLX_ENUMERATION
} FlxType;
typedef enum { FLX_PARAMETER, FLX_STRUCTURAL_PARAMETER, FLX_INPUT, FLX_OUTPUT, FLX_LOCAL } FlxCausality;
typedef enum { FLX_FIXED, FLX_TUNABLE, FLX_DISCRETE, FLX_CONTINUOUS } FlxVariability;

/* One dimension of an array: a fixed size, or the structural parameter that holds it. */
typedef struct {
    uint64_t size;               /* the fixed size (or the start value of the parameter) */
    int parameter;               /* storage index (u64[]) of the structural parameter, -1 if fixed */
} FlxDimension;

/* FlxVariable.flags */
enum {
    FLX_VAR_STATE = 1,           /* a continuous state (named by a derivative) */
    FLX_VAR_EXACT_START = 2      /* an output/local state with a start: settable before init */
};

typedef struct {
    uint32_t vr;                 /* value reference (table is sorted by it) */
    FlxType type;
    int index;                   /* storage index (of the first element); Binary: bin_size[] slot */
    FlxCausality causality;
    FlxVariability variability;
    bool has_min, has_max;
    bool min_exclusive, max_exclusive;
    double min, max;             /* bounds of Float64 and Float32 */
    int64_t imin, imax;          /* bounds of signed integers (the type's range by default) */
    uint64_t umin, umax;         /* bounds of unsigned integers (the type's range by default) */
    const int64_t *enum_values;  /* Int32 with an enum and Enumeration: the allowed values */
    size_t n_enum_values;
    const char *name;            /* name as in the modelDescription.xml */
    const char *range;           /* the allowed range as text, e.g. "0 < kappa <= 1e6" */
    unsigned flags;              /* FLX_VAR_* */
    size_t n_dims;               /* 0 for scalars */
    const FlxDimension *dims;
    size_t capacity;             /* storage elements (Binary: bytes) */
    size_t offset;               /* Binary: offset of its bytes in ModelData.bin */
} FlxVariable;

extern const FlxVariable flx_variables[];
extern const size_t flx_n_variables;

#ifdef FLX_MODEL_EXCHANGE
/* A continuous state and its derivative (indices into flx_variables), in the order of the
 * state vector (the order of the derivatives in the modelDescription.xml). */
typedef struct {
    size_t state;
    size_t derivative;
    double nominal;
} FlxStateEntry;

extern const FlxStateEntry flx_states[];
extern const size_t flx_n_states;
extern const size_t flx_event_indicator_variables[]; /* indices into flx_variables */
extern const size_t flx_n_event_indicator_variables;
#endif

/* Write every start value of the table into the storage arrays. */
void flx_set_start_values(ModelData *data);

#endif /* FLX_VARIABLE_TABLE_H */
