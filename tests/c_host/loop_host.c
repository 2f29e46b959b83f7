/* A portable C host (Linux, Windows, ARM Linux) that runs a closed loop of three native
 * FMUs, controller, plant and reference, through their FMI 2.0 or FMI 3.0 C API:
 * co-simulation (Gauss-Seidel: the reference's and the plant's outputs into the
 * controller, its u into the plant, then doStep of each) or Model Exchange (this host
 * integrates the controller's and the plant's states by explicit Euler at the same h).
 * It also checks a few things a host relies on: a rolled-back and a deserialized state
 * repeat a step bit for bit, a damaged state blob and a bad parameter are refused, a NaN
 * input discards the step and the FMU then reports that it wants to terminate.
 *
 * usage: loop_host SETUP_FILE 2|3 cs|me STEPS H
 * SETUP_FILE lines:
 *   fmu c|p|r BINARY MODEL_IDENTIFIER GUID_OR_TOKEN
 *   n N
 *   vr c|p|r NAME VALUE_REFERENCE        (c: x1..xN xd xd_dot u substeps; p: x1..xN u; r: xd xd_dot)
 *   start c|p|r R|I|B VALUE_REFERENCE VALUE
 * prints "t,x1,u" every 100 steps, then "loop seconds=" (the loop's wall time), "x1(T)=",
 * "max|e|=", the checks, "ok".
 */
#ifndef _WIN32
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#endif
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <windows.h>
typedef HMODULE Lib;
static Lib lib_open(const char *path) { return LoadLibraryA(path); }
static void *lib_sym(Lib l, const char *name) { return (void *)GetProcAddress(l, name); }
static double seconds(void) {
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}
#else
#include <dlfcn.h>
#include <time.h>
typedef void *Lib;
static Lib lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *lib_sym(Lib l, const char *name) { return dlsym(l, name); }
static double seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
#endif

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define MAXV 64
#define MAXS 64

typedef struct {
    Lib lib;
    char path[1024], id[256], token[256];
    void *inst;
    int nstart;
    char stype[MAXV];
    unsigned svr[MAXV];
    double sval[MAXV];
} Fmu;

static Fmu F[3]; /* 0 controller, 1 plant, 2 reference */
static int N = 2, VERSION = 2, ME = 0;
static unsigned VR_C[MAXV], VR_P[MAXV], VR_R[2], VR_CU, VR_PU, VR_SUBSTEPS;

static void die(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "loop_host: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(2);
}

static int quiet = 0;
static void logger2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                 fmi2String m, ...) {
    (void)e, (void)c;
    if (quiet || s < fmi2Warning) return;
    va_list ap;
    va_start(ap, m);
    fprintf(stderr, "[%s] ", n ? n : "");
    vfprintf(stderr, m, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}
static void logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e, (void)c;
    if (!quiet && s >= fmi3Warning) fprintf(stderr, "[fmi3] %s\n", m);
}

static void *need(Fmu *f, const char *name) {
    void *p = lib_sym(f->lib, name);
    if (p == NULL) die("%s has no %s", f->path, name);
    return p;
}
#define CALL2(f, name) ((name##TYPE *)need(f, #name))
#define CALL3(f, name) ((name##TYPE *)need(f, #name))

static fmi2CallbackFunctions CB2 = {logger2, calloc, free, NULL, NULL};

