/* A minimal C host for the FMI 3.0 FMUs' binaries (test support, see test_fmi3.py).
 *
 * usage: fmi3_host LIBRARY TOKEN VR_IN VR_OUT STEPS
 * Loads the binary, runs one co-simulation (start 0, h = 1e-3) with the input
 * 0.2 sin(0.01 k) on VR_IN, prints the output VR_OUT after the last step (%.17g), then
 * checks that a call in a wrong state, h = 0 and a wrong instantiationToken are refused.
 * Exit 0 on success. Uses only the FMI 3.0 standard headers shipped in the FMU's sources/.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi3FunctionTypes.h"

#include "host_loader.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

int main(int argc, char **argv)
{
    if (argc != 6) { fprintf(stderr, "usage: fmi3_host LIBRARY TOKEN VR_IN VR_OUT STEPS\n"); return 2; }
    const char *path = argv[1];
    void *lib = host_open(path);
    if (!lib) return 2;
    HOST_GET(fmi3InstantiateCoSimulationTYPE *, fmi3InstantiateCoSimulation)
    HOST_GET(fmi3EnterInitializationModeTYPE *, fmi3EnterInitializationMode)
    HOST_GET(fmi3ExitInitializationModeTYPE *, fmi3ExitInitializationMode)
    HOST_GET(fmi3SetFloat64TYPE *, fmi3SetFloat64)
    HOST_GET(fmi3GetFloat64TYPE *, fmi3GetFloat64)
    HOST_GET(fmi3DoStepTYPE *, fmi3DoStep)
    HOST_GET(fmi3TerminateTYPE *, fmi3Terminate)
    HOST_GET(fmi3FreeInstanceTYPE *, fmi3FreeInstance)
    if (fmi3InstantiateCoSimulation("host", "{wrong}", "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
                                    logger, NULL)) {
        fprintf(stderr, "a wrong instantiationToken was accepted\n");
        return 1;
    }
    fmi3Instance c = fmi3InstantiateCoSimulation("host", argv[2], "", fmi3False, fmi3False, fmi3False, fmi3False,
                                                 NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 1; }
    fmi3ValueReference vin = (fmi3ValueReference)atoi(argv[3]), vout = (fmi3ValueReference)atoi(argv[4]);
    int steps = atoi(argv[5]);
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    if (fmi3DoStep(c, 0.0, 1e-3, fmi3True, &event, &terminate, &early, &last) != fmi3Error) {
        fprintf(stderr, "doStep before init accepted\n");
        return 1;
    }
    if (fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK
        || fmi3ExitInitializationMode(c) != fmi3OK) {
        fprintf(stderr, "initialization failed\n");
        return 1;
    }
    double y = 0.0;
    for (int k = 0; k < steps; k++) {
        double u = 0.2 * sin(0.01 * k);
        if (fmi3SetFloat64(c, &vin, 1, &u, 1) != fmi3OK
            || fmi3DoStep(c, k * 1e-3, 1e-3, fmi3True, &event, &terminate, &early, &last) != fmi3OK
            || fmi3GetFloat64(c, &vout, 1, &y, 1) != fmi3OK || fabs(last - (k + 1) * 1e-3) > 1e-12) {
            fprintf(stderr, "step %d failed\n", k);
            return 1;
        }
    }
    printf("%.17g\n", y);
    if (fmi3DoStep(c, steps * 1e-3, 0.0, fmi3True, &event, &terminate, &early, &last) != fmi3Error) {
        fprintf(stderr, "h = 0 accepted\n");
        return 1;
    }
    fmi3Terminate(c);
    fmi3FreeInstance(c);
    return 0;
}
