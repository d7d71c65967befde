/* MotorAmplifier private state (plain old data; copied bit for bit by FMU get/set state). */
#ifndef MOTOR_AMPLIFIER_MODEL_STATE_H
#define MOTOR_AMPLIFIER_MODEL_STATE_H

typedef struct ModelState {
    double q_lag; /* output of the current-loop lag [V] (used when current_lag > 0) */
} ModelState;

#endif
