/*
 * model.c -- FlexLink2DOF: 2-DOF single flexible link with a tip payload under gravity
 * (paper 1, Feliu-Talegon & Feliu-Batlle, IEEE TCST 2021, Sec. III, eqs. (1)-(6)),
 * azimuth and attitude joints driven by geared DC motors with viscous friction and
 * stick/slip Coulomb friction. Method, tolerances and limits: METHOD.md.
 *
 * State y = (phi1, phi2, dphi1, dphi2, theta1, theta2, dtheta1, dtheta2).
 * Link (1)-(3):
 *   ddphi1 = 2 tan(phi2) dphi1 dphi2 + Ka mu1
 *   ddphi2 = -Kg cos(phi2) - sin(phi2) cos(phi2) dphi1^2 + Ka mu2
 *   mu1 = sin(theta1 - phi1) cos(theta2) / cos(phi2)
 *   mu2 = cos(phi2) sin(theta2) - cos(theta1 - phi1) sin(phi2) cos(theta2)
 *   Kg = g / l, Ka = kappa / (m_t l^2)
 * Coupling torques (5):  G1 = kappa sin(theta1 - phi1) cos(theta2) cos(phi2) = kappa mu1 cos^2(phi2)
 *                        G2 = kappa (cos(phi2) sin(theta2) - cos(theta1 - phi1) cos(theta2) sin(phi2))
 *                           = kappa mu2
 * Motors (6), link side: J_i ddtheta_i = tau_i - v_i dtheta_i - Gamma_nlc_i * mode_i - G_i
 * Kelvin-Voigt link damping (time constant td): mu -> mu + td dmu/dt, G -> G + td dG/dt.
 */
#include <math.h>
#include <string.h>

#include "numerics/friction.h"
#include "model.h"
#include "numerics/ode.h"

#define VERTICAL_LIMIT (1.5707963267948966 - 0.1) /* pi/2 - 0.1, paper 1 Remark 1 */
#define MAX_EVENTS_PER_STEP 10000

enum { EV_PHI2 = 0, EV_THETA2, EV_FRICTION1, EV_FRICTION2, N_EVENTS };

/* Everything the right-hand side needs, gathered once per doStep. */
typedef struct Plant {
    double kappa, Ka, Kg, td;
    double tau[2], J_inv[2], v[2], coulomb[2], breakaway[2];
    int32_t mode[2];
    bool moving[2];      /* motor integrates its equation (not locked, not stuck) */
    bool friction_on[2];
    int64_t n_rhs;
} Plant;

/* Trigonometric functions of the state, computed once per evaluation. */
typedef struct Trig {
    double s12, c12; /* sin, cos of theta1 - phi1 */
    double st2, ct2; /* sin, cos of theta2 */
    double sp2, cp2; /* sin, cos of phi2 */
} Trig;

static void trig_of(const double *y, Trig *c) {
    const double d = y[Y_TH1] - y[Y_PHI1];
    c->s12 = sin(d);
    c->c12 = cos(d);
    c->st2 = sin(y[Y_TH2]);
    c->ct2 = cos(y[Y_TH2]);
    c->sp2 = sin(y[Y_PHI2]);
    c->cp2 = cos(y[Y_PHI2]);
}

/* Link terms at state y: Ka * (mu + td dmu/dt) into acc[0..1], coupling torques (5)
 * (+ td dG/dt) into G[0..1]. */
