/* The FMI 3.0 co-simulation layer shared by the native FMUs (C99, no Python).
 *
 * Written once for all models, over the same model binding as the FMI 2.0 layer
 * (qlqg/fmi/fmi2_model.h: model_init/step/publish/tunable/save/load and the variable
 * table of the generated fmu_data.h); the models' C files and their bindings are the same
 * for both FMI versions. Design as in the Modelica Reference FMUs (src/fmi3Functions.c):
 * the instance is in one of a few states, each held as one bit, and every fmi3 function
 * starts by checking its mask of legal states; a call in the wrong state is refused with
 * fmi3Error and a logged message, and changes nothing.
 *
 * Variables. The binding's table holds scalars indexed by their FMI 2.0 value reference
 * (vals[]). The FMI 3.0 interface groups them: consecutive scalars named base[1], base[2],
 * ..., base[n] of one type, causality and variability are the one-dimensional array
 * variable "base" with <Dimension start="n"/> (G, H and z of a compensator); every other
 * scalar is a scalar variable. FMI 3.0 value reference 0 is the independent variable
 * "time"; group k (in table order) has value reference k + 1. qlqg/artefacts/native_fmi3.py
 * writes modelDescription.xml by the same rule.
 *
 * Statuses: a bad value (a non-finite input or parameter, an unknown value reference, a
 * variable that cannot be set now, nValues that does not match, h <= 0, an invalid
 * parameter at fmi3ExitInitializationMode) is answered with fmi3Error and a message
 * through logMessage naming it; the model is left unchanged and the instance enters the
 * Error state, from which fmi3SetFMUState (a state saved before), fmi3Reset or
 * fmi3FreeInstance continue (FMI 3.0, section 2.2.3); this Error state is FMI 3.0's Terminated
 * after an fmi3Error (section 2.3.1), so what Terminated allows is allowed in it. A step the
 * model cannot complete, or longer than FMI_MAX_STEP_SIZE, answers fmi3Discard (state unchanged,
 * StepDiscarded); a step ending past a stopTime defined at fmi3EnterInitializationMode is an
 * error. currentCommunicationPoint must be the FMU's time up to the rounding of the importer's
 * own time arithmetic (time_tolerance). Co-simulation only, without event
 * mode, early return or intermediate update: hosts asking for them at instantiation get
 * NULL and a message.
 *
 * FMU state: one serialized form for fmi3GetFMUState and fmi3SerializeFMUState, tagged with
 * a format version, the model identifier and instantiation token, and an FNV-1a checksum;
 * a blob that is corrupt, truncated, of another FMU or of another format is refused with
 * fmi3Error. Its header is checked field by field before anything behind it is read or written,
 * so a smaller state object of another FMU is never overrun. Restoring builds the model from the blob into a second model object and swaps
 * it in only when everything checked out, so a replay is bitwise identical.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi2_model.h"

/* ------------------------------------------------------------ states and masks */
enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepMode = 1 << 3,
    StepDiscarded = 1 << 4,
    Terminated = 1 << 5,
    Error = 1 << 6
};
#define ANY_INSTANCE (Instantiated | InitializationMode | StepMode | StepDiscarded | Terminated | Error)

#define MASK_fmi3SetDebugLogging ANY_INSTANCE
#define MASK_fmi3Reset ANY_INSTANCE
#define MASK_fmi3EnterInitializationMode Instantiated
#define MASK_fmi3ExitInitializationMode InitializationMode
#define MASK_fmi3Terminate (StepMode | StepDiscarded)
#define MASK_fmi3Get (Instantiated | InitializationMode | StepMode | StepDiscarded | Terminated | Error)
#define MASK_fmi3Set (Instantiated | InitializationMode | StepMode)
/* FMI 3.0, section 2.3.1: fmi3GetFMUState in every state of super state FMU State Setable,
 * Terminated included, which an fmi3Error leads to: so in Error too (such a state is for
 * inspection only; restore() does not continue from it). */
#define MASK_fmi3GetFMUState ANY_INSTANCE
#define MASK_fmi3SetFMUState ANY_INSTANCE
#define MASK_fmi3FreeFMUState ANY_INSTANCE
#define MASK_fmi3SerializedFMUStateSize ANY_INSTANCE
#define MASK_fmi3SerializeFMUState ANY_INSTANCE
#define MASK_fmi3DeserializeFMUState ANY_INSTANCE
#define MASK_fmi3DoStep StepMode

/* ------------------------------------------------------------ the instance */
typedef struct {
    size_t first, count;   /* scalars vals[first .. first + count - 1] */
    int array;             /* declared with a Dimension */
    int type;              /* FMI_REAL or FMI_BOOLEAN (the scalars') */
} Group;

