/* A plain C host in the call order of FMI Library based tools (the FMU Compliance
 * Checker, OMSimulator's loader): load the binary, instantiate, set up, initialise, step
 * STEPS times at H with the start values only, terminate, free, optionally dlclose, and
 * return from main (a normal exit: the C runtime's exit handlers and the libraries'
 * destructors run). An abort at exit is what this host exists to catch.
 *
 * usage: exit_host BINARY GUID RESOURCE_URI STEPS H DLCLOSE(0|1)
 * prints "ok" on stdout and exits 0 when every call succeeded.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *Component;
typedef int Status; /* fmi2OK = 0, fmi2Warning = 1 */
typedef struct {
    void (*logger)(void *, const char *, Status, const char *, const char *, ...);
    void *(*allocate)(size_t, size_t);
    void (*release)(void *);
    void *step_finished;
    void *environment;
} Callbacks;

static void logger(void *env, const char *name, Status status, const char *category,
                   const char *message, ...) {
    (void)env, (void)category;
    if (status <= 1) return;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %d] ", name, status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static void *need(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (p == NULL) {
        printf("missing symbol %s\n", name);
        exit(6);
    }
    return p;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        printf("usage: exit_host BINARY GUID RESOURCE_URI STEPS H DLCLOSE\n");
        return 9;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        printf("dlopen: %s\n", dlerror());
        return 1;
    }
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *,
                             int, int) = need(lib, "fmi2Instantiate");
    Status (*setup)(Component, int, double, double, int, double) =
        need(lib, "fmi2SetupExperiment");
    Status (*enter)(Component) = need(lib, "fmi2EnterInitializationMode");
    Status (*leave)(Component) = need(lib, "fmi2ExitInitializationMode");
    Status (*step)(Component, double, double, int) = need(lib, "fmi2DoStep");
    Status (*terminate)(Component) = need(lib, "fmi2Terminate");
    void (*release)(Component) = need(lib, "fmi2FreeInstance");

    Callbacks cb = {logger, calloc, free, NULL, NULL};
    const long steps = atol(argv[4]);
    const double h = atof(argv[5]);
    Component c = instantiate("exit_host", 1 /* fmi2CoSimulation */, argv[2], argv[3], &cb, 0, 0);
    if (c == NULL) {
        printf("fmi2Instantiate failed\n");
        return 2;
    }
    if (setup(c, 0, 0.0, 0.0, 1, steps * h) > 1 || enter(c) > 1 || leave(c) > 1) {
        printf("initialisation failed\n");
        return 3;
    }
    for (long k = 0; k < steps; k++)
        if (step(c, k * h, h, 1) > 1) {
            printf("fmi2DoStep failed at step %ld\n", k);
            return 4;
        }
    if (terminate(c) > 1) {
        printf("fmi2Terminate failed\n");
        return 5;
    }
    release(c);
    if (atoi(argv[6])) dlclose(lib);
    printf("ok\n");
    return 0;
}
