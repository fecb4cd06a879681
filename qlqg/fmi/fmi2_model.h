/* What a model provides to the shared FMI co-simulation layers (fmi2_slave.c, fmi3_slave.c).
 *
 * One binding file per FMU (plant_fmu/plant_fmi.c, controller_fmu/controller_fmi.c)
 * implements these functions on top of its C model; all FMI plumbing (state machine,
 * value checks, status codes, logging, FMU state) is fmi_core.c, written once for both.
 * Variables are Real or Boolean, all values are kept by the layer as doubles indexed by
 * value reference (vr == index in the variable table, checked at instantiation).
 */
#ifndef QLQG_FMI2_MODEL_H
#define QLQG_FMI2_MODEL_H

#include <stddef.h>
#include <string.h>

enum { FMI_REAL = 1, FMI_BOOLEAN = 2 };
enum { FMI_PARAMETER = 1, FMI_INPUT = 2, FMI_OUTPUT = 3 };
enum { FMI_FIXED = 1, FMI_TUNABLE = 2, FMI_CONTINUOUS = 3, FMI_DISCRETE = 4 };

typedef struct {
    const char *name;
    unsigned vr;
    int type, causality, variability;
    double start;
} fmi_variable;

/* The longest communication step any model takes, s (controller_model.h CTRL_MAX_STEP_SIZE and
 * plant_model.h PLANT_MAX_STEP_SIZE are this value): a longer fmi2DoStep / fmi3DoStep is answered
 * by the layer with fmi2Discard / fmi3Discard before the model is called (a shorter step works). */
#define FMI_MAX_STEP_SIZE 1e5

/* model_* status */
#define MODEL_OK 0
#define MODEL_DISCARD 1   /* the step was not done (state unchanged); a shorter one may work */
#define MODEL_ERROR 2     /* a bad value (state unchanged) */

/* the FMU's identity and variables (from its generated fmu_data.h) */
const char *model_identifier(void);
const char *model_guid(void);
const fmi_variable *model_variables(size_t *n);

/* bytes of the model object (allocated once per instance by the layer) */
size_t model_size(void);
/* Build the model from the parameter and start values in vals (fmi2ExitInitializationMode,
 * fmi2SetFMUstate). MODEL_ERROR with a message naming a bad parameter. */
int model_init(void *model, const double *vals, char *msg, size_t len);
/* Write the outputs of the model's current state into vals. */
void model_publish(const void *model, double *vals);
/* Advance over h with the inputs in vals; the model changes only on MODEL_OK. */
int model_step(void *model, const double *vals, double h, char *msg, size_t len);
/* Take the tunable parameters in vals (all of them); nothing changes on error. */
int model_tunable(void *model, const double *vals, char *msg, size_t len);
/* The dynamic state, as model_state_size() bytes in a fixed little-endian-independent layout
 * (what the layer's FMU state blob carries after the variables). */
size_t model_state_size(void);
void model_save(const void *model, unsigned char *buf);
/* Restore a saved state into a model built by model_init; validated first, nothing
 * changes on MODEL_ERROR. */
int model_load(void *model, const unsigned char *buf, char *msg, size_t len);

/* Byte layout helpers for model_save / model_load: little-endian, whatever the host. */
static inline void fmi_put_f64(unsigned char **p, double d)
{
    unsigned char b[8];
    unsigned long long v = 0;
    memcpy(&v, &d, 8);
    for (int i = 0; i < 8; i++) b[i] = (unsigned char)(v >> (8 * i));
    memcpy(*p, b, 8);
    *p += 8;
}
static inline double fmi_get_f64(const unsigned char **p)
{
    unsigned long long v = 0;
    double d;
    for (int i = 0; i < 8; i++) v |= (unsigned long long)(*p)[i] << (8 * i);
    *p += 8;
    memcpy(&d, &v, 8);
    return d;
}
static inline void fmi_put_i32(unsigned char **p, int x)
{
    unsigned long v = (unsigned long)x & 0xffffffffUL;
    for (int i = 0; i < 4; i++) (*p)[i] = (unsigned char)(v >> (8 * i));
    *p += 4;
}
static inline int fmi_get_i32(const unsigned char **p)
{
    unsigned long v = 0;
    for (int i = 0; i < 4; i++) v |= (unsigned long)(*p)[i] << (8 * i);
    *p += 4;
    return v & 0x80000000UL ? (int)(v - 0x100000000UL) : (int)v;
}

/* Index of the variable called name in the table, or n if there is none. */
static inline size_t fmi_find(const fmi_variable *vars, size_t n, const char *name)
{
    for (size_t i = 0; i < n; i++)
        if (strcmp(vars[i].name, name) == 0) return i;
    return n;
}

#endif
