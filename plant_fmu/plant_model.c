/* The geared servo with Coulomb stick-slip on the load: the C twin of
 * plant_fmu/model.py (StickSlipServo), function by function.
 *
 * x' = A0 x + B u + e_J (tau_d + tau_f), e_J = [0, 1/J_L, 0, 0]      (Eq. 36, T_c sgn(x2))
 * Slip with sign s: tau_f = -s T_c (affine, exact flow). Stuck (x2 = 0): the load is held
 * while |F| = |K_G x3 + tau_d| <= T_c, tau_f = -F. Events inside a step are located on
 * the exact solution (zero speed; break-away |F(t)| = T_c), not rounded to the step.
 */
#include "plant_model.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define EDGE_RTOL 1e-12
#define NOISE 2.0
#define EPS DBL_EPSILON

const char *const plant_parameter_names[6] = {"J_m", "B_m", "N_G", "K_G", "J_L", "T_c"};

/* model.SERVO_RANGES (in the order of plant_parameter_names) and SERVO_UNITS */
static const double range_lo[6] = {1e-9, 0.0, 1e-2, 1e-2, 1e-9, 0.0};
static const double range_hi[6] = {1e3, 1e3, 1e5, 1e12, 1e5, 1e5};
static const char *const units[6] = {" kg.m2", " N.m.s/rad", "", " N.m/rad", " kg.m2", " N.m"};

/* validate_servo_parameters */
static int check_parameters(const double par[6], char *msg, size_t len)
{
    for (int i = 0; i < 6; i++) {
        const char *name = plant_parameter_names[i];
        double f = par[i];
        if (!isfinite(f)) {
            snprintf(msg, len, "parameter %s must be finite, got %.17g", name, f);
            return PLANT_BAD_VALUE;
        }
        int nonneg = i == 1 || i == 5;
        if (nonneg ? f < 0.0 : f <= 0.0) {
            snprintf(msg, len, "parameter %s must be %s, got %.17g", name, nonneg ? ">= 0" : "> 0", f);
            return PLANT_BAD_VALUE;
        }
        if (!(range_lo[i] <= f && f <= range_hi[i])) {   /* model.check_range */
            snprintf(msg, len, "parameter %s = %.17g is outside [%g, %g]%s, the range a servo parameter may take",
                     name, f, range_lo[i], range_hi[i], units[i]);
            return PLANT_BAD_VALUE;
        }
    }
    return PLANT_OK;
}

static void context(char *buf, size_t len, double u, double tau_d, double h, const double *x)
{
    snprintf(buf, len, "u = %.17g, tau_d = %.17g, h = %.17g, x = [%.17g, %.17g, %.17g, %.17g]",
             u, tau_d, h, x[0], x[1], x[2], x[3]);
}

/* StickSlipServo._edge_tol, with Fsig the stuck segment's modal F(t) */
static double edge_tol(const plant_model *p, double x3, double tau_d, const flow_signal *Fsig)
{
    double terms = fabs(Fsig->p0);
    for (int k = 0; k < Fsig->nex; k++) terms += hypot(Fsig->ex[k].cr, Fsig->ex[k].ci);
    double a = EDGE_RTOL * (p->T_c + fabs(tau_d) + p->K_G * fabs(x3));
    double b = NOISE * EPS * terms;
    return a > b ? a : b;
}

static void F_signal(const plant_model *p, double x3, double x4, double u, double tau_d, flow_signal *g)
{
    double x0[2] = {x3, x4}, v[1] = {u};
    flow_map_signal(&p->F_map, x0, v, tau_d, g);
}

/* StickSlipServo._decide: the mode at zero speed and the start order (0: stuck). */
static int decide(const plant_model *p, double x3, double x4, double u, double tau_d, int *start)
{
    flow_signal Fsig;
    double T_c = p->T_c;
    double F = p->K_G * x3 + tau_d;
    double aF = fabs(F);
    F_signal(p, x3, x4, u, tau_d, &Fsig);
    double tol = edge_tol(p, x3, tau_d, &Fsig);
    int s = F > 0.0 ? PLANT_SLIP_POS : PLANT_SLIP_NEG;
    if (aF > T_c + tol) { *start = 1; return s; }
    if (aF >= T_c - tol && s * p->K_G * x4 / p->N_G > tol * p->w_stuck) { *start = 2; return s; }
    *start = 0;
    return PLANT_STUCK;
}

