/* ControllerPID.fmu (native): bind the PID's C model (pid_model.c) to the shared FMI 2.0
 * layer (qlqg/fmi/fmi2_slave.c). Variables as in controller_fmu/pid_slave.py; the variable
 * table, GUID and start values (the tuning) come from the generated fmu_data.h. */
#include <math.h>
#include <stdio.h>

#include "fmi2_model.h"
#include "fmu_data.h"
#include "pid_model.h"

static const fmi_variable variables[] = FMU_VARIABLES;
#define N_VARS (sizeof variables / sizeof variables[0])

static const char *const output_names[6] = {"u", "u_ff", "v_r", "r_f", "x_i", "x_d"};

typedef struct {
    pid_model m;
    size_t r, y, out[6], par[PID_N_PARAMETERS];   /* value references */
} pid_fmu;

const char *model_identifier(void) { return FMU_MODEL_IDENTIFIER; }
const char *model_guid(void) { return FMU_GUID; }
const fmi_variable *model_variables(size_t *n) { *n = N_VARS; return variables; }
size_t model_size(void) { return sizeof(pid_fmu); }

static int bind(size_t *slot, const char *name, char *msg, size_t len)
{
    *slot = fmi_find(variables, N_VARS, name);
    if (*slot == N_VARS) { snprintf(msg, len, "the FMU declares no variable %s", name); return MODEL_ERROR; }
    return MODEL_OK;
}

static void parameters(const pid_fmu *f, const double *vals, double *p)
{
    for (int i = 0; i < PID_N_PARAMETERS; i++) p[i] = vals[f->par[i]];
}

int model_init(void *model, const double *vals, char *msg, size_t len)
{
    pid_fmu *f = (pid_fmu *)model;
    int rc = bind(&f->r, "r", msg, len) | bind(&f->y, "y", msg, len);
    for (int i = 0; i < 6; i++) rc |= bind(&f->out[i], output_names[i], msg, len);
    for (int i = 0; i < PID_N_PARAMETERS; i++) rc |= bind(&f->par[i], pid_parameter_names[i], msg, len);
    if (rc) return MODEL_ERROR;
    double p[PID_N_PARAMETERS];
    parameters(f, vals, p);
    return pid_init(&f->m, p, msg, len) == PID_OK ? MODEL_OK : MODEL_ERROR;
}

void model_publish(const void *model, double *vals)
{
    const pid_fmu *f = (const pid_fmu *)model;
    double out[3];
    pid_output(&f->m, f->m.s.x, f->m.s.r, f->m.s.y, out);
    for (int i = 0; i < 3; i++) vals[f->out[i]] = out[i];
    for (int i = 0; i < 3; i++) vals[f->out[3 + i]] = f->m.s.x[i];
}

int model_step(void *model, const double *vals, double h, char *msg, size_t len)
{
    pid_fmu *f = (pid_fmu *)model;
    return pid_step(&f->m, vals[f->r], vals[f->y], h, msg, len) == PID_OK ? MODEL_OK : MODEL_ERROR;
}

int model_tunable(void *model, const double *vals, char *msg, size_t len)
{
    pid_fmu *f = (pid_fmu *)model;
    double p[PID_N_PARAMETERS];
    parameters(f, vals, p);
    return pid_set_parameters(&f->m, p, msg, len) == PID_OK ? MODEL_OK : MODEL_ERROR;
}

size_t model_state_size(void) { return 5 * 8; }

void model_save(const void *model, unsigned char *buf)
{
    const pid_fmu *f = (const pid_fmu *)model;
    for (int i = 0; i < 3; i++) fmi_put_f64(&buf, f->m.s.x[i]);
    fmi_put_f64(&buf, f->m.s.r);
    fmi_put_f64(&buf, f->m.s.y);
}

int model_load(void *model, const unsigned char *buf, char *msg, size_t len)
{
    pid_fmu *f = (pid_fmu *)model;
    pid_state s;
    for (int i = 0; i < 3; i++) s.x[i] = fmi_get_f64(&buf);
    s.r = fmi_get_f64(&buf);
    s.y = fmi_get_f64(&buf);
    if (pid_check_state(&s, msg, len) != PID_OK) return MODEL_ERROR;
    f->m.s = s;
    return MODEL_OK;
}
