/*
 * model.c -- FlexLink1DOF: horizontal single flexible link with a tip mass, a geared DC
 * motor with stick/slip Coulomb friction and a unilateral spring-damper environment
 * (paper 2, Feliu-Talegon et al., ISA Transactions 2019, Sec. 2, eqs. (3)-(23)).
 * Method, tolerances and limits: METHOD.md.
 *
 * State y = (theta_m, dtheta_m, theta_l, dtheta_l).
 *   Motor (3), link side:  J ddtheta_m = tau - v dtheta_m - Gamma_coul * mode - Gamma_c
 *   Coupling (6):          Gamma_c = c (theta_m - theta_l)
 *   Link (5):              m l^2 ddtheta_l + v0 l^2 dtheta_l = Gamma_c + l F_l
 *   Environment (11)-(13), unilateral: delta = side (theta_l - theta_c),
 *                          F_l = -side * max(0, K l delta + v l ddelta/dt) while delta > 0
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "numerics/friction.h"
#include "model.h"
#include "numerics/ode.h"

#define MAX_EVENTS_PER_STEP 10000

enum { EV_FRICTION = 0, EV_CONTACT, EV_FORCE, EV_REGION_LO, EV_REGION_HI, N_EVENTS };

typedef struct Plant {
    const ModelState *s;
    double l, ml2_inv, c, v0l2, J_inv, v, coulomb, breakaway, tau;
    double theta_c, side, K, venv;
    bool env, moving, friction_on, in_contact, force_active, interpolate;
    int32_t mode, region;
    int64_t n_rhs;
} Plant;

/* Stiffness and damping of the environment at penetration delta in the current region. */
static void impedance(const Plant *p, double delta, double *K, double *v) {
    const ModelState *s = p->s;
    const int n = s->n_rows;
    if (n == 0) {
        *K = p->K;
        *v = p->venv;
        return;
    }
    const int r = p->region;
    if (r <= 0) {
        *K = s->imp_K[0];
        *v = s->imp_v[0];
    } else if (r >= n || !p->interpolate) {
        *K = s->imp_K[r - 1];
        *v = s->imp_v[r - 1];
    } else {
        const double w = (delta - s->imp_delta[r - 1]) / (s->imp_delta[r] - s->imp_delta[r - 1]);
        *K = s->imp_K[r - 1] + w * (s->imp_K[r] - s->imp_K[r - 1]);
        *v = s->imp_v[r - 1] + w * (s->imp_v[r] - s->imp_v[r - 1]);
    }
}

/* Unclipped contact force magnitude K l delta + v l ddelta at state y. */
static double raw_force(const Plant *p, const double *y) {
    const double delta = p->side * (y[Y_THL] - p->theta_c);
    const double ddelta = p->side * y[Y_DTHL];
    double K, v;
    impedance(p, delta, &K, &v);
    return p->l * (K * delta + v * ddelta);
}

static int32_t region_of(const ModelState *s, double delta) {
    int32_t r = 0;
    while (r < s->n_rows && s->imp_delta[r] <= delta) ++r;
    return r;
}

static void rhs(void *ctx, double t, const double *y, double *dy) {
    Plant *p = (Plant *)ctx;
    (void)t;
    ++p->n_rhs;
    const double Gc = p->c * (y[Y_THM] - y[Y_THL]);
    double lF = 0.0;
    if (p->in_contact && p->force_active) lF = -p->side * p->l * raw_force(p, y);
    dy[Y_THL] = y[Y_DTHL];
    dy[Y_DTHL] = (Gc + lF - p->v0l2 * y[Y_DTHL]) * p->ml2_inv;
    if (p->moving) {
        const double fr = p->friction_on ? p->coulomb * (double)p->mode : 0.0;
        dy[Y_THM] = y[Y_DTHM];
        dy[Y_DTHM] = (p->tau - p->v * y[Y_DTHM] - fr - Gc) * p->J_inv;
    } else {
        dy[Y_THM] = 0.0;
        dy[Y_DTHM] = 0.0;
    }
}