static int set_tables(plant_model *p, double h)
{
    if (p->h_tab == h) return 0;
    if (flow_transition(&p->slip, h, p->P, p->Gm) || flow_transition(&p->stuck, h, p->Ps, p->Gs)) return -1;
    p->h_tab = h;
    return 0;
}

/* StickSlipServo._propagate; tab = 1: the tables of the step size, else computed for t */
static int propagate(const plant_model *p, int mode, const double *x, double t, double u, double tau_d,
                     int tab, double *out)
{
    double Pb[16], Gb[8];
    const double *P = p->P, *Gm = p->Gm, *Ps = p->Ps, *Gs = p->Gs;
    if (!tab) {
        if (mode == PLANT_STUCK) {
            if (flow_transition(&p->stuck, t, Pb, Gb)) return -1;
            Ps = Pb;
            Gs = Gb;
        } else {
            if (flow_transition(&p->slip, t, Pb, Gb)) return -1;
            P = Pb;
            Gm = Gb;
        }
    }
    double x1 = x[0], x2 = x[1], x3 = x[2], x4 = x[3];
    if (mode == PLANT_STUCK) {
        out[0] = x1;
        out[1] = 0.0;
        out[2] = Ps[0] * x3 + Ps[1] * x4 + Gs[0] * u;
        out[3] = Ps[2] * x3 + Ps[3] * x4 + Gs[1] * u;
        return 0;
    }
    double w = tau_d - mode * p->T_c;
    for (int i = 0; i < 4; i++)
        out[i] = P[4 * i] * x1 + P[4 * i + 1] * x2 + P[4 * i + 2] * x3 + P[4 * i + 3] * x4
                 + Gm[2 * i] * u + Gm[2 * i + 1] * w;
    return 0;
}

int plant_init(plant_model *p, const double par[6], const double x0[4], double u0, double tau_d0,
               char *msg, size_t len)
{
    int rc = check_parameters(par, msg, len);
    if (rc) return rc;
    memset(p, 0, sizeof *p);
    p->J_m = par[0]; p->B_m = par[1]; p->N_G = par[2]; p->K_G = par[3]; p->J_L = par[4]; p->T_c = par[5];
    /* servo_matrices; inputs v = (u, tau_d + tau_f) through G = [B, e_f] */
    double A0[16] = {0.0, 1.0, 0.0, 0.0,
                     0.0, 0.0, p->K_G / p->J_L, 0.0,
                     0.0, -1.0, 0.0, 1.0 / p->N_G,
                     0.0, 0.0, -p->K_G / (p->J_m * p->N_G), -p->B_m / p->J_m};
    double G[8] = {0.0, 0.0, 0.0, 1.0 / p->J_L, 0.0, 0.0, 1.0 / p->J_m, 0.0};
    double Asub[9], Gsub[6], Ast[4], Bst[2];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) Asub[3 * i + j] = A0[4 * (i + 1) + j + 1];
        Gsub[2 * i] = G[2 * (i + 1)];
        Gsub[2 * i + 1] = G[2 * (i + 1) + 1];
    }
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 2; j++) Ast[2 * i + j] = A0[4 * (i + 2) + j + 2];
        Bst[i] = G[2 * (i + 2)];
    }
    flow_affine slip_sub;
    double apos[3] = {1.0, 0.0, 0.0}, aneg[3] = {-1.0, 0.0, 0.0}, aF[2] = {p->K_G, 0.0};
    if (flow_affine_init(&p->slip, 4, 2, A0, G) || flow_affine_init(&slip_sub, 3, 2, Asub, Gsub)
        || flow_affine_init(&p->stuck, 2, 1, Ast, Bst)) {
        snprintf(msg, len, "servo parameters not supported: the matrices overflow");
        return PLANT_BAD_VALUE;
    }
    if (flow_map_init(&p->x2_pos, &slip_sub, apos) || flow_map_init(&p->x2_neg, &slip_sub, aneg)
        || flow_map_init(&p->F_map, &p->stuck, aF)) {
        snprintf(msg, len, "servo parameters J_m = %.17g, B_m = %.17g, N_G = %.17g, K_G = %.17g, "
                 "J_L = %.17g, T_c = %.17g not supported: modal form unavailable (the system is "
                 "(nearly) defective)", par[0], par[1], par[2], par[3], par[4], par[5]);
        return PLANT_BAD_VALUE;
    }
    p->w_stuck = sqrt(p->K_G / (p->N_G * p->N_G * p->J_m));
    p->h_tab = NAN;
    /* reset(x0, u0, tau_d0) */
    for (int i = 0; i < 4; i++)
        if (!isfinite(x0[i])) {
            snprintf(msg, len, "state x%d must be finite, got %.17g", i + 1, x0[i]);
            return PLANT_BAD_VALUE;
        }
    if (!isfinite(u0)) { snprintf(msg, len, "u must be finite, got %.17g", u0); return PLANT_BAD_VALUE; }
    if (!isfinite(tau_d0)) { snprintf(msg, len, "tau_d must be finite, got %.17g", tau_d0); return PLANT_BAD_VALUE; }
    int mode, start;
    if (p->T_c == 0.0) mode = x0[1] >= 0.0 ? PLANT_SLIP_POS : PLANT_SLIP_NEG;
    else if (x0[1] > 0.0) mode = PLANT_SLIP_POS;
    else if (x0[1] < 0.0) mode = PLANT_SLIP_NEG;
    else mode = decide(p, x0[2], x0[3], u0, tau_d0, &start);
    memcpy(p->s.x, x0, sizeof p->s.x);
    p->s.mode = mode;
    p->s.u = u0;
    p->s.tau_d = tau_d0;
    return PLANT_OK;
}

