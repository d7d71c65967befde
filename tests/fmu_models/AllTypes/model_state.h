/* AllTypes private state: none. */
#ifndef ALLTYPES_MODEL_STATE_H
#define ALLTYPES_MODEL_STATE_H

typedef struct ModelState {
    double unused;
} ModelState;

#endif
