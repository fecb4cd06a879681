/* The FMI core: what the FMI 2.0 and 3.0 co-simulation layers share, written once (C99).
 *
 * fmi2_slave.c and fmi3_slave.c keep only what their standards make different (entry points,
 * types, the host's logger, value references); everything else is here: the life-cycle states
 * and their masks' check, logging and errors, the instance's memory and start values, the
 * time checks and the step, the setting of values, and the FMU state blob with its checks.
 * A fix is made once, and a further layer (Model Exchange) adds no third copy.
 *
 * The layer embeds an fmi_core as the first member of its instance (so its fmi2Component or
 * fmi3Instance is a pointer to the core too) and describes itself in an fmi_layer: the words its
 * standard uses in messages, its blob's magic and how it passes a message to the host's logger.
 * Statuses are ints with the values of fmi2Status and fmi3Status alike (OK 0, Discard 2,
 * Error 3, Fatal 4), so a layer returns them as its own status.
 */
#ifndef QLQG_FMI_CORE_H
#define QLQG_FMI_CORE_H

#include <stddef.h>

#include "fmi2_model.h"

/* ints, not an enum: gcc's -Wenum-conversion would flag one enum returned as the other */
#define FMI_OK 0
#define FMI_DISCARD 2
#define FMI_ERROR 3
#define FMI_FATAL 4

/* The life-cycle states, each one bit (the masks of legal states are unions of them). The step
 * states are FMI 2.0's StepComplete and StepFailed, FMI 3.0's StepMode and StepDiscarded; FMI_ERROR_STATE
 * is the state after an fmiXError, from which a state saved before, a reset or freeing continue. */
enum {
    FMI_START_AND_END = 1 << 0,
    FMI_INSTANTIATED = 1 << 1,
    FMI_INITIALIZATION_MODE = 1 << 2,
    FMI_STEP_MODE = 1 << 3,
    FMI_STEP_DISCARDED = 1 << 4,
    FMI_TERMINATED = 1 << 5,
    FMI_ERROR_STATE = 1 << 6
};
#define FMI_ANY_INSTANCE (FMI_INSTANTIATED | FMI_INITIALIZATION_MODE | FMI_STEP_MODE | FMI_STEP_DISCARDED \
                          | FMI_TERMINATED | FMI_ERROR_STATE)
/* The states in which the model is built (after the exit from initialization). */
#define FMI_BUILT (FMI_STEP_MODE | FMI_STEP_DISCARDED | FMI_TERMINATED)

typedef struct fmi_core fmi_core;

/* What makes a layer's messages and blobs its own. */
typedef struct {
    const char *magic;          /* the first 8 bytes of its FMU state blob (a blob of the other layer is foreign) */
    const char *blob_kind;      /* what its blobs are: "native FMU", "native FMI 3.0 FMU" */
    const char *token_name;     /* what the standard calls the GUID */
    const char *state_arg;      /* the name of the FMU state argument in its entry points */
    const char *error_saved;    /* why a state saved in the Error state is not restored */
    const char *step_mode;      /* the standard's names of FMI_STEP_MODE and FMI_STEP_DISCARDED */
    const char *step_discarded;
    const char *timekeeper;     /* whose time currentCommunicationPoint is: "a master's" */
    const char *stop_fn;        /* the call that defines stopTime */
    const char *version;        /* "FMI 2.0" */
    /* Pass text (already formatted) to the host's logger, if the host gave one. */
    void (*log)(const fmi_core *S, int status, const char *category, const char *text);
} fmi_layer;

struct fmi_core {
    const fmi_layer *layer;
    char *name;
    int state;
    int logging;
    double time;            /* the current communication point */
    int stop_defined;       /* the stopTimeDefined of the layer's stop_fn */
    double stop_time;       /* ... and its stopTime: no step may end past it */
    size_t n;               /* scalars of the binding's table */
    const fmi_variable *vars;
    double *vals;           /* values by FMI 2.0 value reference (the table's index) */
    double *tmp;            /* scratch copy of vals (checked before committing) */
    void *model;            /* the model (built at the exit from initialization) */
    void *spare;            /* a second model object: restores and previews are built here */
    char msg[1024];
};

/* ---- logging and errors */
void fmi_core_log(const fmi_core *S, int status, const char *category, const char *fmt, ...);
#define FMI_LOG_ERROR(S, ...) fmi_core_log((S), FMI_ERROR, "logStatusError", __VA_ARGS__)
/* An error that leaves the instance in the Error state (the model is unchanged): FMI_ERROR. */
int fmi_core_fail(fmi_core *S, const char *fn, const char *fmt, ...);
/* May fn be called now (its mask holds the state)? If not, say so; nothing changes. */
int fmi_core_allowed(const fmi_core *S, const char *fn, int mask);
/* The start of every entry point: S, the core of instance, if fn may be called in its state. */
#define FMI_CORE_BEGIN(instance, fn, mask)     \
    fmi_core *S = (fmi_core *)(instance);      \
    if (!fmi_core_allowed(S, fn, mask)) return FMI_ERROR;

/* ---- life cycle */
/* Allocate the instance's memory, check the table, set the start values: FMI_OK, else the instance
 * is to be freed (the reason is logged). */