static void events(void *ctx, double t, const double *y, double *g) {
    const Plant *p = (const Plant *)ctx;
    const ModelState *s = p->s;
    (void)t;
    g[EV_FRICTION] = p->friction_on ? flx_friction_switch(p->mode, y[Y_DTHM],
                                                         p->tau - p->c * (y[Y_THM] - y[Y_THL]),
                                                         p->breakaway)
                                    : 1.0;
    g[EV_CONTACT] = 1.0;
    g[EV_FORCE] = 1.0;
    g[EV_REGION_LO] = 1.0;
    g[EV_REGION_HI] = 1.0;
    if (!p->env) return;
    const double delta = p->side * (y[Y_THL] - p->theta_c);
    g[EV_CONTACT] = p->in_contact ? delta : -delta;
    if (!p->in_contact) return;
    const double f = raw_force(p, y);
    g[EV_FORCE] = p->force_active ? f : -f;
    if (s->n_rows > 0) {
        if (p->region >= 1) g[EV_REGION_LO] = delta - s->imp_delta[p->region - 1];
        if (p->region < s->n_rows) g[EV_REGION_HI] = s->imp_delta[p->region] - delta;
    }
}

static void load_plant(const ModelData *d, Plant *p) {
    const ModelState *s = &d->state;
    const double l = d->f64[F_l];
    p->s = s;
    p->l = l;
    p->ml2_inv = 1.0 / (d->f64[F_m] * l * l);
    p->c = d->f64[F_c];
    p->v0l2 = d->f64[F_v0] * l * l;
    p->J_inv = 1.0 / d->f64[F_J];
    p->v = d->f64[F_v];
    p->coulomb = d->f64[F_Gamma_coul];
    p->breakaway = s->breakaway;
    p->tau = d->f64[F_tau];
    p->theta_c = d->f64[F_theta_c];
    p->side = (double)d->i32[I_contact_side];
    p->K = d->f64[F_K_env];
    p->venv = d->f64[F_v_env];
    p->env = d->b[B_env_enabled];
    p->interpolate = d->i32[I_impedance_mode] == 0;
    p->friction_on = s->friction_on;
    p->mode = s->mode;
    p->moving = !d->b[B_motors_locked] && !(s->friction_on && s->mode == FLX_STUCK);
    p->in_contact = s->in_contact;
    p->force_active = s->force_active;
    p->region = s->region;
    p->n_rhs = 0;
}

static void store_modes(const Plant *p, ModelState *s) {
    s->mode = p->mode;
    s->in_contact = p->in_contact;
    s->force_active = p->force_active;
    s->region = p->region;
}

static void compute_outputs(ModelData *d) {
    const ModelState *s = &d->state;
    const double *y = s->y;
    Plant p;
    load_plant(d, &p);
    d->f64[F_theta_m] = y[Y_THM];
    d->f64[F_dtheta_m] = y[Y_DTHM];
    d->f64[F_theta_l] = y[Y_THL];
    d->f64[F_dtheta_l] = y[Y_DTHL];
    d->f64[F_Gamma_c] = p.c * (y[Y_THM] - y[Y_THL]);
    double F = 0.0;
    if (s->in_contact && s->force_active) {
        F = raw_force(&p, y);
        if (F < 0.0) F = 0.0; /* numerically just past the clipping root */
    }
    d->f64[F_F_contact] = F;
    d->f64[F_tip_y] = p.l * y[Y_THL];
    d->b[B_in_contact] = s->in_contact;
    d->i32[I_contact_count] = s->contact_count;
    d->b[B_stuck] = s->friction_on && s->mode == FLX_STUCK;
}

/* Re-evaluate the friction mode of the motor at rest against the (possibly new) input. */
static void settle_mode_at_rest(ModelInstance *inst, ModelData *d) {
    ModelState *s = &d->state;
    if (!s->friction_on) return;
    if (!(s->mode == FLX_STUCK || s->y[Y_DTHM] == 0.0)) return;
    const double net = d->f64[F_tau] - d->f64[F_c] * (s->y[Y_THM] - s->y[Y_THL]);
    const int32_t m = flx_friction_mode_at_rest(net, s->breakaway);
    if (m != s->mode) {
        if (m == FLX_STUCK) s->y[Y_DTHM] = 0.0;
        flx_log_info(inst, "t = %.12g: motor %s (|tau - Gamma_c| = %g, breakaway %g)", d->time,
                     m == FLX_STUCK ? "sticks" : "breaks away", fabs(net), s->breakaway);
        s->mode = m;
    }
}

