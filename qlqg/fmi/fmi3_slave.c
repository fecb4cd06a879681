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
 * own time arithmetic (time_tolerance in fmi_core.c). Co-simulation only, without event
 * mode, early return or intermediate update: hosts asking for them at instantiation get
 * NULL and a message.
 *
 * FMU state: one serialized form for fmi3GetFMUState and fmi3SerializeFMUState, tagged with
 * the layer's magic, a format version, the model identifier and instantiation token, and an
 * FNV-1a checksum, checked field by field before anything behind the header is read.
 *
 * What the FMI 2.0 and 3.0 layers share (life-cycle states, value checks, statuses, logging, the
 * step, the FMU state blob) is qlqg/fmi/fmi_core.c; this file holds what FMI 3.0 makes its own:
 * the fmi3 entry points and types, the masks of legal states, its logger (plain text, the
 * instance known by env), its words in messages, and its value references (the groups).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi_core.h"

/* ------------------------------------------------------------ states and masks */
/* The states are fmi_core.h's, named as in FMI 3.0 but for the prefix: FMI_STEP_MODE is StepMode,
 * FMI_STEP_DISCARDED StepDiscarded. */
#define MASK_fmi3SetDebugLogging FMI_ANY_INSTANCE
#define MASK_fmi3Reset FMI_ANY_INSTANCE
#define MASK_fmi3EnterInitializationMode FMI_INSTANTIATED
#define MASK_fmi3ExitInitializationMode FMI_INITIALIZATION_MODE
#define MASK_fmi3Terminate (FMI_STEP_MODE | FMI_STEP_DISCARDED)
#define MASK_fmi3Get (FMI_INSTANTIATED | FMI_INITIALIZATION_MODE | FMI_STEP_MODE | FMI_STEP_DISCARDED | FMI_TERMINATED \
                      | FMI_ERROR_STATE)
#define MASK_fmi3Set (FMI_INSTANTIATED | FMI_INITIALIZATION_MODE | FMI_STEP_MODE)
/* FMI 3.0, section 2.3.1: fmi3GetFMUState in every state of super state FMU State Setable,
 * FMI_TERMINATED included, which an fmi3Error leads to: so in FMI_ERROR_STATE too (such a state is for
 * inspection only; restore() in fmi_core.c does not continue from it). */
#define MASK_fmi3GetFMUState FMI_ANY_INSTANCE
#define MASK_fmi3SetFMUState FMI_ANY_INSTANCE
#define MASK_fmi3FreeFMUState FMI_ANY_INSTANCE
#define MASK_fmi3SerializedFMUStateSize FMI_ANY_INSTANCE
#define MASK_fmi3SerializeFMUState FMI_ANY_INSTANCE
#define MASK_fmi3DeserializeFMUState FMI_ANY_INSTANCE
#define MASK_fmi3DoStep FMI_STEP_MODE

/* ------------------------------------------------------------ the instance */
typedef struct {
    size_t first, count;   /* scalars vals[first .. first + count - 1] */
    int array;             /* declared with a Dimension */
    int type;              /* FMI_REAL or FMI_BOOLEAN (the scalars') */
} Group;

typedef struct {
    fmi_core core;          /* first: an fmi3Instance is a pointer to the core too */
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    size_t ngroups;         /* FMI 3.0 variables besides time */
    Group *groups;          /* FMI 3.0 value reference k + 1 -> groups[k] */
} Instance;

/* FMI 3.0 messages are plain text (no printf format), the instance is known by env. */
static void log_to_host(const fmi_core *S, int status, const char *category, const char *text)
{
    const Instance *I = (const Instance *)S;
    if (I->logger) I->logger(I->env, (fmi3Status)status, category, text);
}

static const fmi_layer FMI3 = {
    "QLQGFM3\0", "native FMI 3.0 FMU", "instantiationToken", "FMUState",
    "the FMU state was saved in the Error state: it is for inspection only, restore a state saved before the error",
    "StepMode", "StepDiscarded", "an importer's", "fmi3EnterInitializationMode", "FMI 3.0", log_to_host
};