typedef struct {
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    char *name;
    int state;
    int logging;
    double time;            /* the current communication point */
    int stop_defined;       /* fmi3EnterInitializationMode's stopTimeDefined */
    double stop_time;       /* ... and its stopTime: no step may end past it */
    size_t n;               /* scalars of the binding's table */
    const fmi_variable *vars;
    double *vals;           /* values by FMI 2.0 value reference (the table's index) */
    double *tmp;            /* scratch copy of vals (checked before committing) */
    size_t ngroups;         /* FMI 3.0 variables besides time */
    Group *groups;          /* FMI 3.0 value reference k + 1 -> groups[k] */
    void *model;            /* the model (built at fmi3ExitInitializationMode) */
    void *spare;            /* a second model object: restores and previews are built here */
    char msg[1024];
} Instance;

static const char *state_name(int s)
{
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case StepMode: return "StepMode";
    case StepDiscarded: return "StepDiscarded";
    case Terminated: return "Terminated";
    case Error: return "Error";
    default: return "StartAndEnd";
    }
}

/* FMI 3.0 messages are plain text (no printf format), the instance is known by env. */
static void log_message(Instance *S, fmi3Status status, const char *category, const char *fmt, ...)
{
    char buf[1400];
    va_list ap;
    if (!S || !S->logger) return;
    if (status == fmi3OK && !S->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    S->logger(S->env, status, category, buf);
}

#define LOG_ERROR(S, ...) log_message((S), fmi3Error, "logStatusError", __VA_ARGS__)

/* Refuse a call in a state its mask does not allow (nothing changes). */
#define BEGIN_MASK(fn, mask)                                                       \
    Instance *S = (Instance *)instance;                                            \
    if (!S) return fmi3Error;                                                      \
    if (!(S->state & (mask))) {                                                    \
        LOG_ERROR(S, fn " must not be called in state %s", state_name(S->state));  \
        return fmi3Error;                                                          \
    }
#define BEGIN(fn) BEGIN_MASK(#fn, MASK_##fn)

/* An error that leaves the instance in the Error state (the model is unchanged). */
static fmi3Status fail(Instance *S, const char *fn, const char *fmt, ...)
{
    char buf[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    LOG_ERROR(S, "%s: %s", fn, buf);
    S->state = Error;
    return fmi3Error;
}

static const char *causality_name(int c)
{
    return c == FMI_PARAMETER ? "parameter" : c == FMI_INPUT ? "input" : "output";
}

/* ------------------------------------------------------------ variables: FMI 3.0 groups */
/* If name is base[k] (k a positive decimal), the length of base and k; else 0. */
static size_t array_element(const char *name, long *k)
{
    size_t len = strlen(name);
    const char *open = strrchr(name, '[');
    if (!open || len < 4 || name[len - 1] != ']' || open == name) return 0;
    long v = 0;
    const char *p = open + 1;
    if (p == name + len - 1) return 0;
    for (; p < name + len - 1; p++) {
        if (*p < '0' || *p > '9' || v > 100000) return 0;
        v = 10 * v + (*p - '0');
    }
    *k = v;
    return (size_t)(open - name);
}

/* Group the table: base[1..n] runs of one type, causality, variability are arrays. */
static size_t make_groups(const fmi_variable *vars, size_t n, Group *out)
{
    size_t ng = 0;
    for (size_t i = 0; i < n;) {
        long k = 0;
        size_t blen = array_element(vars[i].name, &k);
        size_t j = i + 1;
        if (blen && k == 1) {
            long kj = 0;
            while (j < n && array_element(vars[j].name, &kj) == blen && kj == (long)(j - i + 1)
                   && strncmp(vars[j].name, vars[i].name, blen) == 0 && vars[j].type == vars[i].type
                   && vars[j].causality == vars[i].causality && vars[j].variability == vars[i].variability)
                j++;
        }
        if (out) {
            out[ng].first = i;
            out[ng].count = j - i;
            out[ng].array = blen && k == 1;
            out[ng].type = vars[i].type;
        }
        ng++;
        i = j;
    }
    return ng;
}

/* Check value references and nValues against the expected type (FMI_REAL, FMI_BOOLEAN or
 * -1: the FMU has no variable of that type); count the scalars they address. */
static fmi3Status check_vrs(Instance *S, const char *fn, const fmi3ValueReference vr[], size_t nvr, const void *values,
                            size_t nValues, int type, int with_time)
{
    size_t total = 0;
    if (nvr == 0) return fmi3OK;
    if (!vr || !values) return fail(S, fn, "valueReferences and values must not be NULL");
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 0 && with_time && type == FMI_REAL) { total++; continue; }
        if (vr[i] == 0 && type == FMI_REAL) return fail(S, fn, "value reference 0 (time) cannot be set");
        if (vr[i] == 0 || vr[i] > S->ngroups)
            return fail(S, fn, "value reference %u is no variable of this type", (unsigned)vr[i]);
        const Group *g = &S->groups[vr[i] - 1];
        if (S->vars[g->first].type != type)
            return fail(S, fn, "value reference %u (%s) is not of this type", (unsigned)vr[i], S->vars[g->first].name);
        total += g->count;
    }
    if (total != nValues)
        return fail(S, fn, "nValues is %lu, the value references address %lu values", (unsigned long)nValues,
                    (unsigned long)total);
    return fmi3OK;
}

