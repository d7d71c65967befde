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

typedef enum { FLX_FLOAT64, FLX_INT32, FLX_BOOLEAN, FLX_STRING } FlxType;
typedef enum { FLX_PARAMETER, FLX_INPUT, FLX_OUTPUT, FLX_LOCAL } FlxCausality;
typedef enum { FLX_FIXED, FLX_TUNABLE, FLX_DISCRETE, FLX_CONTINUOUS } FlxVariability;

typedef struct {
    uint32_t vr;                 /* value reference (table is sorted by it) */
    FlxType type;
    int index;                   /* storage index in the array of its type */
    FlxCausality causality;
    FlxVariability variability;
    bool has_min, has_max;
    bool min_exclusive, max_exclusive;
    double min, max;             /* Float64 and Int32 bounds */
    const int32_t *enum_values;  /* Int32 with an enum: the allowed values, else NULL */
    size_t n_enum_values;
    const char *name;            /* name as in the modelDescription.xml */
    const char *range;           /* the allowed range as text, e.g. "0 < kappa <= 1e6" */
} FlxVariable;

extern const FlxVariable flx_variables[];
extern const size_t flx_n_variables;

/* Write every start value of the table into the storage arrays. */
void flx_set_start_values(ModelData *data);

#endif /* FLX_VARIABLE_TABLE_H */