/* Refuse a call in a state its mask does not allow (nothing changes). */
#define BEGIN_MASK(fn, mask) FMI_CORE_BEGIN(instance, fn, mask)
#define BEGIN(fn) BEGIN_MASK(#fn, MASK_##fn)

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
static fmi3Status check_vrs(fmi_core *S, const char *fn, const fmi3ValueReference vr[], size_t nvr, const void *values,
                            size_t nValues, int type, int with_time)
{
    const Instance *I = (const Instance *)S;
    size_t total = 0;
    if (nvr == 0) return fmi3OK;
    if (!vr || !values) return fmi_core_fail(S, fn, "valueReferences and values must not be NULL");
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 0 && with_time && type == FMI_REAL) { total++; continue; }
        if (vr[i] == 0 && type == FMI_REAL) return fmi_core_fail(S, fn, "value reference 0 (time) cannot be set");
        if (vr[i] == 0 || vr[i] > I->ngroups)
            return fmi_core_fail(S, fn, "value reference %u is no variable of this type", (unsigned)vr[i]);
        const Group *g = &I->groups[vr[i] - 1];
        if (S->vars[g->first].type != type)
            return fmi_core_fail(S, fn, "value reference %u (%s) is not of this type", (unsigned)vr[i], S->vars[g->first].name);
        total += g->count;
    }
    if (total != nValues)
        return fmi_core_fail(S, fn, "nValues is %lu, the value references address %lu values", (unsigned long)nValues,
                             (unsigned long)total);
    return fmi3OK;
}

/* ------------------------------------------------------------ version */
const char *fmi3GetVersion(void) { return fmi3Version; }

/* ------------------------------------------------------------ life cycle */
static void free_instance(Instance *I)
{
    if (!I) return;
    fmi_core_free(&I->core);
    free(I->groups);
    free(I);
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
    Instance *I = (Instance *)calloc(1, sizeof(Instance));
    if (!I) return NULL;
    I->logger = logMessage;
    I->env = instanceEnvironment;
    if (fmi_core_instantiate(&I->core, &FMI3, name, loggingOn, fn) != FMI_OK) {
        free_instance(I);
        return NULL;
    }
    I->ngroups = make_groups(I->core.vars, I->core.n, NULL);
    I->groups = (Group *)calloc(I->ngroups ? I->ngroups : 1, sizeof(Group));
    if (!I->groups) {
        fmi_core_log(&I->core, FMI_FATAL, "logStatusFatal", "%s: out of memory", fn);
        free_instance(I);
        return NULL;
    }
    make_groups(I->core.vars, I->core.n, I->groups);
    return I;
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
    if (fmi_core_setup(S, "fmi3EnterInitializationMode", startTime, stopTimeDefined, stopTime) != FMI_OK)
        return fmi3Error;
    S->state = FMI_INITIALIZATION_MODE;
    return fmi3OK;
}

FMI_CORE_LIFE_CYCLE_ENTRY_POINTS(fmi3Status, fmi3Instance, fmi3Boolean, fmi3String, fmi3SetDebugLogging,
                                 fmi3ExitInitializationMode, fmi3Terminate, fmi3Reset)

