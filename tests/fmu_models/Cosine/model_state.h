/* Cosine private state: none. */
#ifndef COSINE_MODEL_STATE_H
#define COSINE_MODEL_STATE_H

typedef struct ModelState {
    double unused;
} ModelState;

#endif
