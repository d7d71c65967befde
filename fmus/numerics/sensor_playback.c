/* sensor_playback.c -- CSV loading and interpolation; see sensor_playback.h. */
#include "sensor_playback.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FLX_CSV_LINE_MAX 4096
#define FLX_CSV_FORMAT "expected a header line 'time,value' followed by lines '<time>,<value>' " \
                       "with finite decimal numbers and strictly increasing times"

static char *trim(char *s) {
    while (*s && isspace((unsigned char)*s)) s++;
    size_t len = strlen(s);
    while (len > 0 && isspace((unsigned char)s[len - 1])) s[--len] = '\0';
    return s;
}

/* ASCII case-insensitive equality (strcasecmp is POSIX, not C99). */
static bool equals_ignore_case(const char *a, const char *b) {
    for (; *a && *b; a++, b++)
        if (tolower((unsigned char)*a) != tolower((unsigned char)*b)) return false;
    return *a == *b;
}

enum { LINE_EOF = 0, LINE_OK = 1, LINE_TOO_LONG = 2, LINE_NUL = 3 };

/* Read one line (without its '\n') into buf; NUL bytes and overlong lines are reported
 * instead of being silently truncated (fgets cannot tell a NUL from the end of the line). */
static int read_line(FILE *f, char *buf, size_t cap) {
    size_t len = 0;
    int c;
    bool any = false;
    while ((c = getc(f)) != EOF) {
        any = true;
        if (c == '\n') break;
        if (c == '\0') return LINE_NUL;
        if (len + 1 >= cap) return LINE_TOO_LONG;
        buf[len++] = (char)c;
    }
    buf[len] = '\0';
    return any ? LINE_OK : LINE_EOF;
}

static int grow(FlxSensorTable *t, size_t *cap) {
    size_t new_cap = *cap ? 2 * *cap : 256;
    double *nt = realloc(t->time, new_cap * sizeof(double));
    if (!nt) return -1;
    t->time = nt;
    double *nv = realloc(t->value, new_cap * sizeof(double));
    if (!nv) return -1;
    t->value = nv;
    *cap = new_cap;
    return 0;
}

/* Parse "<number>" from s, skipping leading blanks; returns the end pointer or NULL. */
static char *parse_number(char *s, double *v) {
    char *end;
    errno = 0;
    *v = strtod(s, &end);
    if (end == s || errno == ERANGE || !isfinite(*v)) return NULL;
    return end;
}

int flx_sensor_table_load(const char *path, FlxSensorTable **out, char *err, size_t err_len) {
    *out = NULL;
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, err_len, "cannot open playback file '%s' (%s; relative paths are relative to the "
                 "current working directory); %s", path, strerror(errno), FLX_CSV_FORMAT);
        return -1;
    }
    FlxSensorTable *t = calloc(1, sizeof(FlxSensorTable));
    if (!t) {
        fclose(f);
        snprintf(err, err_len, "playback file '%s': out of memory", path);
        return -1;
    }
    size_t cap = 0;
    char buf[FLX_CSV_LINE_MAX];
    long line = 0;
    bool header_seen = false;
    int status = 0;
    int got;
    while ((got = read_line(f, buf, sizeof buf)) != LINE_EOF) {
        line++;
        if (got == LINE_TOO_LONG) {
            snprintf(err, err_len, "playback file '%s' line %ld: line longer than %d characters; %s", path,
                     line, FLX_CSV_LINE_MAX - 1, FLX_CSV_FORMAT);
            status = -1;
            break;
        }
        if (got == LINE_NUL) {
            snprintf(err, err_len, "playback file '%s' line %ld: contains a NUL byte (not a text file); %s", path,
                     line, FLX_CSV_FORMAT);
            status = -1;
            break;
        }
        char *s = buf;
        if (line == 1 && (unsigned char)s[0] == 0xEF && (unsigned char)s[1] == 0xBB &&
            (unsigned char)s[2] == 0xBF)
            s += 3; /* UTF-8 byte-order mark */
        s = trim(s);
        if (*s == '\0') continue; /* blank line */
        if (!header_seen) {
            char *comma = strchr(s, ',');
            bool ok = false;
            if (comma) {
                *comma = '\0';
                char *a = trim(s), *b = trim(comma + 1);
                ok = equals_ignore_case(a, "time") && equals_ignore_case(b, "value");
            }
            if (!ok) {
                snprintf(err, err_len, "playback file '%s' line %ld: bad header; %s", path, line,
                         FLX_CSV_FORMAT);
                status = -1;
                break;
            }
            header_seen = true;
            continue;
        }
        double tv, vv;
        char *p = parse_number(s, &tv);
        if (p) {
            while (*p == ' ' || *p == '\t') p++;
            p = (*p == ',') ? parse_number(p + 1, &vv) : NULL;
        }
        if (p) {
            while (*p == ' ' || *p == '\t') p++;
            if (*p != '\0') p = NULL;
        }
        if (!p) {
            snprintf(err, err_len, "playback file '%s' line %ld: cannot read '%.80s' as '<time>,<value>'; %s",
                     path, line, s, FLX_CSV_FORMAT);
            status = -1;
            break;
        }
        if (t->n > 0 && !(tv > t->time[t->n - 1])) {
            snprintf(err, err_len, "playback file '%s' line %ld: time %.17g is not greater than the previous "
                     "time %.17g; %s", path, line, tv, t->time[t->n - 1], FLX_CSV_FORMAT);
            status = -1;
            break;
        }
        if (t->n == cap && grow(t, &cap) != 0) {
            snprintf(err, err_len, "playback file '%s' line %ld: out of memory", path, line);
            status = -1;
            break;
        }
        t->time[t->n] = tv;
        t->value[t->n] = vv;
        t->n++;
    }
    if (status == 0 && ferror(f)) {
        snprintf(err, err_len, "playback file '%s': read error after line %ld (%s; a regular text file is needed); "
                 "%s", path, line, strerror(errno), FLX_CSV_FORMAT);
        status = -1;
    }
    fclose(f);
    if (status == 0 && !header_seen) {
        snprintf(err, err_len, "playback file '%s' line %ld: file is empty; %s", path, line + 1,
                 FLX_CSV_FORMAT);
        status = -1;
    } else if (status == 0 && t->n == 0) {
        snprintf(err, err_len, "playback file '%s' line %ld: no samples after the header; %s", path,
                 line + 1, FLX_CSV_FORMAT);
        status = -1;
    }
    if (status != 0) {
        flx_sensor_table_free(t);
        return -1;
    }
    *out = t;
    return 0;
}

void flx_sensor_table_free(FlxSensorTable *table) {
    if (!table) return;
    free(table->time);
    free(table->value);
    free(table);
}

double flx_sensor_table_eval(const FlxSensorTable *table, double t, bool loop) {
    const size_t n = table->n;
    const double *x = table->time, *y = table->value;
    if (n == 1 || t <= x[0]) return y[0];
    if (t >= x[n - 1]) {
        if (!loop) return y[n - 1];
        double period = x[n - 1] - x[0];
        t = x[0] + fmod(t - x[0], period);
        if (t <= x[0]) return y[0];
    }
    /* binary search: x[lo] <= t < x[hi] */
    size_t lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        if (x[mid] <= t) lo = mid;
        else hi = mid;
    }
    double w = (t - x[lo]) / (x[hi] - x[lo]);
    return y[lo] + w * (y[hi] - y[lo]);
}
