/*
 * friction.h -- Coulomb friction with stick and slip as discrete modes (events), shared by
 * the plant FMUs. A motor is in one of three modes:
 *   FLX_SLIP_POS (+1) / FLX_SLIP_NEG (-1): sliding, friction torque = Gamma_coul * mode
 *                                           (the sign is the mode, not sign(velocity), so the
 *                                           right-hand side is smooth between events);
 *   FLX_STUCK (0): velocity exactly 0, angle constant, friction balances the net torque
 *                  while |net| <= breakaway.
 * "net" is the torque on the motor without friction and viscous terms at zero velocity:
 * tau - Gamma_coupling.
 *
 * Switching functions (>= 0 while the mode holds, see numerics/ode.h):
 *   slipping: mode * dtheta            (root: the velocity reaches zero)
 *   stuck:    breakaway^2 - net^2      (root: |net| reaches the breakaway torque)
 */
#ifndef FLX_FRICTION_H
#define FLX_FRICTION_H

#include <stdint.h>

#define FLX_STUCK 0
#define FLX_SLIP_POS 1
#define FLX_SLIP_NEG (-1)

/* Mode of a motor at rest under the net torque `net`: stuck if |net| <= breakaway, else
 * slipping in the direction of the net torque. */
int32_t flx_friction_mode_at_rest(double net, double breakaway);

/* Switching function of the current mode. */
double flx_friction_switch(int32_t mode, double dtheta, double net, double breakaway);

/* New mode after the switching function of `mode` reached zero, at rest (dtheta = 0):
 * from slipping: stuck if |net| <= breakaway, else slipping in the direction of net
 * (velocity reversal); from stuck: slipping in the direction of net. */
int32_t flx_friction_after_event(int32_t mode, double net, double breakaway);

#endif /* FLX_FRICTION_H */
