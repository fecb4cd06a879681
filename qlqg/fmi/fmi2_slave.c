/* The FMI 2.0 co-simulation layer shared by the native FMUs (C99, no Python).
 *
 * Written once for all models; a model plugs in through qlqg/fmi/fmi2_model.h. What the FMI
 * 2.0 and 3.0 layers share (life-cycle states, value checks, statuses, logging, the step, the
 * FMU state blob) is qlqg/fmi/fmi_core.c; this file holds what FMI 2.0 makes its own: the fmi2
 * entry points and types, the mask of legal states of each (the table below, as in the Modelica
 * Reference FMUs, src/fmi2Functions.c), its logger (a printf format) and its words in messages.
 * A call in the wrong state is refused with fmi2Error and a logged message, and changes nothing.
 *
 * Statuses (fmi_core.c): a bad value is answered with fmi2Error and a message through the
 * logger naming it, the model unchanged and the instance in the Error state, from which
 * fmi2SetFMUstate (a state saved before), fmi2Reset or fmi2FreeInstance continue (FMI 2.0,
 * section 2.1.3); a step the model cannot complete answers fmi2Discard (StepFailed). A step ending
 * past a stopTime defined at fmi2SetupExperiment is an error (FMI 2.0, section 2.1.6).
 *
 * FMU state: one serialized form for fmi2GetFMUstate and fmi2SerializeFMUstate (fmi_core.c), with
 * a magic of its own, so an FMI 3.0 state is refused as foreign.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi_core.h"

/* ------------------------------------------------------------ masks of legal states */
/* The states are fmi_core.h's: FMI 2.0 calls FMI_STEP_MODE StepComplete, FMI_STEP_DISCARDED StepFailed. */

#define MASK_fmi2SetDebugLogging FMI_ANY_INSTANCE
#define MASK_fmi2FreeInstance FMI_ANY_INSTANCE
#define MASK_fmi2Reset FMI_ANY_INSTANCE
#define MASK_fmi2SetupExperiment FMI_INSTANTIATED
#define MASK_fmi2EnterInitializationMode FMI_INSTANTIATED
#define MASK_fmi2ExitInitializationMode FMI_INITIALIZATION_MODE
#define MASK_fmi2Terminate (FMI_STEP_MODE | FMI_STEP_DISCARDED)
#define MASK_fmi2GetReal (FMI_INITIALIZATION_MODE | FMI_STEP_MODE | FMI_STEP_DISCARDED | FMI_TERMINATED | FMI_ERROR_STATE)
#define MASK_fmi2GetInteger MASK_fmi2GetReal
#define MASK_fmi2GetBoolean MASK_fmi2GetReal
#define MASK_fmi2GetString MASK_fmi2GetReal
#define MASK_fmi2SetReal (FMI_INSTANTIATED | FMI_INITIALIZATION_MODE | FMI_STEP_MODE)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
/* FMI 2.0 table (section 4.2.4): fmi2GetFMUstate in every state of an instance, FMI_ERROR_STATE included
 * (footnote 7: the state is for debugging only; it cannot be restored, see restore() in fmi_core.c). */
#define MASK_fmi2GetFMUstate FMI_ANY_INSTANCE
#define MASK_fmi2SetFMUstate FMI_ANY_INSTANCE
#define MASK_fmi2FreeFMUstate FMI_ANY_INSTANCE
#define MASK_fmi2SerializedFMUstateSize FMI_ANY_INSTANCE
#define MASK_fmi2SerializeFMUstate FMI_ANY_INSTANCE
#define MASK_fmi2DeSerializeFMUstate FMI_ANY_INSTANCE
#define MASK_fmi2DoStep FMI_STEP_MODE
/* FMI 2.0 table: fmi2Get*Status in stepComplete, stepInProgress, stepFailed and terminated only
 * (not in error: after fmi2FMI_ERROR_STATE there is no step whose status could be asked for). */
#define MASK_fmi2GetStatus (FMI_STEP_MODE | FMI_STEP_DISCARDED | FMI_TERMINATED)

/* ------------------------------------------------------------ the instance */
typedef struct {
    fmi_core core;          /* first: an fmi2Component is a pointer to the core too */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
} Instance;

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

static void log_to_host(const fmi_core *S, int status, const char *category, const char *text)
{
    const Instance *I = (const Instance *)S;
    if (I->logger) emit(I->logger, I->env, S->name ? S->name : "", (fmi2Status)status, category, text);
}