/* ------------------------------------------------------------ version, logging */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    BEGIN(fmi3SetDebugLogging)
    (void)nCategories;
    (void)categories;
    S->logging = loggingOn ? 1 : 0;
    return fmi3OK;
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
    free(S->groups);
    free(S->model);
    free(S->spare);
    free(S);
}

static void refuse(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env, const char *fn, const char *text)
{
    char buf[700];
    snprintf(buf, sizeof buf, "%s: %s", fn, text);
    if (logger) logger(env, fmi3Error, "logStatusError", buf);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath;
    (void)visible;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    const char *fn = "fmi3InstantiateCoSimulation";
    const char *name = instanceName ? instanceName : "";
    char text[512];
    if (!instantiationToken || strcmp(instantiationToken, model_guid()) != 0) {
        snprintf(text, sizeof text, "instantiationToken %s does not match this FMU's %s",
                 instantiationToken ? instantiationToken : "(null)", model_guid());
        refuse(logMessage, instanceEnvironment, fn, text);
        return NULL;
    }
    if (eventModeUsed) {
        refuse(logMessage, instanceEnvironment, fn, "eventModeUsed must be false: this FMU has no event mode "
               "(hasEventMode=false)");
        return NULL;
    }
    if (earlyReturnAllowed || nRequiredIntermediateVariables) {
        refuse(logMessage, instanceEnvironment, fn, "early return and intermediate update are not provided "
               "(canReturnEarlyAfterIntermediateUpdate=false, providesIntermediateUpdate=false)");
        return NULL;
    }
    Instance *S = (Instance *)calloc(1, sizeof(Instance));
    if (!S) return NULL;
    S->logger = logMessage;
    S->env = instanceEnvironment;
    S->logging = loggingOn ? 1 : 0;
    S->vars = model_variables(&S->n);
    S->ngroups = make_groups(S->vars, S->n, NULL);
    S->name = (char *)malloc(strlen(name) + 1);
    S->vals = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->tmp = (double *)calloc(S->n ? S->n : 1, sizeof(double));
    S->groups = (Group *)calloc(S->ngroups ? S->ngroups : 1, sizeof(Group));
    S->model = calloc(1, model_size());
    S->spare = calloc(1, model_size());
    if (!S->name || !S->vals || !S->tmp || !S->groups || !S->model || !S->spare) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Fatal, "logStatusFatal", "fmi3InstantiateCoSimulation: out of memory");
        free_instance(S);
        return NULL;
    }
    strcpy(S->name, name);
    make_groups(S->vars, S->n, S->groups);
    for (size_t i = 0; i < S->n; i++)
        if (S->vars[i].vr != i) {
            LOG_ERROR(S, "%s: the variable table is not indexed by value reference", fn);
            free_instance(S);
            return NULL;
        }
    set_start_values(S);
    preview(S);
    S->state = Instantiated;
    return S;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    refuse(logMessage, instanceEnvironment, "fmi3InstantiateModelExchange", "this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    refuse(logMessage, instanceEnvironment, "fmi3InstantiateScheduledExecution", "this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { free_instance((Instance *)instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    BEGIN(fmi3EnterInitializationMode)
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime))
        return fail(S, "fmi3EnterInitializationMode", "startTime must be finite, got %.17g", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(S, "fmi3EnterInitializationMode", "stopTime %.17g is before startTime %.17g", stopTime, startTime);
    S->time = startTime;
    S->stop_defined = stopTimeDefined ? 1 : 0;
    S->stop_time = stopTimeDefined ? stopTime : INFINITY;
    S->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    BEGIN(fmi3ExitInitializationMode)
    if (model_init(S->model, S->vals, S->msg, sizeof S->msg) != MODEL_OK)
        return fail(S, "fmi3ExitInitializationMode", "%s", S->msg);
    model_publish(S->model, S->vals);
    S->state = StepMode;               /* no event mode: straight to Step Mode */
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    BEGIN(fmi3Terminate)
    S->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    BEGIN(fmi3Reset)
    set_start_values(S);
    preview(S);
    S->state = Instantiated;
    return fmi3OK;
}

/* ------------------------------------------------------------ getting and setting values */
/* One pass: check each value reference and copy its values, never past nValues. */
#define GET_VALUES(fn, T, TYPE, CONVERT, with_time)                                                        \
    BEGIN_MASK(#fn, MASK_fmi3Get)                                                                          \
    size_t j = 0;                                                                                          \
    if (nValueReferences && (!valueReferences || !values))                                                 \
        return fail(S, #fn, "valueReferences and values must not be NULL");                                \
    for (size_t i = 0; i < nValueReferences; i++) {                                                        \
        fmi3ValueReference vr = valueReferences[i];                                                        \
        if (vr - 1u < S->ngroups && S->groups[vr - 1].count == 1 && S->groups[vr - 1].type == TYPE           \
            && j < nValues) {                                      /* a scalar: the common case */         \
            values[j++] = CONVERT(S->vals[S->groups[vr - 1].first]);                                       \
            continue;                                                                                      \
        }                                                                                                  \
        if (vr == 0 && with_time) {                                                                        \
            if (j + 1 > nValues) { j++; break; }                                                           \
            values[j++] = (T)S->time;                                                                      \
            continue;                                                                                      \
        }                                                                                                  \
        if (vr == 0 || vr > S->ngroups)                                                                    \
            return fail(S, #fn, "value reference %u is no variable of this type", (unsigned)vr);          \
        const Group *g = &S->groups[vr - 1];                                                               \
        if (g->type != TYPE)                                                                               \
            return fail(S, #fn, "value reference %u (%s) is not of this type", (unsigned)vr,               \
                        S->vars[g->first].name);                                                           \
        if (j + g->count > nValues) { j += g->count; break; }                                              \
        for (size_t e = 0; e < g->count; e++) values[j++] = CONVERT(S->vals[g->first + e]);               \
    }                                                                                                      \
    if (j != nValues) {                                                                                    \
        size_t total = 0;                                                                                  \
        for (size_t i = 0; i < nValueReferences; i++) {                                                    \
            fmi3ValueReference vr = valueReferences[i];                                                    \
            total += vr == 0 ? 1 : vr <= S->ngroups ? S->groups[vr - 1].count : 0;                          \
        }                                                                                                  \
        if (total != nValues)                                                                              \
            return fail(S, #fn, "nValues is %lu, the value references address %lu values",                \
                        (unsigned long)nValues, (unsigned long)total);                                     \
    }                                                                                                      \
    return fmi3OK;

#define AS_DOUBLE(x) (x)
#define AS_BOOLEAN(x) ((x) != 0.0 ? fmi3True : fmi3False)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    GET_VALUES(fmi3GetFloat64, fmi3Float64, FMI_REAL, AS_DOUBLE, 1)
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    GET_VALUES(fmi3GetBoolean, fmi3Boolean, FMI_BOOLEAN, AS_BOOLEAN, 0)
}

/* May scalar i be set now? NULL if yes, else the reason. */
static const char *settable(const Instance *S, size_t i)
{
    const fmi_variable *v = &S->vars[i];
    if (v->causality == FMI_OUTPUT) return "it is an output";
    if (S->state == StepMode && v->causality == FMI_PARAMETER && v->variability != FMI_TUNABLE)
        return "it is a fixed parameter and the FMU is initialized";
    return NULL;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    BEGIN_MASK("fmi3SetFloat64", MASK_fmi3Set)
    const char *fn = "fmi3SetFloat64";
    int tunable = 0;
    size_t j = 0;
    if (nValueReferences && (!valueReferences || !values))
        return fail(S, fn, "valueReferences and values must not be NULL");
    for (size_t i = 0; i < nValueReferences; i++) {          /* check everything before any change */
        fmi3ValueReference vr = valueReferences[i];
        if (vr == 0) return fail(S, fn, "value reference 0 (time) cannot be set");
        if (vr > S->ngroups) return fail(S, fn, "value reference %u is no variable of this type", (unsigned)vr);
        const Group *g = &S->groups[vr - 1];
        if (g->type != FMI_REAL)
            return fail(S, fn, "value reference %u (%s) is not of this type", (unsigned)vr, S->vars[g->first].name);
        if (j + g->count > nValues) return fail(S, fn, "nValues is %lu, the value references address more values",
                                                (unsigned long)nValues);
        for (size_t e = 0; e < g->count; e++, j++) {
            const fmi_variable *v = &S->vars[g->first + e];
            const char *why = settable(S, g->first + e);
            if (why) return fail(S, fn, "%s cannot be set: %s", v->name, why);
            if (!isfinite(values[j]))
                return fail(S, fn, "%s %s must be finite, got %.17g", causality_name(v->causality), v->name, values[j]);
            tunable |= v->causality == FMI_PARAMETER;
        }
    }
    if (j != nValues)
        return fail(S, fn, "nValues is %lu, the value references address %lu values", (unsigned long)nValues,
                    (unsigned long)j);
    if (!(S->state == StepMode && tunable)) {   /* all checked: nothing can fail now */
        j = 0;
        for (size_t i = 0; i < nValueReferences; i++) {
            const Group *g = &S->groups[valueReferences[i] - 1];
            for (size_t e = 0; e < g->count; e++) S->vals[g->first + e] = values[j++];
        }
        if (S->state != StepMode) preview(S);
        return fmi3OK;
    }
    memcpy(S->tmp, S->vals, S->n * sizeof(double));   /* tunable parameters: the model checks them all */
    j = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &S->groups[valueReferences[i] - 1];
        for (size_t e = 0; e < g->count; e++) S->tmp[g->first + e] = values[j++];
    }
    {
        if (model_tunable(S->model, S->tmp, S->msg, sizeof S->msg) != MODEL_OK) return fail(S, fn, "%s", S->msg);
        memcpy(S->vals, S->tmp, S->n * sizeof(double));
        model_publish(S->model, S->vals);
        return fmi3OK;
    }
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    BEGIN_MASK("fmi3SetBoolean", MASK_fmi3Set)
    const char *fn = "fmi3SetBoolean";
    if (check_vrs(S, fn, valueReferences, nValueReferences, values, nValues, FMI_BOOLEAN, 0) != fmi3OK)
        return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &S->groups[valueReferences[i] - 1];
        for (size_t e = 0; e < g->count; e++) {
            const char *why = settable(S, g->first + e);
            if (why) return fail(S, fn, "%s cannot be set: %s", S->vars[g->first + e].name, why);
        }
    }
    size_t j = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &S->groups[valueReferences[i] - 1];
        for (size_t e = 0; e < g->count; e++) S->vals[g->first + e] = values[j++] ? 1.0 : 0.0;
    }
    return fmi3OK;
}

