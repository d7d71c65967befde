/* Gain private state: none. */
#ifndef GAIN_MODEL_STATE_H
#define GAIN_MODEL_STATE_H

typedef struct ModelState {
    double unused;
} ModelState;

#endif
