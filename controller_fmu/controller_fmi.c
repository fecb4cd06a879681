/* Controller.fmu and ControllerLQG.fmu (native): bind the compensator's C model
 * (controller_model.c) to the shared FMI 2.0 layer (qlqg/fmi/fmi2_slave.c). Variables as
 * in controller_fmu/controller_slave.py; the variable table, GUID and start values (gains
 * and model parameters of the design) and the design's nonlinearity (the IRIDF table, or
 * the linear gain of the LQG/LTR design), its T_c and whether it has integral action
 * (G, H of 5 entries, 7 states z, the fixed parameter prefilter) come from the generated
 * fmu_data.h. The tunable T_c_model scales the friction model by T_c_model / T_c. */
#include <math.h>
#include <stdio.h>

#include "controller_model.h"
#include "fmi2_model.h"
#include "fmu_data.h"

static const fmi_variable variables[] = FMU_VARIABLES;
#define N_VARS (sizeof variables / sizeof variables[0])

#if DESIGN_TABLE_N > 0
static const double table_x[DESIGN_TABLE_N] = DESIGN_TABLE_X;
static const double table_f[DESIGN_TABLE_N] = DESIGN_TABLE_F;
#else
static const double table_x[1] = {0.0}, table_f[1] = {0.0};
#endif

#if DESIGN_INTEGRAL
#define NM 5                                      /* the model's states: servo + integrator */
#define NZ 7                                      /* ... and x_e, r_f */
#else
#define NM 4
#define NZ 4
#endif
/* Layout version of model_save: 2 = (version, nz, z[nz], hint, u); 1 had no version field. */
#define STATE_VERSION 2u

/* The model object: this header, then the compensator's model in the storage sized to
 * the design (ctrl_model_size of its table and integral action: its segments and sample
 * stacks, not the C model's largest). */
typedef struct {
    double u;                                     /* the output u of the last step */
    size_t r, y, vu, z[NZ], G[NM], H[NM], par[5], T_c_model, prefilter;   /* value references */
} ctrl_fmu;

#define HEAD_BYTES ((sizeof(ctrl_fmu) + 15u) / 16u * 16u)   /* the model starts 16-byte aligned */
#define CTRL(f) ((ctrl_model *)(void *)((unsigned char *)(f) + HEAD_BYTES))
#define CTRL_C(f) ((const ctrl_model *)(const void *)((const unsigned char *)(f) + HEAD_BYTES))

const char *model_identifier(void) { return FMU_MODEL_IDENTIFIER; }
const char *model_guid(void) { return FMU_GUID; }
const fmi_variable *model_variables(size_t *n) { *n = N_VARS; return variables; }
size_t model_size(void) { return HEAD_BYTES + ctrl_model_size(DESIGN_TABLE_N, DESIGN_INTEGRAL); }

static int bind(size_t *slot, const char *name, char *msg, size_t len)
{
    *slot = fmi_find(variables, N_VARS, name);
    if (*slot == N_VARS) { snprintf(msg, len, "the FMU declares no variable %s", name); return MODEL_ERROR; }
    return MODEL_OK;
}

static void gains(const ctrl_fmu *f, const double *vals, double *G, double *H)
{
    for (int i = 0; i < NM; i++) { G[i] = vals[f->G[i]]; H[i] = vals[f->H[i]]; }
}

int model_init(void *model, const double *vals, char *msg, size_t len)
{
    ctrl_fmu *f = (ctrl_fmu *)model;
    char name[8];
    int rc = bind(&f->r, "r", msg, len) | bind(&f->y, "y", msg, len) | bind(&f->vu, "u", msg, len)
             | bind(&f->T_c_model, "T_c_model", msg, len);
    for (int i = 0; i < NZ; i++) {
        snprintf(name, sizeof name, "z[%d]", i + 1);
        rc |= bind(&f->z[i], name, msg, len);
    }
    for (int i = 0; i < NM; i++) {
        snprintf(name, sizeof name, "G[%d]", i + 1);
        rc |= bind(&f->G[i], name, msg, len);
        snprintf(name, sizeof name, "H[%d]", i + 1);
        rc |= bind(&f->H[i], name, msg, len);
    }
    for (int i = 0; i < 5; i++) rc |= bind(&f->par[i], ctrl_parameter_names[i], msg, len);
#if DESIGN_INTEGRAL
    rc |= bind(&f->prefilter, "prefilter", msg, len);
#endif
    if (rc) return MODEL_ERROR;
    double p[5], G[NM], H[NM], k;
    for (int i = 0; i < 5; i++) p[i] = vals[f->par[i]];
    gains(f, vals, G, H);
    double prefilter = DESIGN_INTEGRAL ? vals[f->prefilter] : 0.0;
    if (ctrl_init(CTRL(f), p, DESIGN_INTEGRAL, prefilter, G, H, DESIGN_TABLE_N, table_x, table_f,
                  DESIGN_LINEAR_GAIN, msg, len) != CTRL_OK)
        return MODEL_ERROR;                       /* (ctrl_init clears the model only, not the bindings) */
    if (ctrl_friction_scale(DESIGN_T_C, vals[f->T_c_model], &k, msg, len) != CTRL_OK) return MODEL_ERROR;
    if (k != 1.0 && ctrl_set_friction_scale(CTRL(f), k, msg, len) != CTRL_OK) return MODEL_ERROR;
    f->u = 0.0;
    return MODEL_OK;
}

