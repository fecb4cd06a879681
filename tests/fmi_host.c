/* A minimal C host for the native FMUs' binaries (test support, see test_native_fmu.py).
 *
 * usage: fmi_host LIBRARY GUID VR_IN VR_OUT STEPS
 * Loads the binary, runs one co-simulation (start 0, h = 1e-3) with the input
 * 0.2 sin(0.01 k) on VR_IN, prints the output VR_OUT after the last step (%.17g), then
 * checks that a call in a wrong state and h = 0 are refused with fmi2Error. Exit 0 on
 * success. Uses only the FMI 2.0 standard headers shipped in the FMU's sources/.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2FunctionTypes.h"
#define HOST_FMI2
#include "host_loader.h"

int main(int argc, char **argv)
{
    if (argc != 6) { fprintf(stderr, "usage: fmi_host LIBRARY GUID VR_IN VR_OUT STEPS\n"); return 2; }
    const char *path = argv[1];
    void *lib = host_open(path);
    if (!lib) return 2;
    HOST_GET_FMI2()
    fmi2CallbackFunctions cb = {host_fmi2_logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    fmi2ValueReference vin = (fmi2ValueReference)atoi(argv[3]), vout = (fmi2ValueReference)atoi(argv[4]);
    int steps = atoi(argv[5]);
    if (fmi2DoStep(c, 0.0, 1e-3, fmi2True) != fmi2Error) { fprintf(stderr, "doStep before init accepted\n"); return 1; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
        || fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fprintf(stderr, "initialization failed\n");
        return 1;
    }
    double y = 0.0;
    for (int k = 0; k < steps; k++) {
        double u = 0.2 * sin(0.01 * k);
        if (fmi2SetReal(c, &vin, 1, &u) != fmi2OK || fmi2DoStep(c, k * 1e-3, 1e-3, fmi2True) != fmi2OK
            || fmi2GetReal(c, &vout, 1, &y) != fmi2OK) {
            fprintf(stderr, "step %d failed\n", k);
            return 1;
        }
    }
    printf("%.17g\n", y);
    if (fmi2DoStep(c, steps * 1e-3, 0.0, fmi2True) != fmi2Error) { fprintf(stderr, "h = 0 accepted\n"); return 1; }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}