/* The types this FMU has no variables of: any value reference is an error. */
#define NO_VARIABLES(fn, mask, T)                                                                         \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                  T values[], size_t nValues)                                                              \
    {                                                                                                      \
        BEGIN_MASK(#fn, mask)                                                                              \
        return check_vrs(S, #fn, valueReferences, nValueReferences, values, nValues, -1, 0);              \
    }
NO_VARIABLES(fmi3GetFloat32, MASK_fmi3Get, fmi3Float32)
NO_VARIABLES(fmi3GetInt8, MASK_fmi3Get, fmi3Int8)
NO_VARIABLES(fmi3GetUInt8, MASK_fmi3Get, fmi3UInt8)
NO_VARIABLES(fmi3GetInt16, MASK_fmi3Get, fmi3Int16)
NO_VARIABLES(fmi3GetUInt16, MASK_fmi3Get, fmi3UInt16)
NO_VARIABLES(fmi3GetInt32, MASK_fmi3Get, fmi3Int32)
NO_VARIABLES(fmi3GetUInt32, MASK_fmi3Get, fmi3UInt32)
NO_VARIABLES(fmi3GetInt64, MASK_fmi3Get, fmi3Int64)
NO_VARIABLES(fmi3GetUInt64, MASK_fmi3Get, fmi3UInt64)
NO_VARIABLES(fmi3GetString, MASK_fmi3Get, fmi3String)
NO_VARIABLES(fmi3SetFloat32, MASK_fmi3Set, const fmi3Float32)
NO_VARIABLES(fmi3SetInt8, MASK_fmi3Set, const fmi3Int8)
NO_VARIABLES(fmi3SetUInt8, MASK_fmi3Set, const fmi3UInt8)
NO_VARIABLES(fmi3SetInt16, MASK_fmi3Set, const fmi3Int16)
NO_VARIABLES(fmi3SetUInt16, MASK_fmi3Set, const fmi3UInt16)
NO_VARIABLES(fmi3SetInt32, MASK_fmi3Set, const fmi3Int32)
NO_VARIABLES(fmi3SetUInt32, MASK_fmi3Set, const fmi3UInt32)
NO_VARIABLES(fmi3SetInt64, MASK_fmi3Set, const fmi3Int64)
NO_VARIABLES(fmi3SetUInt64, MASK_fmi3Set, const fmi3UInt64)
NO_VARIABLES(fmi3SetString, MASK_fmi3Set, const fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    BEGIN_MASK("fmi3GetBinary", MASK_fmi3Get)
    (void)valueSizes;
    return check_vrs(S, "fmi3GetBinary", valueReferences, nValueReferences, values, nValues, -1, 0);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    BEGIN_MASK("fmi3SetBinary", MASK_fmi3Set)
    (void)valueSizes;
    return check_vrs(S, "fmi3SetBinary", valueReferences, nValueReferences, values, nValues, -1, 0);
}

/* ------------------------------------------------------------ FMU state */
#define BLOB_MAGIC "QLQGFM3\0"
#define BLOB_FORMAT 1u
#define ID_LEN 64

/* magic, format, identifier, token, n, model state size, state, time, values, model, checksum */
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
    if (S->state & (StepMode | StepDiscarded | Terminated)) model_save(S->model, p);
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
 * object of an unrelated FMU is read no further than its first differing byte), then format,
 * identifier, token, variable count and model state size, which every state of every
 * qlqg-servo native FMI 3.0 FMU carries in its first 148 bytes. Only when they all match is
 * its length known to be blob_size(S). NULL if it is, else why not (in S->msg). */
static const char *foreign(Instance *S, const unsigned char *buf)
{
    const unsigned char *p = buf;
    char id[ID_LEN];
    for (int i = 0; i < 8; i++)
        if (buf[i] != (unsigned char)BLOB_MAGIC[i]) return "the FMU state is not a qlqg-servo native FMI 3.0 FMU state";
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
        snprintf(S->msg, sizeof S->msg, "the FMU state belongs to another build of %s (instantiationToken %s, "
                 "this FMU %s)", model_identifier(), id, model_guid());
        return S->msg;
    }
    if (get_u32(&p) != S->n || get_u32(&p) != model_state_size()) return "the FMU state's layout does not match this FMU";
    return NULL;
}

