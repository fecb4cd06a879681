/* The FMI 2.0 co-simulation layer shared by the native FMUs (C99, no Python).
 *
 * Written once for all models; a model plugs in through qlqg/fmi/fmi2_model.h.
 * Design as in the Modelica Reference FMUs (src/fmi2Functions.c): the instance is in one
 * of a few states, each held as one bit, and every fmi2 function starts by checking its
 * mask of legal states (the table below); a call in the wrong state is refused with
 * fmi2Error and a logged message, and changes nothing.
 *
 * Statuses: a bad value (a non-finite input or parameter, a value reference that does not
 * exist or cannot be set now, h <= 0, an invalid parameter at fmi2ExitInitializationMode)
 * is answered with fmi2Error and a message through the logger naming it; the model is left
 * unchanged and the instance enters the Error state, from which fmi2SetFMUstate (a state
 * saved before), fmi2Reset or fmi2FreeInstance continue (FMI 2.0, section 2.1.3). A step
 * the model cannot complete (overflow, chattering) or longer than FMI_MAX_STEP_SIZE answers
 * fmi2Discard, state unchanged (StepFailed: restore a state, or terminate). A step ending past
 * a stopTime defined at fmi2SetupExperiment is an error (FMI 2.0, section 2.1.6).
 *
 * Time: currentCommunicationPoint must be the FMU's time up to the rounding of the master's own
 * time arithmetic (time_tolerance: 16 units in the last place of t, or 1e-9 h).
 *
 * FMU state: one serialized form for fmi2GetFMUstate and fmi2SerializeFMUstate, tagged
 * with a format version, the model identifier and GUID, and an FNV-1a checksum; a blob
 * that is corrupt, of another FMU or of another format version is refused with fmi2Error. Its
 * header (magic, format, identifier, GUID, layout) is checked field by field before anything
 * behind it is read or written, so a smaller state object of another FMU is never overrun.
 * Restoring rebuilds the model from the blob's parameters into a second model object and
 * swaps it in only when everything checked out, so a replay is bitwise identical.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_model.h"

/* ------------------------------------------------------------ states and masks */
enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete = 1 << 3,
    StepFailed = 1 << 4,
    Terminated = 1 << 5,
    Error = 1 << 6
};
#define ANY_INSTANCE (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | Error)

#define MASK_fmi2SetDebugLogging ANY_INSTANCE
#define MASK_fmi2FreeInstance ANY_INSTANCE
#define MASK_fmi2Reset ANY_INSTANCE
#define MASK_fmi2SetupExperiment Instantiated
#define MASK_fmi2EnterInitializationMode Instantiated
#define MASK_fmi2ExitInitializationMode InitializationMode
#define MASK_fmi2Terminate (StepComplete | StepFailed)
#define MASK_fmi2GetReal (InitializationMode | StepComplete | StepFailed | Terminated | Error)
#define MASK_fmi2GetInteger MASK_fmi2GetReal
#define MASK_fmi2GetBoolean MASK_fmi2GetReal
#define MASK_fmi2GetString MASK_fmi2GetReal
#define MASK_fmi2SetReal (Instantiated | InitializationMode | StepComplete)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
/* FMI 2.0 table (section 4.2.4): fmi2GetFMUstate in every state of an instance, Error included
 * (footnote 7: the state is for debugging only; it cannot be restored, see restore()). */
#define MASK_fmi2GetFMUstate ANY_INSTANCE
#define MASK_fmi2SetFMUstate ANY_INSTANCE
#define MASK_fmi2FreeFMUstate ANY_INSTANCE
#define MASK_fmi2SerializedFMUstateSize ANY_INSTANCE
#define MASK_fmi2SerializeFMUstate ANY_INSTANCE
#define MASK_fmi2DeSerializeFMUstate ANY_INSTANCE
#define MASK_fmi2DoStep StepComplete
/* FMI 2.0 table: fmi2Get*Status in stepComplete, stepInProgress, stepFailed and terminated only
 * (not in error: after fmi2Error there is no step whose status could be asked for). */
#define MASK_fmi2GetStatus (StepComplete | StepFailed | Terminated)

