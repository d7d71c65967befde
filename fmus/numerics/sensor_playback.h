/*
 * sensor_playback.h -- a recorded signal read from a two-column CSV file, for playback
 * by the sensor FMUs (StrainGauge).
 *
 * File format (the only one accepted):
 *     time,value            <- header line, exactly these two names (case-insensitive)
 *     0.0,0.0034            <- one sample per line: two finite decimal numbers
 *     0.002,0.0035
 * Blank lines are skipped, a UTF-8 byte-order mark and CR-LF line ends are accepted,
 * spaces around the numbers are allowed, times must be strictly increasing, at least one
 * sample. Numbers are parsed with strtod (C locale: '.' is the decimal separator).
 */
#ifndef FLX_SENSOR_PLAYBACK_H
#define FLX_SENSOR_PLAYBACK_H

#include <stdbool.h>
#include <stddef.h>

typedef struct FlxSensorTable {
    size_t n;       /* number of samples (>= 1) */
    double *time;   /* strictly increasing */
    double *value;
} FlxSensorTable;

/* Read `path` (relative paths: relative to the current working directory). On success
 * returns 0 and stores a table allocated with malloc in *out (free with
 * flx_sensor_table_free). On failure returns -1, leaves *out NULL and writes a message
 * naming the file, the line and the expected format into err (NUL-terminated). */
int flx_sensor_table_load(const char *path, FlxSensorTable **out, char *err, size_t err_len);

/* Release a table from flx_sensor_table_load (NULL is fine). */
void flx_sensor_table_free(FlxSensorTable *table);

/* Value at time t: linear interpolation between samples; before the first sample the first
 * value; after the last sample the last value, or, when loop is true and n >= 2, the
 * recording repeated with period time[n-1] - time[0] (t mapped to
 * time[0] + fmod(t - time[0], period)). */
double flx_sensor_table_eval(const FlxSensorTable *table, double t, bool loop);

#endif /* FLX_SENSOR_PLAYBACK_H */
