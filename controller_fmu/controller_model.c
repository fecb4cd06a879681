/* The compensator of Eq. (37)-(38) (Fig. 11), stepped exactly: the C twin of
 * controller_fmu/model.py, function by function.
 *
 * phi is piecewise affine in v = c_f . z, so on each segment the compensator is the affine
 * ODE z' = M_k z + [H, bias_k] (e, 1), e = y - r, propagated exactly. A step first tests
 * v +- ds v' on the segment's sample grid (one product with a cached matrix); only if a
 * sample leaves the segment (or the step is too long for a grid) is the first exit
 * located on the exact solution: the first root of the modal signals hi - v and v - lo
 * (plant_fmu/flow.c, model._Segment.exit), or, for a (nearly) defective segment matrix,
 * bracketing on the grid and safeguarded Newton (model._Segment._grid_exit); the state
 * is propagated to it and the step continued in the neighbouring segment.
 *
 * The integral design (prefilter p > 0) steps 7 states: the last, r_f, as q = r_f - r
 * inside a step (q' = -p q with r held), back to r_f at its end (Compensator._absolute).
 */
#include "controller_model.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define EPS DBL_EPSILON
#define THETA0 0.25
#define GROWTH 0.25
#define THETA_OSC (3.14159265358979323846 / 8.0)

const char *const ctrl_parameter_names[5] = {"J_m", "B_m", "N_G", "K_G", "J_L"};
/* plant_fmu.model.SERVO_RANGES of the five (as plant_model.c) and their units */
static const double range_lo[5] = {1e-9, 0.0, 1e-2, 1e-2, 1e-9};
static const double range_hi[5] = {1e3, 1e3, 1e5, 1e12, 1e5};
static const char *const units[5] = {" kg.m2", " N.m.s/rad", "", " N.m/rad", " kg.m2"};

static void context(char *buf, size_t len, int n, const double *z, double r, double y, double h)
{
    int w = snprintf(buf, len, "r = %.17g, y = %.17g, h = %.17g, z = [", r, y, h);
    for (int i = 0; i < n && w > 0 && (size_t)w < len; i++)
        w += snprintf(buf + w, len - (size_t)w, i ? ", %.17g" : "%.17g", z[i]);
    if (w > 0 && (size_t)w < len) snprintf(buf + w, len - (size_t)w, "]");
}

/* validate_table + OddPiecewiseLinear.from_table */
static int phi_from_table(ctrl_model *c, int n1, const double *x, const double *f, char *msg, size_t len)
{
    if (n1 < 2) { snprintf(msg, len, "table needs at least 2 points, got len(x) = %d", n1); return CTRL_BAD_VALUE; }
    if (n1 > CTRL_MAX_POINTS) {
        snprintf(msg, len, "table has %d points, the C model holds at most %d (CTRL_MAX_POINTS)", n1, CTRL_MAX_POINTS);
        return CTRL_BAD_VALUE;
    }
    for (int i = 0; i < n1; i++) {
        if (!isfinite(x[i])) { snprintf(msg, len, "table x[%d] = %.17g is not finite", i, x[i]); return CTRL_BAD_VALUE; }
        if (!isfinite(f[i])) { snprintf(msg, len, "table f[%d] = %.17g is not finite", i, f[i]); return CTRL_BAD_VALUE; }
    }
    if (x[0] != 0.0) { snprintf(msg, len, "table x[0] must be 0 (odd extension from the origin), got %.17g", x[0]); return CTRL_BAD_VALUE; }
    if (f[0] != 0.0) { snprintf(msg, len, "table f[0] must be 0 (an odd function), got %.17g", f[0]); return CTRL_BAD_VALUE; }
    for (int i = 1; i < n1; i++) {
        if (!(x[i] > x[i - 1])) {
            snprintf(msg, len, "table x must be strictly ascending, got x[%d] = %.17g after x[%d] = %.17g", i, x[i], i - 1, x[i - 1]);
            return CTRL_BAD_VALUE;
        }
        if (f[i] < f[i - 1]) {
            snprintf(msg, len, "table f must be monotone (non-decreasing), got f[%d] = %.17g after f[%d] = %.17g", i, f[i], i - 1, f[i - 1]);
            return CTRL_BAD_VALUE;
        }
    }
    int n = n1 - 1;
    double rs[CTRL_MAX_POINTS], rc[CTRL_MAX_POINTS];
    for (int i = 0; i < n; i++) {
        double s = (f[i + 1] - f[i]) / (x[i + 1] - x[i]);
        rs[i] = s;
        rc[i] = f[i] - s * x[i];
    }
    rs[n] = 0.0;
    rc[n] = f[n];
    /* odd extension: slopes = rs[n..1] + rs[0..n], icepts = -rc[n..1] + rc[0..n],
     * bounds = -x[n..1] + x[1..n]; neighbours that are one affine piece are merged */
    double sl[2 * CTRL_MAX_POINTS], ic[2 * CTRL_MAX_POINTS], bd[2 * CTRL_MAX_POINTS];
    int ns = 0, nb = 0;
    for (int i = n; i >= 1; i--) { sl[ns] = rs[i]; ic[ns++] = -rc[i]; }
    for (int i = 0; i <= n; i++) { sl[ns] = rs[i]; ic[ns++] = rc[i]; }
    for (int i = n; i >= 1; i--) bd[nb++] = -x[i];
    for (int i = 1; i <= n; i++) bd[nb++] = x[i];
    c->nseg_base = 1;
    c->base_slope[0] = sl[0];
    c->base_icept[0] = ic[0];
    for (int i = 0; i < nb; i++) {
        int k = c->nseg_base;
        if (sl[i + 1] == c->base_slope[k - 1] && ic[i + 1] == c->base_icept[k - 1]) continue;
        c->base_bnd[k - 1] = bd[i];
        c->base_slope[k] = sl[i + 1];
        c->base_icept[k] = ic[i + 1];
        c->nseg_base++;
    }
    return CTRL_OK;
}

