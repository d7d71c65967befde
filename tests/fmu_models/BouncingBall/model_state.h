/* BouncingBall private state: whether the ball came to rest on the floor. */
#ifndef BOUNCINGBALL_MODEL_STATE_H
#define BOUNCINGBALL_MODEL_STATE_H

#include <stdbool.h>

typedef struct ModelState {
    bool resting;
} ModelState;

#endif