static void link_terms(const Plant *p, const double *y, const Trig *c, double acc[2],
                       double G[2]) {
    const double s12 = c->s12, c12 = c->c12, st2 = c->st2, ct2 = c->ct2, sp2 = c->sp2,
                 cp2 = c->cp2;
    const double icp = 1.0 / cp2;
    double mu1 = s12 * ct2 * icp;
    double mu2 = cp2 * st2 - c12 * sp2 * ct2;
    double G1 = p->kappa * s12 * ct2 * cp2;
    double G2 = p->kappa * mu2;
    if (p->td > 0.0) {
        /* chain rule: d/dt of mu1, mu2, G1 (G2 = kappa mu2) */
        const double w = y[Y_DTH1] - y[Y_DPHI1];
        const double dth2 = y[Y_DTH2], dph2 = y[Y_DPHI2];
        const double dmu1 = (c12 * w * ct2 - s12 * st2 * dth2) * icp + mu1 * sp2 * icp * dph2;
        const double dmu2 = -sp2 * dph2 * st2 + cp2 * ct2 * dth2 + s12 * w * sp2 * ct2 -
                            c12 * cp2 * dph2 * ct2 + c12 * sp2 * st2 * dth2;
        const double dG1 = p->kappa * (c12 * w * ct2 * cp2 - s12 * st2 * dth2 * cp2 -
                                       s12 * ct2 * sp2 * dph2);
        G1 += p->td * dG1;
        G2 += p->td * p->kappa * dmu2;
        mu1 += p->td * dmu1;
        mu2 += p->td * dmu2;
    }
    acc[0] = p->Ka * mu1;
    acc[1] = p->Ka * mu2;
    G[0] = G1;
    G[1] = G2;
}

/* Coupling torques only (for friction decisions and outputs). */
static void coupling(const Plant *p, const double *y, double G[2]) {
    Trig c;
    double acc[2];
    trig_of(y, &c);
    link_terms(p, y, &c, acc, G);
}

static void rhs(void *ctx, double t, const double *y, double *dy) {
    Plant *p = (Plant *)ctx;
    Trig c;
    double acc[2], G[2];
    (void)t;
    ++p->n_rhs;
    trig_of(y, &c);
    link_terms(p, y, &c, acc, G);
    const double sp2 = c.sp2, cp2 = c.cp2;
    const double w1 = y[Y_DPHI1], w2 = y[Y_DPHI2];
    dy[Y_PHI1] = w1;
    dy[Y_PHI2] = w2;
    dy[Y_DPHI1] = 2.0 * (sp2 / cp2) * w1 * w2 + acc[0];
    dy[Y_DPHI2] = -p->Kg * cp2 - sp2 * cp2 * w1 * w1 + acc[1];
    for (int i = 0; i < 2; ++i) {
        if (p->moving[i]) {
            const double dth = y[Y_DTH1 + i];
            const double fr = p->friction_on[i] ? p->coulomb[i] * (double)p->mode[i] : 0.0;
            dy[Y_TH1 + i] = dth;
            dy[Y_DTH1 + i] = (p->tau[i] - p->v[i] * dth - fr - G[i]) * p->J_inv[i];
        } else {
            dy[Y_TH1 + i] = 0.0;
            dy[Y_DTH1 + i] = 0.0;
        }
    }
}

static void events(void *ctx, double t, const double *y, double *g) {
    const Plant *p = (const Plant *)ctx;
    (void)t;
    const double L2 = VERTICAL_LIMIT * VERTICAL_LIMIT;
    g[EV_PHI2] = L2 - y[Y_PHI2] * y[Y_PHI2];
    g[EV_THETA2] = L2 - y[Y_TH2] * y[Y_TH2];
    double G[2] = {0.0, 0.0};
    if ((p->friction_on[0] && p->mode[0] == FLX_STUCK) ||
        (p->friction_on[1] && p->mode[1] == FLX_STUCK)) {
        coupling(p, y, G);
    }
    for (int i = 0; i < 2; ++i) {
        g[EV_FRICTION1 + i] =
            p->friction_on[i] ? flx_friction_switch(p->mode[i], y[Y_DTH1 + i], p->tau[i] - G[i],
                                                    p->breakaway[i])
                              : 1.0;
    }
}

