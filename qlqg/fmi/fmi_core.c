/* The FMI core shared by the FMI 2.0 and 3.0 co-simulation layers (C99, no Python): see fmi_core.h.
 *
 * Design as in the Modelica Reference FMUs (src/cosimulation.c beside fmi2Functions.c and
 * fmi3Functions.c): the standards differ in their entry points and types, not in what an
 * instance is, so the instance, its checks and its FMU state are written once.
 *
 * Statuses: a bad value (a non-finite input or parameter, a variable that cannot be set now,
 * h <= 0, an invalid parameter at the exit from initialization) is answered with FMI_ERROR and
 * a message through the layer's logger naming it; the model is left unchanged and the instance
 * enters the Error state, from which a state saved before, a reset or freeing continue. A step
 * the model cannot complete (overflow, chattering) or longer than FMI_MAX_STEP_SIZE answers
 * FMI_DISCARD, state unchanged (step discarded: restore a state, or terminate). A step ending past
 * a defined stopTime is an error.
 *
 * Time: currentCommunicationPoint must be the FMU's time up to the rounding of the master's own
 * time arithmetic (time_tolerance: 16 units in the last place of t, or 1e-9 h).
 *
 * FMU state: one serialized form for getting and serializing, tagged with the layer's magic, a
 * format version, the model identifier and GUID, and an FNV-1a checksum; a blob that is corrupt,
 * of another FMU, of the other FMI version or of another format version is refused with FMI_ERROR.
 * Its header (magic, format, identifier, GUID, layout) is checked field by field before anything
 * behind it is read or written, so a smaller state object of another FMU is never overrun.
 * Restoring rebuilds the model from the blob's parameters into a second model object and swaps
 * it in only when everything checked out, so a replay is bitwise identical.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_core.h"

/* ------------------------------------------------------------ logging and errors */
void fmi_core_log(const fmi_core *S, int status, const char *category, const char *fmt, ...)
{
    char buf[1400];
    va_list ap;
    if (!S || !S->layer) return;
    if (status == FMI_OK && !S->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    S->layer->log(S, status, category, buf);
}

int fmi_core_fail(fmi_core *S, const char *fn, const char *fmt, ...)
{
    char buf[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    FMI_LOG_ERROR(S, "%s: %s", fn, buf);
    S->state = FMI_ERROR_STATE;
    return FMI_ERROR;
}

static const char *state_name(const fmi_core *S)
{
    switch (S->state) {
    case FMI_INSTANTIATED: return "Instantiated";
    case FMI_INITIALIZATION_MODE: return "InitializationMode";
    case FMI_STEP_MODE: return S->layer->step_mode;
    case FMI_STEP_DISCARDED: return S->layer->step_discarded;
    case FMI_TERMINATED: return "Terminated";
    case FMI_ERROR_STATE: return "Error";
    default: return "StartAndEnd";
    }
}

int fmi_core_allowed(const fmi_core *S, const char *fn, int mask)
{
    if (!S) return 0;
    if (S->state & mask) return 1;
    FMI_LOG_ERROR(S, "%s must not be called in state %s", fn, state_name(S));
    return 0;
}

static const char *causality_name(int c)
{
    return c == FMI_PARAMETER ? "parameter" : c == FMI_INPUT ? "input" : "output";
}

/* ------------------------------------------------------------ life cycle */
static void set_start_values(fmi_core *S)
{
    for (size_t i = 0; i < S->n; i++) S->vals[i] = S->vars[i].start;
    S->time = 0.0;
    S->stop_defined = 0;
    S->stop_time = INFINITY;
}

/* Outputs before initialization: the model built from the current values, if valid. */
static void preview(fmi_core *S)
{
    char msg[512];
    if (model_init(S->spare, S->vals, msg, sizeof msg) == MODEL_OK) model_publish(S->spare, S->vals);
}

int fmi_core_instantiate(fmi_core *S, const fmi_layer *layer, const char *name, int logging, const char *fn)
{
    S->layer = layer;
    S->logging = logging ? 1 : 0;
    S->vars = model_variables(&S->n);
    S->name = (char *)malloc(strlen(name) + 1);
    S->vals = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->tmp = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->model = calloc(1, model_size());
    S->spare = calloc(1, model_size());
    if (S->name) strcpy(S->name, name);
    if (!S->name || !S->vals || !S->tmp || !S->model || !S->spare) {
        fmi_core_log(S, FMI_FATAL, "logStatusFatal", "%s: out of memory", fn);
        return FMI_FATAL;
    }
    for (size_t i = 0; i < S->n; i++)
        if (S->vars[i].vr != i) {
            FMI_LOG_ERROR(S, "%s: the variable table is not indexed by value reference", fn);
            return FMI_ERROR;
        }
    set_start_values(S);
    preview(S);
    S->state = FMI_INSTANTIATED;
    return FMI_OK;
}

void fmi_core_free(fmi_core *S)
{
    free(S->name);
    free(S->vals);
    free(S->tmp);
    free(S->model);
    free(S->spare);
}

int fmi_core_setup(fmi_core *S, const char *fn, double startTime, int stopTimeDefined, double stopTime)
{
    if (!isfinite(startTime)) return fmi_core_fail(S, fn, "startTime must be finite, got %.17g", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fmi_core_fail(S, fn, "stopTime %.17g is before startTime %.17g", stopTime, startTime);
    S->time = startTime;
    S->stop_defined = stopTimeDefined ? 1 : 0;
    S->stop_time = stopTimeDefined ? stopTime : INFINITY;
    return FMI_OK;
}

int fmi_core_exit_initialization(fmi_core *S, const char *fn)
{
    if (model_init(S->model, S->vals, S->msg, sizeof S->msg) != MODEL_OK) return fmi_core_fail(S, fn, "%s", S->msg);
    model_publish(S->model, S->vals);
    S->state = FMI_STEP_MODE;          /* no event mode: straight to stepping */
    return FMI_OK;
}

void fmi_core_reset(fmi_core *S)
{
    set_start_values(S);
    preview(S);
    S->state = FMI_INSTANTIATED;
}

/* ------------------------------------------------------------ setting values */
const char *fmi_core_settable(const fmi_core *S, size_t i)
{
    const fmi_variable *v = &S->vars[i];
    if (v->causality == FMI_OUTPUT) return "it is an output";
    if (S->state == FMI_STEP_MODE && v->causality == FMI_PARAMETER && v->variability != FMI_TUNABLE)
        return "it is a fixed parameter and the FMU is initialized";
    return NULL;
}

int fmi_core_check_real(fmi_core *S, const char *fn, size_t i, double value, int *tunable)
{
    const fmi_variable *v = &S->vars[i];
    const char *why = fmi_core_settable(S, i);
    if (why) return fmi_core_fail(S, fn, "%s cannot be set: %s", v->name, why);
    if (!isfinite(value))
        return fmi_core_fail(S, fn, "%s %s must be finite, got %.17g", causality_name(v->causality), v->name, value);
    *tunable |= v->causality == FMI_PARAMETER;
    return FMI_OK;
}

int fmi_core_commit(fmi_core *S, const char *fn, int tunable)
{
    if (S->state == FMI_STEP_MODE && tunable) {   /* the model checks all its tunable parameters */
        if (model_tunable(S->model, S->tmp, S->msg, sizeof S->msg) != MODEL_OK)
            return fmi_core_fail(S, fn, "%s", S->msg);
        memcpy(S->vals, S->tmp, S->n * sizeof(double));
        model_publish(S->model, S->vals);
        return FMI_OK;
    }
    memcpy(S->vals, S->tmp, S->n * sizeof(double));
    if (S->state != FMI_STEP_MODE) preview(S);
    return FMI_OK;
}

/* ------------------------------------------------------------ the step */
/* The distance from |x| to the next smaller double: the representable spacing at x (finite
 * for every finite x, 0 at x = 0). */
static double spacing(double x)
{
    x = fabs(x);
    return x - nextafter(x, 0.0);
}

/* How far two times may differ and still be the same communication point: 16 units in the last
 * place of t, the rounding of a master's own time arithmetic (t_k + h against t0 + (k+1) h, or
 * a time grid read back: 2 ulps at most), or a billionth of the step, the rounding of a master's
 * h (t_{k+1} - t_k computed apart from its grid), whichever is more. No real part of a step can
 * be skipped: an absolute or relative-to-t bound (1e-9 max(1, |t|)) let a master skip 0.5 s at
 * t = 1e9 s and 1e5 s at t = 1e15 s. */
static double time_tolerance(double a, double b, double h)
{
    double ulp = 16.0 * spacing(fabs(a) > fabs(b) ? a : b);
    return ulp > 1e-9 * h ? ulp : 1e-9 * h;
}

/* How far a step may end past a defined stopTime and still end at it: the rounding of the
 * master's time (64 units in the last place of stopTime; more than time_tolerance allows, since
 * a master adding h step by step accumulates it) or a thousandth of the step, whichever is more. */
static double stop_tolerance(double stop, double h)
{
    double ulp = 64.0 * spacing(stop);
    return ulp > 1e-3 * h ? ulp : 1e-3 * h;
}

/* A step the FMU does not take (state unchanged): a shorter one may work. */
static int discard(fmi_core *S)
{
    S->state = FMI_STEP_DISCARDED;
    return FMI_DISCARD;
}

int fmi_core_do_step(fmi_core *S, const char *fn, double t, double h)
{
    const fmi_layer *L = S->layer;
    if (!(h > 0.0) || !isfinite(h)) return fmi_core_fail(S, fn, "the step size h must be finite and > 0, got %.17g", h);
    if (!isfinite(t) || fabs(t - S->time) > time_tolerance(t, S->time, h))
        return fmi_core_fail(S, fn, "currentCommunicationPoint %.17g is not the FMU's time %.17g (they differ by %.3g s, "
                             "more than the rounding of %s time, %.3g s)", t, S->time, t - S->time, L->timekeeper,
                             time_tolerance(t, S->time, h));
    if (S->stop_defined && t + h - S->stop_time > stop_tolerance(S->stop_time, h))
        return fmi_core_fail(S, fn, "the step from t = %.17g over h = %.17g ends at %.17g, past the stopTime %.17g of "
                             "%s (%s: computing past a defined stopTime is an error)", t, h, t + h, S->stop_time,
                             L->stop_fn, L->version);
    if (h > FMI_MAX_STEP_SIZE) {     /* a shorter step will do: discard, the instance lives on */
        fmi_core_log(S, FMI_DISCARD, "logStatusDiscard", "%s at t = %.17g: the step size h = %.17g s is longer than "
                     "this FMU's MAX_STEP_SIZE = %g s; nothing was computed, repeat with shorter steps", fn, t, h,
                     FMI_MAX_STEP_SIZE);
        return discard(S);
    }
    int rc = model_step(S->model, S->vals, h, S->msg, sizeof S->msg);
    if (rc == MODEL_DISCARD) {
        fmi_core_log(S, FMI_DISCARD, "logStatusDiscard", "%s at t = %.17g: %s", fn, t, S->msg);
        return discard(S);
    }
    if (rc != MODEL_OK) return fmi_core_fail(S, fn, "at t = %.17g: %s", t, S->msg);
    model_publish(S->model, S->vals);
    S->time = t + h;
    return FMI_OK;
}

/* ------------------------------------------------------------ FMU state: the blob */
#define BLOB_FORMAT 1u
#define ID_LEN 64

/* magic, format, identifier, GUID, n, model state size, state, time, values, model, checksum */
static size_t blob_size(const fmi_core *S)
{
    return 8 + 4 + ID_LEN + ID_LEN + 4 + 4 + 4 + 8 + 8 * S->n + model_state_size() + 8;
}

static uint64_t fnv1a(const unsigned char *p, size_t n)
{
    uint64_t h = 14695981039346656037ull;
    for (size_t i = 0; i < n; i++) { h ^= p[i]; h *= 1099511628211ull; }
    return h;
}

static void put_u32(unsigned char **p, uint32_t v) { for (int i = 0; i < 4; i++) *(*p)++ = (unsigned char)(v >> (8 * i)); }
static uint32_t get_u32(const unsigned char **p)
{
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v |= (uint32_t)(*(*p)++) << (8 * i);
    return v;
}
static void put_u64(unsigned char **p, uint64_t v) { for (int i = 0; i < 8; i++) *(*p)++ = (unsigned char)(v >> (8 * i)); }
static uint64_t get_u64(const unsigned char **p)
{
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v |= (uint64_t)(*(*p)++) << (8 * i);
    return v;
}
static void put_f64(unsigned char **p, double d) { uint64_t v; memcpy(&v, &d, 8); put_u64(p, v); }
static double get_f64(const unsigned char **p) { uint64_t v = get_u64(p); double d; memcpy(&d, &v, 8); return d; }
static void put_str(unsigned char **p, const char *s)
{
    memset(*p, 0, ID_LEN);
    strncpy((char *)*p, s, ID_LEN - 1);
    *p += ID_LEN;
}

/* Read a NUL-padded ID_LEN field into id (always terminated). */
static void get_str(const unsigned char **p, char *id)
{
    memcpy(id, *p, ID_LEN);
    id[ID_LEN - 1] = 0;
    *p += ID_LEN;
}

static void serialize(const fmi_core *S, unsigned char *buf)
{
    unsigned char *p = buf;
    memcpy(p, S->layer->magic, 8);
    p += 8;
    put_u32(&p, BLOB_FORMAT);
    put_str(&p, model_identifier());
    put_str(&p, model_guid());
    put_u32(&p, (uint32_t)S->n);
    put_u32(&p, (uint32_t)model_state_size());
    put_u32(&p, (uint32_t)S->state);
    put_f64(&p, S->time);
    for (size_t i = 0; i < S->n; i++) put_f64(&p, S->vals[i]);
    if (S->state & FMI_BUILT) model_save(S->model, p);
    else memset(p, 0, model_state_size());
    p += model_state_size();
    put_u64(&p, fnv1a(buf, (size_t)(p - buf)));
}

/* Is buf a state object of this very FMU (layer, build and layout)? Checked field by field in the
 * order of the layout, each only after the ones before it matched: the magic byte by byte (an
 * object of an unrelated FMU is read no further than its first differing byte), then the format
 * version, identifier, GUID, variable count and model state size, which every state of every
 * qlqg-servo native FMU carries in its first 148 bytes. Only when they all match is the length
 * known to be blob_size(S); nothing behind the header is read before. NULL if it is, else why not
 * (in S->msg). */
static const char *foreign(fmi_core *S, const unsigned char *buf)
{
    const unsigned char *p = buf;
    char id[ID_LEN];
    for (int i = 0; i < 8; i++)
        if (buf[i] != (unsigned char)S->layer->magic[i]) {
            snprintf(S->msg, sizeof S->msg, "the FMU state is not a qlqg-servo %s state", S->layer->blob_kind);
            return S->msg;
        }
    p += 8;
    uint32_t format = get_u32(&p);
    if (format != BLOB_FORMAT) {
        snprintf(S->msg, sizeof S->msg, "the FMU state has format version %u, this FMU reads version %u",
                 (unsigned)format, BLOB_FORMAT);
        return S->msg;
    }
    get_str(&p, id);
    if (strcmp(id, model_identifier()) != 0) {
        snprintf(S->msg, sizeof S->msg, "the FMU state belongs to FMU %s, not %s", id, model_identifier());
        return S->msg;
    }
    get_str(&p, id);
    if (strcmp(id, model_guid()) != 0) {
        snprintf(S->msg, sizeof S->msg, "the FMU state belongs to another build of %s (%s %s, this FMU %s)",
                 model_identifier(), S->layer->token_name, id, model_guid());
        return S->msg;
    }
    if (get_u32(&p) != S->n || get_u32(&p) != model_state_size()) return "the FMU state's layout does not match this FMU";
    return NULL;
}

static int valid_state(int state)
{
    return state == FMI_INSTANTIATED || state == FMI_INITIALIZATION_MODE || state == FMI_STEP_MODE
           || state == FMI_STEP_DISCARDED || state == FMI_TERMINATED || state == FMI_ERROR_STATE;
}

/* Check a blob completely; with commit, restore it (the model is swapped in only then).
 * size: the blob's length if the host gave it (deserializing), 0 for a state object (setting:
 * its length is known only once its header says it is one of this FMU's). */
static int restore(fmi_core *S, const char *fn, const unsigned char *buf, size_t size, int commit)
{
    const unsigned char *p;
    const char *why;
    if (!buf) return fmi_core_fail(S, fn, "the FMU state is NULL");
    if (size && size != blob_size(S))
        return fmi_core_fail(S, fn, "the FMU state has %lu bytes, %lu expected: not a state of this FMU",
                             (unsigned long)size, (unsigned long)blob_size(S));
    if ((why = foreign(S, buf)) != NULL) return fmi_core_fail(S, fn, "%s", why);
    size = blob_size(S);
    if (fnv1a(buf, size - 8) != (p = buf + size - 8, get_u64(&p)))
        return fmi_core_fail(S, fn, "the FMU state is corrupt (checksum mismatch)");
    p = buf + 8 + 4 + 2 * ID_LEN + 4 + 4;
    int state = (int)get_u32(&p);
    double time = get_f64(&p);
    if (state == FMI_ERROR_STATE && commit)    /* restart from a state saved before the error */
        return fmi_core_fail(S, fn, "%s", S->layer->error_saved);
    if (!valid_state(state)) return fmi_core_fail(S, fn, "the FMU state holds an invalid life-cycle state %d", state);
    if (!isfinite(time)) return fmi_core_fail(S, fn, "the FMU state's time %.17g is not finite", time);
    for (size_t i = 0; i < S->n; i++) {
        S->tmp[i] = get_f64(&p);
        if (!isfinite(S->tmp[i]))
            return fmi_core_fail(S, fn, "the FMU state's value of %s is not finite (%.17g)", S->vars[i].name, S->tmp[i]);
    }
    int built = state & FMI_BUILT;
    if (built) {
        if (model_init(S->spare, S->tmp, S->msg, sizeof S->msg) != MODEL_OK)
            return fmi_core_fail(S, fn, "the FMU state's parameters are invalid: %s", S->msg);
        if (model_load(S->spare, p, S->msg, sizeof S->msg) != MODEL_OK)
            return fmi_core_fail(S, fn, "the FMU state's model state is invalid: %s", S->msg);
    }
    if (!commit) return FMI_OK;
    if (built) {
        void *t = S->model;
        S->model = S->spare;
        S->spare = t;
    }
    memcpy(S->vals, S->tmp, S->n * sizeof(double));
    S->time = time;
    S->state = state;
    return FMI_OK;
}

/* ------------------------------------------------------------ FMU state: the entry points' bodies */
int fmi_core_get_state(fmi_core *S, const char *fn, void **state)
{
    const char *arg = S->layer->state_arg, *why;
    if (!state) return fmi_core_fail(S, fn, "%s must not be NULL", arg);
    if (*state && (why = foreign(S, (const unsigned char *)*state)) != NULL)   /* overwritten only if ours */
        return fmi_core_fail(S, fn, "*%s is not a state object of this FMU, it is not overwritten: %s", arg, why);
    if (!*state) {
        *state = malloc(blob_size(S));
        if (!*state) return fmi_core_fail(S, fn, "out of memory");
    }
    serialize(S, (unsigned char *)*state);
    return FMI_OK;
}

int fmi_core_set_state(fmi_core *S, const char *fn, const void *state)
{
    return restore(S, fn, (const unsigned char *)state, 0, 1);
}

void fmi_core_free_state(void **state)
{
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
}

int fmi_core_state_size(fmi_core *S, const char *fn, const void *state, size_t *size)
{
    const char *why;
    if (!size) return fmi_core_fail(S, fn, "size must not be NULL");
    if (!state) return fmi_core_fail(S, fn, "%s must not be NULL", S->layer->state_arg);
    if ((why = foreign(S, (const unsigned char *)state)) != NULL) return fmi_core_fail(S, fn, "%s", why);
    *size = blob_size(S);
    return FMI_OK;
}

int fmi_core_serialize(fmi_core *S, const char *fn, const void *state, void *out, size_t size)
{
    const char *why;
    if (!state || !out) return fmi_core_fail(S, fn, "%s and serializedState must not be NULL", S->layer->state_arg);
    if ((why = foreign(S, (const unsigned char *)state)) != NULL) return fmi_core_fail(S, fn, "%s", why);
    if (size < blob_size(S))
        return fmi_core_fail(S, fn, "size %lu is smaller than the state's %lu bytes", (unsigned long)size,
                             (unsigned long)blob_size(S));
    memcpy(out, state, blob_size(S));
    return FMI_OK;
}

/* A new (or this FMU's, overwritten) state object of a checked blob; the instance is unchanged. */
int fmi_core_deserialize(fmi_core *S, const char *fn, const void *in, size_t size, void **state)
{
    const char *arg = S->layer->state_arg;
    if (!state) return fmi_core_fail(S, fn, "%s must not be NULL", arg);
    if (!in) return fmi_core_fail(S, fn, "the FMU state is NULL");
    if (size != blob_size(S))
        return fmi_core_fail(S, fn, "the FMU state has %lu bytes, %lu expected: not a state of this FMU",
                             (unsigned long)size, (unsigned long)blob_size(S));
    if (*state && foreign(S, (const unsigned char *)*state))
        return fmi_core_fail(S, fn, "*%s is not a state object of this FMU, it is not overwritten", arg);
    int saved = S->state;
    if (restore(S, fn, (const unsigned char *)in, size, 0) != FMI_OK) return FMI_ERROR;
    S->state = saved;
    if (!*state) {
        *state = malloc(blob_size(S));
        if (!*state) return fmi_core_fail(S, fn, "out of memory");
    }
    memcpy(*state, in, blob_size(S));
    return FMI_OK;
}
