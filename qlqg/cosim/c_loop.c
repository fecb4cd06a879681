/* The closed-loop stepper's loop in C (qlqg/cosim/c_loop.py): the plant's C model
 * (plant_fmu/plant_model.c) and a controller's C model (controller_fmu/controller_model.c, the
 * compensator of Eq. (37)-(38), or pid_model.c, the PID baseline) stepped together exactly as
 * closed_loop.py steps their Python twins, coupled as its _jacobi or _heun:
 *
 *   jacobi: over [t_j, t_j + h] the plant holds u(t_j) and tau_d(t_j), the controller r(t_j)
 *           and y(t_j); both step from t_j;
 *   heun:   a predictor of both with u(t_j), y(t_j) held, then both again from t_j with the
 *           trapezoidal means held; r and tau_d at mid-step (the compensator only: its output
 *           of a state is -G z).
 *
 * No Python between the steps: a loop then costs the models' own work. Compiled with the C
 * plant into one library (c_plant.py's), so the plant_model it steps is the CPlant's own, its
 * state and step tables included. */
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "controller_model.h"
#include "pid_model.h"
#include "plant_model.h"

#define C_LOOP_COMPENSATOR 0
#define C_LOOP_PID 1
#define C_LOOP_JACOBI 0
#define C_LOOP_HEUN 1
#define C_LOOP_NO_MEMORY -1
#define C_LOOP_BAD_CALL -2

size_t c_loop_pid_size(void) { return sizeof(pid_model); }

/* One controller step with (r, y) held over h: its output at the step's end in *u. */
static int controller_step(int kind, void *ctrl, double r, double y, double h, double *u, char *msg, size_t len)
{
    if (kind == C_LOOP_COMPENSATOR) return ctrl_step((ctrl_model *)ctrl, r, y, h, u, msg, len);
    pid_model *m = (pid_model *)ctrl;
    int rc = pid_step(m, r, y, h, msg, len);
    if (rc) return rc;
    double out[3];
    pid_output(m, m->s.x, m->s.r, m->s.y, out);      /* (u, u_ff, v_r), as pid.PID.step answers */
    *u = out[0];
    return 0;
}

/* The controller's state as the Python loop carries it: the compensator's z (n entries), the PID's x (3). */
static void controller_state(int kind, const void *ctrl, double *out)
{
    if (kind == C_LOOP_COMPENSATOR) {
        const ctrl_model *c = (const ctrl_model *)ctrl;
        memcpy(out, c->s.z, sizeof(double) * (size_t)c->n);
    } else {
        memcpy(out, ((const pid_model *)ctrl)->s.x, sizeof(double) * 3);
    }
}

/* closed_loop._heun: the predictor on a copy of the plant and from the controller's state,
 * which is then restored for the corrector. */
static int heun_step(plant_model *p, plant_model *probe, ctrl_model *c, double *uk, double r, double tau,
                     double h, char *msg, size_t len)
{
    double y0 = p->s.x[0], u1, unused;
    *probe = *p;
    int rc = plant_step(probe, *uk, tau, h, msg, len);
    if (rc) return rc;
    ctrl_state saved = c->s;
    rc = ctrl_step(c, r, y0, h, &u1, msg, len);
    c->s = saved;
    if (rc) return rc;
    rc = plant_step(p, 0.5 * (*uk + u1), tau, h, msg, len);
    if (rc) return rc;
    rc = ctrl_step(c, r, 0.5 * (y0 + probe->s.x[0]), h, &unused, msg, len);
    if (rc) return rc;
    *uk = ctrl_output(c, c->s.z);
    return 0;
}

static void record(const plant_model *p, int kind, const void *ctrl, double uk, int k, double *x, double *u,
                   int *mode, double *z, int nz)
{
    for (int i = 0; i < 4; i++) x[4 * (size_t)k + i] = p->s.x[i];
    u[k] = uk;
    mode[k] = p->s.mode;
    if (nz > 0) controller_state(kind, ctrl, z + (size_t)nz * k);
}

/* n steps of h from the plant's and controller's present states, u0 held over the first.
 * r[j], tau[j]: the command and load disturbance where the coupling samples them (j < n).
 * Records every `every`-th step, k = 0..n/every (the states at t = k every h): x[4 k + i]
 * (x1..x4), u[k] (the controller's output, u[0] = u0), mode[k] and, with nz > 0, the
 * controller's state z[nz k + i]. Returns 0, or the failing model's status with its reason in
 * msg (the records then stop), C_LOOP_NO_MEMORY, or C_LOOP_BAD_CALL (heun with a PID). */
int c_loop_run(plant_model *p, int kind, void *ctrl, int coupling, double u0, int n, double h, int every,
               const double *r, const double *tau, double *x, double *u, int *mode, double *z, int nz,
               char *msg, size_t len)
{
    if (every < 1 || (coupling == C_LOOP_HEUN && kind != C_LOOP_COMPENSATOR)) return C_LOOP_BAD_CALL;
    plant_model *probe = coupling == C_LOOP_HEUN ? malloc(sizeof *probe) : NULL;
    if (coupling == C_LOOP_HEUN && !probe) return C_LOOP_NO_MEMORY;
    double uk = u0;
    int rc = 0;
    record(p, kind, ctrl, uk, 0, x, u, mode, z, nz);
    for (int j = 0; j < n; j++) {
        if (coupling == C_LOOP_HEUN) {
            rc = heun_step(p, probe, (ctrl_model *)ctrl, &uk, r[j], tau[j], h, msg, len);
        } else {
            double y = p->s.x[0];
            rc = plant_step(p, uk, tau[j], h, msg, len);
            if (!rc) rc = controller_step(kind, ctrl, r[j], y, h, &uk, msg, len);
        }
        if (rc) break;
        if ((j + 1) % every == 0) record(p, kind, ctrl, uk, (j + 1) / every, x, u, mode, z, nz);
    }
    free(probe);
    return rc;
}
