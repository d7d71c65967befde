/* StateSpace private state: none (the states x are variables). */
#ifndef STATESPACE_MODEL_STATE_H
#define STATESPACE_MODEL_STATE_H

typedef struct ModelState {
    double unused;
} ModelState;

#endif
