/* model_state.h -- FlexLink2DOF private state (plain old data, copied bit for bit by
 * FMU get/set state). See METHOD.md. */
#ifndef FLX_MODEL_STATE_H
#define FLX_MODEL_STATE_H

#include <stdbool.h>
#include <stdint.h>

/* indices into ModelState.y */
enum { Y_PHI1 = 0, Y_PHI2, Y_DPHI1, Y_DPHI2, Y_TH1, Y_TH2, Y_DTH1, Y_DTH2, Y_N };

typedef struct ModelState {
    double y[Y_N];        /* phi1, phi2, dphi1, dphi2, theta1, theta2, dtheta1, dtheta2 */
    double h;             /* integrator step-size proposal carried between doSteps */
    int32_t mode[2];      /* friction mode per motor: +1 / -1 slipping, 0 stuck */
    bool friction_on[2];  /* Gamma_nlc > 0 and motors not locked */
    /* derived at initialization */
    double Ka, Kg;        /* kappa / (m_t l^2), g / l */
    double breakaway[2];  /* breakaway_ratio * Gamma_nlc */
    double atol[Y_N];     /* absolute tolerances */
    /* counters (diagnostics; part of the state so reruns stay identical) */
    int64_t n_rhs, n_steps, n_rejected, n_events;
} ModelState;

#endif /* FLX_MODEL_STATE_H */
