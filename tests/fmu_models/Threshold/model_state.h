/* Threshold keeps no private state: level is a discrete output. */
#ifndef THRESHOLD_MODEL_STATE_H
#define THRESHOLD_MODEL_STATE_H

typedef struct ModelState {
    int unused;
} ModelState;

#endif