/* ------------------------------------------------------------ the instance */
typedef struct {
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char *name;
    int state;
    int logging;
    double time;            /* the current communication point */
    int stop_defined;       /* fmi2SetupExperiment's stopTimeDefined */
    double stop_time;       /* ... and its stopTime: no step may end past it */
    size_t n;               /* variables */
    const fmi_variable *vars;
    double *vals;           /* values by value reference */
    double *tmp;            /* scratch copy of vals (checked before committing) */
    void *model;            /* the model (built at fmi2ExitInitializationMode) */
    void *spare;            /* a second model object: restores and previews are built here */
    char msg[1024];
} Instance;

static const char *state_name(int s)
{
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case StepComplete: return "StepComplete";
    case StepFailed: return "StepFailed";
    case Terminated: return "Terminated";
    case Error: return "Error";
    default: return "StartAndEnd";
    }
}

/* The logger's message is a printf format: pass the text with % escaped and no arguments
 * (hosts whose logger does not format, e.g. through ctypes, then show the text as is). */
static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name, fmi2Status status,
                 const char *category, const char *text)
{
    char esc[2800];
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof esc; i++) {
        if (text[i] == '%') esc[j++] = '%';
        esc[j++] = text[i];
    }
    esc[j] = 0;
    logger(env, name, status, category, esc);
}