/* Parse "G1 K1 v1; G2 K2 v2; ..." into breakpoints delta_i = G_i / (K_i l^2). */
static ModelStatus parse_impedance_table(ModelInstance *inst, ModelData *d) {
    ModelState *s = &d->state;
    const char *text = d->str[S_impedance_table];
    const double l = d->f64[F_l];
    static const char *format =
        "expected rows 'Gamma_c K v' (three numbers: N.m > 0, N/m > 0, N.s/m >= 0, separated by "
        "spaces) separated by ';', e.g. '0.067 6.60 0.16; 0.076 7.34 0.17' (paper 2 Table 3)";
    s->n_rows = 0;
    const char *p = text;
    int row = 0;
    while (*p) {
        const char *end = strchr(p, ';');
        const size_t len = end ? (size_t)(end - p) : strlen(p);
        char buf[256];
        ++row;
        if (len >= sizeof buf) {
            flx_log_error(inst, "FlexLink1DOF.impedance_table row %d is too long: %s", row, format);
            return MODEL_ERROR;
        }
        memcpy(buf, p, len);
        buf[len] = '\0';
        /* blank row (e.g. after a trailing ';') is skipped */
        const char *q = buf;
        while (*q == ' ' || *q == '\t' || *q == '\n' || *q == '\r') ++q;
        if (*q != '\0') {
            double v3[3];
            char *cur = buf;
            for (int k = 0; k < 3; ++k) {
                char *stop;
                v3[k] = strtod(cur, &stop);
                if (stop == cur || !isfinite(v3[k])) {
                    flx_log_error(inst,
                                  "FlexLink1DOF.impedance_table row %d ('%s') is malformed: "
                                  "number %d is missing or not finite; %s",
                                  row, buf, k + 1, format);
                    return MODEL_ERROR;
                }
                cur = stop;
            }
            while (*cur == ' ' || *cur == '\t' || *cur == '\n' || *cur == '\r') ++cur;
            if (*cur != '\0') {
                flx_log_error(inst,
                              "FlexLink1DOF.impedance_table row %d ('%s') has more than three "
                              "numbers or trailing text '%s'; %s",
                              row, buf, cur, format);
                return MODEL_ERROR;
            }
            if (!(v3[0] > 0.0) || !(v3[1] > 0.0) || !(v3[2] >= 0.0)) {
                flx_log_error(inst,
                              "FlexLink1DOF.impedance_table row %d ('%s'): Gamma_c = %g, K = %g, "
                              "v = %g out of range; %s",
                              row, buf, v3[0], v3[1], v3[2], format);
                return MODEL_ERROR;
            }
            if (s->n_rows >= IMPEDANCE_MAX_ROWS) {
                flx_log_error(inst, "FlexLink1DOF.impedance_table has more than %d rows",
                              IMPEDANCE_MAX_ROWS);
                return MODEL_ERROR;
            }
            const int n = s->n_rows;
            const double delta = v3[0] / (v3[1] * l * l);
            if (n > 0 && !(delta > s->imp_delta[n - 1])) {
                flx_log_error(inst,
                              "FlexLink1DOF.impedance_table row %d ('%s'): its steady-state "
                              "penetration Gamma_c/(K l^2) = %g rad must exceed the previous "
                              "row's %g rad (rows sorted by increasing penetration); %s",
                              row, buf, delta, s->imp_delta[n - 1], format);
                return MODEL_ERROR;
            }
            s->imp_delta[n] = delta;
            s->imp_K[n] = v3[1];
            s->imp_v[n] = v3[2];
            s->n_rows = n + 1;
        }
        if (!end) break;
        p = end + 1;
    }
    return MODEL_OK;
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    ModelState *s = &d->state;
    memset(s, 0, sizeof *s);
    if (d->i32[I_contact_side] != 1 && d->i32[I_contact_side] != -1) {
        flx_log_error(inst, "FlexLink1DOF.contact_side = %d: expected +1 or -1",
                      (int)d->i32[I_contact_side]);
        return MODEL_ERROR;
    }
    if (parse_impedance_table(inst, d) != MODEL_OK) return MODEL_ERROR;
    const double th0 = d->f64[F_theta_m0];
    s->y[Y_THM] = th0;
    s->y[Y_THL] = th0; /* undeformed link at rest */
    const double rtol = d->f64[F_rtol];
    for (int i = 0; i < Y_N; ++i) s->atol[i] = rtol;
    s->h = 0.0;
    s->breakaway = d->f64[F_breakaway_ratio] * d->f64[F_Gamma_coul];
    s->friction_on = !d->b[B_motors_locked] && d->f64[F_Gamma_coul] > 0.0;
    s->mode = FLX_STUCK;
    settle_mode_at_rest(inst, d);
    if (!s->friction_on) s->mode = FLX_SLIP_POS; /* irrelevant without friction */
    if (d->b[B_env_enabled]) {
        const double delta = (double)d->i32[I_contact_side] * (th0 - d->f64[F_theta_c]);
        if (delta > 0.0) {
            Plant p;
            s->in_contact = true;
            s->contact_count = 1;
            s->region = region_of(s, delta);
            load_plant(d, &p);
            s->force_active = raw_force(&p, s->y) > 0.0;
        }
    }
    compute_outputs(d);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ModelData *d = flx_data(inst);
    ModelState *s = &d->state;
    const double t_end = d->time + h;
    double t = d->time;
    Plant p;
    FlxOdeStats stats = {0, 0, 0, 0};
    settle_mode_at_rest(inst, d);
    load_plant(d, &p);
    const FlxOdeProblem prob = flx_ode_problem(Y_N, N_EVENTS, rhs, events, &p, d->f64[F_rtol],
                                               s->atol, d->f64[F_max_substep]);
    int n_events = 0;
    ModelStatus status = MODEL_OK;
    for (;;) {
        int which = -1;
        const FlxOdeResult r = flx_ode_advance(&prob, &t, t_end, s->y, &s->h, &which, &stats);
        if (r == FLX_ODE_DONE) break;
        if (r != FLX_ODE_EVENT) {
            flx_log_error(inst,
                          "FlexLink1DOF: the integrator %s at t = %.12g s (step %g s, rtol %g): "
                          "the state is not finite or the dynamics too stiff for the tolerances; "
                          "check K_env, v_env and the impedance table",
                          r == FLX_ODE_STEP_TOO_SMALL ? "could not find a finite step"
                                                      : "exceeded its step limit",
                          t, s->h, prob.rtol);
            status = MODEL_ERROR;
            break;
        }
        if (++n_events > MAX_EVENTS_PER_STEP) {
            flx_log_error(inst,
                          "FlexLink1DOF: more than %d stick/slip or contact events in the step "
                          "from t = %.12g by %g s (expected a finite number; Zeno behaviour)",
                          MAX_EVENTS_PER_STEP, d->time, h);
            status = MODEL_ERROR;
            break;
        }
        const double delta = p.side * (s->y[Y_THL] - p.theta_c);
        switch (which) {
        case EV_FRICTION: {
            const double net = p.tau - p.c * (s->y[Y_THM] - s->y[Y_THL]);
            const int32_t m = flx_friction_after_event(p.mode, net, p.breakaway);
            if (p.mode != FLX_STUCK) s->y[Y_DTHM] = 0.0; /* velocity root: exactly at rest */
            flx_log_info(inst, "t = %.12g: motor %s (|tau - Gamma_c| = %g, breakaway %g)", t,
                         m == FLX_STUCK ? "sticks"
                                        : (p.mode == FLX_STUCK ? "breaks away" : "reverses"),
                         fabs(net), p.breakaway);
            p.mode = m;
            p.moving = !d->b[B_motors_locked] && m != FLX_STUCK;
            break;
        }
        case EV_CONTACT:
            if (p.in_contact) {
                p.in_contact = false;
                p.force_active = false;
                flx_log_info(inst, "t = %.12g: contact ends", t);
            } else {
                p.in_contact = true;
                p.region = region_of(s, delta);
                p.force_active = raw_force(&p, s->y) >= 0.0;
                ++s->contact_count;
                flx_log_info(inst, "t = %.12g: contact %d begins (tip rate %g rad/s)", t,
                             (int)s->contact_count, s->y[Y_DTHL]);
            }
            break;
        case EV_FORCE:
            p.force_active = !p.force_active;
            break;
        default: /* impedance region boundary */
            p.region = region_of(s, delta);
            break;
        }
        store_modes(&p, s);
    }
    s->n_rhs += p.n_rhs;
    s->n_steps += stats.n_accepted;
    s->n_rejected += stats.n_rejected;
    s->n_events += stats.n_events;
    if (status != MODEL_OK) return status;
    store_modes(&p, s);
    compute_outputs(d);
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    (void)inst; /* no output depends directly on an input */
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
