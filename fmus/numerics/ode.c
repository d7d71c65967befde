/*
 * ode.c -- Dormand-Prince 5(4) with the 4th-order continuous extension of Hairer,
 * Norsett & Wanner ("Solving ODEs I", sec. II.5/II.6, code DOPRI5), error-per-step
 * control in the RMS norm, Illinois root location on the dense output.
 * See ode.h for the contract.
 */
#include "ode.h"

#include <float.h>
#include <math.h>

/* Butcher tableau of DOPRI5 (Dormand & Prince 1980). */
static const double c2 = 1.0 / 5.0, c3 = 3.0 / 10.0, c4 = 4.0 / 5.0, c5 = 8.0 / 9.0;
static const double a21 = 1.0 / 5.0;
static const double a31 = 3.0 / 40.0, a32 = 9.0 / 40.0;
static const double a41 = 44.0 / 45.0, a42 = -56.0 / 15.0, a43 = 32.0 / 9.0;
static const double a51 = 19372.0 / 6561.0, a52 = -25360.0 / 2187.0, a53 = 64448.0 / 6561.0,
                    a54 = -212.0 / 729.0;
static const double a61 = 9017.0 / 3168.0, a62 = -355.0 / 33.0, a63 = 46732.0 / 5247.0,
                    a64 = 49.0 / 176.0, a65 = -5103.0 / 18656.0;
static const double a71 = 35.0 / 384.0, a73 = 500.0 / 1113.0, a74 = 125.0 / 192.0,
                    a75 = -2187.0 / 6784.0, a76 = 11.0 / 84.0;
/* error coefficients: 5th-order minus embedded 4th-order weights */
static const double e1 = 71.0 / 57600.0, e3 = -71.0 / 16695.0, e4 = 71.0 / 1920.0,
                    e5 = -17253.0 / 339200.0, e6 = 22.0 / 525.0, e7 = -1.0 / 40.0;
/* dense output coefficients (Hairer's contd5) */
static const double d1 = -12715105075.0 / 11282082432.0, d3 = 87487479700.0 / 32700410799.0,
                    d4 = -10690763975.0 / 1880347072.0, d5 = 701980252875.0 / 199316789632.0,
                    d6 = -1453857185.0 / 822651844.0, d7 = 69997945.0 / 29380423.0;

typedef struct Dense {
    int n;
    double r1[FLX_ODE_MAX_N], r2[FLX_ODE_MAX_N], r3[FLX_ODE_MAX_N], r4[FLX_ODE_MAX_N],
        r5[FLX_ODE_MAX_N];
} Dense;

static void dense_eval(const Dense *d, double th, double *out) {
    const double th1 = 1.0 - th;
    for (int i = 0; i < d->n; ++i) {
        out[i] = d->r1[i] + th * (d->r2[i] + th1 * (d->r3[i] + th * (d->r4[i] + th1 * d->r5[i])));
    }
}

/* Locate the root of switching function j in (0, 1] of the step (unit step fraction),
 * given g_j(start) = ga and g_j(end) = gb < 0. Returns the fraction on the negative side. */
static double locate_root(const FlxOdeProblem *p, const Dense *d, double t0, double h, int j,
                          double ga, double gb, FlxOdeStats *stats) {
    double ta = 0.0, tb = 1.0;
    double y[FLX_ODE_MAX_N], g[FLX_ODE_MAX_EVENTS];
    int side = 0; /* Illinois: which end was kept last time */
    const double frac_tol = p->t_tol / h;
    for (int it = 0; it < 200 && (tb - ta) > frac_tol; ++it) {
        double tm;
        if (ga > 0.0) {
            tm = tb - gb * (tb - ta) / (gb - ga); /* regula falsi */
            /* keep the iterate strictly inside and away from the ends */
            const double lo = ta + 0.5 * frac_tol, hi = tb - 0.5 * frac_tol;
            if (!(tm > lo)) tm = lo;
            if (!(tm < hi)) tm = hi;
            if (!(tm > ta && tm < tb)) tm = 0.5 * (ta + tb);
        } else {
            tm = 0.5 * (ta + tb); /* start value on the boundary: bisect */
        }
        dense_eval(d, tm, y);
        p->g(p->ctx, t0 + tm * h, y, g);
        const double gm = g[j];
        if (gm < 0.0) {
            tb = tm;
            gb = gm;
            if (side == -1) ga *= 0.5;
            side = -1;
        } else {
            ta = tm;
            ga = gm;
            if (side == +1) gb *= 0.5;
            side = +1;
        }
    }
    if (stats) ++stats->n_events;
    return tb;
}