/* searchsorted(boundaries, v, side="left") */
static int segment_of(const ctrl_model *c, double v)
{
    int k = 0;
    while (k < c->nseg - 1 && c->bnd[k] < v) k++;
    return k;
}

double ctrl_phi(const ctrl_model *c, double v)
{
    int k = segment_of(c, v);
    return c->slope[k] * v + c->icept[k];
}

/* ------------------------------------------------ the storage sized to the design */

static size_t doubles_of(size_t bytes) { return (bytes + sizeof(double) - 1) / sizeof(double); }

/* segments of phi for a table of table_n points (odd extension), 1 for the linear model */
static int seg_capacity(int table_n) { return table_n > 1 ? 2 * table_n - 1 : 1; }

/* doubles of a stack of m samples: its sample times and 2 rows of n + 2 per sample */
static size_t stack_doubles(int m, int n) { return (size_t)m * (1 + 2 * (size_t)(n + 2)); }

size_t ctrl_model_size(int table_n, int integral)
{
    if (table_n < 0 || table_n > CTRL_MAX_POINTS) return sizeof(ctrl_model);   /* ctrl_init refuses it */
    int nseg = seg_capacity(table_n), n = integral ? 7 : 4;
    int samples = nseg > 1 ? CTRL_MAX_SAMPLES : 0;   /* one unbounded segment: no grid */
    size_t d = doubles_of(nseg * sizeof(ctrl_segment)) + doubles_of(CTRL_STACKS * sizeof(ctrl_stack))
               + stack_doubles(samples, n);        /* the arena: one stack of the longest grid */
    return sizeof(ctrl_model) + d * sizeof(double);
}

static ctrl_segment *seg_at(ctrl_model *c, int k) { return (ctrl_segment *)(void *)c->mem + k; }

static ctrl_stack *stack_at(ctrl_model *c, int i) { return (ctrl_stack *)(void *)(c->mem + c->stack_off) + i; }

/* the m sample times of a stack in the arena, followed by its 2 m rows of n + 2 */
static double *stack_s(ctrl_model *c, const ctrl_stack *st) { return c->mem + c->arena_off + st->off; }

static double *stack_q(ctrl_model *c, const ctrl_stack *st) { return stack_s(c, st) + st->m; }

/* room for m samples in the arena: the stacks' rows are placed one after the other; when
 * the arena is full, every stack with rows is dropped (a pure function of (segment, h),
 * rebuilt when next needed: no number changes) and the arena starts again. */
static size_t arena_take(ctrl_model *c, int m)
{
    size_t need = stack_doubles(m, c->n);
    if (c->arena_used + need > stack_doubles(c->samples, c->n)) {
        for (int i = 0; i < CTRL_STACKS; i++)
            if (stack_at(c, i)->m > 0) stack_at(c, i)->seg = -1;
        c->arena_used = 0;
    }
    size_t off = c->arena_used;
    c->arena_used += need;
    return off;
}

/* every segment and stack to be rebuilt (new gains, friction scale or locator) */
static void invalidate(ctrl_model *c)
{
    for (int k = 0; k < c->seg_cap; k++) seg_at(c, k)->ready = 0;
    for (int i = 0; i < CTRL_STACKS; i++) stack_at(c, i)->seg = -1;
    c->arena_used = 0;
}

int ctrl_set_gains(ctrl_model *c, const double *G, const double *H, char *msg, size_t len)
{
    const int nm = c->nm, n = c->n;
    for (int i = 0; i < nm; i++) {
        if (!isfinite(G[i])) { snprintf(msg, len, "G must be finite, got G[%d] = %.17g", i + 1, G[i]); return CTRL_BAD_VALUE; }
        if (!isfinite(H[i])) { snprintf(msg, len, "H must be finite, got H[%d] = %.17g", i + 1, H[i]); return CTRL_BAD_VALUE; }
    }
    memcpy(c->G, G, sizeof(double) * nm);
    memcpy(c->H, H, sizeof(double) * nm);
    /* Eq. (37) with u = -G z inside: the model's own closed-loop matrix */
    for (int i = 0; i < n * n; i++) c->M[i] = 0.0;
    for (int i = 0; i < n; i++) c->h_in[i] = c->g_out[i] = 0.0;
    for (int i = 0; i < nm; i++)
        for (int j = 0; j < nm; j++) c->M[n * i + j] = c->A0[nm * i + j] - c->B[i] * G[j] - H[i] * c->C[j];
    if (c->prefilter > 0.0) {
        /* the model's measurement is x_e = int (y - r_f) dt, so H enters through x_e;
         * x_e' = e - q with e = y - r and q = r_f - r (q' = -p q) */
        for (int i = 0; i < nm; i++) c->M[n * i + nm] = H[i];
        c->M[n * nm + nm + 1] = -1.0;
        c->M[n * (nm + 1) + nm + 1] = -c->prefilter;
        c->h_in[nm] = 1.0;
    } else {
        memcpy(c->h_in, H, sizeof(double) * nm);
    }
    memcpy(c->g_out, G, sizeof(double) * nm);
    invalidate(c);
    c->s.hint = segment_of(c, 0.0);
    return CTRL_OK;
}

int ctrl_check_friction_scale(const ctrl_model *c, double k, char *msg, size_t len)
{
    if (!(isfinite(k) && k >= 0.0)) {
        snprintf(msg, len, "the friction-model scale must be finite and >= 0, got %.17g", k);
        return CTRL_BAD_VALUE;
    }
    for (int i = 0; i < c->nseg_base; i++)
        if (!(isfinite(k * c->base_slope[i]) && isfinite(k * c->base_icept[i]))) {
            snprintf(msg, len, "the friction-model scale %.17g overflows the friction model", k);
            return CTRL_BAD_VALUE;
        }
    return CTRL_OK;
}

