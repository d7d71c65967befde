/* Stair private state: the index k of the next multiple k * period the counter steps at. */
#ifndef STAIR_MODEL_STATE_H
#define STAIR_MODEL_STATE_H

typedef struct ModelState {
    double next_k;
} ModelState;

#endif