int fmi_core_instantiate(fmi_core *S, const fmi_layer *layer, const char *name, int logging, const char *fn);
/* Free what fmi_core_instantiate allocated (not S). */
void fmi_core_free(fmi_core *S);
/* startTime and stopTime of the experiment, checked. */
int fmi_core_setup(fmi_core *S, const char *fn, double startTime, int stopTimeDefined, double stopTime);
int fmi_core_exit_initialization(fmi_core *S, const char *fn);
void fmi_core_reset(fmi_core *S);

/* ---- setting values: check every scalar, then commit S->tmp (a copy of vals with the new values) */
/* May scalar i be set now? NULL if yes, else the reason. */
const char *fmi_core_settable(const fmi_core *S, size_t i);
/* Check a real value for scalar i (settable, finite); note a parameter in *tunable. */
int fmi_core_check_real(fmi_core *S, const char *fn, size_t i, double value, int *tunable);
/* Take S->tmp as the values: tunable parameters of a built model through the model (all or none). */
int fmi_core_commit(fmi_core *S, const char *fn, int tunable);

/* ---- the step: from S->time over h (checked); the outputs in vals */
int fmi_core_do_step(fmi_core *S, const char *fn, double t, double h);

/* ---- FMU state: the serialized form is the state object itself */
int fmi_core_get_state(fmi_core *S, const char *fn, void **state);
int fmi_core_set_state(fmi_core *S, const char *fn, const void *state);
void fmi_core_free_state(void **state);
int fmi_core_state_size(fmi_core *S, const char *fn, const void *state, size_t *size);
int fmi_core_serialize(fmi_core *S, const char *fn, const void *state, void *out, size_t size);
int fmi_core_deserialize(fmi_core *S, const char *fn, const void *in, size_t size, void **state);

/* The entry points of a layer's life cycle that FMI 2.0 and 3.0 have alike but for the names of the
 * functions and types. Each checks its mask (MASK_<name>, the layer's) and calls the core. */
#define FMI_CORE_LIFE_CYCLE_ENTRY_POINTS(Status, Instance, Boolean, String, SetDebugLogging, ExitInitializationMode, \
                                         Terminate, Reset)                                                        \
    Status SetDebugLogging(Instance instance, Boolean loggingOn, size_t nCategories, const String categories[])   \
    {                                                                                                              \
        FMI_CORE_BEGIN(instance, #SetDebugLogging, MASK_##SetDebugLogging)                                         \
        (void)nCategories;                                                                                         \
        (void)categories;                                                                                          \
        S->logging = loggingOn ? 1 : 0;                                                                            \
        return FMI_OK;                                                                                             \
    }                                                                                                              \
    Status ExitInitializationMode(Instance instance)                                                               \
    {                                                                                                              \
        FMI_CORE_BEGIN(instance, #ExitInitializationMode, MASK_##ExitInitializationMode)                           \
        return fmi_core_exit_initialization(S, #ExitInitializationMode);                                           \
    }                                                                                                              \
    Status Terminate(Instance instance)                                                                            \
    {                                                                                                              \
        FMI_CORE_BEGIN(instance, #Terminate, MASK_##Terminate)                                                     \
        S->state = FMI_TERMINATED;                                                                                 \
        return FMI_OK;                                                                                             \
    }                                                                                                              \
    Status Reset(Instance instance)                                                                                \
    {                                                                                                              \
        FMI_CORE_BEGIN(instance, #Reset, MASK_##Reset)                                                             \
        fmi_core_reset(S);                                                                                         \
        return FMI_OK;                                                                                             \
    }

/* The six FMU state entry points of a layer: FMI 2.0 and 3.0 have them alike but for the names of
 * the functions and types. Each checks its mask (MASK_<name>, the layer's) and calls the core. */
#define FMI_CORE_STATE_ENTRY_POINTS(Status, Instance, State, Byte, Get, Set, Free, Size, Serialize, Deserialize) \
    Status Get(Instance instance, State *state)                                                                 \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Get, MASK_##Get)                                                              \
        return fmi_core_get_state(S, #Get, state);                                                              \
    }                                                                                                           \
    Status Set(Instance instance, State state)                                                                  \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Set, MASK_##Set)                                                              \
        return fmi_core_set_state(S, #Set, state);                                                              \
    }                                                                                                           \
    Status Free(Instance instance, State *state)                                                                \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Free, MASK_##Free)                                                            \
        fmi_core_free_state(state);                                                                             \
        return FMI_OK;                                                                                          \
    }                                                                                                           \
    Status Size(Instance instance, State state, size_t *size)                                                   \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Size, MASK_##Size)                                                            \
        return fmi_core_state_size(S, #Size, state, size);                                                      \
    }                                                                                                           \
    Status Serialize(Instance instance, State state, Byte serializedState[], size_t size)                       \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Serialize, MASK_##Serialize)                                                  \
        return fmi_core_serialize(S, #Serialize, state, serializedState, size);                                 \
    }                                                                                                           \
    Status Deserialize(Instance instance, const Byte serializedState[], size_t size, State *state)              \
    {                                                                                                           \
        FMI_CORE_BEGIN(instance, #Deserialize, MASK_##Deserialize)                                              \
        return fmi_core_deserialize(S, #Deserialize, serializedState, size, state);                             \
    }

#endif
