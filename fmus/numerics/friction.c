/* friction.c -- stick/slip mode logic; see friction.h. */
#include "friction.h"

int32_t flx_friction_mode_at_rest(double net, double breakaway) {
    if (net > breakaway) return FLX_SLIP_POS;
    if (net < -breakaway) return FLX_SLIP_NEG;
    return FLX_STUCK;
}

double flx_friction_switch(int32_t mode, double dtheta, double net, double breakaway) {
    if (mode == FLX_STUCK) return breakaway * breakaway - net * net;
    return (double)mode * dtheta;
}

int32_t flx_friction_after_event(int32_t mode, double net, double breakaway) {
    if (mode == FLX_STUCK) return net >= 0.0 ? FLX_SLIP_POS : FLX_SLIP_NEG;
    return flx_friction_mode_at_rest(net, breakaway);
}
