/* Passthrough has no state of its own (y = u). */
#ifndef PASSTHROUGH_MODEL_STATE_H
#define PASSTHROUGH_MODEL_STATE_H

typedef struct ModelState {
    int unused; /* C99 forbids empty structs */
} ModelState;

#endif
