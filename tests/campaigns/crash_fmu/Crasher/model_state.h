/* Crasher has no state of its own. */
#ifndef CRASHER_MODEL_STATE_H
#define CRASHER_MODEL_STATE_H

typedef struct ModelState {
    int unused; /* C99 forbids empty structs */
} ModelState;

#endif
