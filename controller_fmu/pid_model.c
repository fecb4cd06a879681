/* The PID baseline with Coulomb-friction feed-forward: the C twin of controller_fmu/pid.py.
 * See pid_model.h; every expression follows pid.py operation by operation. */
#include "pid_model.h"

#include <math.h>
#include <stdio.h>

const char *const pid_parameter_names[PID_N_PARAMETERS] = {"Kp", "Ki", "Kd", "T_f", "T_ff", "T_r", "v_ff", "b"};
/* 1: must be > 0, 0: must be >= 0 (pid.CHECKS) */
static const int strictly_positive[PID_N_PARAMETERS] = {0, 0, 0, 1, 0, 1, 1, 0};
#define B_INDEX 7   /* the setpoint weight, also <= 1 (pid.UPPER) */

static int check(const double par[PID_N_PARAMETERS], char *msg, size_t len)
{
    for (int i = 0; i < PID_N_PARAMETERS; i++) {
        double v = par[i];
        if (!isfinite(v)) {
            snprintf(msg, len, "PID parameter %s = %.17g must be finite", pid_parameter_names[i], v);
            return PID_BAD_VALUE;
        }
        if (strictly_positive[i] ? !(v > 0.0) : !(v >= 0.0)) {
            snprintf(msg, len, "PID parameter %s = %.17g must be %s", pid_parameter_names[i], v,
                     strictly_positive[i] ? "> 0" : ">= 0");
            return PID_BAD_VALUE;
        }
    }
    if (par[B_INDEX] > 1.0) {
        snprintf(msg, len, "PID parameter b = %.17g must be <= 1", par[B_INDEX]);
        return PID_BAD_VALUE;
    }
    return PID_OK;
}

int pid_set_parameters(pid_model *m, const double par[PID_N_PARAMETERS], char *msg, size_t len)
{
    if (check(par, msg, len) != PID_OK) return PID_BAD_VALUE;
    m->Kp = par[0];
    m->Ki = par[1];
    m->kdf = par[2] / par[3];
    m->T_f = par[3];
    m->T_ff = par[4];
    m->T_r = par[5];
    m->v_ff = par[6];
    m->b = par[7];
    m->h = 0.0;                                   /* coefficients of the new time constants */
    return PID_OK;
}

int pid_init(pid_model *m, const double par[PID_N_PARAMETERS], char *msg, size_t len)
{
    if (pid_set_parameters(m, par, msg, len) != PID_OK) return PID_BAD_VALUE;
    for (int i = 0; i < 3; i++) m->s.x[i] = 0.0;
    m->s.r = 0.0;
    m->s.y = 0.0;
    return PID_OK;
}

void pid_output(const pid_model *m, const double x[3], double r, double y, double out[3])
{
    double e_b = m->b * r - y;
    double v_r = (r - x[0]) / m->T_r;
    double s = v_r / m->v_ff;
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    double u_ff = m->T_ff * s;
    double u = m->Kp * e_b + m->Ki * x[1] + m->kdf * (e_b - x[2]) + u_ff;
    out[0] = u;
    out[1] = u_ff;
    out[2] = v_r;
}

int pid_step(pid_model *m, double r, double y, double h, char *msg, size_t len)
{
    if (!isfinite(r) || !isfinite(y)) {
        snprintf(msg, len, "inputs must be finite, got r = %.17g, y = %.17g", r, y);
        return PID_BAD_VALUE;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        snprintf(msg, len, "the step size h must be finite and > 0, got %.17g", h);
        return PID_BAD_VALUE;
    }
    double a_r, a_d;
    if (h == m->h) {
        a_r = m->a_r;
        a_d = m->a_d;
    } else {
        a_r = -expm1(-h / m->T_r);
        a_d = -expm1(-h / m->T_f);
    }
    const double *x = m->s.x;
    double e = r - y;
    double e_b = m->b * r - y;
    double nx[3], out[3];
    nx[0] = x[0] + (r - x[0]) * a_r;
    nx[1] = x[1] + h * e;
    nx[2] = x[2] + (e_b - x[2]) * a_d;
    pid_output(m, nx, r, y, out);
    for (int i = 0; i < 3; i++)
        if (!isfinite(nx[i]) || !isfinite(out[i])) {
            snprintf(msg, len, "the step would overflow: r = %.17g, y = %.17g, h = %.17g, x = [%.17g, %.17g, %.17g]",
                     r, y, h, x[0], x[1], x[2]);
            return PID_BAD_VALUE;
        }
    m->h = h;
    m->a_r = a_r;
    m->a_d = a_d;
    for (int i = 0; i < 3; i++) m->s.x[i] = nx[i];
    m->s.r = r;
    m->s.y = y;
    return PID_OK;
}

int pid_check_state(const pid_state *s, char *msg, size_t len)
{
    for (int i = 0; i < 3; i++)
        if (!isfinite(s->x[i])) {
            snprintf(msg, len, "PID state x[%d] must be finite, got %.17g", i, s->x[i]);
            return PID_BAD_VALUE;
        }
    if (!isfinite(s->r) || !isfinite(s->y)) {
        snprintf(msg, len, "PID state held inputs must be finite, got r = %.17g, y = %.17g", s->r, s->y);
        return PID_BAD_VALUE;
    }
    return PID_OK;
}
