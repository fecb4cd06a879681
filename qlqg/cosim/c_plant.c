/* The C plant of the closed-loop stepper (qlqg/cosim/c_plant.py) around plant_fmu/plant_model.c:
 * where its state lies, the Python model's transition tables, and a step that hands the steps
 * with a friction event back to the Python model (whose bits there differ: see c_plant.py). */
#include <stddef.h>
#include <string.h>

#include "plant_model.h"

/* c_plant_step's status when the step located a friction event (its state is left unchanged) */
#define C_PLANT_EVENT 3

size_t c_plant_state_offset(void) { return offsetof(plant_model, s); }

size_t c_plant_state_size(void) { return sizeof(plant_state); }

/* The transition tables of the step size h (what set_tables computes), the Python model's. */
void c_plant_set_tables(plant_model *p, double h, const double P[16], const double Gm[8], const double Ps[4],
                        const double Gs[2])
{
    memcpy(p->P, P, sizeof p->P);
    memcpy(p->Gm, Gm, sizeof p->Gm);
    memcpy(p->Ps, Ps, sizeof p->Ps);
    memcpy(p->Gs, Gs, sizeof p->Gs);
    p->h_tab = h;
}

/* plant_step; with events_back, a step with a friction event is undone and answered C_PLANT_EVENT. */
int c_plant_step(plant_model *p, double u, double tau_d, double h, int events_back, char *msg, size_t len)
{
    plant_state before = p->s;
    int rc = plant_step(p, u, tau_d, h, msg, len);
    if (rc == PLANT_OK && events_back && p->last_events > 0) {
        p->s = before;
        return C_PLANT_EVENT;
    }
    return rc;
}