/* Check a blob completely; with commit, restore it (the model is swapped in only then).
 * size: the blob's length if the importer gave it (fmi3DeserializeFMUState), 0 for a state
 * object (fmi3SetFMUState: its length is known only once its header says it is ours). */
static fmi3Status restore(Instance *S, const char *fn, const unsigned char *buf, size_t size, int commit)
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
    if (state == Error && commit)
        return fail(S, fn, "the FMU state was saved in the Error state: it is for inspection only, restore a state "
                    "saved before the error");
    if (!(state == Instantiated || state == InitializationMode || state == StepMode || state == StepDiscarded
          || state == Terminated || state == Error))
        return fail(S, fn, "the FMU state holds an invalid life-cycle state %d", state);
    if (!isfinite(time)) return fail(S, fn, "the FMU state's time %.17g is not finite", time);
    for (size_t i = 0; i < S->n; i++) {
        S->tmp[i] = get_f64(&p);
        if (!isfinite(S->tmp[i]))
            return fail(S, fn, "the FMU state's value of %s is not finite (%.17g)", S->vars[i].name, S->tmp[i]);
    }
    int built = state & (StepMode | StepDiscarded | Terminated);
    if (built) {
        if (model_init(S->spare, S->tmp, S->msg, sizeof S->msg) != MODEL_OK)
            return fail(S, fn, "the FMU state's parameters are invalid: %s", S->msg);
        if (model_load(S->spare, p, S->msg, sizeof S->msg) != MODEL_OK)
            return fail(S, fn, "the FMU state's model state is invalid: %s", S->msg);
    }
    if (!commit) return fmi3OK;
    if (built) {
        void *t = S->model;
        S->model = S->spare;
        S->spare = t;
    }
    memcpy(S->vals, S->tmp, S->n * sizeof(double));
    S->time = time;
    S->state = state;
    return fmi3OK;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN(fmi3GetFMUState)
    const char *why;
    if (!FMUState) return fail(S, "fmi3GetFMUState", "FMUState must not be NULL");
    if (*FMUState && (why = foreign(S, (const unsigned char *)*FMUState)) != NULL)   /* overwritten only if ours */
        return fail(S, "fmi3GetFMUState", "*FMUState is not a state object of this FMU, it is not overwritten: %s", why);
    if (!*FMUState) {
        *FMUState = malloc(blob_size(S));
        if (!*FMUState) return fail(S, "fmi3GetFMUState", "out of memory");
    }
    serialize(S, (unsigned char *)*FMUState);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    BEGIN(fmi3SetFMUState)
    return restore(S, "fmi3SetFMUState", (const unsigned char *)FMUState, 0, 1);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN(fmi3FreeFMUState)
    if (FMUState && *FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    BEGIN(fmi3SerializedFMUStateSize)
    const char *why;
    if (!size) return fail(S, "fmi3SerializedFMUStateSize", "size must not be NULL");
    if (!FMUState) return fail(S, "fmi3SerializedFMUStateSize", "FMUState must not be NULL");
    if ((why = foreign(S, (const unsigned char *)FMUState)) != NULL) return fail(S, "fmi3SerializedFMUStateSize", "%s", why);
    *size = blob_size(S);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    BEGIN(fmi3SerializeFMUState)
    const char *why;
    if (!FMUState || !serializedState)
        return fail(S, "fmi3SerializeFMUState", "FMUState and serializedState must not be NULL");
    if ((why = foreign(S, (const unsigned char *)FMUState)) != NULL) return fail(S, "fmi3SerializeFMUState", "%s", why);
    if (size < blob_size(S))
        return fail(S, "fmi3SerializeFMUState", "size %lu is smaller than the state's %lu bytes", (unsigned long)size,
                    (unsigned long)blob_size(S));
    memcpy(serializedState, FMUState, blob_size(S));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    BEGIN(fmi3DeserializeFMUState)
    if (!FMUState) return fail(S, "fmi3DeserializeFMUState", "FMUState must not be NULL");
    if (!serializedState) return fail(S, "fmi3DeserializeFMUState", "the FMU state is NULL");
    if (size != blob_size(S))
        return fail(S, "fmi3DeserializeFMUState", "the FMU state has %lu bytes, %lu expected: not a state of this FMU",
                    (unsigned long)size, (unsigned long)blob_size(S));
    if (*FMUState && foreign(S, (const unsigned char *)*FMUState))
        return fail(S, "fmi3DeserializeFMUState", "*FMUState is not a state object of this FMU, it is not overwritten");
    int saved = S->state;
    if (restore(S, "fmi3DeserializeFMUState", (const unsigned char *)serializedState, size, 0) != fmi3OK)
        return fmi3Error;
    S->state = saved;
    if (!*FMUState) {
        *FMUState = malloc(blob_size(S));
        if (!*FMUState) return fail(S, "fmi3DeserializeFMUState", "out of memory");
    }
    memcpy(*FMUState, serializedState, blob_size(S));
    return fmi3OK;
}

