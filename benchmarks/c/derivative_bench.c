/* Cost of one derivative evaluation of a controller FMU as Model Exchange, from a C host.
 *
 * usage: derivative_bench FMU_DIR MODEL_IDENTIFIER GUID VR_X1 VR_X2 VR_XD VR_XD_DOT VR_U NX
 *        EVALUATIONS
 *
 * Loads binaries/linux64/<id>.so, instantiates it as fmi2ModelExchange, initializes,
 * enters continuous-time mode, then per evaluation what an integrator's stage does:
 * fmi2SetTime, fmi2SetContinuousStates (NX states), fmi2SetReal of the 4 inputs,
 * fmi2GetReal of u, fmi2GetDerivatives. Prints the wall time per evaluation in
 * microseconds (CLOCK_MONOTONIC), best of 3 runs.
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
    if (argc != 11) {
        fprintf(stderr, "usage: derivative_bench FMU_DIR ID GUID VR_X1 VR_X2 VR_XD VR_XDD VR_U "
                "NX EVALUATIONS\n");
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
    LOAD(fmi2NewDiscreteStatesTYPE, fmi2NewDiscreteStates)
    LOAD(fmi2EnterContinuousTimeModeTYPE, fmi2EnterContinuousTimeMode)
    LOAD(fmi2SetTimeTYPE, fmi2SetTime)
    LOAD(fmi2SetContinuousStatesTYPE, fmi2SetContinuousStates)
    LOAD(fmi2GetContinuousStatesTYPE, fmi2GetContinuousStates)
    LOAD(fmi2GetDerivativesTYPE, fmi2GetDerivatives)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vin[4] = {atoi(argv[4]), atoi(argv[5]), atoi(argv[6]), atoi(argv[7])};
    fmi2ValueReference vu = atoi(argv[8]);
    int nx = atoi(argv[9]);
    long evals = atol(argv[10]);
    double *x = calloc(nx, sizeof(double)), *dx = calloc(nx, sizeof(double));
    double best = 1e30, sink = 0.0;
    for (int run = 0; run < 3; run++) {
        fmi2Component c = fmi2Instantiate("bench", fmi2ModelExchange, argv[3], res, &cb,
                                          fmi2False, fmi2False);
        if (!c) return 5;
        fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        fmi2EventInfo info;
        fmi2NewDiscreteStates(c, &info);
        fmi2EnterContinuousTimeMode(c);
        if (fmi2GetContinuousStates(c, x, nx) > fmi2Warning) return 6;
        double t0 = now();
        for (long k = 0; k < evals; k++) {
            double in[4] = {0.2 + 1e-6 * k, 0.5, 0.0, 0.05}, u;
            x[0] += 1e-9;
            if (fmi2SetTime(c, 1e-6 * k) > fmi2Warning) return 7;
            if (fmi2SetContinuousStates(c, x, nx) > fmi2Warning) return 8;
            if (fmi2SetReal(c, vin, 4, in) > fmi2Warning) return 9;
            if (fmi2GetReal(c, &vu, 1, &u) > fmi2Warning) return 10;
            if (fmi2GetDerivatives(c, dx, nx) > fmi2Warning) return 11;
            sink += u + dx[0];
        }
        double dt = (now() - t0) / evals;
        if (dt < best) best = dt;
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    printf("%.4f\n", best * 1e6);
    free(x);
    free(dx);
    return sink == 12345.678 ? 12 : 0;
}
