/* A scripted C host for the native FMUs' binaries (test support, see test_native_attack.py).
 *
 * usage: attack_host LIBRARY GUID COMMAND...
 * Loads the binary (the shipped one, or one built from the FMU's sources/ with the
 * sanitizers) and runs the FMI 2.0 calls its commands name, in order, on one instance:
 *
 *   setup T0 [STOP]     fmi2SetupExperiment (stop time defined if STOP is given)
 *   enter | exit        fmi2Enter/ExitInitializationMode
 *   set VR VALUE        fmi2SetReal of one value
 *   step T H            fmi2DoStep
 *   get VR              fmi2GetReal, printed as "get VR VALUE" (%.17g)
 *   rss N               N more instances, each instantiated and initialised (with the
 *                       values set so far), then "rss N BYTES": the growth of the
 *                       resident set, and all N freed
 *
 * Every call prints "CALL STATUS" (0 fmi2OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal) on
 * stdout; the FMU's log goes to stderr. Exit 0 when the script ran to its end (whatever
 * the statuses), 1 if fmi2Instantiate failed, 2 for a bad command line. Uses only the
 * FMI 2.0 standard headers shipped in the FMU's sources/.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define HOST_FMI2
#include "host_loader.h"

/* resident set in bytes (Linux /proc/self/statm) */
static long rss_bytes(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f) return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    fclose(f);
    return resident < 0 ? -1 : resident * 4096L;
}

#define MAX_SET 64

int main(int argc, char **argv)
{
    if (argc < 3) { fprintf(stderr, "usage: attack_host LIBRARY GUID COMMAND...\n"); return 2; }
    const char *path = argv[1];
    void *lib = host_open(path);
    if (!lib) return 2;
    HOST_GET_FMI2()
    fmi2CallbackFunctions cb = {host_fmi2_logger, calloc, free, NULL, NULL};
    const char *guid = argv[2];
    fmi2Component c = fmi2Instantiate("attack", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    fmi2ValueReference set_vr[MAX_SET];
    fmi2Real set_val[MAX_SET];
    int nset = 0;
    for (int i = 3; i < argc; i++) {
        const char *cmd = argv[i];
        int left = argc - i - 1;
        if (!strcmp(cmd, "setup") && left >= 1) {
            double t0 = atof(argv[++i]);
            int stop = i + 1 < argc && strchr("0123456789-+.", argv[i + 1][0]) != NULL;
            double tstop = stop ? atof(argv[++i]) : 0.0;
            printf("setup %d\n", (int)fmi2SetupExperiment(c, fmi2False, 0.0, t0, stop ? fmi2True : fmi2False, tstop));
        } else if (!strcmp(cmd, "enter")) {
            printf("enter %d\n", (int)fmi2EnterInitializationMode(c));
        } else if (!strcmp(cmd, "exit")) {
            printf("exit %d\n", (int)fmi2ExitInitializationMode(c));
        } else if (!strcmp(cmd, "set") && left >= 2) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
            fmi2Real v = strtod(argv[++i], NULL);
            if (nset < MAX_SET) { set_vr[nset] = vr; set_val[nset++] = v; }
            printf("set %d\n", (int)fmi2SetReal(c, &vr, 1, &v));
        } else if (!strcmp(cmd, "step") && left >= 2) {
            double t = strtod(argv[++i], NULL), h = strtod(argv[++i], NULL);
            printf("step %d\n", (int)fmi2DoStep(c, t, h, fmi2True));
        } else if (!strcmp(cmd, "get") && left >= 1) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
            fmi2Real v = 0.0;
            fmi2Status st = fmi2GetReal(c, &vr, 1, &v);
            printf("get %d\nget %u %.17g\n", (int)st, vr, v);
        } else if (!strcmp(cmd, "rss") && left >= 1) {
            int n = atoi(argv[++i]);
            fmi2Component *many = (fmi2Component *)calloc((size_t)(n > 0 ? n : 1), sizeof *many);
            if (!many) return 2;
            long before = rss_bytes();
            int bad = 0;
            for (int k = 0; k < n; k++) {
                many[k] = fmi2Instantiate("many", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
                if (!many[k]) { bad++; continue; }
                bad += fmi2SetupExperiment(many[k], fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK;
                bad += fmi2EnterInitializationMode(many[k]) != fmi2OK;
                if (nset) bad += fmi2SetReal(many[k], set_vr, (size_t)nset, set_val) != fmi2OK;
                bad += fmi2ExitInitializationMode(many[k]) != fmi2OK;
            }
            long after = rss_bytes();
            for (int k = 0; k < n; k++)
                if (many[k]) fmi2FreeInstance(many[k]);
            free(many);
            printf("rss %d\nrss %d %ld\n", bad ? 3 : 0, n, after - before);
        } else {
            fprintf(stderr, "bad command %s (argument %d)\n", cmd, i);
            fmi2FreeInstance(c);
            return 2;
        }
    }
    fmi2FreeInstance(c);
    dlclose(lib);
    return 0;
}
