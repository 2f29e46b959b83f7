/* A fuzz harness of a native FMU's C API, FMI 2.0 and 3.0, co-simulation and Model
 * Exchange, compiled together with the FMU's own sources (sources/ of its FMI 3.0 FMU:
 * fmi2.c, fmi3.c, the generated law) under AddressSanitizer and UndefinedBehaviorSanitizer
 * (float-cast-overflow included), so that any out-of-bounds access, use of freed memory,
 * undefined integer conversion or overflow aborts the run.
 *
 * Each iteration makes one call, chosen by a seeded generator, with arguments drawn
 * from a pool of extreme values (NaN, +-inf, +-1e308, denormals, INT_MIN, INT_MAX, 2^31
 * as a double) and ordinary ones, to one of a few instances: variables of every value
 * reference (and past the last), times and steps, FMU states got, set, serialized,
 * mutated (bytes flipped, doubles and ints overwritten, truncated, lengthened) and
 * deserialized, the Model Exchange calls, the status calls. Besides the sanitizers it
 * checks what a host relies on:
 *   - a refused deserialization leaves the caller's state pointer as it was;
 *   - a refused fmi3UpdateDiscreteStates writes none of its outputs;
 *   - fmi2GetDerivatives/fmi3GetContinuousStateDerivatives never answer OK with a
 *     non-finite derivative; a discarded fmi3DoStep sets terminateSimulation and a
 *     finite lastSuccessfulTime;
 *   - an iteration returns within WATCHDOG seconds (no legal call may hang).
 *
 * usage: fuzz_native GUID NVARS NX SEED ITERATIONS
 * prints "ok <calls> <status counts>" and exits 0; any failed check prints its reason
 * and aborts.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <signal.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define WATCHDOG 10 /* seconds a call may take */
#define SLOTS 3
#define MAXNX 64

static uint64_t rng_state;
static uint64_t next(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}
static int pick(int n) { return (int)(next() % (uint64_t)n); }
static double uniform(void) { return (double)(next() >> 11) / 9007199254740992.0; }

static double any_real(void) {
    static const double pool[] = {0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 4.0, 1e-3, 1e3, 1e308,
                                  -1e308, DBL_MIN / 4, 2147483648.0, -2147483649.0, 1e300};
    switch (pick(4)) {
    case 0: return pool[pick(sizeof pool / sizeof pool[0])];
    case 1: return pick(3) == 0 ? NAN : pick(2) ? INFINITY : -INFINITY;
    default: return (uniform() - 0.5) * pow(10.0, pick(7) - 3);
    }
}
static int any_int(void) {
    static const int pool[] = {0, 1, 2, 3, 4, -1, 10000, 10001, INT_MAX, INT_MIN, 5};
    return pick(2) ? pool[pick(sizeof pool / sizeof pool[0])] : (int)(next() >> 33) - (1 << 30);
}

static unsigned long counts[6];
static void logger2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                    fmi2String m, ...) {
    (void)e, (void)n, (void)c, (void)m, (void)s; /* the message is formatted and dropped */
    char buf[8192];
    va_list ap;
    va_start(ap, m);
    vsnprintf(buf, sizeof buf, m, ap);
    va_end(ap);
}
static void logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e, (void)s, (void)c;
    if (m == NULL) { fprintf(stderr, "null message\n"); abort(); }
    volatile size_t n = strlen(m);
    (void)n;
}

static void fail(const char *what) {
    fprintf(stderr, "fuzz_native: %s\n", what);
    abort();
}

static void on_alarm(int sig) {
    (void)sig;
    static const char text[] = "fuzz_native: one call took longer than the watchdog (a hang)\n";
    if (write(2, text, sizeof text - 1) < 0) _exit(3);
    abort();
}

/* A serialized state, mutated. */
static size_t mutate(fmi2Byte *buf, size_t size, size_t cap) {
    switch (pick(6)) {
    case 0: /* flip bytes */
        for (int k = pick(8) + 1; k > 0; k--) buf[pick((int)size)] ^= (fmi2Byte)(1 + pick(255));
        return size;
    case 1: { /* a double anywhere (aligned), from the pool */
        double d = any_real();
        size_t off = 8 * (size_t)pick((int)(size / 8));
        if (off + 8 <= size) memcpy(buf + off, &d, 8);
        return size;
    }
    case 2: { /* an int in the tail (the phase and the flags) */
        int v = any_int();
        size_t back = 4 * (size_t)(1 + pick(8));
        if (back <= size) memcpy(buf + size - back, &v, 4);
        return size;
    }
    case 3: return (size_t)pick((int)size); /* truncated */
    case 4: return size + (size_t)pick((int)(cap - size) + 1); /* lengthened */
    default: return size; /* as it was */
    }
}

