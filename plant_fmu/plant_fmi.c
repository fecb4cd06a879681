/* Plant.fmu (native): binds the stick-slip servo's C model (plant_model.c) to the shared
 * FMI 2.0 layer (qlqg/fmi/fmi2_slave.c). Variables as in plant_fmu/plant_slave.py; their
 * table, the GUID and the start values come from the generated fmu_data.h. */
#include <stdio.h>

#include "fmi2_model.h"
#include "fmu_data.h"
#include "plant_model.h"

static const fmi_variable variables[] = FMU_VARIABLES;
#define N_VARS (sizeof variables / sizeof variables[0])

static const char *const output_names[4] = {"theta_L", "omega_L", "twist", "omega_m"};
static const char *const start_names[4] = {"theta_L_start", "omega_L_start", "twist_start", "omega_m_start"};

typedef struct {
    plant_model m;
    size_t u, tau_d, x[4], tau_f, stuck, par[6], x0[4];   /* value references */
} plant_fmu;

const char *model_identifier(void) { return FMU_MODEL_IDENTIFIER; }
const char *model_guid(void) { return FMU_GUID; }
const fmi_variable *model_variables(size_t *n) { *n = N_VARS; return variables; }
size_t model_size(void) { return sizeof(plant_fmu); }

static int bind(size_t *slot, const char *name, char *msg, size_t len)
{
    *slot = fmi_find(variables, N_VARS, name);
    if (*slot == N_VARS) { snprintf(msg, len, "the FMU declares no variable %s", name); return MODEL_ERROR; }
    return MODEL_OK;
}

int model_init(void *model, const double *vals, char *msg, size_t len)
{
    plant_fmu *f = (plant_fmu *)model;
    size_t u, tau_d, x[4], tau_f, stuck, par[6], x0[4];
    int rc = bind(&u, "u", msg, len) | bind(&tau_d, "tau_d", msg, len) | bind(&tau_f, "tau_f", msg, len)
             | bind(&stuck, "stuck", msg, len);
    for (int i = 0; i < 4; i++) rc |= bind(&x[i], output_names[i], msg, len) | bind(&x0[i], start_names[i], msg, len);
    for (int i = 0; i < 6; i++) rc |= bind(&par[i], plant_parameter_names[i], msg, len);
    if (rc) return MODEL_ERROR;
    double p[6], xs[4];
    for (int i = 0; i < 6; i++) p[i] = vals[par[i]];
    for (int i = 0; i < 4; i++) xs[i] = vals[x0[i]];
    if (plant_init(&f->m, p, xs, vals[u], vals[tau_d], msg, len) != PLANT_OK) return MODEL_ERROR;
    f->u = u; f->tau_d = tau_d; f->tau_f = tau_f; f->stuck = stuck;
    for (int i = 0; i < 4; i++) { f->x[i] = x[i]; f->x0[i] = x0[i]; }
    for (int i = 0; i < 6; i++) f->par[i] = par[i];
    return MODEL_OK;
}

void model_publish(const void *model, double *vals)
{
    const plant_fmu *f = (const plant_fmu *)model;
    double out[5];
    int stuck;
    plant_outputs(&f->m, out, &stuck);
    for (int i = 0; i < 4; i++) vals[f->x[i]] = out[i];
    vals[f->tau_f] = out[4];
    vals[f->stuck] = stuck ? 1.0 : 0.0;
}

int model_step(void *model, const double *vals, double h, char *msg, size_t len)
{
    plant_fmu *f = (plant_fmu *)model;
    int rc = plant_step(&f->m, vals[f->u], vals[f->tau_d], h, msg, len);
    return rc == PLANT_OK ? MODEL_OK : rc == PLANT_STEP_ERROR ? MODEL_DISCARD : MODEL_ERROR;
}

int model_tunable(void *model, const double *vals, char *msg, size_t len)
{
    (void)model; (void)vals; (void)msg; (void)len;
    return MODEL_OK;                                /* the plant has no tunable parameters */
}

size_t model_state_size(void) { return 4 * 8 + 4 + 2 * 8; }

void model_save(const void *model, unsigned char *buf)
{
    const plant_state *s = &((const plant_fmu *)model)->m.s;
    for (int i = 0; i < 4; i++) fmi_put_f64(&buf, s->x[i]);
    fmi_put_i32(&buf, s->mode);
    fmi_put_f64(&buf, s->u);
    fmi_put_f64(&buf, s->tau_d);
}

int model_load(void *model, const unsigned char *buf, char *msg, size_t len)
{
    plant_fmu *f = (plant_fmu *)model;
    plant_state s;
    for (int i = 0; i < 4; i++) s.x[i] = fmi_get_f64(&buf);
    s.mode = fmi_get_i32(&buf);
    s.u = fmi_get_f64(&buf);
    s.tau_d = fmi_get_f64(&buf);
    if (plant_check_state(&f->m, &s, msg, len) != PLANT_OK) return MODEL_ERROR;
    f->m.s = s;
    return MODEL_OK;
}
