/* The model-based compensator of the paper, Eq. (37)-(38), Fig. 11: the C twin of
 * controller_fmu/model.py (Compensator with OddPiecewiseLinear). C99 + libm, no allocation.
 *
 *   z' = (A0 - B G - H C) z - e_f phi(c_f . z) + H (y - r),   u = -G z
 *
 * phi: the IRIDF table of the QLQG/LTR design (odd, piecewise linear, constant beyond the
 * table) or the linear friction model of the LQG/LTR design, scaled by the friction-model
 * level k = T_c_model / T_c (Compensator.set_friction_scale).
 *
 * The integral design (design.integral, Compensator(prefilter=p)): the model is the servo
 * with an integrator of its output (5 states, model.integral_matrices), and the compensator
 * carries two more states, x_e = int (y - r_f) dt and the prefilter's r_f (7 in all):
 *
 *   z_a' = M z_a + H x_e - e_f phi(c_f . z_a),  x_e' = e - q,  q' = -p q,   q = r_f - r
 *
 * stepped in q form with r held (ctrl_step, as Compensator.step). */
#ifndef QLQG_CONTROLLER_MODEL_H
#define QLQG_CONTROLLER_MODEL_H

#include <stddef.h>

#include "flow.h"

#define CTRL_MAXM 5                             /* model states: 4, or 5 with integral action */
#define CTRL_MAXZ 7                             /* compensator states: 4, or 7 (integral) */
#define CTRL_MAXX (CTRL_MAXZ + 2)               /* rows over (z, e, 1) */
#define CTRL_MAX_POINTS 16                      /* IRIDF table points x[0..n] */
#define CTRL_MAX_SEG (2 * CTRL_MAX_POINTS - 1)  /* affine segments of phi */
#define CTRL_MAX_SAMPLES 256                    /* model._MAX_SAMPLES */
#define CTRL_MAX_CROSSINGS_PER_STEP 1000
#define CTRL_MAX_STEP_SIZE 1e5
#define CTRL_MAX_REFINE 200
#define CTRL_MAX_SEARCH_NODES_PER_STEP 10000
#define CTRL_STACKS 4                           /* sample stacks kept (segment, h): a pool */

#define CTRL_OK 0
#define CTRL_BAD_VALUE 1    /* ValueError */
#define CTRL_STEP_ERROR 2   /* SteppingError */

/* Parameter order of the internal model: J_m, B_m, N_G, K_G, J_L (model.MODEL_PARAMETERS). */
extern const char *const ctrl_parameter_names[5];

/* One affine piece z' = M_k z + [h_in, bias_k] (e, 1) (model._Segment). */
typedef struct {
    double lo, hi;
    flow_affine flow;
    double cM[CTRL_MAXZ], cG[2];
    double ds0, ds_max;
    int ready;                 /* flow and spacing built for the current gains */
    int maps;                  /* modal maps of hi - v and v - lo: -1 not built, 0 unavailable, 1 ok */
    flow_map map_neg, map_pos; /* g = -c_el . z + d and g = c_el . z + d */
} ctrl_segment;

/* The sample stack of one segment and step size (_Segment.stack). The few segments a
 * trajectory visits share a pool of CTRL_STACKS (least recently used one rebuilt): a
 * stack is a pure function of (segment, h), so which stacks are kept changes no number.
 * Its sample times and rows live in the model's storage (sized to the design). */
typedef struct {
    int seg;                   /* its segment (-1: free) */
    double h;
    unsigned long used;        /* last use, for the replacement */
    int m, untested;
    size_t off;                /* its m sample times and 2 m rows: at off in the model's arena */
    double PG[CTRL_MAXZ + 1][CTRL_MAXX];         /* z(h) rows and u(h) = -G z(h) */
} ctrl_stack;

/* The dynamic state saved by get/set FMU state. */
typedef struct {
    double z[CTRL_MAXZ];       /* n entries; the integral design's last one is r_f (absolute) */
    int hint;                  /* segment tried first (model.Compensator._hint) */
} ctrl_state;

