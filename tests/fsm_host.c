/* An adversarial FMI 2.0 co-simulation host for the native FMUs (test support, see
 * tests/test_fmi_state_table.py).
 *
 * Built two ways from this one file:
 *  - with -DFSM_LINKED together with an FMU's shipped sources/ C files (gcc -fsanitize=address,undefined:
 *    the FMI layer and the model are instrumented), calling the fmi2 functions directly;
 *  - without it, loading the shipped binary given as LIBRARY with dlopen (run under valgrind).
 *
 * usage: fsm_host [LIBRARY] GUID VARS H0 case NAME [FOREIGN_BLOB]
 *        fsm_host [LIBRARY] GUID VARS H0 walk SEED SEQUENCES
 *  VARS: the variables by value reference, comma separated, each TCV=START with T the type (R, B),
 *        C the causality (p parameter, i input, o output), V the variability (f fixed, t tunable,
 *        c continuous, d discrete), e.g. "Rpf=0.5,Rid=0,Roc=0"; H0 a step size the FMU takes.
 *  case NAME: stop_time, tolerance, state_table, long_step or foreign (all: every one); exit 0 if
 *        it holds. FOREIGN_BLOB: a file holding another FMU's serialized state (case foreign).
 *  walk: SEQUENCES random call sequences from SEED, each in a forked child with an alarm; every
 *        status is checked against expect(), the FMI 2.0 table; a child that crashes, hangs, leaks
 *        (sanitizer builds: allocated bytes after fmi2FreeInstance) or sees a wrong status fails.
 *        Prints "walk: ..." and the (function, state) pairs exercised.
 */
#define _DEFAULT_SOURCE   /* MAP_ANONYMOUS, fork, alarm */
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#ifdef FSM_LINKED
#include "fmi2Functions.h"
#if defined(__SANITIZE_ADDRESS__)
size_t __sanitizer_get_current_allocated_bytes(void);   /* <sanitizer/allocator_interface.h> */
#define ALLOCATED() __sanitizer_get_current_allocated_bytes()
#endif
#else
#include "fmi2FunctionTypes.h"
#include "host_loader.h"
#endif
#ifndef ALLOCATED
#define ALLOCATED() ((size_t)0)   /* valgrind's leak check covers the loaded binary */
#endif

/* ------------------------------------------------------------ the API, linked or loaded */
#define API(X)                                                                                      \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance)             \
    X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset)   \
    X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) X(SetInteger) X(SetBoolean)       \
    X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize)            \
    X(SerializeFMUstate) X(DeSerializeFMUstate) X(GetDirectionalDerivative)                         \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep) X(CancelStep) X(GetStatus)     \
    X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)
#define FIELD(n) fmi2##n##TYPE *n;
static struct { API(FIELD) } F;

static int load_api(const char *path)
{
#ifdef FSM_LINKED
    (void)path;
#define LINK(n) F.n = fmi2##n;
    API(LINK)
#else
    void *lib = host_open(path);
    if (!lib) return 0;
#define SYM(n)                                                  \
    *(void **)(&F.n) = host_symbol(lib, path, "fmi2" #n);        \
    if (!F.n) return 0;
    API(SYM)
#endif
    return 1;
}

/* ------------------------------------------------------------ the FMU's variables */
typedef struct { char type, causality, variability; double start; } Var;
static Var vars[256];
static int nvars;
static const char *guid;
static double h0;

static int parse_vars(const char *s)
{
    while (*s && nvars < 256) {
        Var *v = &vars[nvars++];
        if (strlen(s) < 5 || s[3] != '=') return 0;
        v->type = s[0], v->causality = s[1], v->variability = s[2];
        char *end;
        v->start = strtod(s + 4, &end);
        s = *end == ',' ? end + 1 : end;
    }
    return nvars > 0;
}

/* value references of the variables of one kind (type, causality, variability; 0 = any) */
static int select_vars(char type, char causality, char variability, fmi2ValueReference *out)
{
    int k = 0;
    for (int i = 0; i < nvars; i++)
        if ((!type || vars[i].type == type) && (!causality || vars[i].causality == causality)
            && (!variability || vars[i].variability == variability))
            out[k++] = (fmi2ValueReference)i;
    return k;
}

/* ------------------------------------------------------------ logger, callbacks */
static int verbose, messages;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    messages++;
    if (!message) { fprintf(stderr, "logger called with a NULL message\n"); exit(4); }
    if (verbose) fprintf(stderr, "  [%s %d %s] %s\n", name, (int)status, category, message);
}
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static fmi2Component instantiate(void)
{
    return F.Instantiate("fsm", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2True);
}

