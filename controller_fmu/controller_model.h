/* The model-based compensator of the paper, Eq. (37)-(38), Fig. 11: the C twin of
 * controller_fmu/model.py (Compensator with OddPiecewiseLinear). C99 + libm, no allocation.
 *
 *   z' = (A0 - B G - H C) z - e_f phi(c_f . z) + H (y - r),   u = -G z
 *
 * phi: the IRIDF table of the QLQG/LTR design (odd, piecewise linear, constant beyond the
 * table) or the linear friction model of the LQG/LTR design. */
#ifndef QLQG_CONTROLLER_MODEL_H
#define QLQG_CONTROLLER_MODEL_H

#include <stddef.h>

#include "flow.h"

#define CTRL_MAX_POINTS 16                      /* IRIDF table points x[0..n] */
#define CTRL_MAX_SEG (2 * CTRL_MAX_POINTS - 1)  /* affine segments of phi */
#define CTRL_MAX_SAMPLES 256                    /* model._MAX_SAMPLES */
#define CTRL_MAX_CROSSINGS_PER_STEP 1000
#define CTRL_MAX_STEP_SIZE 1e5
#define CTRL_MAX_REFINE 200
#define CTRL_MAX_SEARCH_NODES_PER_STEP 10000

#define CTRL_OK 0
#define CTRL_BAD_VALUE 1    /* ValueError */
#define CTRL_STEP_ERROR 2   /* SteppingError */

/* Parameter order of the internal model: J_m, B_m, N_G, K_G, J_L (model.MODEL_PARAMETERS). */
extern const char *const ctrl_parameter_names[5];

/* One affine piece z' = M_k z + [H, bias_k] (e, 1) (model._Segment) and its sample stack. */
typedef struct {
    double lo, hi;
    flow_affine flow;
    double cM[4], cG[2];
    double ds0, ds_max;
    int ready;                 /* flow and spacing built for the current gains */
    int maps;                  /* modal maps of hi - v and v - lo: -1 not built, 0 unavailable, 1 ok */
    flow_map map_neg, map_pos; /* g = -c_f . z + d and g = c_f . z + d */
    double h;                  /* step size of the stack below (NaN: none) */
    int m, untested;
    double s[CTRL_MAX_SAMPLES];
    double Q[2 * CTRL_MAX_SAMPLES][6];   /* v(s_j) rows, then v'(s_j) rows, over (z, e, 1) */
    double PG[5][6];                     /* z(h) rows and u(h) = -G z(h) */
} ctrl_segment;

/* The dynamic state saved by get/set FMU state. */
typedef struct {
    double z[4];
    int hint;                  /* segment tried first (model.Compensator._hint) */
} ctrl_state;

typedef struct {
    double A0[16], B[4], C[4], c_f[4], e_f[4];
    double G[4], H[4], M[16];
    int nseg;
    double bnd[CTRL_MAX_SEG], slope[CTRL_MAX_SEG], icept[CTRL_MAX_SEG];
    ctrl_segment seg[CTRL_MAX_SEG];
    ctrl_state s;
    int last_crossings;
    int grid_only;             /* locator "grid" of model.Compensator: no modal search */
} ctrl_model;

/* Build the compensator (servo_compensator + OddPiecewiseLinear.from_table / .linear).
 * table_n > 0: the QLQG/LTR table x[0..table_n-1], f[...]; table_n == 0: phi(v) = gain v.
 * The state is set to z = 0. 0, or CTRL_BAD_VALUE with the reason in msg. */
int ctrl_init(ctrl_model *c, const double par[5], const double G[4], const double H[4],
              int table_n, const double *x, const double *f, double linear_gain,
              char *msg, size_t len);
/* Compensator.set_gains: 0, or CTRL_BAD_VALUE (nothing changed). */
int ctrl_set_gains(ctrl_model *c, const double G[4], const double H[4], char *msg, size_t len);
/* Compensator.step on the state c->s: z <- z(h), *u = -G z(h). State unchanged on error. */
int ctrl_step(ctrl_model *c, double r, double y, double h, double *u, char *msg, size_t len);
/* locator: 0 "modal" (default; the grid for (nearly) defective segments), 1 "grid". */
void ctrl_set_locator(ctrl_model *c, int grid_only);
/* u = -G z (Eq. 38) */
double ctrl_output(const ctrl_model *c, const double z[4]);
/* 0 if the state fits (finite z, hint a segment), else CTRL_BAD_VALUE. */
int ctrl_check_state(const ctrl_model *c, const ctrl_state *s, char *msg, size_t len);
/* phi(v) */
double ctrl_phi(const ctrl_model *c, double v);
size_t ctrl_model_size(void);
/* The state z now (for hosts and tests). */
void ctrl_get_z(const ctrl_model *c, double z[4]);

#endif