int ctrl_set_friction_scale(ctrl_model *c, double k, char *msg, size_t len)
{
    if (ctrl_check_friction_scale(c, k, msg, len) != CTRL_OK) return CTRL_BAD_VALUE;
    c->friction_scale = k;
    if (k == 0.0) {                                  /* OddPiecewiseLinear.linear(0.0) */
        c->nseg = 1;
        c->slope[0] = 0.0;
        c->icept[0] = 0.0;
    } else {                                         /* the breakpoints stay */
        c->nseg = c->nseg_base;
        for (int i = 0; i < c->nseg_base; i++) {
            c->slope[i] = k * c->base_slope[i];
            c->icept[i] = k * c->base_icept[i];
            if (i < c->nseg_base - 1) c->bnd[i] = c->base_bnd[i];
        }
    }
    invalidate(c);
    c->s.hint = segment_of(c, 0.0);
    return CTRL_OK;
}

int ctrl_friction_scale(double T_c, double T_c_model, double *k, char *msg, size_t len)
{
    *k = 1.0;
    if (T_c < 0.0) return CTRL_OK;                   /* the design's T_c unknown: no scaling */
    if (!(isfinite(T_c_model) && T_c_model >= 0.0)) {
        snprintf(msg, len, "T_c_model must be a finite number >= 0 [N.m], got %.17g", T_c_model);
        return CTRL_BAD_VALUE;
    }
    if (T_c == 0.0) {
        if (T_c_model != 0.0) {
            snprintf(msg, len, "T_c_model = %.17g N.m: the design has T_c = 0, so its friction model has no "
                     "level to scale; T_c_model must be 0", T_c_model);
            return CTRL_BAD_VALUE;
        }
        return CTRL_OK;
    }
    *k = T_c_model / T_c;
    return CTRL_OK;
}

/* Compensator._segment / _Segment.__init__: NULL if the segment's matrix or its rows
 * overflow (gains so large that M_k = M - a e c^T is not finite) */
static ctrl_segment *segment(ctrl_model *c, int k)
{
    ctrl_segment *sg = seg_at(c, k);
    if (sg->ready) return sg;
    const int n = c->n;
    double a = c->slope[k], ci = c->icept[k];
    double Mk[CTRL_MAXZ * CTRL_MAXZ], Gin[2 * CTRL_MAXZ];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) Mk[n * i + j] = c->M[n * i + j] - a * c->e_el[i] * c->c_el[j];
        Gin[2 * i] = c->h_in[i];
        Gin[2 * i + 1] = -ci * c->e_el[i];
    }
    sg->lo = k > 0 ? c->bnd[k - 1] : -INFINITY;
    sg->hi = k < c->nseg - 1 ? c->bnd[k] : INFINITY;
    if (flow_affine_init(&sg->flow, n, 2, Mk, Gin)) return NULL;   /* M_k or its inputs overflow */
    double check = 0.0;
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += c->c_el[i] * Mk[n * i + j];
        sg->cM[j] = s;
        check += s;
    }
    for (int j = 0; j < 2; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += c->c_el[i] * Gin[2 * i + j];
        sg->cG[j] = s;
        check += s;
    }
    if (!isfinite(check)) return NULL;
    double rho, omega;
    flow_spectral(n, Mk, &rho, &omega);
    sg->ds0 = rho > 0.0 ? THETA0 / rho : INFINITY;
    sg->ds_max = omega > 0.0 ? THETA_OSC / omega : INFINITY;
    sg->maps = c->grid_only ? 0 : -1;
    sg->ready = 1;
    return sg;
}

/* z(t) = Phi z0 + Gam (e, 1) (_Segment.propagate) */
static int seg_propagate(const ctrl_segment *sg, const double *z0, double t, double e, double *z)
{
    const int n = sg->flow.n;
    double Phi[CTRL_MAXZ * CTRL_MAXZ], Gam[2 * CTRL_MAXZ];
    if (flow_transition(&sg->flow, t, Phi, Gam)) return -1;
    for (int i = 0; i < n; i++) {
        double a = 0.0, b = 0.0;
        for (int j = 0; j < n; j++) a += Phi[n * i + j] * z0[j];
        b = Gam[2 * i] * e + Gam[2 * i + 1];
        z[i] = a + b;
    }
    return 0;
}

/* (v(t), v'(t)) (_Segment.eval); a failed transition gives NaN and sets c->fault */
static void seg_eval(ctrl_model *c, const ctrl_segment *sg, const double *z0, double e, double t,
                     double *v, double *dv)
{
    double z[CTRL_MAXZ];
    if (seg_propagate(sg, z0, t, e, z)) {
        c->fault = 1;
        *v = *dv = NAN;
        return;
    }
    double a = 0.0, b = 0.0;
    for (int i = 0; i < c->n; i++) { a += c->c_el[i] * z[i]; b += sg->cM[i] * z[i]; }
    *v = a;
    *dv = b + (sg->cG[0] * e + sg->cG[1]);
}

/* _Segment.grid: the sample times, or -1 (more than CTRL_MAX_SAMPLES) */
static int seg_grid(const ctrl_segment *sg, double h, double *s)
{
    int m = 1;
    s[0] = 0.0;
    for (;;) {
        double ds = GROWTH * s[m - 1];
        if (sg->ds0 > ds) ds = sg->ds0;
        if (sg->ds_max < ds) ds = sg->ds_max;
        if (s[m - 1] + ds >= h * (1.0 - 1e-9)) break;
        s[m] = s[m - 1] + ds;
        m++;
        if (m >= CTRL_MAX_SAMPLES) return -1;
    }
    s[m++] = h;
    return m;
}