static void load_plant(const ModelData *d, Plant *p) {
    const ModelState *s = &d->state;
    const bool locked = d->b[B_motors_locked];
    p->kappa = d->f64[F_kappa];
    p->Ka = s->Ka;
    p->Kg = s->Kg;
    p->td = d->f64[F_link_damping];
    p->tau[0] = d->f64[F_tau1];
    p->tau[1] = d->f64[F_tau2];
    p->J_inv[0] = 1.0 / d->f64[F_J1];
    p->J_inv[1] = 1.0 / d->f64[F_J2];
    p->v[0] = d->f64[F_v1];
    p->v[1] = d->f64[F_v2];
    p->coulomb[0] = d->f64[F_Gamma_nlc1];
    p->coulomb[1] = d->f64[F_Gamma_nlc2];
    for (int i = 0; i < 2; ++i) {
        p->breakaway[i] = s->breakaway[i];
        p->mode[i] = s->mode[i];
        p->friction_on[i] = s->friction_on[i];
        p->moving[i] = !locked && !(s->friction_on[i] && s->mode[i] == FLX_STUCK);
    }
    p->n_rhs = 0;
}

static void store_modes(const Plant *p, ModelState *s) {
    s->mode[0] = p->mode[0];
    s->mode[1] = p->mode[1];
}

static void compute_outputs(ModelData *d) {
    const ModelState *s = &d->state;
    const double *y = s->y;
    const double l = d->f64[F_l];
    Plant p;
    double G[2];
    load_plant(d, &p);
    coupling(&p, y, G);
    d->f64[F_phi1] = y[Y_PHI1];
    d->f64[F_phi2] = y[Y_PHI2];
    d->f64[F_dphi1] = y[Y_DPHI1];
    d->f64[F_dphi2] = y[Y_DPHI2];
    d->f64[F_theta1] = y[Y_TH1];
    d->f64[F_theta2] = y[Y_TH2];
    d->f64[F_dtheta1] = y[Y_DTH1];
    d->f64[F_dtheta2] = y[Y_DTH2];
    d->f64[F_Gamma_coup1] = G[0];
    d->f64[F_Gamma_coup2] = G[1];
    const double cp2 = cos(y[Y_PHI2]);
    d->f64[F_tip_x] = l * cp2 * cos(y[Y_PHI1]);
    d->f64[F_tip_y] = l * cp2 * sin(y[Y_PHI1]);
    d->f64[F_tip_z] = l * sin(y[Y_PHI2]);
    d->b[B_stuck1] = s->friction_on[0] && s->mode[0] == FLX_STUCK;
    d->b[B_stuck2] = s->friction_on[1] && s->mode[1] == FLX_STUCK;
}

/* Re-evaluate the friction mode of motors at rest against the (possibly new) inputs. */
static void settle_modes_at_rest(ModelInstance *inst, ModelData *d) {
    ModelState *s = &d->state;
    Plant p;
    double G[2];
    bool any = false;
    for (int i = 0; i < 2; ++i) {
        any |= s->friction_on[i] && (s->mode[i] == FLX_STUCK || s->y[Y_DTH1 + i] == 0.0);
    }
    if (!any) return;
    load_plant(d, &p);
    coupling(&p, s->y, G);
    for (int i = 0; i < 2; ++i) {
        if (!s->friction_on[i]) continue;
        const bool at_rest = s->mode[i] == FLX_STUCK || s->y[Y_DTH1 + i] == 0.0;
        if (!at_rest) continue;
        const int32_t m = flx_friction_mode_at_rest(p.tau[i] - G[i], s->breakaway[i]);
        if (m != s->mode[i]) {
            if (m == FLX_STUCK) s->y[Y_DTH1 + i] = 0.0;
            flx_log_info(inst, "t = %.12g: motor %d %s (|tau - Gamma_coup| = %g, breakaway %g)",
                         d->time, i + 1, m == FLX_STUCK ? "sticks" : "breaks away",
                         fabs(p.tau[i] - G[i]), s->breakaway[i]);
            s->mode[i] = m;
        }
    }
}

