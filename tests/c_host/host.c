/* A host that is not a Python process: loads the controller FMU's binary through the
 * FMI 2.0 C API and runs the closed loop of the paper's Example 2 (the pulled car,
 * written here in C, one RK4 step per communication step with u held, as the plant FMU
 * does) with the reference 0.5 sin(0.1 t), Gauss-Seidel: set x, xd, xd_dot, get u,
 * step the controller, step the plant.
 *
 * usage: host FMU_DIR MODEL_IDENTIFIER GUID VR_X1 VR_X2 VR_XD VR_XD_DOT VR_U STEPS H
 * prints "t,x1,x2,u" lines on stdout; exit code 0 on success.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Simple)(fmi2Component);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*FreeInstance)(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s] %s: ", name, category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
    (void)status;
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "host: missing symbol %s\n", name);
        exit(3);
    }
    return p;
}

/* The paper's Example 2: x1' = x2 + d1, x2' = (-k0 e^-x1 x1 - Fd x2 + u + d2) / M. */
static void plant(double t, const double *x, double u, double *dx) {
    const double k0 = 0.33, Fd = 1.1, M = 1.0, d = 0.1 * sin(0.1 * t);
    dx[0] = x[1] + d;
    dx[1] = (-k0 * exp(-x[0]) * x[0] - Fd * x[1] + u + d) / M;
}

#define CHECK(call, what)                                                     \
    do {                                                                      \
        fmi2Status s_ = (call);                                               \
        if (s_ > fmi2Warning) {                                               \
            fprintf(stderr, "host: %s failed with status %d\n", what, s_);    \
            return 2;                                                         \
        }                                                                     \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 11) {
        fprintf(stderr, "usage: host FMU_DIR MODEL_ID GUID VR_X1 VR_X2 VR_XD VR_XDD VR_U STEPS H\n");
        return 1;
    }
    const char *dir = argv[1], *mid = argv[2], *guid = argv[3];
    fmi2ValueReference vin[4] = {atoi(argv[4]), atoi(argv[5]), atoi(argv[6]), atoi(argv[7])};
    fmi2ValueReference vu = atoi(argv[8]);
    long steps = atol(argv[9]);
    double h = atof(argv[10]);

    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, mid);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "host: dlopen failed: %s\n", dlerror());
        return 4;
    }
    Instantiate instantiate = (Instantiate)sym(lib, "fmi2Instantiate");
    Setup setup = (Setup)sym(lib, "fmi2SetupExperiment");
    Simple enter = (Simple)sym(lib, "fmi2EnterInitializationMode");
    Simple exitinit = (Simple)sym(lib, "fmi2ExitInitializationMode");
    Simple terminate = (Simple)sym(lib, "fmi2Terminate");
    SetReal setReal = (SetReal)sym(lib, "fmi2SetReal");
    GetReal getReal = (GetReal)sym(lib, "fmi2GetReal");
    DoStep doStep = (DoStep)sym(lib, "fmi2DoStep");
    FreeInstance freeInstance = (FreeInstance)sym(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("controller", fmi2CoSimulation, guid, uri, &cb, 0, 1);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate failed\n");
        return 2;
    }
    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(exitinit(c), "fmi2ExitInitializationMode");

    double x[2] = {0.2, 0.5};
    for (long k = 0; k <= steps; k++) {
        double t = k * h;
        double in[4] = {x[0], x[1], 0.5 * sin(0.1 * t), 0.05 * cos(0.1 * t)};
        double u;
        CHECK(setReal(c, vin, 4, in), "fmi2SetReal");
        CHECK(getReal(c, &vu, 1, &u), "fmi2GetReal");
        printf("%.17g,%.17g,%.17g,%.17g\n", t, x[0], x[1], u);
        if (k == steps) break;
        CHECK(doStep(c, t, h, 1), "fmi2DoStep");
        double k1[2], k2[2], k3[2], k4[2], y[2];
        plant(t, x, u, k1);
        for (int i = 0; i < 2; i++) y[i] = x[i] + 0.5 * h * k1[i];
        plant(t + 0.5 * h, y, u, k2);
        for (int i = 0; i < 2; i++) y[i] = x[i] + 0.5 * h * k2[i];
        plant(t + 0.5 * h, y, u, k3);
        for (int i = 0; i < 2; i++) y[i] = x[i] + h * k3[i];
        plant(t + h, y, u, k4);
        for (int i = 0; i < 2; i++) x[i] += h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    CHECK(terminate(c), "fmi2Terminate");
    freeInstance(c);
    return 0;
}