/* _Segment.stack / _build_stack: the stack of segment k for the step size h, from the pool
 * (built into the least recently used slot if not there). NULL if the segment or a
 * transition of the grid overflows (M_k h not finite): nothing is cached then. */
static ctrl_stack *seg_stack(ctrl_model *c, int k, double h)
{
    const int n = c->n, nx = n + 2;
    ctrl_stack *st = NULL;
    c->clock++;
    for (int i = 0; i < CTRL_STACKS; i++) {
        ctrl_stack *si = stack_at(c, i);
        if (si->seg == k && si->h == h) { si->used = c->clock; return si; }
    }
    st = stack_at(c, 0);                  /* a free slot, else the least recently used */
    for (int i = 1; i < CTRL_STACKS && st->seg >= 0; i++) {
        ctrl_stack *si = stack_at(c, i);
        if (si->seg < 0 || si->used < st->used) st = si;
    }
    ctrl_segment *sg = segment(c, k);
    if (!sg) return NULL;
    st->seg = -1;                         /* rebuilt: free until complete */
    double grid[CTRL_MAX_SAMPLES];
    double Phi[CTRL_MAXZ * CTRL_MAXZ], Gam[2 * CTRL_MAXZ], PG[CTRL_MAXZ][CTRL_MAXX];
    int m = 0;
    st->untested = 0;
    if (sg->lo > -INFINITY || sg->hi < INFINITY) {
        m = c->samples > 0 ? seg_grid(sg, h, grid) : -1;
        if (m < 0) { m = 0; st->untested = 1; }
    }
    st->m = 0;
    st->off = arena_take(c, m);           /* (may drop the other stacks' rows, not st's header) */
    st->m = m;
    double *s = stack_s(c, st), *Q = stack_q(c, st);
    memcpy(s, grid, sizeof(double) * (size_t)m);
    for (int j = 0; j < m; j++) {
        if (flow_transition(&sg->flow, s[j], Phi, Gam)) return NULL;
        for (int i = 0; i < n; i++) {
            for (int l = 0; l < n; l++) PG[i][l] = Phi[n * i + l];
            PG[i][n] = Gam[2 * i];
            PG[i][n + 1] = Gam[2 * i + 1];
        }
        for (int l = 0; l < nx; l++) {
            double a = 0.0, b = 0.0;
            for (int i = 0; i < n; i++) { a += c->c_el[i] * PG[i][l]; b += sg->cM[i] * PG[i][l]; }
            Q[nx * j + l] = a;
            Q[nx * (m + j) + l] = b + (l >= n ? sg->cG[l - n] : 0.0);
        }
    }
    if (flow_transition(&sg->flow, h, Phi, Gam)) return NULL;
    for (int i = 0; i < n; i++) {
        for (int l = 0; l < n; l++) st->PG[i][l] = Phi[n * i + l];
        st->PG[i][n] = Gam[2 * i];
        st->PG[i][n + 1] = Gam[2 * i + 1];
    }
    for (int l = 0; l < nx; l++) {
        double a = 0.0;
        for (int i = 0; i < n; i++) a += c->g_out[i] * st->PG[i][l];
        st->PG[n][l] = -a;
    }
    st->seg = k;
    st->h = h;
    st->used = c->clock;
    return st;
}

static double dotx(int nx, const double *row, const double *X)
{
    double s = 0.0;
    for (int l = 0; l < nx; l++) s += row[l] * X[l];
    return s;
}

/* _Segment._extremum: root of v' in (a, b) by bisection; returns s, *ve = v(s) */
static double seg_extremum(ctrl_model *c, const ctrl_segment *sg, const double *z0, double e,
                           double a, double b, double da, double *ve)
{
    double mid = 0.5 * (a + b), vm = 0.0, dm;
    for (int it = 0; it < CTRL_MAX_REFINE; it++) {
        mid = 0.5 * (a + b);
        seg_eval(c, sg, z0, e, mid, &vm, &dm);
        if (dm == 0.0 || b - a <= 4 * EPS * b) break;
        if ((dm > 0.0) == (da > 0.0)) { a = mid; da = dm; } else b = mid;
    }
    *ve = vm;
    return mid;
}

/* _Segment._root: s in (a, b] with v(s) = beta, side (v - beta) turning > 0 */
static double seg_root(ctrl_model *c, const ctrl_segment *sg, const double *z0, double e,
                       double a, double b, double va, double vb, double beta, int side)
{
    double ga = side * (va - beta), gb = side * (vb - beta);
    double s = ga < 0.0 ? a + (b - a) * ga / (ga - gb) : a;
    for (int it = 0; it < CTRL_MAX_REFINE; it++) {
        double vs, dvs;
        seg_eval(c, sg, z0, e, s, &vs, &dvs);
        double g = side * (vs - beta), dg = side * dvs;
        if (g > 0.0) b = s;
        else if (g < 0.0) a = s;
        else return s;
        double s_new = dg != 0.0 ? s - g / dg : NAN;
        if (!(a <= s_new && s_new <= b)) s_new = 0.5 * (a + b);
        if (b - a <= 4 * EPS * b) return b;
        if (fabs(s_new - s) <= 4 * EPS * s) return s_new;
        s = s_new;
    }
    return b;
}

/* _Segment._grid_exit: 1 with (*s_exit, *side), 0 for none, -1 grid too long, -3 an
 * overflow of the segment's transitions */