typedef struct {
    fmi2Component c2;
    fmi3Instance c3;
    int me;
} Slot;

int main(int argc, char **argv) {
    if (argc != 6) {
        printf("usage: fuzz_native GUID NVARS NX SEED ITERATIONS\n");
        return 9;
    }
    const char *guid = argv[1];
    const int nvars = atoi(argv[2]), nx = atoi(argv[3]);
    rng_state = strtoull(argv[4], NULL, 10) * 0x9E3779B97F4A7C15ULL + 1;
    const long iters = atol(argv[5]);
    signal(SIGALRM, on_alarm);
    if (nx > MAXNX) fail("too many states for the harness");
    fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    Slot slots[SLOTS];
    memset(slots, 0, sizeof slots);
    fmi2FMUstate st2 = NULL;
    fmi3FMUState st3 = NULL;
    static fmi2Byte blob[1 << 16];
    double x[MAXNX + 4];
    long calls = 0;

    for (long it = 0; it < iters; it++) {
        Slot *s = &slots[pick(SLOTS)];
        const int api3 = s->c3 != NULL ? 1 : s->c2 != NULL ? 0 : pick(2);
        const fmi2ValueReference vr = (fmi2ValueReference)pick(nvars + 3);
        alarm(WATCHDOG);
        int status = 0;
        if (s->c2 == NULL && s->c3 == NULL) { /* instantiate */
            s->me = pick(2);
            const char *g = pick(20) ? guid : "{not-the-guid}";
            if (api3)
                s->c3 = s->me ? fmi3InstantiateModelExchange("f3", g, NULL, 0, pick(2), NULL,
                                                             logger3)
                              : fmi3InstantiateCoSimulation("f3", g, NULL, 0, pick(2), pick(8) == 0,
                                                            0, NULL, 0, NULL, logger3, NULL);
            else
                s->c2 = fmi2Instantiate("f2", s->me ? fmi2ModelExchange : fmi2CoSimulation, g,
                                        NULL, &cb, 0, pick(2));
            calls++;
            continue;
        }
        const int op = pick(24);
        if (pick(4) == 0) { /* a guided run: initialise (where allowed) and step on */
            if (!api3) {
                fmi2Real last = 0;
                fmi2SetupExperiment(s->c2, 0, 0, 0, 0, 0);
                fmi2EnterInitializationMode(s->c2);
                fmi2ExitInitializationMode(s->c2);
                if (s->me) {
                    fmi2EnterContinuousTimeMode(s->c2);
                    fmi2SetTime(s->c2, 0.001 * pick(100));
                    fmi2GetDerivatives(s->c2, x, (size_t)nx);
                } else if (fmi2GetRealStatus(s->c2, fmi2LastSuccessfulTime, &last) == fmi2OK) {
                    for (int k = pick(5); k > 0; k--)
                        if (fmi2DoStep(s->c2, last, 0.001, 1) == fmi2OK) last += 0.001;
                }
            } else {
                fmi3Boolean ev, term, early;
                fmi3Float64 last = 0;
                fmi3EnterInitializationMode(s->c3, 0, 0, 0, 0, 0);
                fmi3ExitInitializationMode(s->c3);
                if (s->me) {
                    fmi3EnterContinuousTimeMode(s->c3);
                    fmi3GetContinuousStateDerivatives(s->c3, x, (size_t)nx);
                } else {
                    fmi3ValueReference tv = (fmi3ValueReference)nvars; /* time */
                    fmi3GetFloat64(s->c3, &tv, 1, &last, 1);
                    for (int k = pick(5); k > 0; k--)
                        if (fmi3DoStep(s->c3, last, 0.001, 1, &ev, &term, &early, &last) != fmi3OK)
                            break;
                }
            }
            calls++;
            continue;
        }
        if (!api3) {
            fmi2Component c = s->c2;
            fmi2Real r = any_real();
            fmi2Integer i = any_int();
            fmi2Boolean b = pick(2);
            fmi2Real t = pick(2) ? 0.001 * pick(100) : any_real();
            fmi2Real h = pick(3) ? 0.001 : any_real();
            switch (op) {
            case 0: status = fmi2SetupExperiment(c, pick(2), r, t, pick(2), any_real()); break;
            case 1: status = fmi2EnterInitializationMode(c); break;
            case 2: status = fmi2ExitInitializationMode(c); break;
            case 3: status = fmi2SetReal(c, &vr, 1, &r); break;
            case 4: status = fmi2SetInteger(c, &vr, 1, &i); break;
            case 5: status = fmi2SetBoolean(c, &vr, 1, &b); break;
            case 6: status = fmi2GetReal(c, &vr, 1, &r); break;
            case 7: status = fmi2GetInteger(c, &vr, 1, &i); break;
            case 8: status = fmi2GetBoolean(c, &vr, 1, &b); break;
            case 9: {
                fmi2Real last = 0;
                if (pick(2) && fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &last) == fmi2OK)
                    t = last;
                status = fmi2DoStep(c, t, h, pick(2));
                break;
            }
            case 10: status = fmi2GetFMUstate(c, &st2); break;
            case 11: status = st2 ? fmi2SetFMUstate(c, st2) : 0; break;
            case 12: {
                size_t n = 0;
                fmi2FMUstate tmp = NULL;
                if (fmi2GetFMUstate(c, &tmp) != fmi2OK) break;
                if (fmi2SerializedFMUstateSize(c, tmp, &n) == fmi2OK && n < sizeof blob / 2 &&
                    fmi2SerializeFMUstate(c, tmp, blob, n) == fmi2OK) {
                    size_t m = mutate(blob, n, sizeof blob / 2);
                    fmi2FMUstate before = pick(2) ? st2 : NULL, got = before;
                    status = fmi2DeSerializeFMUstate(c, blob, m, &got);
                    if (status != fmi2OK && got != before) fail("a refused fmi2DeSerializeFMUstate changed the state pointer");
                    if (status == fmi2OK) {
                        if (before == NULL) fmi2FreeFMUstate(c, &st2);
                        st2 = got;
                        if (pick(2)) fmi2SetFMUstate(c, st2);
                    }
                }
                fmi2FreeFMUstate(c, &tmp);
                break;
            }
            case 13: status = fmi2Terminate(c); break;
            case 14: status = pick(4) ? fmi2Reset(c) : 0; break;
            case 15: {
                fmi2Boolean term = 7;
                status = fmi2GetBooleanStatus(c, (fmi2StatusKind)pick(5), &term);
                if (status == fmi2OK && term != fmi2True && term != fmi2False) fail("fmi2Terminated not a boolean");
                fmi2Status ss;
                fmi2GetStatus(c, (fmi2StatusKind)pick(5), &ss);
                fmi2Integer is;
                fmi2GetIntegerStatus(c, (fmi2StatusKind)pick(5), &is);
                break;
            }
            case 16: status = fmi2EnterEventMode(c); break;
            case 17: {
                fmi2EventInfo info;
                status = fmi2NewDiscreteStates(c, &info);
                break;
            }
            case 18: status = fmi2EnterContinuousTimeMode(c); break;
            case 19: status = fmi2SetTime(c, t); break;
            case 20: {
                for (int k = 0; k < nx; k++) x[k] = pick(8) ? 0.1 * (uniform() - 0.5) : any_real();
                status = fmi2SetContinuousStates(c, x, pick(10) ? (size_t)nx : (size_t)pick(nx + 2));
                break;
            }
            case 21: {
                status = fmi2GetDerivatives(c, x, pick(10) ? (size_t)nx : (size_t)pick(nx + 2));
                if (status == fmi2OK)
                    for (int k = 0; k < nx; k++)
                        if (!isfinite(x[k])) fail("fmi2GetDerivatives answered OK with a non-finite derivative");
                fmi2GetContinuousStates(c, x, (size_t)nx);
                fmi2GetNominalsOfContinuousStates(c, x, (size_t)nx);
                fmi2GetEventIndicators(c, x, (size_t)pick(2));
                break;
            }
            case 22: {
                fmi2Boolean e, q;
                status = fmi2CompletedIntegratorStep(c, pick(2), &e, &q);
                break;
            }
            default:
                if (pick(6) == 0) {
                    if (st2) fmi2FreeFMUstate(c, &st2);
                    fmi2FreeInstance(c);
                    s->c2 = NULL;
                }
            }
        } else {
            fmi3Instance c = s->c3;
            fmi3Float64 r = any_real();
            fmi3Int32 i = any_int();
            fmi3Boolean b = pick(2);
            fmi3Float64 t = pick(2) ? 0.001 * pick(100) : any_real();
            fmi3Float64 h = pick(3) ? 0.001 : any_real();
            fmi3ValueReference v3 = (fmi3ValueReference)pick(nvars + 4);
            switch (op) {
            case 0: status = fmi3EnterInitializationMode(c, pick(2), r, t, pick(2), any_real()); break;
            case 1: status = fmi3ExitInitializationMode(c); break;
            case 2: status = fmi3SetFloat64(c, &v3, 1, &r, 1); break;
            case 3: status = fmi3SetInt32(c, &v3, 1, &i, 1); break;
            case 4: status = fmi3SetBoolean(c, &v3, 1, &b, 1); break;
            case 5: status = fmi3GetFloat64(c, &v3, 1, &r, 1); break;
            case 6: status = fmi3GetInt32(c, &v3, 1, &i, 1); break;
            case 7: {
                fmi3Boolean ev, term = false, early;
                fmi3Float64 last = -12345.0;
                status = fmi3DoStep(c, t, h, pick(2), &ev, &term, &early, &last);
                if (status == fmi3Discard && !term) fail("fmi3DoStep discarded a step without terminateSimulation");
                if (status == fmi3Discard && !isfinite(last)) fail("fmi3DoStep's lastSuccessfulTime is not finite");
                break;
            }
            case 8: status = fmi3GetFMUState(c, &st3); break;
            case 9: status = st3 ? fmi3SetFMUState(c, st3) : 0; break;
            case 10: {
                size_t n = 0;
                fmi3FMUState tmp = NULL;
                if (fmi3GetFMUState(c, &tmp) != fmi3OK) break;
                if (fmi3SerializedFMUStateSize(c, tmp, &n) == fmi3OK && n < sizeof blob / 2 &&
                    fmi3SerializeFMUState(c, tmp, (fmi3Byte *)blob, n) == fmi3OK) {
                    size_t m = mutate(blob, n, sizeof blob / 2);
                    fmi3FMUState before = pick(2) ? st3 : NULL, got = before;
                    status = fmi3DeserializeFMUState(c, (fmi3Byte *)blob, m, &got);
                    if (status != fmi3OK && got != before) fail("a refused fmi3DeserializeFMUState changed the state pointer");
                    if (status == fmi3OK) {
                        if (before == NULL) fmi3FreeFMUState(c, &st3);
                        st3 = got;
                        if (pick(2)) fmi3SetFMUState(c, st3);
                    }
                }
                fmi3FreeFMUState(c, &tmp);
                break;
            }
            case 11: {
                fmi3Boolean o[5] = {true, true, true, true, true};
                fmi3Float64 next_time = -777.0;
                status = fmi3UpdateDiscreteStates(c, &o[0], &o[1], &o[2], &o[3], &o[4], &next_time);
                if (status > fmi3Warning) {
                    for (int k = 0; k < 5; k++)
                        if (o[k] != true) fail("a refused fmi3UpdateDiscreteStates wrote its outputs");
                    if (next_time != -777.0) fail("a refused fmi3UpdateDiscreteStates wrote nextEventTime");
                }
                break;
            }
            case 12: status = fmi3EnterEventMode(c); break;
            case 13: status = fmi3EnterContinuousTimeMode(c); break;
            case 14: status = fmi3SetTime(c, t); break;
            case 15: {
                for (int k = 0; k < nx; k++) x[k] = pick(8) ? 0.1 * (uniform() - 0.5) : any_real();
                status = fmi3SetContinuousStates(c, x, pick(10) ? (size_t)nx : (size_t)pick(nx + 2));
                break;
            }
            case 16: {
                status = fmi3GetContinuousStateDerivatives(c, x, pick(10) ? (size_t)nx : (size_t)pick(nx + 2));
                if (status == fmi3OK)
                    for (int k = 0; k < nx; k++)
                        if (!isfinite(x[k])) fail("fmi3GetContinuousStateDerivatives answered OK with a non-finite value");
                fmi3GetContinuousStates(c, x, (size_t)nx);
                fmi3GetNominalsOfContinuousStates(c, x, (size_t)nx);
                break;
            }
            case 17: {
                fmi3Boolean e, q;
                status = fmi3CompletedIntegratorStep(c, pick(2), &e, &q);
                break;
            }
            case 18: status = fmi3Terminate(c); break;
            case 19: status = pick(4) ? fmi3Reset(c) : 0; break;
            case 20: status = fmi3EnterStepMode(c); break;
            case 21: {
                fmi3Float64 arr[4];
                fmi3ValueReference vrs[4] = {v3, 0, (fmi3ValueReference)nvars, v3};
                status = fmi3GetFloat64(c, vrs, 4, arr, (size_t)pick(6));
                break;
            }
            default:
                if (pick(6) == 0) {
                    if (st3) fmi3FreeFMUState(c, &st3);
                    fmi3FreeInstance(c);
                    s->c3 = NULL;
                }
            }
        }
        if (status >= 0 && status < 6) counts[status]++;
        calls++;
        alarm(0);
    }
    alarm(0);
    for (int k = 0; k < SLOTS; k++) {
        if (slots[k].c2) {
            if (st2) fmi2FreeFMUstate(slots[k].c2, &st2);
            fmi2FreeInstance(slots[k].c2);
        }
        if (slots[k].c3) {
            if (st3) fmi3FreeFMUState(slots[k].c3, &st3);
            fmi3FreeInstance(slots[k].c3);
        }
    }
    printf("ok %ld calls, status OK %lu, Warning %lu, Discard %lu, Error %lu, Fatal %lu\n", calls,
           counts[0], counts[1], counts[2], counts[3], counts[4]);
    return 0;
}