FlxOdeResult flx_ode_advance(const FlxOdeProblem *p, double *t, double t_end, double *y,
                             double *h, int *which, FlxOdeStats *stats) {
    const int n = p->n;
    double k1[FLX_ODE_MAX_N], k2[FLX_ODE_MAX_N], k3[FLX_ODE_MAX_N], k4[FLX_ODE_MAX_N],
        k5[FLX_ODE_MAX_N], k6[FLX_ODE_MAX_N], k7[FLX_ODE_MAX_N];
    double yt[FLX_ODE_MAX_N], ynew[FLX_ODE_MAX_N];
    double gend[FLX_ODE_MAX_EVENTS], gstart[FLX_ODE_MAX_EVENTS];
    double tc = *t;
    double hc = *h;
    long steps = 0;
    int reject_streak = 0;

    if (!(hc > 0.0)) hc = 1e-4;
    if (hc > p->h_max) hc = p->h_max;

    p->f(p->ctx, tc, y, k1);
    if (stats) ++stats->n_rhs;

    while (tc < t_end) {
        if (++steps > p->max_steps) {
            *t = tc;
            *h = hc;
            return FLX_ODE_TOO_MANY_STEPS;
        }
        const double hmin = 16.0 * DBL_EPSILON * (fabs(tc) + fabs(t_end)) + 1e-15;
        if (hc < hmin) {
            *t = tc;
            *h = hc;
            return FLX_ODE_STEP_TOO_SMALL;
        }
        /* clip the last step to t_end; keep the proposal hc for the next call */
        double hs = hc;
        int last = 0;
        if (tc + 1.01 * hs >= t_end) {
            hs = t_end - tc;
            last = 1;
        }

        for (int i = 0; i < n; ++i) yt[i] = y[i] + hs * a21 * k1[i];
        p->f(p->ctx, tc + c2 * hs, yt, k2);
        for (int i = 0; i < n; ++i) yt[i] = y[i] + hs * (a31 * k1[i] + a32 * k2[i]);
        p->f(p->ctx, tc + c3 * hs, yt, k3);
        for (int i = 0; i < n; ++i) yt[i] = y[i] + hs * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
        p->f(p->ctx, tc + c4 * hs, yt, k4);
        for (int i = 0; i < n; ++i)
            yt[i] = y[i] + hs * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
        p->f(p->ctx, tc + c5 * hs, yt, k5);
        for (int i = 0; i < n; ++i)
            yt[i] = y[i] +
                    hs * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] + a65 * k5[i]);
        p->f(p->ctx, tc + hs, yt, k6);
        for (int i = 0; i < n; ++i)
            ynew[i] = y[i] +
                      hs * (a71 * k1[i] + a73 * k3[i] + a74 * k4[i] + a75 * k5[i] + a76 * k6[i]);
        p->f(p->ctx, tc + hs, ynew, k7);
        if (stats) stats->n_rhs += 6;

        double err = 0.0;
        for (int i = 0; i < n; ++i) {
            const double ei = hs * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] +
                                    e6 * k6[i] + e7 * k7[i]);
            const double ay = fabs(y[i]), an = fabs(ynew[i]);
            const double sk = p->atol[i] + p->rtol * (ay > an ? ay : an);
            const double q = ei / sk;
            err += q * q;
        }
        err = sqrt(err / n);

        if (!(err <= 1.0)) { /* rejected (also NaN / Inf) */
            if (stats) ++stats->n_rejected;
            double fac = isfinite(err) ? 0.9 * pow(err, -0.2) : 0.1;
            if (fac < 0.1) fac = 0.1;
            if (++reject_streak > 1 && fac > 0.5) fac = 0.5;
            hc = hs * fac;
            continue;
        }
        reject_streak = 0;
        if (stats) ++stats->n_accepted;

        /* step-size proposal for the next step */
        double fac = (err > 1e-10) ? 0.9 * pow(err, -0.2) : 10.0;
        if (fac > 10.0) fac = 10.0;
        if (fac < 0.2) fac = 0.2;
        double hnext = hs * fac;
        if (hnext > p->h_max) hnext = p->h_max;
        /* a clipped final step says nothing bad about hc; do not shrink the proposal */
        /* (the growth cap hides the optimum after a short clipped step: keep the old proposal) */
        if (last && hs < hc && hnext < hc && fac >= 10.0) hnext = hc;

        /* events at the end of the accepted step */
        int fired = -1;
        double th_first = 2.0;
        if (p->n_events > 0) {
            p->g(p->ctx, tc + hs, ynew, gend);
            int any = 0;
            for (int j = 0; j < p->n_events; ++j) any |= (gend[j] < 0.0);
            if (any) {
                Dense d;
                d.n = n;
                for (int i = 0; i < n; ++i) {
                    const double dy = ynew[i] - y[i];
                    const double bspl = hs * k1[i] - dy;
                    d.r1[i] = y[i];
                    d.r2[i] = dy;
                    d.r3[i] = bspl;
                    d.r4[i] = dy - hs * k7[i] - bspl;
                    d.r5[i] = hs * (d1 * k1[i] + d3 * k3[i] + d4 * k4[i] + d5 * k5[i] +
                                    d6 * k6[i] + d7 * k7[i]);
                }
                p->g(p->ctx, tc, y, gstart);
                for (int j = 0; j < p->n_events; ++j) {
                    if (gend[j] < 0.0) {
                        const double th = locate_root(p, &d, tc, hs, j, gstart[j], gend[j], stats);
                        if (th < th_first) {
                            th_first = th;
                            fired = j;
                        }
                    }
                }
                if (fired >= 0) {
                    if (th_first >= 1.0) {
                        for (int i = 0; i < n; ++i) y[i] = ynew[i];
                        *t = last ? t_end : tc + hs;
                    } else {
                        dense_eval(&d, th_first, y);
                        *t = tc + th_first * hs;
                    }
                    *h = hs > hnext ? hnext : hs;
                    if (*h < 1e-6 * p->h_max) *h = 1e-6 * p->h_max; /* restart not too small */
                    *which = fired;
                    return FLX_ODE_EVENT;
                }
            }
        }

        for (int i = 0; i < n; ++i) {
            y[i] = ynew[i];
            k1[i] = k7[i]; /* FSAL */
        }
        tc = last ? t_end : tc + hs;
        hc = hnext;
    }
    *t = tc;
    *h = hc;
    return FLX_ODE_DONE;
}