static int seg_exit(ctrl_model *c, int k, const double *z0, double e, double T, double h,
                    int entry, double *s_exit, int *side_out)
{
    const ctrl_stack *st = seg_stack(c, k, h);
    const ctrl_segment *sg = segment(c, k);
    if (!st || !sg) return -3;
    if (st->untested) return -1;
    int m = st->m, n = c->n;
    const double *Q = stack_q(c, st), *st_s = stack_s(c, st);
    double X[CTRL_MAXX];
    for (int i = 0; i < n; i++) X[i] = z0[i];
    X[n] = e;
    X[n + 1] = 1.0;
    double s[CTRL_MAX_SAMPLES], v[CTRL_MAX_SAMPLES], d[CTRL_MAX_SAMPLES];
    int ms = m;
    for (int j = 0; j < m; j++) {
        s[j] = st_s[j];
        v[j] = dotx(n + 2, Q + (n + 2) * j, X);
        d[j] = dotx(n + 2, Q + (n + 2) * (m + j), X);
    }
    if (T < h) {                            /* the rest of a step: bisect_left(s, T) */
        int j = 0;
        while (j < m && s[j] < T) j++;
        double vT, dT;
        seg_eval(c, sg, z0, e, T, &vT, &dT);
        s[j] = T; v[j] = vT; d[j] = dT;
        ms = j + 1;
    }
    for (int j = 0; j < ms - 1; j++) {
        double a = s[j], b = s[j + 1];
        double slack = 0.5 * (b - a) * (fabs(d[j]) + fabs(d[j + 1]));
        for (int q = 0; q < 2; q++) {
            int side = q == 0 ? 1 : -1;
            double beta = q == 0 ? sg->hi : sg->lo;
            if (side * (v[j + 1] - beta) > 0.0) {
                *s_exit = seg_root(c, sg, z0, e, a, b, v[j], v[j + 1], beta, side);
                *side_out = side;
                return 1;
            }
            double pa = side * v[j], pb = side * v[j + 1];
            double peak = (pa > pb ? pa : pb) + slack;
            if (side * d[j] > 0.0 && 0.0 > side * d[j + 1] && peak > side * beta && !(j == 0 && entry == side)) {
                double ve, se = seg_extremum(c, sg, z0, e, a, b, d[j], &ve);
                if (side * (ve - beta) > 0.0) {
                    *s_exit = seg_root(c, sg, z0, e, a, se, v[j], ve, beta, side);
                    *side_out = side;
                    return 1;
                }
            }
        }
    }
    return 0;
}

/* _Segment.exit: the first exit by the modal first-root search. 1 hit, 0 none, -1 the
 * search failed (RootSearchError), -2 modal form unavailable (use the grid). */
static int seg_exit_modal(const ctrl_model *c, ctrl_segment *sg, const double *z0, double e, double T,
                          int entry, int *budget, double *s_exit, int *side_out)
{
    if (sg->maps < 0) {
        double a_neg[CTRL_MAXZ], a_pos[CTRL_MAXZ];
        for (int i = 0; i < c->n; i++) { a_neg[i] = -c->c_el[i]; a_pos[i] = c->c_el[i]; }
        sg->maps = flow_map_init(&sg->map_neg, &sg->flow, a_neg) == 0
                   && flow_map_init(&sg->map_pos, &sg->flow, a_pos) == 0;
    }
    if (!sg->maps) return -2;
    double vin[2] = {e, 1.0};
    int found_any = 0;
    flow_chain ch;
    for (int q = 0; q < 2; q++) {
        int side = q == 0 ? 1 : -1;
        double d = q == 0 ? sg->hi : -sg->lo;
        if (isinf(d)) continue;
        /* g = hi - v (side +1) or v - lo (side -1): > 0 inside, its first root is the exit */
        flow_map_signal(q == 0 ? &sg->map_neg : &sg->map_pos, z0, vin, d, &ch.d[0]);
        flow_chain_build(&ch);
        int found;
        double t;
        int rc = flow_first_root(&ch, T, entry == side ? 1 : 0, *budget, &found, &t);
        *budget -= ch.nodes;
        if (rc) return -1;
        if (found && (!found_any || t < *s_exit)) {
            found_any = 1;
            *s_exit = t;
            *side_out = side;
        }
    }
    return found_any;
}

double ctrl_output(const ctrl_model *c, const double *z)
{
    double s = 0.0;
    for (int i = 0; i < c->n; i++) s += c->g_out[i] * z[i];
    return -s;
}

/* Compensator._locate: segment of z (v = c_f . z) and the boundary it lies on (0: none);
 * -1 if the segment above a boundary overflows */
static int locate(ctrl_model *c, double v, const double *z, double e, int *entry)
{
    int k = segment_of(c, v);
    int nb = c->nseg - 1;
    for (int i = k - 1; i <= k; i++) {
        if (i < 0 || i >= nb) continue;
        double bi = c->bnd[i], sc = fabs(v) > fabs(bi) ? fabs(v) : fabs(bi);
        if (fabs(v - bi) <= 8 * EPS * sc) {
            ctrl_segment *up = segment(c, i + 1);
            if (!up) return -1;
            const int n = c->n;
            double dv = 0.0;
            for (int j = 0; j < n; j++) dv += up->cM[j] * z[j];
            dv += up->cG[0] * e + up->cG[1];
            if (dv == 0.0) {                  /* tangent: decide by v'' */
                double rate[CTRL_MAXZ];
                for (int r = 0; r < n; r++) {
                    double a = 0.0;
                    for (int j = 0; j < n; j++) a += up->flow.M[n * r + j] * z[j];
                    rate[r] = a + up->flow.G[2 * r] * e + up->flow.G[2 * r + 1];
                }
                dv = 0.0;
                for (int j = 0; j < n; j++) dv += up->cM[j] * rate[j];
            }
            if (dv > 0.0) { *entry = -1; return i + 1; }
            *entry = 1;
            return i;
        }
    }
    *entry = 0;
    return k;
}

/* The refusal of a step whose segment matrix (matrix = 1) or transitions overflow:
 * CTRL_STEP_ERROR, state unchanged. */
