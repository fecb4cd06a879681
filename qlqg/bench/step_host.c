/* qlqg bench: the cost of a master step of a native FMU, FMI 2.0 or FMI 3.0, timed in C.
 *
 * usage: step_host 2|3 LIBRARY GUID_OR_TOKEN N REPEATS "VR_IN,..." "VALUE_IN,..." "VR_OUT,..." N_OUT_VALUES
 *
 * Loads the binary, instantiates and initializes it, then times REPEATS runs of N steps of
 * set inputs (fmi2SetReal / fmi3SetFloat64), doStep, get outputs (fmi2GetReal /
 * fmi3GetFloat64) on the grid t_k = k h, h = 1e-3, and prints the best seconds per step.
 * No Python in the loop: what is timed is the FMU's own cost (qlqg/bench/bench_fmi3.py).
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

static void log_fmi2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e; (void)n; (void)c;
    if (s > fmi2Warning) fprintf(stderr, "FMU: %s\n", m);
}
static void log_fmi3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m)
{
    (void)e; (void)c;
    if (s > fmi3Warning) fprintf(stderr, "FMU: %s\n", m);
}

static size_t parse(const char *s, double *out, size_t max)
{
    size_t n = 0;
    char *end;
    while (*s && n < max) {
        out[n++] = strtod(s, &end);
        s = *end == ',' ? end + 1 : end;
        if (end == s && *s) break;
    }
    return n;
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

#define SYM(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 2; }

int main(int argc, char **argv)
{
    if (argc != 10) { fprintf(stderr, "usage: see step_host.c\n"); return 2; }
    int version = atoi(argv[1]);
    long n = atol(argv[4]), repeats = atol(argv[5]);
    double d[64], in[64], h = 1e-3, best = 1e300;
    unsigned vr_in[64], vr_out[64];
    size_t n_in = parse(argv[6], d, 64), n_out;
    for (size_t i = 0; i < n_in; i++) vr_in[i] = (unsigned)d[i];
    if (parse(argv[7], in, 64) != n_in) { fprintf(stderr, "inputs and values differ in number\n"); return 2; }
    n_out = parse(argv[8], d, 64);
    for (size_t i = 0; i < n_out; i++) vr_out[i] = (unsigned)d[i];
    size_t n_values = (size_t)atol(argv[9]);
    double *out = calloc(n_values ? n_values : 1, sizeof(double));
    void *lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (!lib || !out) { fprintf(stderr, "cannot load %s: %s\n", argv[2], dlerror()); return 2; }
    long k = 0;
    if (version == 2) {
        SYM(fmi2InstantiateTYPE, fmi2Instantiate) SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
        SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
        SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode) SYM(fmi2SetRealTYPE, fmi2SetReal)
        SYM(fmi2GetRealTYPE, fmi2GetReal) SYM(fmi2DoStepTYPE, fmi2DoStep) SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance)
        fmi2CallbackFunctions cb = {log_fmi2, calloc, free, NULL, NULL};
        fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[3], "", &cb, fmi2False, fmi2False);
        if (!c || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || fmi2EnterInitializationMode(c)
            || fmi2ExitInitializationMode(c)) return 3;
        for (long r = 0; r <= repeats; r++) {          /* run 0: warm-up */
            double t0 = now();
            for (long j = 0; j < n; j++, k++)
                if (fmi2SetReal(c, vr_in, n_in, in) || fmi2DoStep(c, k * h, h, fmi2True)
                    || fmi2GetReal(c, vr_out, n_out, out)) return 4;
            double t = (now() - t0) / n;
            if (r && t < best) best = t;
        }
        fmi2FreeInstance(c);
    } else {
        SYM(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
        SYM(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
        SYM(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode) SYM(fmi3SetFloat64TYPE, fmi3SetFloat64)
        SYM(fmi3GetFloat64TYPE, fmi3GetFloat64) SYM(fmi3DoStepTYPE, fmi3DoStep) SYM(fmi3FreeInstanceTYPE, fmi3FreeInstance)
        fmi3Instance c = fmi3InstantiateCoSimulation("bench", argv[3], "", fmi3False, fmi3False, fmi3False, fmi3False,
                                                     NULL, 0, NULL, log_fmi3, NULL);
        if (!c || fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) || fmi3ExitInitializationMode(c))
            return 3;
        fmi3Boolean ev, term, early;
        fmi3Float64 last;
        for (long r = 0; r <= repeats; r++) {
            double t0 = now();
            for (long j = 0; j < n; j++, k++)
                if (fmi3SetFloat64(c, vr_in, n_in, in, n_in) || fmi3DoStep(c, k * h, h, fmi3True, &ev, &term, &early, &last)
                    || fmi3GetFloat64(c, vr_out, n_out, out, n_values)) return 4;
            double t = (now() - t0) / n;
            if (r && t < best) best = t;
        }
        fmi3FreeInstance(c);
    }
    printf("%.6e\n", best);
    return 0;
}