static ModelStatus vertical_error(ModelInstance *inst, const char *what, double value, double t) {
    flx_log_error(inst,
                  "FlexLink2DOF reached the vertical configuration at t = %.9g s: |%s| = %.9g rad "
                  ">= pi/2 - 0.1 = %.9g rad (the model (1)-(3) is singular at cos(phi2) = 0, "
                  "paper 1 Remark 1); keep |phi2| and |theta2| below pi/2 - 0.1",
                  t, what, fabs(value), VERTICAL_LIMIT);
    return MODEL_ERROR;
}

/* phi2 with Ka sin(theta2 - phi2) = Kg cos(phi2), the static equilibrium of the tip for a
 * fixed motor attitude theta2 (paper 1, text after (45)). Newton from the explicit
 * approximation phi2 = theta2 - asin((Kg/Ka) cos(theta2)). */
static bool equilibrium_phi2(double Ka, double Kg, double th2, double *phi2) {
    double r = (Kg / Ka) * cos(th2);
    if (r > 1.0) r = 1.0;
    double ph = th2 - asin(r);
    for (int it = 0; it < 100; ++it) {
        const double f = Ka * sin(th2 - ph) - Kg * cos(ph);
        const double df = -Ka * cos(th2 - ph) + Kg * sin(ph);
        if (!(df < 0.0)) return false; /* no stable equilibrium branch */
        const double step = f / df;
        ph -= step;
        if (!isfinite(ph)) return false;
        if (fabs(step) < 1e-15) break;
    }
    const double res = Ka * sin(th2 - ph) - Kg * cos(ph);
    if (!(fabs(res) <= 1e-9 * (Ka + Kg))) return false;
    *phi2 = ph;
    return true;
}