int plant_check_state(const plant_model *p, const plant_state *s, char *msg, size_t len)
{
    for (int i = 0; i < 4; i++)
        if (!isfinite(s->x[i])) {
            snprintf(msg, len, "state x%d must be finite, got %.17g", i + 1, s->x[i]);
            return PLANT_BAD_VALUE;
        }
    if (s->mode != PLANT_STUCK && s->mode != PLANT_SLIP_POS && s->mode != PLANT_SLIP_NEG) {
        snprintf(msg, len, "plant state mode must be -1, 0 or 1, got %d", s->mode);
        return PLANT_BAD_VALUE;
    }
    if (s->mode == PLANT_STUCK && (s->x[1] != 0.0 || p->T_c == 0.0)) {
        snprintf(msg, len, "plant state: stuck mode needs x2 == 0 and T_c > 0 (x2 = %.17g)", s->x[1]);
        return PLANT_BAD_VALUE;
    }
    if (s->mode != PLANT_STUCK && s->mode * s->x[1] < 0.0) {
        snprintf(msg, len, "plant state: slip mode %d contradicts x2 = %.17g", s->mode, s->x[1]);
        return PLANT_BAD_VALUE;
    }
    if (!isfinite(s->u) || !isfinite(s->tau_d)) {
        snprintf(msg, len, "plant state u and tau_d must be finite, got %.17g and %.17g", s->u, s->tau_d);
        return PLANT_BAD_VALUE;
    }
    return PLANT_OK;
}

void plant_outputs(const plant_model *p, double out[5], int *stuck)
{
    const double *x = p->s.x;
    for (int i = 0; i < 4; i++) out[i] = x[i];
    if (p->s.mode == PLANT_STUCK) {
        out[4] = 0.0 - (p->K_G * x[2] + p->s.tau_d);
        *stuck = 1;
    } else {
        out[4] = 0.0 - p->s.mode * p->T_c;
        *stuck = 0;
    }
}

