/* model_state.h -- FlexLink1DOF private state (plain old data, copied bit for bit by
 * FMU get/set state). See METHOD.md. */
#ifndef FLX_MODEL_STATE_H
#define FLX_MODEL_STATE_H

#include <stdbool.h>
#include <stdint.h>

/* indices into ModelState.y */
enum { Y_THM = 0, Y_DTHM, Y_THL, Y_DTHL, Y_N };

#define IMPEDANCE_MAX_ROWS 32

typedef struct ModelState {
    double y[Y_N];        /* theta_m, dtheta_m, theta_l, dtheta_l */
    double h;             /* integrator step-size proposal carried between doSteps */
    int32_t mode;         /* friction mode: +1 / -1 slipping, 0 stuck */
    bool friction_on;     /* Gamma_coul > 0 and motor not locked */
    bool in_contact;      /* penetration delta > 0 */
    bool force_active;    /* in contact and K l delta + v l ddelta > 0 (else the force is clipped to 0) */
    int32_t region;       /* impedance-table region: number of breakpoints <= delta */
    int32_t contact_count;
    double breakaway;     /* breakaway_ratio * Gamma_coul */
    double atol[Y_N];
    /* impedance table parsed at initialization: penetration breakpoints and K, v per row */
    int32_t n_rows;       /* 0: constant K_env, v_env */
    double imp_delta[IMPEDANCE_MAX_ROWS], imp_K[IMPEDANCE_MAX_ROWS], imp_v[IMPEDANCE_MAX_ROWS];
    /* counters (diagnostics) */
    int64_t n_rhs, n_steps, n_rejected, n_events;
} ModelState;

#endif /* FLX_MODEL_STATE_H */