/* ------------------------------------------------------------ checks */
static int failures;
static const char *status_name(int s)
{
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return s >= 0 && s <= 5 ? names[s] : "(not a status)";
}
#define EXPECT(call, want)                                                                                  \
    do {                                                                                                    \
        int got_ = (int)(call);                                                                             \
        if (got_ != (int)(want)) {                                                                          \
            fprintf(stderr, "%s:%d: %s answered %s, %s expected\n", __FILE__, __LINE__, #call,              \
                    status_name(got_), status_name((int)(want)));                                           \
            failures++;                                                                                     \
        }                                                                                                   \
    } while (0)
#define CHECK(cond)                                                                                         \
    do {                                                                                                    \
        if (!(cond)) { fprintf(stderr, "%s:%d: %s does not hold\n", __FILE__, __LINE__, #cond); failures++; } \
    } while (0)

/* Instantiated, set up at start (stopTime if stop_defined), initialized: in StepComplete. */
static fmi2Component ready(double start, int stop_defined, double stop)
{
    fmi2Component c = instantiate();
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); exit(2); }
    EXPECT(F.SetupExperiment(c, fmi2False, 0.0, start, stop_defined ? fmi2True : fmi2False, stop), fmi2OK);
    EXPECT(F.EnterInitializationMode(c), fmi2OK);
    EXPECT(F.ExitInitializationMode(c), fmi2OK);
    return c;
}

static unsigned char *read_file(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) { fprintf(stderr, "cannot read %s\n", path); exit(2); }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc((size_t)n);       /* exactly its size: a byte past is out of bounds */
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) { fprintf(stderr, "cannot read %s\n", path); exit(2); }
    fclose(f);
    *size = (size_t)n;
    return buf;
}

