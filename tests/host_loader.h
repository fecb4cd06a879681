/* The loader shared by the C test hosts (fmi_host.c, fmi3_host.c, attack_host.c, and fsm_host.c /
 * fsm3_host.c when they load the shipped binary): open an FMU's shared library, look its functions
 * up, and, for the FMI 2.0 hosts that want it, a logger that prints the FMU's messages on stderr.
 *
 * One file so that a host differs from another only in the calls it makes. POSIX (dlopen) and
 * Windows (LoadLibraryA: the hosts zig builds for win64 and runs under wine). Test support only.
 *
 *   host_open(path)            the library, or NULL after "cannot load PATH: WHY" on stderr
 *   host_symbol(lib, path, n)  the function n, or NULL after "PATH exports no N" on stderr
 *   HOST_GET(T, name)          in main(): `T name = function name of lib`, or exit 2 (needs
 *                              `lib` and `path` in scope)
 *   HOST_GET_FMI2()            in main(): fmi2Instantiate ... fmi2FreeInstance, the co-simulation
 *                              calls of a one-instance run, each as HOST_GET
 *   host_fmi2_logger           an fmi2CallbackLogger printing "[NAME STATUS CATEGORY] MESSAGE"
 *   (the last two: define HOST_FMI2 and include fmi2FunctionTypes.h first)
 */
#ifndef HOST_LOADER_H
#define HOST_LOADER_H

#include <stdio.h>

#ifdef _WIN32
#include <windows.h>
#else
#include <dlfcn.h>
#endif

static void *host_open(const char *path)
{
#ifdef _WIN32
    void *lib = (void *)LoadLibraryA(path);
    if (!lib) fprintf(stderr, "cannot load %s: error %lu\n", path, (unsigned long)GetLastError());
#else
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
#endif
    return lib;
}

static void *host_symbol(void *lib, const char *path, const char *name)
{
#ifdef _WIN32
    void *f = (void *)GetProcAddress((HMODULE)lib, name);
#else
    void *f = dlsym(lib, name);
#endif
    if (!f) fprintf(stderr, "%s exports no %s\n", path, name);
    return f;
}

/* `T name` looked up in `lib` (opened from `path`); a missing function ends main() with 2 */
#define HOST_GET(T, name)                                  \
    T name = (T)host_symbol(lib, path, #name);             \
    if (!name) return 2;

#ifdef HOST_FMI2
#include <stdarg.h>

#define HOST_FMI2_CALLS(X)                                                                  \
    X(Instantiate) X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode)  \
    X(SetReal) X(GetReal) X(DoStep) X(Terminate) X(FreeInstance)
/* a host that makes fewer of the calls is not warned about the others */
#define HOST_GET_FMI2_CALL(n) HOST_GET(fmi2##n##TYPE *, fmi2##n) (void)fmi2##n;
#define HOST_GET_FMI2() HOST_FMI2_CALLS(HOST_GET_FMI2_CALL)

/* pythonfmu and our C layer pass printf formats: the arguments are formatted here */
static void host_fmi2_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                             fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fprintf(stderr, "\n");
}
#endif

#endif
