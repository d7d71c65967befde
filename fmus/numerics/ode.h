/*
 * ode.h -- adaptive Dormand-Prince 5(4) integrator with dense output and event
 * location, shared by the plant FMUs (FlexLink2DOF, FlexLink1DOF).
 *
 * Design constraints (see fmus/models/FlexLink2DOF/METHOD.md):
 *   - no allocation: all work arrays live on the stack, dimension <= FLX_ODE_MAX_N;
 *   - the only state carried between calls is the proposed step size, which the caller
 *     keeps in its plain-old-data ModelState (so FMU get/set state and reset are exact);
 *   - never returns a non-finite state: a non-finite stage is treated as a rejected step,
 *     and repeated rejection down to a tiny step returns FLX_ODE_STEP_TOO_SMALL.
 *
 * Event convention: the model supplies n_events switching functions g_j(t, y) that are
 * >= 0 while the current mode is valid. An event j occurs in an accepted step when
 * g_j < 0 at the end of the step (the start of every step is taken as inside the mode,
 * so a function that sits exactly on zero right after a mode switch does not re-fire).
 * The earliest such root is located on the dense output by the Illinois variant of
 * regula falsi to within `t_tol` seconds; the integrator returns the state at the
 * root's far side (g_j <= 0, i.e. the new mode's side), so the caller switches mode
 * and calls flx_ode_advance() again. Sign changes that enter and leave the negative
 * region within one accepted step are not seen: bound the step with h_max.
 */
#ifndef FLX_ODE_H
#define FLX_ODE_H

#define FLX_ODE_MAX_N 8
#define FLX_ODE_MAX_EVENTS 16

/* Right-hand side dy/dt = f(t, y). */
typedef void (*FlxOdeRhs)(void *ctx, double t, const double *y, double *dydt);
/* Switching functions g[0..n_events-1] at (t, y). */
typedef void (*FlxOdeEvents)(void *ctx, double t, const double *y, double *g);

typedef struct FlxOdeProblem {
    int n;              /* state dimension, 1..FLX_ODE_MAX_N */
    int n_events;       /* number of switching functions, 0..FLX_ODE_MAX_EVENTS */
    FlxOdeRhs f;
    FlxOdeEvents g;     /* may be NULL when n_events == 0 */
    void *ctx;
    double rtol;        /* relative tolerance (> 0) */
    const double *atol; /* n absolute tolerances (> 0) */
    double h_max;       /* largest step (> 0) */
    double t_tol;       /* event time tolerance [s] */
    long max_steps;     /* accepted + rejected steps allowed in one call */
} FlxOdeProblem;

/* A problem with the defaults both plants use: event times to 1e-12 s, at most 200000 steps
 * per call (a bound on the work of one communication step, not an accuracy setting). */
static inline FlxOdeProblem flx_ode_problem(int n, int n_events, FlxOdeRhs f, FlxOdeEvents g,
                                            void *ctx, double rtol, const double *atol,
                                            double h_max) {
    FlxOdeProblem p;
    p.n = n;
    p.n_events = n_events;
    p.f = f;
    p.g = g;
    p.ctx = ctx;
    p.rtol = rtol;
    p.atol = atol;
    p.h_max = h_max;
    p.t_tol = 1e-12;
    p.max_steps = 200000;
    return p;
}

typedef enum FlxOdeResult {
    FLX_ODE_DONE = 0,           /* reached t_end */
    FLX_ODE_EVENT = 1,          /* stopped at an event (see *which) */
    FLX_ODE_STEP_TOO_SMALL = 2, /* step size underflow (non-finite or too stiff) */
    FLX_ODE_TOO_MANY_STEPS = 3  /* max_steps exceeded */
} FlxOdeResult;

typedef struct FlxOdeStats {
    long n_rhs;      /* right-hand-side evaluations */
    long n_accepted; /* accepted steps */
    long n_rejected; /* rejected steps */
    long n_events;   /* events located */
} FlxOdeStats;

/*
 * Integrate from *t to t_end (> *t) with the right-hand side frozen in its current mode.
 * On entry *h is the proposed step (<= 0: choose one); on return it is the proposal for the
 * next call (not shortened by the final step's clipping to t_end). y is updated in place.
 * On FLX_ODE_EVENT, *t is the event time (< t_end or == t_end), *which the index of the
 * switching function. stats may be NULL.
 */
FlxOdeResult flx_ode_advance(const FlxOdeProblem *p, double *t, double t_end, double *y,
                             double *h, int *which, FlxOdeStats *stats);

#endif /* FLX_ODE_H */