static int overflow(const ctrl_model *c, int matrix, int k, const double *z, double r, double y, double h,
                    char *msg, size_t len)
{
    char ctx[640];
    context(ctx, sizeof ctx, c->n, z, r, y, h);
    if (matrix)
        snprintf(msg, len, "the compensator's matrix M - a e_f c_f of segment %d overflows with these gains "
                 "(G = [%.17g, ...], H = [%.17g, ...]) (%s)", k, c->G[0], c->H[0], ctx);
    else
        snprintf(msg, len, "the compensator's transition over this step overflows (M h not finite, or "
                 "exp(M h) does not exist in floating point); a shorter step may succeed (%s)", ctx);
    return CTRL_STEP_ERROR;
}

/* ctrl_step's arguments and state checked: CTRL_OK with the innovation *e = y - r, or the
 * refusal (CTRL_BAD_VALUE naming the bad value, CTRL_STEP_ERROR if y - r overflows). */
static int check_step(const ctrl_model *c, double r, double y, double h, double *e, char *msg, size_t len)
{
    const int n = c->n;
    const double *z = c->s.z;
    char ctx[640];
    if (!(0.0 < h && h <= CTRL_MAX_STEP_SIZE)) {
        if (!(0.0 < h && h < INFINITY)) snprintf(msg, len, "step size h must be finite and > 0, got %.17g", h);
        else snprintf(msg, len, "step size h must be <= MAX_STEP_SIZE = %g s, got %.17g; use shorter steps",
                      CTRL_MAX_STEP_SIZE, h);
        return CTRL_BAD_VALUE;
    }
    double zsum = 0.0;
    *e = y - r;
    for (int i = 0; i < n; i++) zsum += z[i];
    if (!(isfinite(*e) && isfinite(zsum))) {
        if (!isfinite(r)) { snprintf(msg, len, "input r must be finite, got %.17g", r); return CTRL_BAD_VALUE; }
        if (!isfinite(y)) { snprintf(msg, len, "input y must be finite, got %.17g", y); return CTRL_BAD_VALUE; }
        for (int i = 0; i < n; i++)
            if (!isfinite(z[i])) { snprintf(msg, len, "state z[%d] must be finite, got %.17g", i + 1, z[i]); return CTRL_BAD_VALUE; }
        context(ctx, sizeof ctx, n, z, r, y, h);
        snprintf(msg, len, "the innovation input y - r overflows (%s)", ctx);
        return CTRL_STEP_ERROR;
    }
    return CTRL_OK;
}

/* The state as stepped, zq: the prefilter's q = r_f - r in place of r_f (as Compensator.step). */
static int q_form(const ctrl_model *c, double r, double y, double h, double *zq, char *msg, size_t len)
{
    const int n = c->n;
    const double *z = c->s.z;
    memcpy(zq, z, sizeof(double) * n);
    if (c->prefilter > 0.0) {
        zq[n - 1] -= r;
        if (!isfinite(zq[n - 1])) {
            char ctx[640];
            context(ctx, sizeof ctx, n, z, r, y, h);
            snprintf(msg, len, "the prefilter state r_f - r overflows (%s)", ctx);
            return CTRL_STEP_ERROR;
        }
    }
    return CTRL_OK;
}

/* The step of X = [zq, e, 1] by the segment's stack st: zn and *un at the end of the step, and
 * [*tmin, *tmax] the range of c_el . z that the stack's samples (value -/+ slope times the wider
 * neighbouring gap) allow over the step. Returns the sum of all of them: finite unless one overflowed. */
static double stack_step(ctrl_model *c, const ctrl_stack *st, const double *X, double *zn, double *un,
                         double *tmin, double *tmax)
{
    const int n = c->n, nx = n + 2, m = st->m;
    const double *Q = stack_q(c, st), *st_s = stack_s(c, st);
    double lo = INFINITY, hi = -INFINITY, sum = 0.0;
    for (int j = 0; j < m; j++) {
        double vj = dotx(nx, Q + nx * j, X), dj = dotx(nx, Q + nx * (m + j), X);
        double gap = j + 1 < m ? st_s[j + 1] - st_s[j] : 0.0, gprev = j > 0 ? st_s[j] - st_s[j - 1] : 0.0;
        double ds = gap > gprev ? gap : gprev;
        double p1 = vj + ds * dj, p2 = vj - ds * dj;
        sum += p1 + p2;
        if (p1 > hi) hi = p1;
        if (p2 > hi) hi = p2;
        if (p1 < lo) lo = p1;
        if (p2 < lo) lo = p2;
    }
    for (int i = 0; i < n; i++) { zn[i] = dotx(nx, st->PG[i], X); sum += zn[i]; }
    *un = dotx(nx, st->PG[n], X);
    sum += *un;
    *tmin = lo;
    *tmax = hi;
    return sum;
}

/* From zc (in segment *k, entered across boundary side `entry`) to the end of the step h: the
 * segments' exits located one after the other. CTRL_OK with the end state in zn and its segment
 * in *k, or the refusal (z, r, y: the step's start, for the message). */