ModelStatus model_initialize(ModelInstance *inst) {
    ModelData *d = flx_data(inst);
    ModelState *s = &d->state;
    const double l = d->f64[F_l], m_t = d->f64[F_m_t], kappa = d->f64[F_kappa];
    memset(s, 0, sizeof *s);
    s->Ka = kappa / (m_t * l * l);
    s->Kg = d->f64[F_g] / l;
    double th1 = d->f64[F_theta1_0], th2 = d->f64[F_theta2_0];
    double ph1 = d->f64[F_phi1_0], ph2 = d->f64[F_phi2_0];
    const bool from_tip = d->b[B_equilibrium_from_tip];
    if (from_tip) {
        /* static equilibrium of (1)-(3) with the tip at rest at (phi1_0, phi2_0): theta1 = phi1,
         * Ka sin(theta2 - phi2) = Kg cos(phi2) (paper 1, the line after (43)) */
        const double ratio = s->Kg / s->Ka * cos(ph2);
        if (!(fabs(ratio) <= 1.0)) {
            flx_log_error(inst,
                          "FlexLink2DOF: no static equilibrium with the tip at phi2_0 = %g rad: "
                          "expected (Kg/Ka) cos(phi2_0) <= 1, got %g (Ka = kappa/(m_t l^2) = %g, "
                          "Kg = g/l = %g); stiffen the link or lighten the payload",
                          ph2, ratio, s->Ka, s->Kg);
            return MODEL_ERROR;
        }
        th1 = ph1;
        th2 = ph2 + asin(ratio);
    }
    if (!(fabs(th2) < VERTICAL_LIMIT)) {
        return vertical_error(inst, from_tip ? "theta2 (equilibrium of phi2_0)" : "theta2_0", th2, d->time);
    }
    if (!from_tip && d->b[B_start_at_equilibrium]) {
        ph1 = th1;
        if (!equilibrium_phi2(s->Ka, s->Kg, th2, &ph2)) {
            flx_log_error(inst,
                          "FlexLink2DOF: no static equilibrium of the tip for theta2_0 = %g rad: "
                          "expected Ka = kappa/(m_t l^2) = %g > Kg = g/l = %g and a solution of "
                          "Ka sin(theta2_0 - phi2) = Kg cos(phi2); set start_at_equilibrium = false "
                          "and give phi1_0, phi2_0",
                          th2, s->Ka, s->Kg);
            return MODEL_ERROR;
        }
    }
    if (!(fabs(ph2) < VERTICAL_LIMIT)) {
        return vertical_error(inst, (!from_tip && d->b[B_start_at_equilibrium]) ? "phi2 (equilibrium)" : "phi2_0",
                              ph2, d->time);
    }
    s->y[Y_PHI1] = ph1;
    s->y[Y_PHI2] = ph2;
    s->y[Y_TH1] = th1;
    s->y[Y_TH2] = th2;
    const double rtol = d->f64[F_rtol];
    for (int i = 0; i < Y_N; ++i) s->atol[i] = rtol; /* 1 rad and 1 rad/s scales */
    s->h = 0.0;
    const bool locked = d->b[B_motors_locked];
    s->breakaway[0] = d->f64[F_breakaway_ratio1] * d->f64[F_Gamma_nlc1];
    s->breakaway[1] = d->f64[F_breakaway_ratio2] * d->f64[F_Gamma_nlc2];
    s->friction_on[0] = !locked && d->f64[F_Gamma_nlc1] > 0.0;
    s->friction_on[1] = !locked && d->f64[F_Gamma_nlc2] > 0.0;
    s->mode[0] = s->mode[1] = FLX_STUCK;
    settle_modes_at_rest(inst, d); /* at rest: stuck unless the net torque exceeds breakaway */
    for (int i = 0; i < 2; ++i) {
        if (!s->friction_on[i]) s->mode[i] = FLX_SLIP_POS; /* irrelevant without friction */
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
    settle_modes_at_rest(inst, d);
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
                          "FlexLink2DOF: the integrator %s at t = %.12g s (step %g s, rtol %g): "
                          "the state is not finite or the dynamics too stiff for the tolerances; "
                          "check the parameters (phi2 = %g, theta2 = %g rad)",
                          r == FLX_ODE_STEP_TOO_SMALL ? "could not find a finite step"
                                                      : "exceeded its step limit",
                          t, s->h, prob.rtol, s->y[Y_PHI2], s->y[Y_TH2]);
            status = MODEL_ERROR;
            break;
        }
        if (which == EV_PHI2) {
            status = vertical_error(inst, "phi2", s->y[Y_PHI2], t);
            break;
        }
        if (which == EV_THETA2) {
            status = vertical_error(inst, "theta2", s->y[Y_TH2], t);
            break;
        }
        if (++n_events > MAX_EVENTS_PER_STEP) {
            flx_log_error(inst,
                          "FlexLink2DOF: more than %d stick/slip events in the step from t = %.12g "
                          "by %g s (expected a finite number; Zeno behaviour)",
                          MAX_EVENTS_PER_STEP, d->time, h);
            status = MODEL_ERROR;
            break;
        }
        /* friction event of motor i: the far side of the root is in the new mode */
        const int i = which - EV_FRICTION1;
        double G[2];
        coupling(&p, s->y, G);
        const double net = p.tau[i] - G[i];
        const int32_t m = flx_friction_after_event(p.mode[i], net, p.breakaway[i]);
        if (p.mode[i] != FLX_STUCK) s->y[Y_DTH1 + i] = 0.0; /* velocity root: exactly at rest */
        flx_log_info(inst, "t = %.12g: motor %d %s (|tau - Gamma_coup| = %g, breakaway %g)", t,
                     i + 1,
                     m == FLX_STUCK ? "sticks"
                                    : (p.mode[i] == FLX_STUCK ? "breaks away" : "reverses"),
                     fabs(net), p.breakaway[i]);
        p.mode[i] = m;
        p.moving[i] = !d->b[B_motors_locked] && m != FLX_STUCK;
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