typedef struct {
    int nm, n;                 /* model states (4 or 5), compensator states (4 or 7) */
    double prefilter;          /* the prefilter pole p [rad/s]; 0: no integral action */
    double A0[CTRL_MAXM * CTRL_MAXM], B[CTRL_MAXM], C[CTRL_MAXM], c_f[CTRL_MAXM], e_f[CTRL_MAXM];
    double G[CTRL_MAXM], H[CTRL_MAXM];
    /* the compensator's flow (Compensator.M, h_in, g_out, c_el, e_el) */
    double M[CTRL_MAXZ * CTRL_MAXZ], h_in[CTRL_MAXZ], g_out[CTRL_MAXZ], c_el[CTRL_MAXZ], e_el[CTRL_MAXZ];
    int nseg, nseg_base;
    double bnd[CTRL_MAX_SEG], slope[CTRL_MAX_SEG], icept[CTRL_MAX_SEG];
    double base_bnd[CTRL_MAX_SEG], base_slope[CTRL_MAX_SEG], base_icept[CTRL_MAX_SEG];   /* phi_base */
    double friction_scale;     /* phi = friction_scale * phi_base */
    unsigned long clock;
    ctrl_state s;
    int last_crossings;
    int grid_only;             /* locator "grid" of model.Compensator: no modal search */
    int fault;                 /* a transition of this step failed (overflow): the step is refused */
    /* the storage that follows, sized to the design by ctrl_model_size (offsets in doubles):
     * seg_cap segments, CTRL_STACKS stack headers, and the arena of the stacks' sample
     * times and rows (v(s_j) rows, then v'(s_j) rows, over (z, e, 1)): room for one grid
     * of `samples` (CTRL_MAX_SAMPLES; 0 for one unbounded segment, which has no grid) */
    int seg_cap, samples;
    size_t stack_off, arena_off, arena_used;
    double mem[];
} ctrl_model;

/* Bytes of a model for a design of table_n table points (0: the linear friction model)
 * and integral action or not: what ctrl_init needs at c. 0 if table_n is outside
 * 0..CTRL_MAX_POINTS. */
size_t ctrl_model_size(int table_n, int integral);

/* Build the compensator (servo_compensator + OddPiecewiseLinear.from_table / .linear).
 * integral = 0: G, H have 4 entries; integral = 1: the integral design with the prefilter
 * pole prefilter (finite, > 0) and G, H of 5 entries. table_n > 0: the QLQG/LTR table
 * x[0..table_n-1], f[...]; table_n == 0: phi(v) = gain v. Friction scale 1, state z = 0.
 * c: ctrl_model_size(table_n, integral) bytes, suitably aligned (malloc'd).
 * 0, or CTRL_BAD_VALUE with the reason in msg. */
int ctrl_init(ctrl_model *c, const double par[5], int integral, double prefilter, const double *G,
              const double *H, int table_n, const double *x, const double *f, double linear_gain,
              char *msg, size_t len);
/* Compensator.set_gains (nm entries each): 0, or CTRL_BAD_VALUE (nothing changed). */
int ctrl_set_gains(ctrl_model *c, const double *G, const double *H, char *msg, size_t len);
/* Compensator.set_friction_scale: phi = k phi_base (k = 0: phi = 0, one segment). 0, or
 * CTRL_BAD_VALUE for k not finite and >= 0 or overflowing phi (nothing changed). */
int ctrl_set_friction_scale(ctrl_model *c, double k, char *msg, size_t len);
/* 0 if ctrl_set_friction_scale(c, k) would succeed, else CTRL_BAD_VALUE with the reason. */
int ctrl_check_friction_scale(const ctrl_model *c, double k, char *msg, size_t len);
/* model.friction_scale: T_c_model / T_c (1 for T_c < 0, i.e. unknown). 0 with *k, or
 * CTRL_BAD_VALUE (T_c_model not finite and >= 0, or > 0 with T_c = 0). */
int ctrl_friction_scale(double T_c, double T_c_model, double *k, char *msg, size_t len);
/* Compensator.step on the state c->s: z <- z(h), *u = -G z(h). State unchanged on error:
 * CTRL_BAD_VALUE, or CTRL_STEP_ERROR when the step cannot be computed (an overflow of
 * the segment matrices or of a transition, a crossing not located). */
int ctrl_step(ctrl_model *c, double r, double y, double h, double *u, char *msg, size_t len);
/* locator: 0 "modal" (default; the grid for (nearly) defective segments), 1 "grid". */
void ctrl_set_locator(ctrl_model *c, int grid_only);
/* u = -G z (Eq. 38), z of n entries */
double ctrl_output(const ctrl_model *c, const double *z);
/* 0 if the state fits (finite z, hint a segment), else CTRL_BAD_VALUE. */
int ctrl_check_state(const ctrl_model *c, const ctrl_state *s, char *msg, size_t len);
/* phi(v) */
double ctrl_phi(const ctrl_model *c, double v);
/* The compensator's state dimension n (4 or 7) and the model's nm (4 or 5). */
int ctrl_n(const ctrl_model *c);
int ctrl_nm(const ctrl_model *c);
/* The state z now, n entries (for hosts and tests). */
void ctrl_get_z(const ctrl_model *c, double *z);
/* The crossings of the last step (Compensator.last_crossings). */
int ctrl_last_crossings(const ctrl_model *c);

#endif