static void log_message(Instance *S, fmi2Status status, const char *category, const char *fmt, ...)
{
    char buf[1400];
    va_list ap;
    if (!S || !S->logger) return;
    if (status == fmi2OK && !S->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    emit(S->logger, S->env, S->name, status, category, buf);
}

#define LOG_ERROR(S, ...) log_message((S), fmi2Error, "logStatusError", __VA_ARGS__)

/* Refuse a call in a state its mask does not allow (nothing changes). */
#define BEGIN(fn)                                                                  \
    Instance *S = (Instance *)c;                                                   \
    if (!S) return fmi2Error;                                                      \
    if (!(S->state & MASK_##fn)) {                                                 \
        LOG_ERROR(S, #fn " must not be called in state %s", state_name(S->state)); \
        return fmi2Error;                                                          \
    }

/* An error that leaves the instance in the Error state (the model is unchanged). */
static fmi2Status fail(Instance *S, const char *fn, const char *fmt, ...)
{
    char buf[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    LOG_ERROR(S, "%s: %s", fn, buf);
    S->state = Error;
    return fmi2Error;
}

static const char *causality_name(int c)
{
    return c == FMI_PARAMETER ? "parameter" : c == FMI_INPUT ? "input" : "output";
}

/* ------------------------------------------------------------ version, logging */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN(fmi2SetDebugLogging)
    (void)nCategories;
    (void)categories;
    S->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ------------------------------------------------------------ life cycle */
static void set_start_values(Instance *S)
{
    for (size_t i = 0; i < S->n; i++) S->vals[i] = S->vars[i].start;
    S->time = 0.0;
    S->stop_defined = 0;
    S->stop_time = INFINITY;
}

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

/* Outputs before initialization: the model built from the current values, if valid. */
static void preview(Instance *S)
{
    char msg[512];
    if (model_init(S->spare, S->vals, msg, sizeof msg) == MODEL_OK) model_publish(S->spare, S->vals);
}

static void free_instance(Instance *S)
{
    if (!S) return;
    free(S->name);
    free(S->vals);
    free(S->tmp);
    free(S->model);
    free(S->spare);
    free(S);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *name = instanceName ? instanceName : "";
    char text[512];
    if (fmuType != fmi2CoSimulation) {
        snprintf(text, sizeof text, "fmi2Instantiate: %s supports co-simulation only", model_identifier());
        if (logger) emit(logger, env, name, fmi2Error, "logStatusError", text);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, model_guid()) != 0) {
        snprintf(text, sizeof text, "fmi2Instantiate: GUID %s does not match this FMU's %s",
                 fmuGUID ? fmuGUID : "(null)", model_guid());
        if (logger) emit(logger, env, name, fmi2Error, "logStatusError", text);
        return NULL;
    }
    Instance *S = (Instance *)calloc(1, sizeof(Instance));
    if (!S) return NULL;
    S->logger = logger;
    S->env = env;
    S->logging = loggingOn ? 1 : 0;
    S->vars = model_variables(&S->n);
    S->name = (char *)malloc(strlen(name) + 1);
    S->vals = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->tmp = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->model = calloc(1, model_size());
    S->spare = calloc(1, model_size());
    if (!S->name || !S->vals || !S->tmp || !S->model || !S->spare) {
        if (logger) emit(logger, env, name, fmi2Fatal, "logStatusFatal", "fmi2Instantiate: out of memory");
        free_instance(S);
        return NULL;
    }
    strcpy(S->name, name);
    for (size_t i = 0; i < S->n; i++)
        if (S->vars[i].vr != i) {
            LOG_ERROR(S, "fmi2Instantiate: the variable table is not indexed by value reference");
            free_instance(S);
            return NULL;
        }
    set_start_values(S);
    preview(S);
    S->state = Instantiated;
    return S;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *S = (Instance *)c;
    if (!S) return;
    free_instance(S);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN(fmi2SetupExperiment)
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime)) return fail(S, "fmi2SetupExperiment", "startTime must be finite, got %.17g", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(S, "fmi2SetupExperiment", "stopTime %.17g is before startTime %.17g", stopTime, startTime);
    S->time = startTime;
    S->stop_defined = stopTimeDefined ? 1 : 0;
    S->stop_time = stopTimeDefined ? stopTime : INFINITY;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(fmi2EnterInitializationMode)
    S->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN(fmi2ExitInitializationMode)
    if (model_init(S->model, S->vals, S->msg, sizeof S->msg) != MODEL_OK)
        return fail(S, "fmi2ExitInitializationMode", "%s", S->msg);
    model_publish(S->model, S->vals);
    S->state = StepComplete;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(fmi2Terminate)
    S->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(fmi2Reset)
    set_start_values(S);
    preview(S);
    S->state = Instantiated;
    return fmi2OK;
}

/* ------------------------------------------------------------ get / set */
static fmi2Status check_vrs(Instance *S, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                            const void *value, int type)
{
    if (nvr > 0 && (!vr || !value)) return fail(S, fn, "vr and value must not be NULL");
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= S->n) return fail(S, fn, "value reference %u does not exist", (unsigned)vr[i]);
        if (S->vars[vr[i]].type != type)
            return fail(S, fn, "variable %s (value reference %u) is not of this type", S->vars[vr[i]].name,
                        (unsigned)vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    BEGIN(fmi2GetReal)
    if (check_vrs(S, "fmi2GetReal", vr, nvr, value, FMI_REAL) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = S->vals[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    BEGIN(fmi2GetBoolean)
    if (check_vrs(S, "fmi2GetBoolean", vr, nvr, value, FMI_BOOLEAN) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = S->vals[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    BEGIN(fmi2GetInteger)
    return check_vrs(S, "fmi2GetInteger", vr, nvr, value, -1);   /* no Integer variables */
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    BEGIN(fmi2GetString)
    return check_vrs(S, "fmi2GetString", vr, nvr, value, -1);    /* no String variables */
}

/* May variable i be set now? NULL if yes, else the reason. */
static const char *settable(const Instance *S, size_t i)
{
    const fmi_variable *v = &S->vars[i];
    if (v->causality == FMI_OUTPUT) return "it is an output";
    if (S->state == StepComplete && v->causality == FMI_PARAMETER && v->variability != FMI_TUNABLE)
        return "it is a fixed parameter and the FMU is initialized";
    return NULL;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    BEGIN(fmi2SetReal)
    if (check_vrs(S, "fmi2SetReal", vr, nvr, value, FMI_REAL) != fmi2OK) return fmi2Error;
    int tunable = 0;
    for (size_t i = 0; i < nvr; i++) {
        const fmi_variable *v = &S->vars[vr[i]];
        const char *why = settable(S, vr[i]);
        if (why) return fail(S, "fmi2SetReal", "%s cannot be set: %s", v->name, why);
        if (!isfinite(value[i]))
            return fail(S, "fmi2SetReal", "%s %s must be finite, got %.17g", causality_name(v->causality), v->name,
                        value[i]);
        tunable |= v->causality == FMI_PARAMETER;
    }
    memcpy(S->tmp, S->vals, S->n * sizeof(double));
    for (size_t i = 0; i < nvr; i++) S->tmp[vr[i]] = value[i];
    if (S->state == StepComplete && tunable) {
        if (model_tunable(S->model, S->tmp, S->msg, sizeof S->msg) != MODEL_OK)
            return fail(S, "fmi2SetReal", "%s", S->msg);
        memcpy(S->vals, S->tmp, S->n * sizeof(double));
        model_publish(S->model, S->vals);
        return fmi2OK;
    }
    memcpy(S->vals, S->tmp, S->n * sizeof(double));
    if (S->state != StepComplete) preview(S);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    BEGIN(fmi2SetBoolean)
    if (check_vrs(S, "fmi2SetBoolean", vr, nvr, value, FMI_BOOLEAN) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const char *why = settable(S, vr[i]);
        if (why) return fail(S, "fmi2SetBoolean", "%s cannot be set: %s", S->vars[vr[i]].name, why);
    }
    for (size_t i = 0; i < nvr; i++) S->vals[vr[i]] = value[i] ? 1.0 : 0.0;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    BEGIN(fmi2SetInteger)
    return check_vrs(S, "fmi2SetInteger", vr, nvr, value, -1);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    BEGIN(fmi2SetString)
    return check_vrs(S, "fmi2SetString", vr, nvr, value, -1);
}

/* ------------------------------------------------------------ FMU state */
#define BLOB_MAGIC "QLQGFMU\0"
#define BLOB_FORMAT 1u
#define ID_LEN 64

/* magic, format, identifier, GUID, n, model state size, state, time, values, model, checksum */
static size_t blob_size(const Instance *S)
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

static void serialize(const Instance *S, unsigned char *buf)
{
    unsigned char *p = buf;
    memcpy(p, BLOB_MAGIC, 8);
    p += 8;
    put_u32(&p, BLOB_FORMAT);
    put_str(&p, model_identifier());
    put_str(&p, model_guid());
    put_u32(&p, (uint32_t)S->n);
    put_u32(&p, (uint32_t)model_state_size());
    put_u32(&p, (uint32_t)S->state);
    put_f64(&p, S->time);
    for (size_t i = 0; i < S->n; i++) put_f64(&p, S->vals[i]);
    if (S->state & (StepComplete | StepFailed | Terminated)) model_save(S->model, p);
    else memset(p, 0, model_state_size());
    p += model_state_size();
    put_u64(&p, fnv1a(buf, (size_t)(p - buf)));
}

/* Read a NUL-padded ID_LEN field into id (always terminated). */
static void get_str(const unsigned char **p, char *id)
{
    memcpy(id, *p, ID_LEN);
    id[ID_LEN - 1] = 0;
    *p += ID_LEN;
}

/* Is buf a state object of this very FMU (build and layout)? Checked field by field in the
 * order of the layout, each only after the ones before it matched: the magic byte by byte (an
 * object of an unrelated FMU is read no further than its first differing byte), then the format
 * version, identifier, GUID, variable count and model state size, which every state of every
 * qlqg-servo native FMU carries in its first 148 bytes. Only when they all match is the length
 * known to be blob_size(S); nothing behind the header is read before. NULL if it is, else why not
 * (in S->msg). */
static const char *foreign(Instance *S, const unsigned char *buf)
{
    const unsigned char *p = buf;
    char id[ID_LEN];
    for (int i = 0; i < 8; i++)
        if (buf[i] != (unsigned char)BLOB_MAGIC[i]) return "the FMU state is not a qlqg-servo native FMU state";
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
        snprintf(S->msg, sizeof S->msg, "the FMU state belongs to another build of %s (GUID %s, this FMU %s)",
                 model_identifier(), id, model_guid());
        return S->msg;
    }
    if (get_u32(&p) != S->n || get_u32(&p) != model_state_size()) return "the FMU state's layout does not match this FMU";
    return NULL;
}

/* Check a blob completely; with commit, restore it (the model is swapped in only then).
 * size: the blob's length if the host gave it (fmi2DeSerializeFMUstate), 0 for a state object
 * (fmi2SetFMUstate: its length is known only once its header says it is one of this FMU's). */
static fmi2Status restore(Instance *S, const char *fn, const unsigned char *buf, size_t size, int commit)
{
    const unsigned char *p;
    const char *why;
    if (!buf) return fail(S, fn, "the FMU state is NULL");
    if (size && size != blob_size(S))
        return fail(S, fn, "the FMU state has %lu bytes, %lu expected: not a state of this FMU",
                    (unsigned long)size, (unsigned long)blob_size(S));
    if ((why = foreign(S, buf)) != NULL) return fail(S, fn, "%s", why);
    size = blob_size(S);
    if (fnv1a(buf, size - 8) != (p = buf + size - 8, get_u64(&p)))
        return fail(S, fn, "the FMU state is corrupt (checksum mismatch)");
    p = buf + 8 + 4 + 2 * ID_LEN + 4 + 4;
    int state = (int)get_u32(&p);
    double time = get_f64(&p);
    if (state == Error && commit)    /* FMI 2.0, section 2.1.3: restart from a state saved before the error */
        return fail(S, fn, "the FMU state was saved in the Error state: it is for debugging only (FMI 2.0 "
                    "section 4.2.4), restore a state saved before the error");
    if (!(state == Instantiated || state == InitializationMode || state == StepComplete || state == StepFailed
          || state == Terminated || state == Error))
        return fail(S, fn, "the FMU state holds an invalid life-cycle state %d", state);
    if (!isfinite(time)) return fail(S, fn, "the FMU state's time %.17g is not finite", time);
    for (size_t i = 0; i < S->n; i++) {
        S->tmp[i] = get_f64(&p);
        if (!isfinite(S->tmp[i]))
            return fail(S, fn, "the FMU state's value of %s is not finite (%.17g)", S->vars[i].name, S->tmp[i]);
    }
    int built = state & (StepComplete | StepFailed | Terminated);
    if (built) {
        if (model_init(S->spare, S->tmp, S->msg, sizeof S->msg) != MODEL_OK)
            return fail(S, fn, "the FMU state's parameters are invalid: %s", S->msg);
        if (model_load(S->spare, p, S->msg, sizeof S->msg) != MODEL_OK)
            return fail(S, fn, "the FMU state's model state is invalid: %s", S->msg);
    }
    if (!commit) return fmi2OK;
    if (built) {
        void *t = S->model;
        S->model = S->spare;
        S->spare = t;
    }
    memcpy(S->vals, S->tmp, S->n * sizeof(double));
    S->time = time;
    S->state = state;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2GetFMUstate)
    const char *why;
    if (!FMUstate) return fail(S, "fmi2GetFMUstate", "FMUstate must not be NULL");
    if (*FMUstate && (why = foreign(S, (const unsigned char *)*FMUstate)) != NULL)   /* overwritten only if ours */
        return fail(S, "fmi2GetFMUstate", "*FMUstate is not a state object of this FMU, it is not overwritten: %s", why);
    if (!*FMUstate) {
        *FMUstate = malloc(blob_size(S));
        if (!*FMUstate) return fail(S, "fmi2GetFMUstate", "out of memory");
    }
    serialize(S, (unsigned char *)*FMUstate);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN(fmi2SetFMUstate)
    return restore(S, "fmi2SetFMUstate", (const unsigned char *)FMUstate, 0, 1);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2FreeFMUstate)
    if (FMUstate && *FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN(fmi2SerializedFMUstateSize)
    const char *why;
    if (!size) return fail(S, "fmi2SerializedFMUstateSize", "size must not be NULL");
    if (!FMUstate) return fail(S, "fmi2SerializedFMUstateSize", "FMUstate must not be NULL");
    if ((why = foreign(S, (const unsigned char *)FMUstate)) != NULL) return fail(S, "fmi2SerializedFMUstateSize", "%s", why);
    *size = blob_size(S);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN(fmi2SerializeFMUstate)
    const char *why;
    if (!FMUstate || !serializedState) return fail(S, "fmi2SerializeFMUstate", "FMUstate and serializedState must not be NULL");
    if ((why = foreign(S, (const unsigned char *)FMUstate)) != NULL) return fail(S, "fmi2SerializeFMUstate", "%s", why);
    if (size < blob_size(S))
        return fail(S, "fmi2SerializeFMUstate", "size %lu is smaller than the state's %lu bytes", (unsigned long)size,
                    (unsigned long)blob_size(S));
    memcpy(serializedState, FMUstate, blob_size(S));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2DeSerializeFMUstate)
    if (!FMUstate) return fail(S, "fmi2DeSerializeFMUstate", "FMUstate must not be NULL");
    if (!serializedState) return fail(S, "fmi2DeSerializeFMUstate", "the FMU state is NULL");
    if (size != blob_size(S))
        return fail(S, "fmi2DeSerializeFMUstate", "the FMU state has %lu bytes, %lu expected: not a state of this FMU",
                    (unsigned long)size, (unsigned long)blob_size(S));
    if (*FMUstate && foreign(S, (const unsigned char *)*FMUstate))
        return fail(S, "fmi2DeSerializeFMUstate", "*FMUstate is not a state object of this FMU, it is not overwritten");
    int saved = S->state;
    if (restore(S, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size, 0) != fmi2OK)
        return fmi2Error;
    S->state = saved;
    if (!*FMUstate) {
        *FMUstate = malloc(blob_size(S));
        if (!*FMUstate) return fail(S, "fmi2DeSerializeFMUstate", "out of memory");
    }
    memcpy(*FMUstate, serializedState, blob_size(S));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    Instance *S = (Instance *)c;
    if (S) LOG_ERROR(S, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
    return fmi2Error;
}

/* ------------------------------------------------------------ co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    Instance *S = (Instance *)c;
    if (S) LOG_ERROR(S, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    Instance *S = (Instance *)c;
    if (S) LOG_ERROR(S, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    BEGIN(fmi2DoStep)
    (void)noSetFMUStatePriorToCurrentPoint;
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(h > 0.0) || !isfinite(h))
        return fail(S, "fmi2DoStep", "the step size h must be finite and > 0, got %.17g", h);
    if (!isfinite(t) || fabs(t - S->time) > time_tolerance(t, S->time, h))
        return fail(S, "fmi2DoStep", "currentCommunicationPoint %.17g is not the FMU's time %.17g (they differ by %.3g s, "
                    "more than the rounding of a master's time, %.3g s)", t, S->time, t - S->time,
                    time_tolerance(t, S->time, h));
    if (S->stop_defined && t + h - S->stop_time > stop_tolerance(S->stop_time, h))
        return fail(S, "fmi2DoStep", "the step from t = %.17g over h = %.17g ends at %.17g, past the stopTime %.17g of "
                    "fmi2SetupExperiment (FMI 2.0: computing past a defined stopTime is an error)", t, h, t + h,
                    S->stop_time);
    if (h > FMI_MAX_STEP_SIZE) {     /* a shorter step will do: fmi2Discard, the instance lives on */
        log_message(S, fmi2Discard, "logStatusDiscard", "fmi2DoStep at t = %.17g: the step size h = %.17g s is longer "
                    "than this FMU's MAX_STEP_SIZE = %g s; nothing was computed, repeat with shorter steps", t, h,
                    FMI_MAX_STEP_SIZE);
        S->state = StepFailed;
        return fmi2Discard;
    }
    int rc = model_step(S->model, S->vals, h, S->msg, sizeof S->msg);
    if (rc == MODEL_DISCARD) {
        log_message(S, fmi2Discard, "logStatusDiscard", "fmi2DoStep at t = %.17g: %s", t, S->msg);
        S->state = StepFailed;
        return fmi2Discard;
    }
    if (rc != MODEL_OK) return fail(S, "fmi2DoStep", "at t = %.17g: %s", t, S->msg);
    model_publish(S->model, S->vals);
    S->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *S = (Instance *)c;
    if (S) LOG_ERROR(S, "fmi2CancelStep: steps are synchronous, there is nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    BEGIN(fmi2GetStatus)
    if (!value) return fail(S, "fmi2GetStatus", "value must not be NULL");
    if (s == fmi2DoStepStatus) {
        *value = S->state == StepFailed ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN(fmi2GetStatus)
    if (!value) return fail(S, "fmi2GetRealStatus", "value must not be NULL");
    if (s == fmi2LastSuccessfulTime) {
        *value = S->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    BEGIN(fmi2GetStatus)
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN(fmi2GetStatus)
    if (!value) return fail(S, "fmi2GetBooleanStatus", "value must not be NULL");
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    BEGIN(fmi2GetStatus)
    (void)s;
    (void)value;
    return fmi2Discard;
}
