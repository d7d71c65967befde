/* Encoder private state: none (a memoryless quantiser); one dummy member keeps the struct legal C99. */
#ifndef ENCODER_MODEL_STATE_H
#define ENCODER_MODEL_STATE_H

typedef struct ModelState {
    double unused;
} ModelState;

#endif