/* ------------------------------------------------------------ getting and setting values */
/* One pass: check each value reference and copy its values, never past nValues. */
#define GET_VALUES(fn, T, TYPE, CONVERT, with_time)                                                        \
    BEGIN_MASK(#fn, MASK_fmi3Get)                                                                          \
    const Instance *I = (const Instance *)S;                                                               \
    size_t j = 0;                                                                                          \
    if (nValueReferences && (!valueReferences || !values))                                                 \
        return fmi_core_fail(S, #fn, "valueReferences and values must not be NULL");                                \
    for (size_t i = 0; i < nValueReferences; i++) {                                                        \
        fmi3ValueReference vr = valueReferences[i];                                                        \
        if (vr - 1u < I->ngroups && I->groups[vr - 1].count == 1 && I->groups[vr - 1].type == TYPE           \
            && j < nValues) {                                      /* a scalar: the common case */         \
            values[j++] = CONVERT(S->vals[I->groups[vr - 1].first]);                                       \
            continue;                                                                                      \
        }                                                                                                  \
        if (vr == 0 && with_time) {                                                                        \
            if (j + 1 > nValues) { j++; break; }                                                           \
            values[j++] = (T)S->time;                                                                      \
            continue;                                                                                      \
        }                                                                                                  \
        if (vr == 0 || vr > I->ngroups)                                                                    \
            return fmi_core_fail(S, #fn, "value reference %u is no variable of this type", (unsigned)vr);          \
        const Group *g = &I->groups[vr - 1];                                                               \
        if (g->type != TYPE)                                                                               \
            return fmi_core_fail(S, #fn, "value reference %u (%s) is not of this type", (unsigned)vr,               \
                        S->vars[g->first].name);                                                           \
        if (j + g->count > nValues) { j += g->count; break; }                                              \
        for (size_t e = 0; e < g->count; e++) values[j++] = CONVERT(S->vals[g->first + e]);               \
    }                                                                                                      \
    if (j != nValues) {                                                                                    \
        size_t total = 0;                                                                                  \
        for (size_t i = 0; i < nValueReferences; i++) {                                                    \
            fmi3ValueReference vr = valueReferences[i];                                                    \
            total += vr == 0 ? 1 : vr <= I->ngroups ? I->groups[vr - 1].count : 0;                          \
        }                                                                                                  \
        if (total != nValues)                                                                              \
            return fmi_core_fail(S, #fn, "nValues is %lu, the value references address %lu values",                \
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

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    BEGIN_MASK("fmi3SetFloat64", MASK_fmi3Set)
    const Instance *I = (const Instance *)S;
    const char *fn = "fmi3SetFloat64";
    int tunable = 0;
    size_t j = 0;
    if (nValueReferences && (!valueReferences || !values))
        return fmi_core_fail(S, fn, "valueReferences and values must not be NULL");
    for (size_t i = 0; i < nValueReferences; i++) {          /* check everything before any change */
        fmi3ValueReference vr = valueReferences[i];
        if (vr == 0) return fmi_core_fail(S, fn, "value reference 0 (time) cannot be set");
        if (vr > I->ngroups) return fmi_core_fail(S, fn, "value reference %u is no variable of this type", (unsigned)vr);
        const Group *g = &I->groups[vr - 1];
        if (g->type != FMI_REAL)
            return fmi_core_fail(S, fn, "value reference %u (%s) is not of this type", (unsigned)vr,
                                 S->vars[g->first].name);
        if (j + g->count > nValues)
            return fmi_core_fail(S, fn, "nValues is %lu, the value references address more values", (unsigned long)nValues);
        for (size_t e = 0; e < g->count; e++, j++)
            if (fmi_core_check_real(S, fn, g->first + e, values[j], &tunable) != FMI_OK) return fmi3Error;
    }
    if (j != nValues)
        return fmi_core_fail(S, fn, "nValues is %lu, the value references address %lu values", (unsigned long)nValues,
                             (unsigned long)j);
    memcpy(S->tmp, S->vals, S->n * sizeof(double));    /* all checked: the new values, committed at once */
    j = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &I->groups[valueReferences[i] - 1];
        for (size_t e = 0; e < g->count; e++) S->tmp[g->first + e] = values[j++];
    }
    return fmi_core_commit(S, fn, tunable);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    BEGIN_MASK("fmi3SetBoolean", MASK_fmi3Set)
    const Instance *I = (const Instance *)S;
    const char *fn = "fmi3SetBoolean";
    if (check_vrs(S, fn, valueReferences, nValueReferences, values, nValues, FMI_BOOLEAN, 0) != fmi3OK)
        return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &I->groups[valueReferences[i] - 1];
        for (size_t e = 0; e < g->count; e++) {
            const char *why = fmi_core_settable(S, g->first + e);
            if (why) return fmi_core_fail(S, fn, "%s cannot be set: %s", S->vars[g->first + e].name, why);
        }
    }
    size_t j = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const Group *g = &I->groups[valueReferences[i] - 1];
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

/* ------------------------------------------------------------ FMU state (fmi_core.c) */
FMI_CORE_STATE_ENTRY_POINTS(fmi3Status, fmi3Instance, fmi3FMUState, fmi3Byte, fmi3GetFMUState, fmi3SetFMUState,
                            fmi3FreeFMUState, fmi3SerializedFMUStateSize, fmi3SerializeFMUState, fmi3DeserializeFMUState)

/* ------------------------------------------------------------ co-simulation */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime)
{
    BEGIN(fmi3DoStep)
    (void)noSetFMUStatePriorToCurrentPoint;
    const char *fn = "fmi3DoStep";
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return fmi_core_fail(S, fn, "eventHandlingNeeded, terminateSimulation, earlyReturn and lastSuccessfulTime "
                             "must not be NULL");
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    int status = fmi_core_do_step(S, fn, currentCommunicationPoint, communicationStepSize);
    *lastSuccessfulTime = S->time;     /* the step's end, or where the FMU stays after a failed one */
    return status;
}

/* ------------------------------------------------------------ what this FMU does not provide */
/* Each answers fmi3Error with a message saying why (the capability flag that rules it out). */
static fmi3Status unsupported(fmi3Instance instance, const char *fn, const char *why)
{
    FMI_LOG_ERROR((fmi_core *)instance, "%s is not provided: %s", fn, why);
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