static int follow_exits(ctrl_model *c, int *k_io, ctrl_segment *sg, double *zc, double e, double h, int entry,
                        double *zn, const double *z, double r, double y, char *msg, size_t len)
{
    const int n = c->n;
    char ctx[640];
    int k = *k_io, budget = CTRL_MAX_SEARCH_NODES_PER_STEP;
    double t = 0.0;
    for (int it = 0; it < CTRL_MAX_CROSSINGS_PER_STEP; it++) {
        double s_exit = 0.0;
        int side = 0;
        int hit = seg_exit_modal(c, sg, zc, e, h - t, entry, &budget, &s_exit, &side);
        if (hit == -1) {
            context(ctx, sizeof ctx, n, z, r, y, h);
            snprintf(msg, len, "a boundary crossing of this step could not be located (search budget of %d "
                     "intervals exhausted or the signal overflows) (%s)", CTRL_MAX_SEARCH_NODES_PER_STEP, ctx);
            return CTRL_STEP_ERROR;
        }
        if (hit == -2) hit = seg_exit(c, k, zc, e, h - t, h, entry, &s_exit, &side);
        if (hit == -3 || c->fault) return overflow(c, 0, k, z, r, y, h, msg, len);
        if (hit < 0) {
            context(ctx, sizeof ctx, n, z, r, y, h);
            snprintf(msg, len, "the grid locator needs more than %d samples for a step of h = %.17g; "
                     "a shorter step may succeed (%s)", CTRL_MAX_SAMPLES, h, ctx);
            return CTRL_STEP_ERROR;
        }
        if (!hit) {
            if (t == 0.0) {               /* Phi(h) of this segment's stack (built if needed) */
                const ctrl_stack *st = seg_stack(c, k, h);
                if (!st) return overflow(c, 0, k, z, r, y, h, msg, len);
                for (int i = 0; i < n; i++) {
                    double a = 0.0;
                    for (int j = 0; j < n; j++) a += st->PG[i][j] * zc[j];
                    zn[i] = a + (st->PG[i][n] * e + st->PG[i][n + 1]);
                }
            } else if (seg_propagate(sg, zc, h - t, e, zn)) {
                return overflow(c, 0, k, z, r, y, h, msg, len);
            }
            *k_io = k;
            return CTRL_OK;
        }
        if (seg_propagate(sg, zc, s_exit, e, zn)) return overflow(c, 0, k, z, r, y, h, msg, len);
        memcpy(zc, zn, sizeof(double) * n);
        t += s_exit;
        c->last_crossings++;
        k += side;
        entry = -side;
        sg = segment(c, k);
        if (!sg) return overflow(c, 1, k, z, r, y, h, msg, len);
        if (t >= h) { *k_io = k; return CTRL_OK; }
    }
    context(ctx, sizeof ctx, n, z, r, y, h);
    snprintf(msg, len, "more than %d crossings of the nonlinearity's segment boundaries in one step "
             "(MAX_CROSSINGS_PER_STEP); a shorter step may succeed (%s)", CTRL_MAX_CROSSINGS_PER_STEP, ctx);
    return CTRL_STEP_ERROR;
}

/* A crossing is possible in this step: locate the exits one by one (Compensator._step_crossing),
 * starting in the hinted segment sg = segment *k unless zq lies outside it. CTRL_OK with zn, *un
 * and the end's segment *k, or the refusal. */
static int step_crossing(ctrl_model *c, ctrl_segment *sg, int *k_io, const double *zq, double e, double r,
                         double y, double h, double *zn, double *un, char *msg, size_t len)
{
    const int n = c->n;
    const double *z = c->s.z;
    int k = *k_io;
    double v0 = 0.0;
    for (int i = 0; i < n; i++) v0 += c->c_el[i] * zq[i];
    int entry = 0;
    if (!(sg->lo < v0 && v0 < sg->hi)) {
        int kl = locate(c, v0, zq, e, &entry);
        if (kl < 0) return overflow(c, 1, segment_of(c, v0) + 1, z, r, y, h, msg, len);
        k = kl;
    }
    double zc[CTRL_MAXZ];
    memcpy(zc, zq, sizeof(double) * n);
    sg = segment(c, k);
    if (!sg) return overflow(c, 1, k, z, r, y, h, msg, len);
    int rc = follow_exits(c, &k, sg, zc, e, h, entry, zn, z, r, y, msg, len);
    if (rc != CTRL_OK) return rc;
    *un = ctrl_output(c, zn);
    double sum = *un;
    for (int i = 0; i < n; i++) sum += zn[i];
    if (!isfinite(sum)) {
        char ctx[640];
        context(ctx, sizeof ctx, n, z, r, y, h);
        snprintf(msg, len, "the compensator state overflows in this step (%s)", ctx);
        return CTRL_STEP_ERROR;
    }
    *k_io = k;
    return CTRL_OK;
}

int ctrl_step(ctrl_model *c, double r, double y, double h, double *u, char *msg, size_t len)
{
    const int n = c->n;
    const double *z = c->s.z;
    double e, zq[CTRL_MAXZ];              /* zq: the state as stepped, the prefilter's r_f - r */
    int rc = check_step(c, r, y, h, &e, msg, len);
    if (rc == CTRL_OK) rc = q_form(c, r, y, h, zq, msg, len);
    if (rc != CTRL_OK) return rc;
    c->last_crossings = 0;
    c->fault = 0;
    double X[CTRL_MAXX];
    for (int i = 0; i < n; i++) X[i] = zq[i];
    X[n] = e;
    X[n + 1] = 1.0;
    int k = c->s.hint;
    ctrl_segment *sg = segment(c, k);
    const ctrl_stack *st = sg ? seg_stack(c, k, h) : NULL;
    if (!st) return overflow(c, sg == NULL, k, z, r, y, h, msg, len);
    double zn[CTRL_MAXZ], un, tmin, tmax;
    if (!isfinite(stack_step(c, st, X, zn, &un, &tmin, &tmax))) {
        char ctx[640];
        context(ctx, sizeof ctx, n, z, r, y, h);
        snprintf(msg, len, "the compensator state overflows in this step (%s)", ctx);
        return CTRL_STEP_ERROR;
    }
    int crossing = !((st->m && tmax < sg->hi && tmin > sg->lo) || (!st->m && !st->untested));
    if (crossing) {
        rc = step_crossing(c, sg, &k, zq, e, r, y, h, zn, &un, msg, len);
        if (rc != CTRL_OK) return rc;
    }
    if (c->prefilter > 0.0) {             /* Compensator._absolute: q back to r_f */
        zn[n - 1] += r;
        if (!isfinite(zn[n - 1])) {
            snprintf(msg, len, "the prefilter state r_f overflows (r = %.17g)", r);
            return CTRL_STEP_ERROR;
        }
    }
    memcpy(c->s.z, zn, sizeof(double) * n);
    if (crossing) c->s.hint = k;
    *u = un;
    return CTRL_OK;
}

