/* Cost of one communication step of a controller FMU seen from a C host.
 *
 * usage: step_bench FMU_DIR MODEL_IDENTIFIER GUID VR_X1 VR_X2 VR_XD VR_XD_DOT VR_U STEPS
 *
 * Loads binaries/linux64/<id>.so, instantiates, initializes, then per step:
 * fmi2SetReal of the 4 inputs, fmi2DoStep (h = 1 ms), fmi2GetReal of u. Prints the
 * wall time per step in microseconds (CLOCK_MONOTONIC), best of 3 runs of STEPS steps.
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env, (void)category;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 3; }

int main(int argc, char **argv) {
    if (argc != 10) {
        fprintf(stderr, "usage: step_bench FMU_DIR ID GUID VR_X1 VR_X2 VR_XD VR_XDD VR_U STEPS\n");
        return 2;
    }
    char path[4096], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(res, sizeof res, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 4;
    }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vin[4] = {atoi(argv[4]), atoi(argv[5]), atoi(argv[6]), atoi(argv[7])};
    fmi2ValueReference vu = atoi(argv[8]);
    long steps = atol(argv[9]);
    double best = 1e30, h = 1e-3, sink = 0.0;
    for (int run = 0; run < 3; run++) {
        fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[3], res, &cb,
                                          fmi2False, fmi2False);
        if (!c) return 5;
        fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        double t0 = now();
        for (long k = 0; k < steps; k++) {
            double in[4] = {0.2 + 1e-6 * k, 0.5, 0.0, 0.05}, u;
            if (fmi2SetReal(c, vin, 4, in) > fmi2Warning) return 6;
            if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 7;
            if (fmi2GetReal(c, &vu, 1, &u) > fmi2Warning) return 8;
            sink += u;
        }
        double dt = (now() - t0) / steps;
        if (dt < best) best = dt;
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    printf("%.4f\n", best * 1e6);
    return sink == 12345.678 ? 9 : 0;
}