/* StickSlipServo._next_event: 0 with found and t_ev set, or -1 (search budget or overflow). */
static int next_event(const plant_model *p, int mode, int start, const double *x, double u, double tau_d,
                      double t_end, int *budget, int *found, double *t_ev)
{
    flow_chain ch;
    *found = 0;
    if (mode == PLANT_STUCK) {
        flow_signal Fsig;
        F_signal(p, x[2], x[3], u, tau_d, &Fsig);
        double edge = p->T_c + 2.0 * edge_tol(p, x[2], tau_d, &Fsig);
        double lo, hi;
        flow_bounds(&Fsig, 0.0, t_end, &lo, &hi);
        if (hi < edge && lo > -edge) return 0;
        for (int k = 0; k < 2; k++) {
            double s = k == 0 ? 1.0 : -1.0;
            int f;
            double t;
            flow_scaled(&Fsig, -s, edge, &ch.d[0]);
            flow_chain_build(&ch);
            int rc = flow_first_root(&ch, t_end, 0, *budget, &f, &t);
            *budget -= ch.nodes;
            if (rc) return -1;
            if (f && (!*found || t < *t_ev)) {
                *found = 1;
                *t_ev = t;
                t_end = t;
            }
        }
        return 0;
    }
    const flow_map *smap = mode == PLANT_SLIP_POS ? &p->x2_pos : &p->x2_neg;
    double x0[3] = {x[1], x[2], x[3]}, v[2] = {u, tau_d - mode * p->T_c};
    flow_map_signal(smap, x0, v, 0.0, &ch.d[0]);
    flow_chain_build(&ch);
    int rc = flow_first_root(&ch, t_end, start, *budget, found, t_ev);
    *budget -= ch.nodes;
    return rc;
}

static int all_finite(const double *x) { return isfinite(x[0] + x[1] + x[2] + x[3]); }

static int overflow(double u, double tau_d, double h, const double *x, char *msg, size_t len)
{
    char c[400];
    context(c, sizeof c, u, tau_d, h, x);
    snprintf(msg, len, "the plant state overflows in this step (%s); state unchanged", c);
    return PLANT_STEP_ERROR;
}

/* StickSlipServo._general_step: -1 search failure, PLANT_STEP_ERROR chattering, 0 ok */
static int general_step(plant_model *p, int *pmode, double *x, double u, double tau_d, double h,
                        char *msg, size_t len)
{
    int mode = *pmode, start = 0;
    double x_start[4];
    memcpy(x_start, x, sizeof x_start);
    p->last_events = 0;
    if (x[1] == 0.0) {
        mode = decide(p, x[2], x[3], u, tau_d, &start);
        if (mode != p->s.mode) p->last_events = 1;
    }
    int budget = PLANT_MAX_SEARCH_NODES_PER_STEP;
    int n_located = 0;
    double tau = 0.0;
    for (;;) {
        double rem = n_located ? h - tau : h;
        int found;
        double t_ev;
        if (next_event(p, mode, start, x, u, tau_d, rem, &budget, &found, &t_ev)) return -1;
        double xn[4];
        if (!found) {
            if (propagate(p, mode, x, rem, u, tau_d, !n_located, xn)) return -1;
            memcpy(x, xn, sizeof xn);
            break;
        }
        if (propagate(p, mode, x, t_ev, u, tau_d, 0, xn)) return -1;
        memcpy(x, xn, sizeof xn);
        x[1] = 0.0;
        tau += t_ev;
        mode = decide(p, x[2], x[3], u, tau_d, &start);
        p->last_events++;
        n_located++;
        if (n_located > PLANT_MAX_EVENTS_PER_STEP) {
            char c[400];
            context(c, sizeof c, u, tau_d, h, x_start);
            snprintf(msg, len, "more than %d friction events in one step (chattering) (%s); state unchanged",
                     PLANT_MAX_EVENTS_PER_STEP, c);
            return PLANT_STEP_ERROR;
        }
        if (t_ev >= rem) break;
    }
    *pmode = mode;
    return 0;
}

