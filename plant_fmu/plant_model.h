/* The stick-slip geared servo of the paper (section 3, Fig. 3, Eq. 36 with T_c sgn(x2)):
 * the C twin of plant_fmu/model.py (StickSlipServo). C99 + libm, no allocation. */
#ifndef QLQG_PLANT_MODEL_H
#define QLQG_PLANT_MODEL_H

#include <stddef.h>

#include "flow.h"

#define PLANT_STUCK 0
#define PLANT_SLIP_POS 1
#define PLANT_SLIP_NEG (-1)
#define PLANT_MAX_STEP_SIZE 1e5
#define PLANT_MAX_EVENTS_PER_STEP 200
#define PLANT_MAX_SEARCH_NODES_PER_STEP 10000

/* status of plant_* calls */
#define PLANT_OK 0
#define PLANT_BAD_VALUE 1   /* ValueError: a bad parameter, state, input or step size */
#define PLANT_STEP_ERROR 2  /* StepError: chattering, search budget, overflow */

/* Parameter order: J_m, B_m, N_G, K_G, J_L, T_c (model.SERVO_DEFAULTS). */
extern const char *const plant_parameter_names[6];

/* The dynamic state: what get/set state saves (StickSlipServo.get_state). */
typedef struct {
    double x[4];
    int mode;
    double u, tau_d;
} plant_state;

typedef struct {
    double J_m, B_m, N_G, K_G, J_L, T_c;
    flow_affine slip, stuck;
    flow_map x2_pos, x2_neg, F_map;
    double w_stuck;
    /* tables of the last step size (StickSlipServo._fast_tables) */
    double h_tab;
    double P[16], Gm[8], Ps[4], Gs[2];
    plant_state s;
    int last_events;
} plant_model;

/* StickSlipServo.__init__ + reset: 0, or PLANT_BAD_VALUE with the reason in msg. */
int plant_init(plant_model *p, const double par[6], const double x0[4], double u0, double tau_d0,
               char *msg, size_t len);
/* StickSlipServo.check_state: 0 if the state fits this plant, else PLANT_BAD_VALUE. */
int plant_check_state(const plant_model *p, const plant_state *s, char *msg, size_t len);
/* StickSlipServo.step: the state changes only on PLANT_OK. */
int plant_step(plant_model *p, double u, double tau_d, double h, char *msg, size_t len);
/* (theta_L, omega_L, twist, omega_m, tau_f) and stuck (StickSlipServo.outputs). */
void plant_outputs(const plant_model *p, double out[5], int *stuck);
/* sizeof(plant_model), for hosts that allocate it (tests through ctypes). */
size_t plant_model_size(void);

#endif