int ctrl_init(ctrl_model *c, const double par[5], int integral, double prefilter, const double *G,
              const double *H, int table_n, const double *x, const double *f, double linear_gain,
              char *msg, size_t len)
{
    memset(c, 0, sizeof *c);
    if (table_n < 0 || table_n > CTRL_MAX_POINTS) {
        snprintf(msg, len, "table has %d points, the C model holds 0 to %d (CTRL_MAX_POINTS)", table_n, CTRL_MAX_POINTS);
        return CTRL_BAD_VALUE;
    }
    {                                          /* the storage of ctrl_model_size(table_n, integral) */
        int n = integral ? 7 : 4;
        c->n = n;
        c->seg_cap = seg_capacity(table_n);
        c->samples = c->seg_cap > 1 ? CTRL_MAX_SAMPLES : 0;
        c->stack_off = doubles_of(c->seg_cap * sizeof(ctrl_segment));
        c->arena_off = c->stack_off + doubles_of(CTRL_STACKS * sizeof(ctrl_stack));
        memset(c->mem, 0, (c->arena_off + stack_doubles(c->samples, n)) * sizeof(double));
        invalidate(c);
    }
    for (int i = 0; i < 5; i++) {
        int nonneg = i == 1;
        double v = par[i];
        if (!(isfinite(v) && (nonneg ? v >= 0.0 : v > 0.0))) {
            snprintf(msg, len, "plant parameter %s must be finite and %s, got %.17g", ctrl_parameter_names[i],
                     nonneg ? ">= 0" : "> 0", v);
            return CTRL_BAD_VALUE;
        }
        if (!(range_lo[i] <= v && v <= range_hi[i])) {   /* plant_fmu.model.check_range */
            snprintf(msg, len, "plant parameter %s = %.17g is outside [%g, %g]%s, the range a servo parameter "
                     "may take", ctrl_parameter_names[i], v, range_lo[i], range_hi[i], units[i]);
            return CTRL_BAD_VALUE;
        }
    }
    if (integral && !(isfinite(prefilter) && prefilter > 0.0)) {
        snprintf(msg, len, "prefilter must be a finite pole > 0 [rad/s], got %.17g", prefilter);
        return CTRL_BAD_VALUE;
    }
    double J_m = par[0], B_m = par[1], N_G = par[2], K_G = par[3], J_L = par[4];
    double A0[16] = {0.0, 1.0, 0.0, 0.0,
                     0.0, 0.0, K_G / J_L, 0.0,
                     0.0, -1.0, 0.0, 1.0 / N_G,
                     0.0, 0.0, -K_G / (J_m * N_G), -B_m / J_m};
    for (int i = 0; i < 16; i++)
        if (!isfinite(A0[i])) { snprintf(msg, len, "plant parameters overflow the model matrix A0"); return CTRL_BAD_VALUE; }
    /* servo_matrices, and integral_matrices for the integral design:
     * A_a = [[A0, 0], [C, 0]], B_a = [B; 0], C_a = [0, 1], c_a = [c_f, 0], e_a = [e_f, 0] */
    int nm = integral ? 5 : 4;
    c->nm = nm;
    c->n = integral ? 7 : 4;
    c->prefilter = integral ? prefilter : 0.0;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) c->A0[nm * i + j] = A0[4 * i + j];
    c->B[3] = 1.0 / J_m;
    c->c_f[1] = 1.0;
    c->e_f[1] = 1.0 / J_L;
    if (integral) {
        c->A0[nm * 4 + 0] = 1.0;          /* x_e' = C x = theta_L */
        c->C[4] = 1.0;
    } else {
        c->C[0] = 1.0;
    }
    for (int i = 0; i < nm; i++) { c->c_el[i] = c->c_f[i]; c->e_el[i] = c->e_f[i]; }
    if (table_n > 0) {
        int rc = phi_from_table(c, table_n, x, f, msg, len);
        if (rc) return rc;
    } else {
        if (!isfinite(linear_gain)) { snprintf(msg, len, "linear_gain must be finite, got %.17g", linear_gain); return CTRL_BAD_VALUE; }
        c->nseg_base = 1;
        c->base_slope[0] = linear_gain;
        c->base_icept[0] = 0.0;
    }
    c->nseg = c->nseg_base;                   /* phi = phi_base (scale 1) */
    memcpy(c->bnd, c->base_bnd, sizeof c->bnd);
    memcpy(c->slope, c->base_slope, sizeof c->slope);
    memcpy(c->icept, c->base_icept, sizeof c->icept);
    c->friction_scale = 1.0;
    return ctrl_set_gains(c, G, H, msg, len);
}

int ctrl_check_state(const ctrl_model *c, const ctrl_state *s, char *msg, size_t len)
{
    for (int i = 0; i < c->n; i++)
        if (!isfinite(s->z[i])) {
            snprintf(msg, len, "controller state z[%d] must be finite, got %.17g", i + 1, s->z[i]);
            return CTRL_BAD_VALUE;
        }
    if (s->hint < 0 || s->hint >= c->nseg) {
        snprintf(msg, len, "controller state segment %d is not one of the %d segments of phi", s->hint, c->nseg);
        return CTRL_BAD_VALUE;
    }
    return CTRL_OK;
}

void ctrl_set_locator(ctrl_model *c, int grid_only)
{
    c->grid_only = grid_only ? 1 : 0;
    invalidate(c);
}

void ctrl_get_z(const ctrl_model *c, double *z) { memcpy(z, c->s.z, sizeof(double) * c->n); }

int ctrl_n(const ctrl_model *c) { return c->n; }

int ctrl_nm(const ctrl_model *c) { return c->nm; }

int ctrl_last_crossings(const ctrl_model *c) { return c->last_crossings; }