int plant_step(plant_model *p, double u, double tau_d, double h, char *msg, size_t len)
{
    if (p->h_tab != h) {
        if (!isfinite(h)) { snprintf(msg, len, "step size h must be finite, got %.17g", h); return PLANT_BAD_VALUE; }
        if (!(h > 0.0)) { snprintf(msg, len, "step size h must be > 0, got %.17g", h); return PLANT_BAD_VALUE; }
        if (h > PLANT_MAX_STEP_SIZE) {
            snprintf(msg, len, "step size h must be <= MAX_STEP_SIZE = %g s (the exact propagation loses "
                     "accuracy beyond), got %.17g; use shorter steps", PLANT_MAX_STEP_SIZE, h);
            return PLANT_BAD_VALUE;
        }
        if (set_tables(p, h)) return overflow(u, tau_d, h, p->s.x, msg, len);
    }
    if (!isfinite(u)) { snprintf(msg, len, "input u must be finite, got %.17g", u); return PLANT_BAD_VALUE; }
    if (!isfinite(tau_d)) { snprintf(msg, len, "input tau_d must be finite, got %.17g", tau_d); return PLANT_BAD_VALUE; }
    const double *x = p->s.x;
    int mode = p->s.mode;
    double T_c = p->T_c;
    double xn[4];
    p->last_events = 0;
    if (T_c == 0.0) {                      /* linear plant: no events */
        propagate(p, mode, x, h, u, tau_d, 1, xn);
        if (!all_finite(xn)) return overflow(u, tau_d, h, x, msg, len);
        if (mode * xn[1] < 0.0) p->s.mode = -mode;
        memcpy(p->s.x, xn, sizeof xn);
        p->s.u = u;
        p->s.tau_d = tau_d;
        return PLANT_OK;
    }
    /* hot path: no friction event, proven by the cheap modal bounds */
    if (x[1] != 0.0) {
        double x0[3] = {x[1], x[2], x[3]}, v[2] = {u, tau_d - mode * T_c}, lo, hi;
        flow_map_quick_bounds(&p->x2_pos, x0, v, 0.0, h, &lo, &hi);
        if ((mode > 0 ? lo : -hi) > 0.0) {
            propagate(p, mode, x, h, u, tau_d, 1, xn);
            if (!all_finite(xn)) return overflow(u, tau_d, h, x, msg, len);
            if (mode * xn[1] < 0.0) xn[1] = 0.0;
            memcpy(p->s.x, xn, sizeof xn);
            p->s.u = u;
            p->s.tau_d = tau_d;
            return PLANT_OK;
        }
    } else if (fabs(p->K_G * x[2] + tau_d) < T_c) {
        double x0[2] = {x[2], x[3]}, v[1] = {u}, lo, hi;
        flow_map_quick_bounds(&p->F_map, x0, v, tau_d, h, &lo, &hi);
        if (-T_c < lo && hi < T_c) {
            propagate(p, PLANT_STUCK, x, h, u, tau_d, 1, xn);
            if (!isfinite(xn[0] + xn[2] + xn[3])) return overflow(u, tau_d, h, x, msg, len);
            memcpy(p->s.x, xn, sizeof xn);
            p->s.mode = PLANT_STUCK;
            p->s.u = u;
            p->s.tau_d = tau_d;
            return PLANT_OK;
        }
    }
    memcpy(xn, x, sizeof xn);
    int rc = general_step(p, &mode, xn, u, tau_d, h, msg, len);
    if (rc == -1) {
        char c[400];
        context(c, sizeof c, u, tau_d, h, p->s.x);
        snprintf(msg, len, "a friction event of this step could not be located (search budget of %d "
                 "intervals exhausted or the signal overflows) (%s); state unchanged",
                 PLANT_MAX_SEARCH_NODES_PER_STEP, c);
        return PLANT_STEP_ERROR;
    }
    if (rc) return rc;
    if (!all_finite(xn)) return overflow(u, tau_d, h, p->s.x, msg, len);
    if (mode != PLANT_STUCK && mode * xn[1] < 0.0) xn[1] = 0.0;
    memcpy(p->s.x, xn, sizeof xn);
    p->s.mode = mode;
    p->s.u = u;
    p->s.tau_d = tau_d;
    return PLANT_OK;
}

size_t plant_model_size(void) { return sizeof(plant_model); }
