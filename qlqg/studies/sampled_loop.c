/* The sampled-data servo loop as the drive runs it: the exported compensator step
 * (qlqg_compensator.c, loaded separately, called through a pointer) at a fixed sample time TS,
 * in closed loop with the stick-slip plant's C model (plant_fmu/plant_model.c and flow.c: the
 * C twin of the Python plant, the physics in one place). Compiled once by zig, called by
 * ctypes from qlqg/studies/sampled_loop.py.
 *
 * A sample k at t_k = k TS: the load angle y(t_k) is read (and quantized to an encoder's
 * count when quantum > 0), the step computes u_k from it; with delay 0 the plant gets u_k over
 * [t_k, t_k + TS], with delay 1 (one sample of computation) over [t_k + TS, t_k + 2 TS].
 *
 * A diverging loop is a result, not a failure: once y leaves DIVERGED_BOUND (1e3 times the
 * step, at least 1e3 rad) or the torque is not finite, the loop stops and the rest of y and u
 * is NaN, before the plant would refuse a non-finite torque and fail the run.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "plant_model.h"

#define DIVERGED_BOUND 1e3

typedef void (*init_fn)(void *state);
typedef double (*step_fn)(void *state, double r, double y);

/* y[0..n] = y(t_k), u[0..n-1] = the torque the plant got over [t_k, t_k + TS].
 * Returns 0, -1 (no memory) or the plant's status (the reason in msg). */
int sampled_loop(const double par[6], init_fn init, step_fn step, void *state, double TS, int delay,
                 double quantum, double r, int n, double *y, double *u, char *msg, size_t len)
{
    plant_model *p = malloc(sizeof *p);
    if (!p) return -1;
    const double x0[4] = {0.0, 0.0, 0.0, 0.0};
    int rc = plant_init(p, par, x0, 0.0, 0.0, msg, len);
    if (rc) { free(p); return rc; }
    init(state);
    double held = 0.0, out[5];
    const double bound = DIVERGED_BOUND * fmax(fabs(r), 1.0);
    int stuck;
    for (int k = 0; k < n; k++) {
        plant_outputs(p, out, &stuck);
        y[k] = out[0];
        double ym = quantum > 0.0 ? quantum * floor(out[0] / quantum + 0.5) : out[0];
        double uk = step(state, r, ym);
        double applied = delay ? held : uk;
        if (!(fabs(out[0]) <= bound) || !isfinite(applied) || !isfinite(uk)) {
            for (int j = k; j < n; j++) { y[j + 1] = NAN; u[j] = NAN; }
            free(p);
            return 0;
        }
        u[k] = applied;
        rc = plant_step(p, applied, 0.0, TS, msg, len);
        if (rc) { free(p); return rc; }
        held = uk;
    }
    plant_outputs(p, out, &stuck);
    y[n] = out[0];
    free(p);
    return 0;
}
