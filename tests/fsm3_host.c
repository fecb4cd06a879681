/* The FMI 3.0 cases of tests/fsm_host.c for the native FMI 3.0 FMUs (test support, see
 * tests/test_fmi_state_table.py). Built, like fsm_host.c, with -DFSM_LINKED together with an
 * FMU's shipped sources/ (gcc ASan+UBSan) or as a loader of the shipped binary (valgrind).
 *
 * usage: fsm3_host [LIBRARY] TOKEN H0 NAME
 *  NAME: stop_time, tolerance, state_table, long_step, foreign or all; exit 0 if it holds.
 *  Value reference 0 (time) is the one variable every FMU has: setting it is an error, which
 *  is how the cases reach the Error state.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef FSM_LINKED
#include "fmi3Functions.h"
#else
#include "fmi3FunctionTypes.h"
#include "host_loader.h"
#endif

#define API(X)                                                                                   \
    X(InstantiateCoSimulation) X(FreeInstance) X(EnterInitializationMode) X(ExitInitializationMode) \
    X(Terminate) X(Reset) X(SetFloat64) X(GetFloat64) X(DoStep) X(GetFMUState) X(SetFMUState)       \
    X(FreeFMUState) X(SerializedFMUStateSize) X(SerializeFMUState) X(DeserializeFMUState)
#define FIELD(n) fmi3##n##TYPE *n;
static struct { API(FIELD) } F;

static int load_api(const char *path)
{
#ifdef FSM_LINKED
    (void)path;
#define LINK(n) F.n = fmi3##n;
    API(LINK)
#else
    void *lib = host_open(path);
    if (!lib) return 0;
#define SYM(n)                                                  \
    *(void **)(&F.n) = host_symbol(lib, path, "fmi3" #n);        \
    if (!F.n) return 0;
    API(SYM)
#endif
    return 1;
}

static const char *token;
static double h0;
static int failures, verbose;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    if (verbose) fprintf(stderr, "  [%d %s] %s\n", (int)status, category, message);
}

static const char *status_name(int s)
{
    static const char *names[] = {"fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal"};
    return s >= 0 && s <= 4 ? names[s] : "(not a status)";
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

static fmi3Boolean event, term, early;
static fmi3Float64 last;
#define STEP(c, t, h) F.DoStep((c), (t), (h), fmi3True, &event, &term, &early, &last)

static fmi3Instance ready(double start, int stop_defined, double stop)
{
    fmi3Instance c = F.InstantiateCoSimulation("fsm3", token, "", fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0,
                                               NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); exit(2); }
    EXPECT(F.EnterInitializationMode(c, fmi3False, 0.0, start, stop_defined ? fmi3True : fmi3False, stop), fmi3OK);
    EXPECT(F.ExitInitializationMode(c), fmi3OK);
    return c;
}

static void case_stop_time(void)
{
    fmi3Instance c = ready(0.0, 1, 10 * h0);
    EXPECT(STEP(c, 0.0, 10 * h0), fmi3OK);
    EXPECT(STEP(c, 10 * h0, 10 * h0), fmi3Error);
    EXPECT(F.Reset(c), fmi3OK);                                          /* forgets the stop time */
    EXPECT(F.EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
    EXPECT(F.ExitInitializationMode(c), fmi3OK);
    for (int k = 0; k < 12; k++) EXPECT(STEP(c, k * h0, h0), fmi3OK);
    F.FreeInstance(c);
    c = ready(0.0, 1, 10 * h0);
    for (int k = 0; k < 10; k++) EXPECT(STEP(c, k * h0, h0), fmi3OK);
    EXPECT(STEP(c, 10 * h0, h0), fmi3Error);
    F.FreeInstance(c);
}

static void case_tolerance(void)
{
    static const double starts[] = {0.0, 1e9, 1e15};
    static const double offsets[] = {0.5, 0.5, 1e5};
    for (int i = 0; i < 3; i++) {
        fmi3Instance c = ready(starts[i], 0, 0.0);
        EXPECT(STEP(c, starts[i] + offsets[i], h0), fmi3Error);
        F.FreeInstance(c);
        if (starts[i] < 1e15) {
            c = ready(starts[i], 0, 0.0);
            for (int k = 0; k < 50; k++) EXPECT(STEP(c, starts[i] + k * h0, h0), fmi3OK);
            F.FreeInstance(c);
        }
    }
}

