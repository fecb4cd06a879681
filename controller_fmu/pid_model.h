/* The PID baseline with Coulomb-friction feed-forward: the C twin of controller_fmu/pid.py.
 * C99 + libm, no allocation.
 *
 *   r_f' = (r - r_f) / T_r,  x_i' = e,  x_d' = (e_b - x_d) / T_f,   e = r - y, e_b = b r - y
 *   u = Kp e_b + Ki x_i + (Kd / T_f) (e_b - x_d) + T_ff sat(v_r / v_ff),   v_r = (r - r_f) / T_r
 *
 * Stepped exactly in closed form (expm1), the output at the end of the step; the same
 * operations in the same order as pid.py, so the numbers agree to the bit on one libm. */
#ifndef QLQG_PID_MODEL_H
#define QLQG_PID_MODEL_H

#include <stddef.h>

#define PID_OK 0
#define PID_BAD_VALUE 1

/* Parameter order: Kp, Ki, Kd, T_f, T_ff, T_r, v_ff, b (pid.PARAMETERS). */
#define PID_N_PARAMETERS 8
extern const char *const pid_parameter_names[PID_N_PARAMETERS];

/* The dynamic state saved by get/set FMU state: x = (r_f, x_i, x_d) and the inputs held
 * over the last step (0 before the first), from which the outputs are computed. */
typedef struct {
    double x[3];
    double r, y;
} pid_state;

typedef struct {
    double Kp, Ki, kdf, T_f, T_ff, T_r, v_ff, b;
    double h, a_r, a_d;        /* coefficients of the last step size (h = 0: none yet) */
    pid_state s;
} pid_model;

/* Check and take the parameters; the state is set to zero. PID_OK or PID_BAD_VALUE (msg). */
int pid_init(pid_model *m, const double par[PID_N_PARAMETERS], char *msg, size_t len);
/* PID.set_parameters: nothing changes on PID_BAD_VALUE. */
int pid_set_parameters(pid_model *m, const double par[PID_N_PARAMETERS], char *msg, size_t len);
/* PID.step on m->s: nothing changes on PID_BAD_VALUE (non-finite input or result, h <= 0). */
int pid_step(pid_model *m, double r, double y, double h, char *msg, size_t len);
/* PID.output: out = (u, u_ff, v_r) of the state x with the inputs r, y. */
void pid_output(const pid_model *m, const double x[3], double r, double y, double out[3]);
/* PID_OK if the state is finite. */
int pid_check_state(const pid_state *s, char *msg, size_t len);

#endif