/* --------------------------------------------------------------- the two APIs */
static void *instantiate(Fmu *f) {
    if (VERSION == 2)
        return CALL2(f, fmi2Instantiate)(f->id, ME ? fmi2ModelExchange : fmi2CoSimulation,
                                         f->token, NULL, &CB2, fmi2False, fmi2False);
    if (ME)
        return CALL3(f, fmi3InstantiateModelExchange)(f->id, f->token, NULL, fmi3False,
                                                      fmi3False, NULL, logger3);
    return CALL3(f, fmi3InstantiateCoSimulation)(f->id, f->token, NULL, fmi3False, fmi3False,
                                                 fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
}

static int set_real(Fmu *f, void *c, const unsigned *vr, size_t n, const double *v) {
    if (VERSION == 2) return CALL2(f, fmi2SetReal)(c, vr, n, v);
    return CALL3(f, fmi3SetFloat64)(c, vr, n, v, n);
}
static int get_real(Fmu *f, void *c, const unsigned *vr, size_t n, double *v) {
    if (VERSION == 2) return CALL2(f, fmi2GetReal)(c, vr, n, v);
    return CALL3(f, fmi3GetFloat64)(c, vr, n, v, n);
}
static int set_int(Fmu *f, void *c, unsigned vr, int v) {
    if (VERSION == 2) return CALL2(f, fmi2SetInteger)(c, &vr, 1, &v);
    return CALL3(f, fmi3SetInt32)(c, &vr, 1, &v, 1);
}
static int set_bool(Fmu *f, void *c, unsigned vr, int v) {
    if (VERSION == 2) {
        fmi2Boolean b = v ? fmi2True : fmi2False;
        return CALL2(f, fmi2SetBoolean)(c, &vr, 1, &b);
    }
    fmi3Boolean b = v != 0;
    return CALL3(f, fmi3SetBoolean)(c, &vr, 1, &b, 1);
}

/* Set the start values, initialise; returns the status of exitInitializationMode. */
static int initialise(Fmu *f, void *c) {
    int s;
    if (VERSION == 2) {
        if (CALL2(f, fmi2SetupExperiment)(c, fmi2False, 0, 0.0, fmi2False, 0)) die("setup %s", f->id);
        if (CALL2(f, fmi2EnterInitializationMode)(c)) die("enter init %s", f->id);
    } else if (CALL3(f, fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0))
        die("enter init %s", f->id);
    for (int k = 0; k < f->nstart; k++) {
        if (f->stype[k] == 'R') s = set_real(f, c, &f->svr[k], 1, &f->sval[k]);
        else if (f->stype[k] == 'I') s = set_int(f, c, f->svr[k], (int)f->sval[k]);
        else s = set_bool(f, c, f->svr[k], f->sval[k] != 0);
        if (s) die("start value %u of %s refused", f->svr[k], f->id);
    }
    s = VERSION == 2 ? CALL2(f, fmi2ExitInitializationMode)(c) : CALL3(f, fmi3ExitInitializationMode)(c);
    return s;
}

static int do_step(Fmu *f, void *c, double t, double h) {
    if (VERSION == 2) return CALL2(f, fmi2DoStep)(c, t, h, fmi2True);
    fmi3Boolean ev, term, early;
    fmi3Float64 last;
    return CALL3(f, fmi3DoStep)(c, t, h, fmi3True, &ev, &term, &early, &last);
}

static void enter_continuous(Fmu *f, void *c) {
    if (VERSION == 2) {
        fmi2EventInfo info;
        if (CALL2(f, fmi2NewDiscreteStates)(c, &info) || CALL2(f, fmi2EnterContinuousTimeMode)(c))
            die("continuous-time mode %s", f->id);
    } else {
        fmi3Boolean a, b, d, e, g;
        fmi3Float64 next;
        if (CALL3(f, fmi3UpdateDiscreteStates)(c, &a, &b, &d, &e, &g, &next) ||
            CALL3(f, fmi3EnterContinuousTimeMode)(c))
            die("continuous-time mode %s", f->id);
    }
}
static void set_time(Fmu *f, void *c, double t) {
    if ((VERSION == 2 ? CALL2(f, fmi2SetTime)(c, t) : CALL3(f, fmi3SetTime)(c, t))) die("setTime %s", f->id);
}
static void states(Fmu *f, void *c, double *x, size_t nx, int set) {
    int s;
    if (VERSION == 2)
        s = set ? CALL2(f, fmi2SetContinuousStates)(c, x, nx) : CALL2(f, fmi2GetContinuousStates)(c, x, nx);
    else
        s = set ? CALL3(f, fmi3SetContinuousStates)(c, x, nx) : CALL3(f, fmi3GetContinuousStates)(c, x, nx);
    if (s) die("%s continuous states of %s", set ? "set" : "get", f->id);
}
static void derivatives(Fmu *f, void *c, double *dx, size_t nx) {
    int s = VERSION == 2 ? CALL2(f, fmi2GetDerivatives)(c, dx, nx)
                         : CALL3(f, fmi3GetContinuousStateDerivatives)(c, dx, nx);
    if (s) die("derivatives of %s", f->id);
}
static size_t n_states(Fmu *f, void *c) {
    if (VERSION == 3) {
        size_t nx = 0;
        if (CALL3(f, fmi3GetNumberOfContinuousStates)(c, &nx)) die("nx of %s", f->id);
        return nx;
    }
    return 0; /* FMI 2.0: from the setup file */
}

/* ------------------------------------------------------------------- the loop */
static double max_err = 0.0, x1_end = 0.0;

static void exchange(double t, double *u_out) {
    double ref[2], x[MAXV], in[MAXV + 2], u;
    if (get_real(&F[2], F[2].inst, VR_R, 2, ref)) die("reference outputs at t = %g", t);
    if (get_real(&F[1], F[1].inst, VR_P, (size_t)N, x)) die("plant outputs at t = %g", t);
    for (int m = 0; m < N; m++) in[m] = x[m];
    in[N] = ref[0];
    in[N + 1] = ref[1];
    if (set_real(&F[0], F[0].inst, VR_C, (size_t)N + 2, in)) die("controller inputs at t = %g", t);
    if (get_real(&F[0], F[0].inst, &VR_CU, 1, &u)) die("u at t = %g", t);
    if (set_real(&F[1], F[1].inst, &VR_PU, 1, &u)) die("plant u at t = %g", t);
    if (fabs(x[0] - ref[0]) > max_err) max_err = fabs(x[0] - ref[0]);
    x1_end = x[0];
    *u_out = u;
}

static void run_cs(long steps, double h) {
    double u;
    for (long k = 0; k <= steps; k++) {
        const double t = k * h;
        exchange(t, &u);
        if (k % 100 == 0) printf("%.17g,%.17g,%.17g\n", t, x1_end, u);
        if (k == steps) break;
        for (int i = 0; i < 3; i++)
            if (do_step(&F[i], F[i].inst, t, h)) die("doStep of %s at t = %g", F[i].id, t);
    }
}

static size_t NX_C, NX_P;
static void run_me(long steps, double h) {
    double xc[MAXS], xp[MAXS], dc[MAXS], dp[MAXS], u;
    for (int i = 0; i < 3; i++) enter_continuous(&F[i], F[i].inst);
    if (VERSION == 3) {
        NX_C = n_states(&F[0], F[0].inst);
        NX_P = n_states(&F[1], F[1].inst);
    }
    if (NX_C > MAXS || NX_P > MAXS) die("too many states");
    for (int i = 0; i < 3; i++) set_time(&F[i], F[i].inst, 0.0);
    states(&F[1], F[1].inst, xp, NX_P, 0);
    exchange(0.0, &u); /* the controller's initial state follows its inputs */
    states(&F[0], F[0].inst, xc, NX_C, 0);
    for (long k = 0; k <= steps; k++) {
        const double t = k * h;
        for (int i = 0; i < 3; i++) set_time(&F[i], F[i].inst, t);
        states(&F[0], F[0].inst, xc, NX_C, 1);
        states(&F[1], F[1].inst, xp, NX_P, 1);
        exchange(t, &u);
        if (k % 100 == 0) printf("%.17g,%.17g,%.17g\n", t, x1_end, u);
        if (k == steps) break;
        derivatives(&F[0], F[0].inst, dc, NX_C);
        derivatives(&F[1], F[1].inst, dp, NX_P);
        for (size_t j = 0; j < NX_C; j++) xc[j] += h * dc[j];
        for (size_t j = 0; j < NX_P; j++) xp[j] += h * dp[j];
    }
}

/* ----------------------------------------------------------------- the checks */
static void check(int ok, const char *what) {
    printf("check %s: %s\n", what, ok ? "ok" : "FAILED");
    if (!ok) exit(3);
}

static void checks_cs(void) {
    Fmu *f = &F[0];
    void *c = f->inst;
    double u1, u2, t = 0.5;
    const double h = 1e-3;
    /* The loop ended at some t; step the controller alone from its last point. */
    if (VERSION == 2) {
        CALL2(f, fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &t);
        fmi2FMUstate st = NULL;
        check(CALL2(f, fmi2GetFMUstate)(c, &st) == fmi2OK, "fmi2GetFMUstate");
        check(do_step(f, c, t, h) == 0 && get_real(f, c, &VR_CU, 1, &u1) == 0, "a step");
        check(CALL2(f, fmi2SetFMUstate)(c, st) == fmi2OK, "fmi2SetFMUstate");
        check(do_step(f, c, t, h) == 0 && get_real(f, c, &VR_CU, 1, &u2) == 0, "the step again");
        check(memcmp(&u1, &u2, sizeof u1) == 0, "a rolled-back step repeats bit for bit");
        size_t n = 0;
        check(CALL2(f, fmi2SerializedFMUstateSize)(c, st, &n) == fmi2OK && n > 32, "state size");
        fmi2Byte *blob = malloc(n);
        check(CALL2(f, fmi2SerializeFMUstate)(c, st, blob, n) == fmi2OK, "serialize");
        fmi2FMUstate back = NULL;
        check(CALL2(f, fmi2DeSerializeFMUstate)(c, blob, n, &back) == fmi2OK, "deserialize");
        check(CALL2(f, fmi2SetFMUstate)(c, back) == fmi2OK, "set the deserialized state");
        check(do_step(f, c, t, h) == 0 && get_real(f, c, &VR_CU, 1, &u2) == 0, "step from it");
        check(memcmp(&u1, &u2, sizeof u1) == 0, "a deserialized state repeats the step bit for bit");
        int phase = 99; /* the phase: the second int of the State's tail */
        memcpy(blob + n - 20, &phase, sizeof phase);
        fmi2FMUstate bad = NULL;
        quiet = 1;
        check(CALL2(f, fmi2DeSerializeFMUstate)(c, blob, n, &bad) == fmi2Error && bad == NULL,
              "a damaged state is refused");
        double nan_in = NAN;
        check(set_real(f, c, &VR_C[0], 1, &nan_in) == 0, "a NaN input is taken");
        check(do_step(f, c, t + h, h) == fmi2Discard, "and discards the step");
        fmi2Boolean term = fmi2False;
        double last = -1.0;
        check(CALL2(f, fmi2GetBooleanStatus)(c, fmi2Terminated, &term) == fmi2OK && term == fmi2True,
              "fmi2Terminated after the discard");
        check(CALL2(f, fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &last) == fmi2OK &&
                  fabs(last - (t + h)) < 1e-12, "fmi2LastSuccessfulTime is the last point");
        quiet = 0;
        CALL2(f, fmi2FreeFMUstate)(c, &st);
        CALL2(f, fmi2FreeFMUstate)(c, &back);
        free(blob);
    } else {
        fmi3ValueReference vt = 0;
        (void)vt;
        fmi3FMUState st = NULL;
        fmi3Boolean ev, term = fmi3False, early;
        fmi3Float64 last = 0.0;
        /* the time of the last step: fmi3DoStep of 0 is refused, so read it from a step */
        check(CALL3(f, fmi3GetFMUState)(c, &st) == fmi3OK, "fmi3GetFMUState");
        size_t n = 0;
        check(CALL3(f, fmi3SerializedFMUStateSize)(c, st, &n) == fmi3OK, "state size");
        fmi3Byte *blob = malloc(n);
        check(CALL3(f, fmi3SerializeFMUState)(c, st, blob, n) == fmi3OK, "serialize");
        memcpy(&t, blob, sizeof t); /* the FMI 3.0 blob starts with the time */
        check(do_step(f, c, t, h) == 0 && get_real(f, c, &VR_CU, 1, &u1) == 0, "a step");
        fmi3FMUState back = NULL;
        check(CALL3(f, fmi3DeserializeFMUState)(c, blob, n, &back) == fmi3OK, "deserialize");
        check(CALL3(f, fmi3SetFMUState)(c, back) == fmi3OK, "set the deserialized state");
        check(do_step(f, c, t, h) == 0 && get_real(f, c, &VR_CU, 1, &u2) == 0, "step from it");
        check(memcmp(&u1, &u2, sizeof u1) == 0, "a deserialized state repeats the step bit for bit");
        double nan_in = NAN;
        quiet = 1;
        check(set_real(f, c, &VR_C[0], 1, &nan_in) == 0, "a NaN input is taken");
        check(CALL3(f, fmi3DoStep)(c, t + h, h, fmi3True, &ev, &term, &early, &last) == fmi3Discard &&
                  term && fabs(last - (t + h)) < 1e-12,
              "and discards the step, terminateSimulation and lastSuccessfulTime set");
        quiet = 0;
        CALL3(f, fmi3FreeFMUState)(c, &st);
        CALL3(f, fmi3FreeFMUState)(c, &back);
        free(blob);
    }
    /* A bad parameter is refused at exitInitializationMode (a fresh instance). */
    void *c2 = instantiate(f);
    check(c2 != NULL, "a second instance");
    f->sval[f->nstart] = 0.0;
    f->svr[f->nstart] = VR_SUBSTEPS;
    f->stype[f->nstart] = 'I';
    f->nstart++;
    quiet = 1;
    int s = initialise(f, c2);
    quiet = 0;
    f->nstart--;
    check(s == 3, "substeps = 0 is refused at exitInitializationMode (fmiError)");
    if (VERSION == 2) CALL2(f, fmi2FreeInstance)(c2);
    else CALL3(f, fmi3FreeInstance)(c2);
}

/* ---------------------------------------------------------------------- main */
static int which(const char *k) {
    if (!strcmp(k, "c")) return 0;
    if (!strcmp(k, "p")) return 1;
    if (!strcmp(k, "r")) return 2;
    die("unknown FMU key %s", k);
    return -1;
}

int main(int argc, char **argv) {
    if (argc != 6) die("usage: loop_host SETUP_FILE 2|3 cs|me STEPS H");
    VERSION = atoi(argv[2]);
    ME = !strcmp(argv[3], "me");
    const long steps = atol(argv[4]);
    const double h = atof(argv[5]);
    FILE *in = fopen(argv[1], "r");
    if (!in) die("cannot open %s", argv[1]);
    char key[64], a[1024], b[256], c[256], d[256];
    while (fscanf(in, "%63s", key) == 1) {
        if (!strcmp(key, "fmu")) {
            if (fscanf(in, "%255s %1023s %255s %255s", b, a, c, d) != 4) die("bad fmu line");
            Fmu *f = &F[which(b)];
            strcpy(f->path, a), strcpy(f->id, c), strcpy(f->token, d);
        } else if (!strcmp(key, "n")) {
            if (fscanf(in, "%d", &N) != 1 || N < 1 || N > MAXV - 4) die("bad n");
        } else if (!strcmp(key, "nx")) {
            if (fscanf(in, "%zu %zu", &NX_C, &NX_P) != 2) die("bad nx");
        } else if (!strcmp(key, "vr")) {
            unsigned vr;
            if (fscanf(in, "%255s %255s %u", b, c, &vr) != 3) die("bad vr line");
            int i = which(b);
            const int state = c[0] == 'x' && c[1] >= '1' && c[1] <= '9';
            if (state && (atoi(c + 1) < 1 || atoi(c + 1) > N)) die("bad state %s", c);
            if (i == 0 && state) VR_C[atoi(c + 1) - 1] = vr;
            else if (i == 0 && !strcmp(c, "xd")) VR_C[N] = vr;
            else if (i == 0 && !strcmp(c, "xd_dot")) VR_C[N + 1] = vr;
            else if (i == 0 && !strcmp(c, "u")) VR_CU = vr;
            else if (i == 0 && !strcmp(c, "substeps")) VR_SUBSTEPS = vr;
            else if (i == 1 && state) VR_P[atoi(c + 1) - 1] = vr;
            else if (i == 1 && !strcmp(c, "u")) VR_PU = vr;
            else if (i == 2 && !strcmp(c, "xd")) VR_R[0] = vr;
            else if (i == 2 && !strcmp(c, "xd_dot")) VR_R[1] = vr;
            else die("unknown vr %s %s", b, c);
        } else if (!strcmp(key, "start")) {
            char t[8];
            unsigned vr;
            double v;
            if (fscanf(in, "%255s %7s %u %lf", b, t, &vr, &v) != 4) die("bad start line");
            Fmu *f = &F[which(b)];
            if (f->nstart >= MAXV - 1) die("too many start values");
            f->stype[f->nstart] = t[0], f->svr[f->nstart] = vr, f->sval[f->nstart] = v;
            f->nstart++;
        } else
            die("unknown line %s", key);
    }
    fclose(in);
    for (int i = 0; i < 3; i++) {
        F[i].lib = lib_open(F[i].path);
        if (!F[i].lib) die("cannot load %s", F[i].path);
        F[i].inst = instantiate(&F[i]);
        if (!F[i].inst) die("instantiate %s failed", F[i].id);
        if (initialise(&F[i], F[i].inst)) die("exitInitializationMode of %s failed", F[i].id);
    }
    const double t0 = seconds();
    if (ME) run_me(steps, h);
    else run_cs(steps, h);
    printf("loop seconds=%.6f\n", seconds() - t0); /* the wall time of the loop alone */
    printf("x1(T)=%.17g\nmax|e|=%.17g\n", x1_end, max_err);
    if (!ME) checks_cs();
    for (int i = 0; i < 3; i++) {
        if (VERSION == 2) {
            CALL2(&F[i], fmi2Terminate)(F[i].inst);
            CALL2(&F[i], fmi2FreeInstance)(F[i].inst);
        } else {
            CALL3(&F[i], fmi3Terminate)(F[i].inst);
            CALL3(&F[i], fmi3FreeInstance)(F[i].inst);
        }
    }
    printf("ok\n");
    return 0;
}