/* ------------------------------------------------------------ the cases */
/* stop_time: a step past a defined stopTime is fmi2Error; steps up to it (on the master's grid) are not. */
static void case_stop_time(void)
{
    fmi2Component c = ready(0.0, 1, 10 * h0);
    EXPECT(F.DoStep(c, 0.0, 10 * h0, fmi2True), fmi2OK);
    EXPECT(F.DoStep(c, 10 * h0, 10 * h0, fmi2True), fmi2Error);
    F.FreeInstance(c);
    c = ready(0.0, 1, 10 * h0);
    for (int k = 0; k < 10; k++) EXPECT(F.DoStep(c, k * h0, h0, fmi2True), fmi2OK);
    EXPECT(F.DoStep(c, 10 * h0, h0, fmi2True), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);                         /* fmi2Reset forgets the stop time */
    EXPECT(F.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT(F.EnterInitializationMode(c), fmi2OK);
    EXPECT(F.ExitInitializationMode(c), fmi2OK);
    for (int k = 0; k < 12; k++) EXPECT(F.DoStep(c, k * h0, h0, fmi2True), fmi2OK);
    F.FreeInstance(c);
}

/* tolerance: currentCommunicationPoint is the FMU's time up to rounding, at any t. */
static void case_tolerance(void)
{
    static const double starts[] = {0.0, 1.0, 1e9, 1e15};
    static const double offsets[] = {0.5, 0.5, 0.5, 1e5};
    for (int i = 0; i < 4; i++) {
        double t0 = starts[i];
        fmi2Component c = ready(t0, 0, 0.0);
        EXPECT(F.DoStep(c, t0 + offsets[i], h0, fmi2True), fmi2Error);   /* skipping time */
        F.FreeInstance(c);
        if (t0 < 1e15) {                        /* t0 + h0 / 2 and t0 + k h0 are other doubles than t0 */
            c = ready(t0, 0, 0.0);
            EXPECT(F.DoStep(c, t0 + h0 / 2, h0, fmi2True), fmi2Error);   /* half a step off */
            F.FreeInstance(c);
            c = ready(t0, 0, 0.0);
            for (int k = 0; k < 50; k++) EXPECT(F.DoStep(c, t0 + k * h0, h0, fmi2True), fmi2OK);  /* the grid */
            double t = t0 + 50 * h0;
            for (int k = 0; k < 50; k++, t += h0) EXPECT(F.DoStep(c, t, h0, fmi2True), fmi2OK);   /* summed */
            F.FreeInstance(c);
        }
    }
}

/* state_table: the state table: fmi2Get*Status is refused in Error, fmi2GetFMUstate is not (and its
 * state cannot be restored); a state saved before the error restores. */
static void case_state_table(void)
{
    fmi2ValueReference in[256], out[256];
    int nin = select_vars('R', 'i', 0, in), nout = select_vars('R', 'o', 0, out);
    fmi2Component c = ready(0.0, 0, 0.0);
    fmi2FMUstate before = NULL, after = NULL;
    fmi2Status st;
    fmi2Real r;
    fmi2Integer i;
    fmi2Boolean b;
    fmi2String s;
    EXPECT(F.DoStep(c, 0.0, h0, fmi2True), fmi2OK);
    EXPECT(F.GetStatus(c, fmi2DoStepStatus, &st), fmi2OK);
    EXPECT(F.GetRealStatus(c, fmi2LastSuccessfulTime, &r), fmi2OK);
    CHECK(r == h0);
    EXPECT(F.GetBooleanStatus(c, fmi2Terminated, &b), fmi2OK);
    EXPECT(F.GetFMUstate(c, &before), fmi2OK);
    double nan = NAN;
    if (nin) EXPECT(F.SetReal(c, in, 1, &nan), fmi2Error);              /* into the Error state */
    else EXPECT(F.SetReal(c, out, 1, &r), fmi2Error);
    EXPECT(F.GetStatus(c, fmi2DoStepStatus, &st), fmi2Error);
    EXPECT(F.GetRealStatus(c, fmi2LastSuccessfulTime, &r), fmi2Error);
    EXPECT(F.GetIntegerStatus(c, fmi2DoStepStatus, &i), fmi2Error);
    EXPECT(F.GetBooleanStatus(c, fmi2Terminated, &b), fmi2Error);
    EXPECT(F.GetStringStatus(c, fmi2PendingStatus, &s), fmi2Error);
    EXPECT(F.GetFMUstate(c, &after), fmi2OK);                           /* allowed in Error (debugging) */
    size_t size = 0;
    EXPECT(F.SerializedFMUstateSize(c, after, &size), fmi2OK);
    if (nout) EXPECT(F.GetReal(c, out, (size_t)nout, (double[256]){0}), fmi2OK);
    EXPECT(F.SetFMUstate(c, after), fmi2Error);                         /* not a state to continue from */
    EXPECT(F.SetFMUstate(c, before), fmi2OK);
    EXPECT(F.DoStep(c, h0, h0, fmi2True), fmi2OK);
    EXPECT(F.Terminate(c), fmi2OK);
    EXPECT(F.GetRealStatus(c, fmi2LastSuccessfulTime, &r), fmi2OK);     /* allowed in Terminated */
    EXPECT(F.GetFMUstate(c, &after), fmi2OK);                           /* overwrites its own object */
    EXPECT(F.FreeFMUstate(c, &before), fmi2OK);
    EXPECT(F.FreeFMUstate(c, &after), fmi2OK);
    CHECK(before == NULL && after == NULL);
    F.FreeInstance(c);
}

/* long_step: a step longer than MAX_STEP_SIZE answers fmi2Discard; the instance lives on. */
static void case_long_step(void)
{
    fmi2Component c = ready(0.0, 0, 0.0);
    fmi2FMUstate saved = NULL;
    fmi2Real r = -1.0;
    EXPECT(F.GetFMUstate(c, &saved), fmi2OK);
    EXPECT(F.DoStep(c, 0.0, 2e5, fmi2True), fmi2Discard);
    EXPECT(F.GetRealStatus(c, fmi2LastSuccessfulTime, &r), fmi2OK);
    CHECK(r == 0.0);
    EXPECT(F.DoStep(c, 0.0, h0, fmi2True), fmi2Error);                  /* stepFailed: restore first */
    EXPECT(F.SetFMUstate(c, saved), fmi2OK);
    EXPECT(F.DoStep(c, 0.0, h0, fmi2True), fmi2OK);
    EXPECT(F.DoStep(c, h0, 1e300, fmi2True), fmi2Discard);
    EXPECT(F.Terminate(c), fmi2OK);                                      /* stepFailed -> terminated */
    EXPECT(F.FreeFMUstate(c, &saved), fmi2OK);
    F.FreeInstance(c);
}

/* foreign: a foreign state object (another FMU's, exactly its size) is refused, never overrun. */
static void case_foreign(const char *blob_path)
{
    size_t n = 0, own_size = 0;
    unsigned char *foreign = read_file(blob_path, &n), *copy = malloc(n);
    memcpy(copy, foreign, n);
    fmi2Component c = ready(0.0, 0, 0.0);
    fmi2FMUstate own = NULL, p = foreign;
    EXPECT(F.GetFMUstate(c, &own), fmi2OK);
    EXPECT(F.SerializedFMUstateSize(c, own, &own_size), fmi2OK);
    EXPECT(F.SetFMUstate(c, foreign), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);
    EXPECT(F.GetFMUstate(c, &p), fmi2Error);                             /* not overwritten */
    CHECK(p == (fmi2FMUstate)foreign && memcmp(foreign, copy, n) == 0);
    EXPECT(F.Reset(c), fmi2OK);
    EXPECT(F.SerializedFMUstateSize(c, foreign, &n), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);
    /* another build of this FMU with one variable fewer: same identifier, other GUID, 8 bytes short */
    unsigned char *other = malloc(own_size - 8);
    memcpy(other, own, own_size - 8);
    other[8 + 4 + 64] ^= 1;
    EXPECT(F.SetFMUstate(c, other), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);
    p = other;
    EXPECT(F.GetFMUstate(c, &p), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);
    fmi2FMUstate q = NULL;                                               /* a serialized foreign state */
    EXPECT(F.DeSerializeFMUstate(c, (const fmi2Byte *)copy, n, &q), fmi2Error);
    CHECK(q == NULL);
    EXPECT(F.Reset(c), fmi2OK);
    unsigned char *tiny = malloc(1);                                      /* not even a magic */
    tiny[0] = 'X';
    EXPECT(F.SetFMUstate(c, tiny), fmi2Error);
    EXPECT(F.Reset(c), fmi2OK);
    EXPECT(F.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT(F.EnterInitializationMode(c), fmi2OK);
    EXPECT(F.ExitInitializationMode(c), fmi2OK);
    EXPECT(F.DoStep(c, 0.0, h0, fmi2True), fmi2OK);
    EXPECT(F.SetFMUstate(c, own), fmi2OK);                               /* its own state still restores */
    EXPECT(F.FreeFMUstate(c, &own), fmi2OK);
    F.FreeInstance(c);
    free(foreign);
    free(copy);
    free(other);
    free(tiny);
}

static int run_case(const char *name, const char *blob)
{
    static const char *names[] = {"stop_time", "tolerance", "state_table", "long_step", "foreign"};
    int ran = 0;
    for (int i = 0; i < 5; i++) {
        if (strcmp(name, "all") != 0 && strcmp(name, names[i]) != 0) continue;
        int before = failures;
        switch (i) {
        case 0: case_stop_time(); break;
        case 1: case_tolerance(); break;
        case 2: case_state_table(); break;
        case 3: case_long_step(); break;
        case 4:
            if (!blob) { fprintf(stderr, "case foreign needs FOREIGN_BLOB\n"); return 2; }
            case_foreign(blob);
            break;
        }
        printf("case %s: %s\n", names[i], failures == before ? "ok" : "FAILED");
        ran++;
    }
    if (!ran) { fprintf(stderr, "no case %s\n", name); return 2; }
    return failures ? 1 : 0;
}

#include "fsm_walk.h"

int main(int argc, char **argv)
{
    int a = 1;
    verbose = getenv("FSM_VERBOSE") != NULL;
#ifndef FSM_LINKED
    if (argc < 2 || !load_api(argv[a++])) return 2;
#else
    load_api(NULL);
#endif
    if (argc < a + 5) {
        fprintf(stderr, "usage: fsm_host [LIBRARY] GUID VARS H0 case NAME [BLOB] | walk SEED SEQUENCES\n");
        return 2;
    }
    guid = argv[a];
    if (!parse_vars(argv[a + 1])) { fprintf(stderr, "bad VARS %s\n", argv[a + 1]); return 2; }
    h0 = strtod(argv[a + 2], NULL);
    if (strcmp(argv[a + 3], "case") == 0) return run_case(argv[a + 4], argc > a + 5 ? argv[a + 5] : NULL);
    if (strcmp(argv[a + 3], "walk") == 0 && argc > a + 5)
        return walk(strtoul(argv[a + 4], NULL, 10), atoi(argv[a + 5]));
    fprintf(stderr, "unknown mode %s\n", argv[a + 3]);
    return 2;
}