static const fmi_layer FMI2 = {
    "QLQGFMU\0", "native FMU", "GUID", "FMUstate",
    "the FMU state was saved in the Error state: it is for debugging only (FMI 2.0 section 4.2.4), restore a "
    "state saved before the error",
    "StepComplete", "StepFailed", "a master's", "fmi2SetupExperiment", "FMI 2.0", log_to_host
};

/* Refuse a call in a state its mask does not allow (nothing changes). */
#define BEGIN(fn) FMI_CORE_BEGIN(c, #fn, MASK_##fn)

/* ------------------------------------------------------------ version */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* ------------------------------------------------------------ life cycle */
static void free_instance(Instance *I)
{
    fmi_core_free(&I->core);
    free(I);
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
    Instance *I = (Instance *)calloc(1, sizeof(Instance));
    if (!I) return NULL;
    I->logger = logger;
    I->env = env;
    if (fmi_core_instantiate(&I->core, &FMI2, name, loggingOn, "fmi2Instantiate") != FMI_OK) {
        free_instance(I);
        return NULL;
    }
    return I;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c) free_instance((Instance *)c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN(fmi2SetupExperiment)
    (void)toleranceDefined;
    (void)tolerance;
    return fmi_core_setup(S, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(fmi2EnterInitializationMode)
    S->state = FMI_INITIALIZATION_MODE;
    return fmi2OK;
}

FMI_CORE_LIFE_CYCLE_ENTRY_POINTS(fmi2Status, fmi2Component, fmi2Boolean, fmi2String, fmi2SetDebugLogging,
                                 fmi2ExitInitializationMode, fmi2Terminate, fmi2Reset)

/* ------------------------------------------------------------ get / set */
static fmi2Status check_vrs(fmi_core *S, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                            const void *value, int type)
{
    if (nvr > 0 && (!vr || !value)) return fmi_core_fail(S, fn, "vr and value must not be NULL");
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= S->n) return fmi_core_fail(S, fn, "value reference %u does not exist", (unsigned)vr[i]);
        if (S->vars[vr[i]].type != type)
            return fmi_core_fail(S, fn, "variable %s (value reference %u) is not of this type", S->vars[vr[i]].name,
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

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    BEGIN(fmi2SetReal)
    if (check_vrs(S, "fmi2SetReal", vr, nvr, value, FMI_REAL) != fmi2OK) return fmi2Error;
    int tunable = 0;
    for (size_t i = 0; i < nvr; i++)
        if (fmi_core_check_real(S, "fmi2SetReal", vr[i], value[i], &tunable) != FMI_OK) return fmi2Error;
    memcpy(S->tmp, S->vals, S->n * sizeof(double));
    for (size_t i = 0; i < nvr; i++) S->tmp[vr[i]] = value[i];
    return fmi_core_commit(S, "fmi2SetReal", tunable);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    BEGIN(fmi2SetBoolean)
    if (check_vrs(S, "fmi2SetBoolean", vr, nvr, value, FMI_BOOLEAN) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const char *why = fmi_core_settable(S, vr[i]);
        if (why) return fmi_core_fail(S, "fmi2SetBoolean", "%s cannot be set: %s", S->vars[vr[i]].name, why);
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

/* ------------------------------------------------------------ FMU state (fmi_core.c) */
FMI_CORE_STATE_ENTRY_POINTS(fmi2Status, fmi2Component, fmi2FMUstate, fmi2Byte, fmi2GetFMUstate, fmi2SetFMUstate,
                            fmi2FreeFMUstate, fmi2SerializedFMUstateSize, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate)

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    FMI_LOG_ERROR((fmi_core *)c, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
    return fmi2Error;
}

/* ------------------------------------------------------------ co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    FMI_LOG_ERROR((fmi_core *)c, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    FMI_LOG_ERROR((fmi_core *)c, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    BEGIN(fmi2DoStep)
    (void)noSetFMUStatePriorToCurrentPoint;
    return fmi_core_do_step(S, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    FMI_LOG_ERROR((fmi_core *)c, "fmi2CancelStep: steps are synchronous, there is nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    BEGIN(fmi2GetStatus)
    if (!value) return fmi_core_fail(S, "fmi2GetStatus", "value must not be NULL");
    if (s == fmi2DoStepStatus) {
        *value = S->state == FMI_STEP_DISCARDED ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN(fmi2GetStatus)
    if (!value) return fmi_core_fail(S, "fmi2GetRealStatus", "value must not be NULL");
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
    if (!value) return fmi_core_fail(S, "fmi2GetBooleanStatus", "value must not be NULL");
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