void model_publish(const void *model, double *vals)
{
    const ctrl_fmu *f = (const ctrl_fmu *)model;
    double z[NZ];
    ctrl_get_z(CTRL_C(f), z);
    vals[f->vu] = f->u;
    for (int i = 0; i < NZ; i++) vals[f->z[i]] = z[i];
}

int model_step(void *model, const double *vals, double h, char *msg, size_t len)
{
    ctrl_fmu *f = (ctrl_fmu *)model;
    double u;
    int rc = ctrl_step(CTRL(f), vals[f->r], vals[f->y], h, &u, msg, len);
    if (rc == CTRL_OK) f->u = u;
    return rc == CTRL_OK ? MODEL_OK : rc == CTRL_STEP_ERROR ? MODEL_DISCARD : MODEL_ERROR;
}

/* All tunables at once (G, H and T_c_model): every value checked before anything changes. */
int model_tunable(void *model, const double *vals, char *msg, size_t len)
{
    ctrl_fmu *f = (ctrl_fmu *)model;
    double G[NM], H[NM], z[NZ], k;
    gains(f, vals, G, H);
    for (int i = 0; i < NM; i++)
        if (!(isfinite(G[i]) && isfinite(H[i]))) {
            snprintf(msg, len, "%s must be finite, got %s[%d] = %.17g", isfinite(G[i]) ? "H" : "G",
                     isfinite(G[i]) ? "H" : "G", i + 1, isfinite(G[i]) ? H[i] : G[i]);
            return MODEL_ERROR;
        }
    if (ctrl_friction_scale(DESIGN_T_C, vals[f->T_c_model], &k, msg, len) != CTRL_OK) return MODEL_ERROR;
    if (ctrl_check_friction_scale(CTRL(f), k, msg, len) != CTRL_OK) return MODEL_ERROR;
    if (ctrl_set_gains(CTRL(f), G, H, msg, len) != CTRL_OK) return MODEL_ERROR;
    if (k != CTRL(f)->friction_scale && ctrl_set_friction_scale(CTRL(f), k, msg, len) != CTRL_OK) return MODEL_ERROR;
    ctrl_get_z(CTRL(f), z);
    f->u = ctrl_output(CTRL(f), z);                 /* u = -G z with the new G */
    return MODEL_OK;
}

size_t model_state_size(void) { return 4 + 4 + NZ * 8 + 4 + 8; }

void model_save(const void *model, unsigned char *buf)
{
    const ctrl_fmu *f = (const ctrl_fmu *)model;
    fmi_put_i32(&buf, (int)STATE_VERSION);
    fmi_put_i32(&buf, NZ);
    for (int i = 0; i < NZ; i++) fmi_put_f64(&buf, CTRL_C(f)->s.z[i]);
    fmi_put_i32(&buf, CTRL_C(f)->s.hint);
    fmi_put_f64(&buf, f->u);
}

int model_load(void *model, const unsigned char *buf, char *msg, size_t len)
{
    ctrl_fmu *f = (ctrl_fmu *)model;
    ctrl_state s = {{0.0}, 0};
    int version = fmi_get_i32(&buf), nz = fmi_get_i32(&buf);
    if (version != (int)STATE_VERSION || nz != NZ) {
        snprintf(msg, len, "controller state layout %d with %d states, this FMU reads layout %u with %d",
                 version, nz, STATE_VERSION, NZ);
        return MODEL_ERROR;
    }
    for (int i = 0; i < NZ; i++) s.z[i] = fmi_get_f64(&buf);
    s.hint = fmi_get_i32(&buf);
    double u = fmi_get_f64(&buf);
    if (ctrl_check_state(CTRL(f), &s, msg, len) != CTRL_OK) return MODEL_ERROR;
    if (!isfinite(u)) { snprintf(msg, len, "controller state u must be finite, got %.17g", u); return MODEL_ERROR; }
    CTRL(f)->s = s;
    f->u = u;
    return MODEL_OK;
}