/* ------------------------------------------------------------ co-simulation */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime)
{
    BEGIN(fmi3DoStep)
    (void)noSetFMUStatePriorToCurrentPoint;
    const char *fn = "fmi3DoStep";
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return fail(S, fn, "eventHandlingNeeded, terminateSimulation, earlyReturn and lastSuccessfulTime must not be NULL");
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = S->time;
    if (!(h > 0.0) || !isfinite(h)) return fail(S, fn, "the step size h must be finite and > 0, got %.17g", h);
    if (!isfinite(t) || fabs(t - S->time) > time_tolerance(t, S->time, h))
        return fail(S, fn, "currentCommunicationPoint %.17g is not the FMU's time %.17g (they differ by %.3g s, more "
                    "than the rounding of an importer's time, %.3g s)", t, S->time, t - S->time,
                    time_tolerance(t, S->time, h));
    if (S->stop_defined && t + h - S->stop_time > stop_tolerance(S->stop_time, h))
        return fail(S, fn, "the step from t = %.17g over h = %.17g ends at %.17g, past the stopTime %.17g of "
                    "fmi3EnterInitializationMode (FMI 3.0: computing past a defined stopTime is an error)", t, h, t + h,
                    S->stop_time);
    if (h > FMI_MAX_STEP_SIZE) {     /* a shorter step will do: fmi3Discard, the instance lives on */
        log_message(S, fmi3Discard, "logStatusDiscard", "fmi3DoStep at t = %.17g: the step size h = %.17g s is longer "
                    "than this FMU's MAX_STEP_SIZE = %g s; nothing was computed, repeat with shorter steps", t, h,
                    FMI_MAX_STEP_SIZE);
        S->state = StepDiscarded;
        return fmi3Discard;
    }
    int rc = model_step(S->model, S->vals, h, S->msg, sizeof S->msg);
    if (rc == MODEL_DISCARD) {
        log_message(S, fmi3Discard, "logStatusDiscard", "fmi3DoStep at t = %.17g: %s", t, S->msg);
        S->state = StepDiscarded;
        return fmi3Discard;
    }
    if (rc != MODEL_OK) return fail(S, fn, "at t = %.17g: %s", t, S->msg);
    model_publish(S->model, S->vals);
    S->time = t + h;
    *lastSuccessfulTime = S->time;
    return fmi3OK;
}