static void case_state_table(void)
{
    fmi3Instance c = ready(0.0, 0, 0.0);
    fmi3FMUState before = NULL, after = NULL;
    fmi3ValueReference time_vr = 0;
    double t = 1.0, v = -1.0;
    size_t size = 0;
    EXPECT(STEP(c, 0.0, h0), fmi3OK);
    EXPECT(F.GetFMUState(c, &before), fmi3OK);
    EXPECT(F.SetFloat64(c, &time_vr, 1, &t, 1), fmi3Error);             /* into the Error state */
    EXPECT(F.GetFMUState(c, &after), fmi3OK);                           /* allowed there */
    EXPECT(F.SerializedFMUStateSize(c, after, &size), fmi3OK);
    EXPECT(F.GetFloat64(c, &time_vr, 1, &v, 1), fmi3OK);
    CHECK(v == h0);
    EXPECT(F.SetFMUState(c, after), fmi3Error);                         /* not a state to continue from */
    EXPECT(F.SetFMUState(c, before), fmi3OK);
    EXPECT(STEP(c, h0, h0), fmi3OK);
    EXPECT(F.Terminate(c), fmi3OK);
    EXPECT(F.GetFMUState(c, &after), fmi3OK);                           /* overwrites its own object */
    EXPECT(F.FreeFMUState(c, &before), fmi3OK);
    EXPECT(F.FreeFMUState(c, &after), fmi3OK);
    F.FreeInstance(c);
}

static void case_long_step(void)
{
    fmi3Instance c = ready(0.0, 0, 0.0);
    fmi3FMUState saved = NULL;
    EXPECT(F.GetFMUState(c, &saved), fmi3OK);
    last = -1.0;
    EXPECT(STEP(c, 0.0, 2e5), fmi3Discard);
    CHECK(last == 0.0);
    EXPECT(F.SetFMUState(c, saved), fmi3OK);
    EXPECT(STEP(c, 0.0, h0), fmi3OK);
    EXPECT(STEP(c, h0, 1e300), fmi3Discard);
    EXPECT(F.Terminate(c), fmi3OK);
    EXPECT(F.FreeFMUState(c, &saved), fmi3OK);
    F.FreeInstance(c);
}

/* Foreign state objects made from this FMU's own: another build (other token) 8 bytes
 * shorter, and another FMU (other identifier) no longer than the header every state carries. */
static void case_foreign(void)
{
    fmi3Instance c = ready(0.0, 0, 0.0);
    fmi3FMUState own = NULL, p;
    size_t size = 0;
    EXPECT(F.GetFMUState(c, &own), fmi3OK);
    EXPECT(F.SerializedFMUStateSize(c, own, &size), fmi3OK);
    unsigned char *other = malloc(size - 8), *copy = malloc(size - 8);
    memcpy(other, own, size - 8);
    other[8 + 4 + 64] ^= 1;                                              /* the token */
    memcpy(copy, other, size - 8);
    unsigned char *small = malloc(148);
    memcpy(small, own, 148);
    memset(small + 12, 0, 64);
    memcpy(small + 12, "AnotherFMU", 10);                                /* the identifier */
    EXPECT(F.SetFMUState(c, other), fmi3Error);
    EXPECT(F.Reset(c), fmi3OK);
    p = other;
    EXPECT(F.GetFMUState(c, &p), fmi3Error);
    CHECK(p == (fmi3FMUState)other && memcmp(other, copy, size - 8) == 0);
    EXPECT(F.Reset(c), fmi3OK);
    EXPECT(F.SetFMUState(c, small), fmi3Error);
    EXPECT(F.Reset(c), fmi3OK);
    p = small;
    EXPECT(F.GetFMUState(c, &p), fmi3Error);
    EXPECT(F.Reset(c), fmi3OK);
    EXPECT(F.SerializedFMUStateSize(c, small, &size), fmi3Error);
    EXPECT(F.Reset(c), fmi3OK);
    fmi3FMUState q = NULL;
    EXPECT(F.DeserializeFMUState(c, (const fmi3Byte *)copy, size - 8, &q), fmi3Error);
    CHECK(q == NULL);
    EXPECT(F.Reset(c), fmi3OK);
    EXPECT(F.EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
    EXPECT(F.ExitInitializationMode(c), fmi3OK);
    EXPECT(F.SetFMUState(c, own), fmi3OK);                               /* its own still restores */
    EXPECT(F.FreeFMUState(c, &own), fmi3OK);
    F.FreeInstance(c);
    free(other);
    free(copy);
    free(small);
}

int main(int argc, char **argv)
{
    int a = 1;
    verbose = getenv("FSM_VERBOSE") != NULL;
#ifndef FSM_LINKED
    if (argc < 2 || !load_api(argv[a++])) return 2;
#else
    load_api(NULL);
#endif
    if (argc < a + 3) { fprintf(stderr, "usage: fsm3_host [LIBRARY] TOKEN H0 NAME\n"); return 2; }
    token = argv[a];
    h0 = strtod(argv[a + 1], NULL);
    const char *name = argv[a + 2];
    static const char *names[] = {"stop_time", "tolerance", "state_table", "long_step", "foreign"};
    static void (*const cases[])(void) = {case_stop_time, case_tolerance, case_state_table, case_long_step,
                                          case_foreign};
    int ran = 0;
    for (int i = 0; i < 5; i++) {
        if (strcmp(name, "all") != 0 && strcmp(name, names[i]) != 0) continue;
        int before = failures;
        cases[i]();
        printf("case %s: %s\n", names[i], failures == before ? "ok" : "FAILED");
        ran++;
    }
    if (!ran) { fprintf(stderr, "no case %s\n", name); return 2; }
    return failures ? 1 : 0;
}