/* ------------------------------------------------------------ what this FMU does not provide */
/* Each answers fmi3Error with a message saying why (the capability flag that rules it out). */
static fmi3Status unsupported(fmi3Instance instance, const char *fn, const char *why)
{
    Instance *S = (Instance *)instance;
    if (S) LOG_ERROR(S, "%s is not provided: %s", fn, why);
    return fmi3Error;
}
#define CS_ONLY "this FMU supports co-simulation only"
#define NO_EVENTS "this FMU has no event mode (hasEventMode=false)"
#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterEventMode", NO_EVENTS); }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterStepMode", NO_EVENTS); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EvaluateDiscreteStates", NO_EVENTS);
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *c,
                                    fmi3Boolean *d, fmi3Boolean *e, fmi3Float64 *f)
{
    (void)a; (void)b; (void)c; (void)d; (void)e; (void)f;
    return unsupported(instance, "fmi3UpdateDiscreteStates", NO_EVENTS);
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n)
{
    (void)vr; (void)n;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies", "the dependencies are in modelDescription.xml");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t a[],
                                       fmi3ValueReference b[], size_t c[], fmi3DependencyKind d[], size_t n)
{
    (void)dependent; (void)a; (void)b; (void)c; (void)d; (void)n;
    return unsupported(instance, "fmi3GetVariableDependencies", "the dependencies are in modelDescription.xml");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sens[], size_t nsens)
{
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    return unsupported(instance, "fmi3GetDirectionalDerivative", "providesDirectionalDerivative=false");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sens[], size_t nsens)
{
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    return unsupported(instance, "fmi3GetAdjointDerivative", "providesAdjointDerivatives=false");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Clock v[])
{
    (void)vr; (void)n; (void)v;
    return unsupported(instance, "fmi3GetClock", NO_CLOCKS);
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[])
{
    (void)vr; (void)n; (void)v;
    return unsupported(instance, "fmi3SetClock", NO_CLOCKS);
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[],
                                  fmi3IntervalQualifier q[])
{
    (void)vr; (void)n; (void)i; (void)q;
    return unsupported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
                                   fmi3UInt64 r[], fmi3IntervalQualifier q[])
{
    (void)vr; (void)n; (void)c; (void)r; (void)q;
    return unsupported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
{
    (void)vr; (void)n; (void)s;
    return unsupported(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
                                fmi3UInt64 r[])
{
    (void)vr; (void)n; (void)c; (void)r;
    return unsupported(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[])
{
    (void)vr; (void)n; (void)i;
    return unsupported(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 c[], const fmi3UInt64 r[])
{
    (void)vr; (void)n; (void)c; (void)r;
    return unsupported(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[])
{
    (void)vr; (void)n; (void)s;
    return unsupported(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[],
                                const fmi3UInt64 r[])
{
    (void)vr; (void)n; (void)c; (void)r;
    return unsupported(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 t)
{
    (void)clockReference; (void)t;
    return unsupported(instance, "fmi3ActivateModelPartition", CS_ONLY);
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterContinuousTimeMode", CS_ONLY);
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSet, fmi3Boolean *enter,
                                       fmi3Boolean *terminate)
{
    (void)noSet; (void)enter; (void)terminate;
    return unsupported(instance, "fmi3CompletedIntegratorStep", CS_ONLY);
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return unsupported(instance, "fmi3SetTime", CS_ONLY);
}
#define ME_ARRAY(fn, T)                                              \
    fmi3Status fn(fmi3Instance instance, T x[], size_t n)            \
    {                                                                \
        (void)x; (void)n;                                            \
        return unsupported(instance, #fn, CS_ONLY);                  \
    }
ME_ARRAY(fmi3SetContinuousStates, const fmi3Float64)
ME_ARRAY(fmi3GetContinuousStateDerivatives, fmi3Float64)
ME_ARRAY(fmi3GetEventIndicators, fmi3Float64)
ME_ARRAY(fmi3GetContinuousStates, fmi3Float64)
ME_ARRAY(fmi3GetNominalsOfContinuousStates, fmi3Float64)
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n)
{
    (void)n;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators", CS_ONLY);
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n)
{
    (void)n;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates", CS_ONLY);
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=0");
}
