/* FMI 2.0 wrapper of the native ftcf-fmu FMUs, co-simulation and Model Exchange in one
 * binary (hand-written, one for all).
 *
 * Every variable lives in v[] at its value reference (integers and booleans as exact
 * doubles). The model-specific part is generated into model.h by
 * ftcf_fmu/fmu/native/build.py: the variable table, the start values, the parameter
 * checks, and the glue to the C that CasADi generated from the project's Python law,
 * plant or reference (ftcf_fmu/compiled/codegen.py). model.h includes the kind's
 * semantics (controller.h, plant.h or reference.h), which provide
 *     kind_setup(c, t0)        fmi2SetupExperiment
 *     kind_exit_init(c)        the cache derived from the parameters (also after a
 *                              fmi2SetFMUstate)
 *     kind_start(c)            the initial state, once, at fmi2ExitInitializationMode
 *     kind_outputs(c)          the outputs at the current state and inputs into v[]
 *     kind_step(c, t, h)       one communication step; 0 = done, else a message was logged
 *     kind_set_time(c, t)      fmi2SetTime (Model Exchange)
 *     kind_derivatives(c, dx)  the derivatives of the KIND_NX continuous states at the
 *                              current time, states and inputs; 0 = done, else logged
 * and use KIND_STATE_SIZE doubles of c->st.s as their state, the first KIND_NX of them
 * the continuous states of Model Exchange (the same numbers a doStep integrates).
 *
 * Model Exchange (docs/fmus.md, "Model Exchange"): the host integrates the states; no
 * event indicators and no time events (the law is continuous: sig^gamma has no event,
 * though its derivative is unbounded at 0), so event mode has nothing to update. The
 * controller's states follow its inputs (Law.initial_state) until the host first sets
 * them, as they do until the first doStep in co-simulation.
 *
 * What the host sees is what the pythonfmu FMU of the same name shows (docs/fmus.md):
 * a bad parameter fails fmi2ExitInitializationMode with every bad value named, a NaN
 * input, a step <= 0, a skipped communication point or a non-finite state give
 * fmi2Discard, misuse of a variable gives fmi2Error, all with a message. Messages go
 * to the host's logger as an argument of the format "%s", never as the format.
 */
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MSG_LEN 4096

enum { T_REAL = 0, T_INTEGER = 1, T_BOOLEAN = 2 };
enum { C_PARAMETER = 0, C_INPUT = 1, C_OUTPUT = 2, C_LOCAL = 3 };
/* P_FAILED is the standard's stepFailed: after a doStep that returned fmi2Discard.
 * P_STEP is co-simulation's step mode and Model Exchange's event mode; P_CONTINUOUS is
 * Model Exchange's continuous-time mode. */
enum { P_INSTANTIATED = 0, P_INITIALIZATION, P_STEP, P_TERMINATED, P_ERROR, P_FAILED,
       P_CONTINUOUS };

struct Instance;
typedef struct Instance Instance;

/* Append "; "-separated problems into msg (the parameter checks of model.h use it). */
static inline void add_problem(char *msg, size_t len, const char *fmt, ...) {
    size_t used = strlen(msg);
    if (used + 3 >= len) return;
    if (used > 0) {
        strcat(msg, "; ");
        used += 2;
    }
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg + used, len - used, fmt, ap);
    va_end(ap);
}

/* "name = value is outside (lo, hi)" when value is not finite or not in the interval; an
 * interval closed at +inf (u_max's (0, inf]) takes inf itself. */
static inline void check_range(char *msg, size_t len, const char *name, double value, double lo,
                        double hi, int lo_open, int hi_open) {
    int ok_lo = lo_open ? value > lo : value >= lo;
    int ok_hi = hi_open ? value < hi : value <= hi;
    int finite = isfinite(value) || (!hi_open && value == INFINITY && hi == INFINITY);
    if (finite && ok_lo && ok_hi) return;
    add_problem(msg, len, "%s = %g is outside %c%g, %g%c", name, value, lo_open ? '(' : '[',
                lo, hi, hi_open ? ')' : ']');
}

/* A double as an int with no undefined behaviour: NaN is 0, values past the int range
 * saturate. Every integer variable is stored as a double; the setters and the
 * deserializer keep them exact integers, and every cast goes through here. */
static inline int as_int(double x) {
    if (x != x) return 0;
    if (x >= (double)INT_MAX) return INT_MAX;
    if (x <= (double)INT_MIN) return INT_MIN;
    return (int)x;
}

#include "model.h"

/* The kind header in two parts: its state size and cache type here, its functions
 * after the helpers below. */
#define KIND_PART 1
#include KIND_HEADER
#undef KIND_PART
#if KIND_NX != MD_NX
#error "the kind's continuous states and the modelDescription's differ"
#endif

/* What fmi2GetFMUstate saves: everything that determines the next outputs and steps. */
typedef struct {
    double v[NVARS];
    double s[KIND_STATE_SIZE + 1];
    double t_next;
    double time; /* Model Exchange: the time of fmi2SetTime */
    int has_t_next, phase, started, dirty;
    int initialized; /* exitInitializationMode succeeded (the outputs are the model's) */
} State;

struct Instance {
    State st;
    KindCache cache; /* derived from the parameters at exitInitializationMode */
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    int me; /* instantiated as fmi2ModelExchange */
};

static const char *const PHASE_NAME[] = {"instantiated", "initialization mode", "step mode",
                                         "terminated", "error",
                                         "step failed (after a discarded doStep)",
                                         "continuous-time mode"};
/* A serialized state: this header, then the State. The magic's last two characters
 * are the format's version; `model` is a hash of the GUID (a state of another model of
 * the same size is refused), `size` the State's size in bytes. */
typedef struct {
    char magic[8];
    uint64_t model;
    uint64_t size;
} BlobHeader;
static const char STATE_MAGIC[8] = {'f', 't', 'c', 'f', 'S', 'T', '0', '3'};
#define BLOB_SIZE (sizeof(BlobHeader) + sizeof(State))

static uint64_t model_hash(void) { /* FNV-1a of the GUID */
    uint64_t h = 1469598103934665603ULL;
    for (const char *p = MODEL_GUID; *p; p++) h = (h ^ (unsigned char)*p) * 1099511628211ULL;
    return h;
}

static const char *phase_text(const Instance *c, int phase) {
    if (phase < P_INSTANTIATED || phase > P_CONTINUOUS) return "an unknown phase";
    if (c->me && phase == P_STEP) return "event mode";
    return PHASE_NAME[phase];
}

static const char *phase_name(const Instance *c) { return phase_text(c, c->st.phase); }

/* ------------------------------------------------------------------------- logging */
static void log_msg(Instance *c, fmi2Status status, const char *fmt, ...) {
    char buf[MSG_LEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (c == NULL || c->cb.logger == NULL) return;
    if (status == fmi2OK && !c->logging_on) return;
    static const char *const CATEGORY[] = {"logStatusOK",    "logStatusWarning",
                                           "logStatusDiscard", "logStatusError",
                                           "logStatusFatal", "logStatusPending"};
    c->cb.logger(c->cb.componentEnvironment, c->name, status, CATEGORY[status], "%s", buf);
}

static inline int all_finite(const double *a, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(a[i])) return 0;
    return 1;
}

/* A number as Python's repr writes nan and inf (glibc would print "-nan"). */
static inline const char *num(char *buf, size_t len, double x) {
    if (isnan(x)) return "nan";
    if (isinf(x)) return x > 0 ? "inf" : "-inf";
    snprintf(buf, len, "%.17g", x);
    return buf;
}

/* 0 if every input is finite, else a message naming the first one that is not. */
static inline int inputs_finite(Instance *c, const int *vrs, int n, double t) {
    for (int i = 0; i < n; i++) {
        double x = c->st.v[vrs[i]];
        if (!isfinite(x)) {
            char b[32];
            log_msg(c, fmi2Discard, "%s: input %s = %s at t = %g is not finite", c->name,
                    VAR_NAME[vrs[i]], num(b, sizeof b, x), t);
            return 0;
        }
    }
    return 1;
}

#define KIND_PART 2
#include KIND_HEADER
#undef KIND_PART

/* ------------------------------------------------------------------ instance life */
static void set_start(Instance *c) {
    memset(&c->st, 0, sizeof c->st);
    memcpy(c->st.v, VAR_START, sizeof c->st.v);
    c->st.phase = P_INSTANTIATED;
    c->st.dirty = 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging_on) {
    (void)resources;
    (void)visible;
    if (cb == NULL || cb->allocateMemory == NULL || cb->freeMemory == NULL) return NULL;
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = *cb;
    tmp.name = (char *)(name ? name : "?");
    if (type != fmi2CoSimulation && type != fmi2ModelExchange) {
        log_msg(&tmp, fmi2Error, "%s: fmi2Type %d is neither fmi2ModelExchange (0) nor "
                "fmi2CoSimulation (1)", tmp.name, (int)type);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, MODEL_GUID) != 0) {
        log_msg(&tmp, fmi2Error, "%s: GUID %s does not match %s's %s", tmp.name,
                guid ? guid : "(null)", MODEL_IDENTIFIER, MODEL_GUID);
        return NULL;
    }
    Instance *c = (Instance *)cb->allocateMemory(1, sizeof(Instance));
    if (c == NULL) return NULL;
    memset(c, 0, sizeof *c);
    c->cb = *cb;
    size_t n = strlen(tmp.name) + 1;
    c->name = (char *)cb->allocateMemory(n, 1);
    if (c->name == NULL) {
        cb->freeMemory(c);
        return NULL;
    }
    memcpy(c->name, tmp.name, n);
    c->logging_on = logging_on == fmi2True;
    c->me = type == fmi2ModelExchange;
    set_start(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return;
    fmi2CallbackFreeMemory free_memory = c->cb.freeMemory;
    free_memory(c->name);
    free_memory(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    (void)n;
    (void)categories;
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    c->logging_on = on == fmi2True;
    return fmi2OK;
}

static fmi2Status phase_error(Instance *c, const char *call) {
    log_msg(c, fmi2Error, "%s: %s is not allowed in %s", c->name, call, phase_name(c));
    return fmi2Error;
}

/* A function of the other interface than the one this instance was instantiated for. */
static fmi2Status interface_error(Instance *c, const char *call, const char *interface) {
    log_msg(c, fmi2Error, "%s: %s is a %s function; this instance was instantiated for %s",
            c->name, call, interface, c->me ? "Model Exchange" : "co-simulation");
    return fmi2Error;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined;
    (void)tol;
    (void)stop_defined;
    (void)stop;
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (c->st.phase != P_INSTANTIATED) return phase_error(c, "fmi2SetupExperiment");
    if (!isfinite(start)) {
        log_msg(c, fmi2Error, "%s: start time %g is not finite", c->name, start);
        return fmi2Error;
    }
    c->st.t_next = start;
    c->st.has_t_next = 1;
    c->st.time = start;
    kind_setup(c, start);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (c->st.phase != P_INSTANTIATED) return phase_error(c, "fmi2EnterInitializationMode");
    c->st.phase = P_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (c->st.phase != P_INITIALIZATION) return phase_error(c, "fmi2ExitInitializationMode");
    char msg[MSG_LEN] = "";
    validate(c->st.v, msg, sizeof msg);
    if (msg[0] != '\0') {
        log_msg(c, fmi2Error, "%s: invalid parameter: %s", c->name, msg);
        c->st.phase = P_ERROR;
        return fmi2Error;
    }
    kind_exit_init(c);
    c->st.started = 0;
    kind_start(c);
    c->st.phase = P_STEP;
    c->st.initialized = 1;
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    /* The standard allows it in step mode and after a discarded step; it is also
     * accepted right after fmi2Instantiate or fmi2Reset (nothing to end), as the
     * pythonfmu FMUs do: hosts call it before fmi2FreeInstance whatever happened. */
    if (c->st.phase != P_STEP && c->st.phase != P_FAILED && c->st.phase != P_INSTANTIATED &&
        c->st.phase != P_CONTINUOUS)
        return phase_error(c, "fmi2Terminate");
    c->st.phase = P_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    set_start(c);
    return fmi2OK;
}

/* ---------------------------------------------------------------------- variables */
static int lookup(Instance *c, const char *call, fmi2ValueReference vr, int type) {
    static const char *const TYPE_NAME[] = {"Real", "Integer", "Boolean"};
    if (vr >= NVARS) {
        log_msg(c, fmi2Error, "%s: %s: unknown value reference %u; this FMU has the value "
                "references 0..%d", c->name, call, (unsigned)vr, NVARS - 1);
        return 0;
    }
    if (VAR_TYPE[vr] != type) {
        log_msg(c, fmi2Error, "%s: %s: %s (value reference %u) is of type %s, not %s",
                c->name, call, VAR_NAME[vr], (unsigned)vr, TYPE_NAME[VAR_TYPE[vr]],
                TYPE_NAME[type]);
        return 0;
    }
    return 1;
}

static int settable(Instance *c, const char *call, fmi2ValueReference vr) {
    if (c->st.phase != P_INSTANTIATED && c->st.phase != P_INITIALIZATION &&
        c->st.phase != P_STEP && c->st.phase != P_CONTINUOUS) {
        log_msg(c, fmi2Error, "%s: %s of %s is not allowed in %s (restore a state with "
                "fmi2SetFMUstate, or fmi2Reset)", c->name, call, VAR_NAME[vr], phase_name(c));
        return 0;
    }
    if (VAR_CAUSALITY[vr] == C_LOCAL) {
        log_msg(c, fmi2Error, "%s: %s: %s is a continuous state or its derivative; states "
                "are set with fmi2SetContinuousStates (Model Exchange)", c->name, call,
                VAR_NAME[vr]);
        return 0;
    }
    if (VAR_CAUSALITY[vr] == C_OUTPUT) {
        log_msg(c, fmi2Error, "%s: %s: %s is an output; only inputs and parameters can be "
                "set", c->name, call, VAR_NAME[vr]);
        return 0;
    }
    if (VAR_CAUSALITY[vr] == C_PARAMETER && c->st.phase != P_INSTANTIATED &&
        c->st.phase != P_INITIALIZATION) {
        log_msg(c, fmi2Error, "%s: %s is a fixed parameter; it can be set before "
                "exitInitializationMode only, not in %s", c->name, VAR_NAME[vr], phase_name(c));
        return 0;
    }
    return 1;
}

/* The states and derivatives as variables (VR_STATE0.., VR_DER0..): the numbers of
 * fmi2GetContinuousStates and fmi2GetDerivatives; 0 before exitInitializationMode. */
static void refresh_locals(Instance *c) {
#if KIND_NX > 0
    double dx[KIND_NX];
    if (!c->st.initialized) {
        for (int i = 0; i < KIND_NX; i++) c->st.v[VR_STATE0 + i] = c->st.v[VR_DER0 + i] = 0.0;
        return;
    }
    kind_outputs(c); /* the controller's states follow its inputs until they are set */
    int quiet = c->logging_on;
    c->logging_on = 0;
    int bad = kind_derivatives(c, dx);
    c->logging_on = quiet;
    for (int i = 0; i < KIND_NX; i++) {
        c->st.v[VR_STATE0 + i] = c->st.s[i];
        c->st.v[VR_DER0 + i] = bad ? NAN : dx[i];
    }
#else
    (void)c;
#endif
}

static fmi2Status get_values(Instance *c, const char *call, const fmi2ValueReference vr[],
                             size_t n, int type, double *out) {
    if (c == NULL) return fmi2Error;
    if (n > 0 && vr == NULL) return fmi2Error;
    if (c->st.phase == P_INSTANTIATED) return phase_error(c, call);
    for (size_t k = 0; k < n; k++)
        if (!lookup(c, call, vr[k], type)) return fmi2Error;
    for (size_t k = 0; k < n; k++)
        if (VAR_CAUSALITY[vr[k]] == C_OUTPUT) {
            kind_outputs(c);
            break;
        }
    for (size_t k = 0; k < n; k++)
        if (VAR_CAUSALITY[vr[k]] == C_LOCAL) {
            refresh_locals(c);
            break;
        }
    for (size_t k = 0; k < n; k++) out[k] = c->st.v[vr[k]];
    for (size_t k = 0; k < n; k++) {
        const int caus = VAR_CAUSALITY[vr[k]];
        if ((caus == C_OUTPUT || caus == C_LOCAL) && !isfinite(out[k])) { /* never silent */
            log_msg(c, fmi2Error, "%s: %s: %s %s = %g is not finite (from a non-finite "
                    "input or state)", c->name, call, caus == C_OUTPUT ? "output" : "variable",
                    VAR_NAME[vr[k]], out[k]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    return get_values((Instance *)comp, "fmi2GetReal", vr, n, T_REAL, value);
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer value[]) {
    Instance *c = (Instance *)comp;
    for (size_t k = 0; k < n; k++) {
        double d;
        if (get_values(c, "fmi2GetInteger", &vr[k], 1, T_INTEGER, &d) != fmi2OK)
            return fmi2Error;
        value[k] = as_int(d);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean value[]) {
    Instance *c = (Instance *)comp;
    for (size_t k = 0; k < n; k++) {
        double d;
        if (get_values(c, "fmi2GetBoolean", &vr[k], 1, T_BOOLEAN, &d) != fmi2OK)
            return fmi2Error;
        value[k] = d != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)value;
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (n == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s: fmi2GetString: unknown value reference %u; this FMU has no "
            "String variables", c->name, vr ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

static fmi2Status set_value(Instance *c, const char *call, fmi2ValueReference vr, int type,
                            double value) {
    if (!lookup(c, call, vr, type) || !settable(c, call, vr)) return fmi2Error;
    c->st.v[vr] = value;
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    for (size_t k = 0; k < n; k++)
        if (set_value(c, "fmi2SetReal", vr[k], T_REAL, value[k]) != fmi2OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer value[]) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    for (size_t k = 0; k < n; k++)
        if (set_value(c, "fmi2SetInteger", vr[k], T_INTEGER, (double)value[k]) != fmi2OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean value[]) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    for (size_t k = 0; k < n; k++)
        if (set_value(c, "fmi2SetBoolean", vr[k], T_BOOLEAN, value[k] ? 1.0 : 0.0) != fmi2OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)value;
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (n == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s: fmi2SetString: unknown value reference %u; this FMU has no "
            "String variables", c->name, vr ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

/* ---------------------------------------------------------------------- FMU state */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    if (c == NULL || state == NULL) return fmi2Error;
    State *s = (State *)*state;
    if (s == NULL) {
        s = (State *)c->cb.allocateMemory(1, sizeof(State));
        if (s == NULL) return fmi2Error;
    }
    *s = c->st;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    Instance *c = (Instance *)comp;
    if (c == NULL || state == NULL) return fmi2Error;
    c->st = *(const State *)state;
    if (c->st.initialized) kind_exit_init(c); /* the cache follows the parameters */
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    if (c == NULL || state == NULL) return fmi2Error;
    if (*state != NULL) c->cb.freeMemory(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    (void)state;
    if (comp == NULL || size == NULL) return fmi2Error;
    *size = BLOB_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte data[],
                                 size_t size) {
    Instance *c = (Instance *)comp;
    if (c == NULL || state == NULL || data == NULL) return fmi2Error;
    if (size < BLOB_SIZE) {
        log_msg(c, fmi2Error, "%s: fmi2SerializeFMUstate: a buffer of %zu bytes is too "
                "small, %zu are needed", c->name, size, BLOB_SIZE);
        return fmi2Error;
    }
    BlobHeader h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, STATE_MAGIC, sizeof STATE_MAGIC);
    h.model = model_hash();
    h.size = sizeof(State);
    memcpy(data, &h, sizeof h);
    memcpy(data + sizeof h, state, sizeof(State));
    return fmi2OK;
}

static void flag_problem(char *msg, size_t len, const char *name, int value) {
    if (value != 0 && value != 1) add_problem(msg, len, "%s = %d is not 0 or 1", name, value);
}

/* What is wrong with a State that came from bytes, "" if nothing: every field against
 * what the FMU itself can produce (the setters' and exitInitializationMode's ranges). */
static void state_problems(const Instance *c, const State *s, char *msg, size_t len) {
    char b[32];
    if (s->phase < P_INSTANTIATED || s->phase > P_CONTINUOUS)
        add_problem(msg, len, "phase = %d is not one of 0..%d", s->phase, P_CONTINUOUS);
    else if (s->phase == P_CONTINUOUS && !c->me)
        add_problem(msg, len, "phase is continuous-time mode (Model Exchange), but this "
                    "instance is a co-simulation");
    flag_problem(msg, len, "has_t_next", s->has_t_next);
    flag_problem(msg, len, "started", s->started);
    flag_problem(msg, len, "dirty", s->dirty);
    flag_problem(msg, len, "initialized", s->initialized);
    if ((s->phase == P_STEP || s->phase == P_FAILED || s->phase == P_CONTINUOUS) &&
        s->initialized != 1)
        add_problem(msg, len, "phase %s without initialized = 1", phase_text(c, s->phase));
    if (!isfinite(s->t_next))
        add_problem(msg, len, "t_next = %s is not finite", num(b, sizeof b, s->t_next));
    if (!isfinite(s->time))
        add_problem(msg, len, "time = %s is not finite", num(b, sizeof b, s->time));
    for (int i = 0; i < KIND_STATE_SIZE; i++)
        if (!isfinite(s->s[i])) {
            add_problem(msg, len, "state s[%d] = %s is not finite", i,
                        num(b, sizeof b, s->s[i]));
            break;
        }
    for (int vr = 0; vr < NVARS; vr++) {
        const double x = s->v[vr];
        if (VAR_TYPE[vr] == T_INTEGER &&
            !(isfinite(x) && x == floor(x) && x >= INT_MIN && x <= INT_MAX))
            add_problem(msg, len, "Integer %s = %s is not a 32-bit integer", VAR_NAME[vr],
                        num(b, sizeof b, x));
        else if (VAR_TYPE[vr] == T_BOOLEAN && x != 0.0 && x != 1.0)
            add_problem(msg, len, "Boolean %s = %s is not 0 or 1", VAR_NAME[vr],
                        num(b, sizeof b, x));
    }
    if (msg[0] == '\0' && s->initialized) { /* the parameters were checked when it was */
        char p[MSG_LEN] = "";
        validate(s->v, p, sizeof p);
        if (p[0] != '\0') add_problem(msg, len, "invalid parameter: %s", p);
    }
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    if (c == NULL || data == NULL || state == NULL) return fmi2Error;
    char why[MSG_LEN] = "";
    BlobHeader h;
    State tmp;
    if (size < sizeof h) {
        snprintf(why, sizeof why, "%zu bytes are fewer than a state's header (%zu)", size,
                 sizeof h);
    } else {
        memcpy(&h, data, sizeof h);
        if (memcmp(h.magic, STATE_MAGIC, 6) != 0)
            snprintf(why, sizeof why, "the bytes do not start with a state's magic (ftcfST)");
        else if (memcmp(h.magic, STATE_MAGIC, sizeof STATE_MAGIC) != 0)
            snprintf(why, sizeof why, "a state of format version %c%c; this FMU reads %c%c",
                     h.magic[6], h.magic[7], STATE_MAGIC[6], STATE_MAGIC[7]);
        else if (h.model != model_hash())
            snprintf(why, sizeof why, "a state of another model (not of GUID %s)", MODEL_GUID);
        else if (h.size != sizeof(State) || size != BLOB_SIZE)
            snprintf(why, sizeof why, "%zu bytes holding a state of %llu bytes; this FMU's "
                     "states are %zu bytes in %zu", size, (unsigned long long)h.size,
                     sizeof(State), BLOB_SIZE);
        else {
            memcpy(&tmp, data + sizeof h, sizeof tmp);
            state_problems(c, &tmp, why, sizeof why);
        }
    }
    if (why[0] != '\0') {
        log_msg(c, fmi2Error, "%s: fmi2DeSerializeFMUstate: refused, nothing changed: %s",
                c->name, why);
        return fmi2Error;
    }
    tmp.s[KIND_STATE_SIZE] = 0.0; /* the spare element is never read */
    State *s = (State *)*state;
    if (s == NULL) {
        s = (State *)c->cb.allocateMemory(1, sizeof(State));
        if (s == NULL) return fmi2Error;
    }
    *s = tmp;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    Instance *c = (Instance *)comp;
    if (c != NULL)
        log_msg(c, fmi2Error, "%s: fmi2GetDirectionalDerivative is not provided "
                "(providesDirectionalDerivative = false)", c->name);
    return fmi2Error;
}

/* ----------------------------------------------------------------- co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    Instance *c = (Instance *)comp;
    if (c != NULL)
        log_msg(c, fmi2Error, "%s: fmi2SetRealInputDerivatives: canInterpolateInputs is "
                "false", c->name);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    Instance *c = (Instance *)comp;
    if (c != NULL)
        log_msg(c, fmi2Error, "%s: fmi2GetRealOutputDerivatives: "
                "maxOutputDerivativeOrder is 0", c->name);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (c->me) return interface_error(c, "fmi2DoStep", "co-simulation");
    if (c->st.phase != P_STEP) {
        log_msg(c, fmi2Error, "%s: doStep at t = %g in %s%s", c->name, t,
                phase_name(c), c->st.phase == P_FAILED ?
                "; restore a state with fmi2SetFMUstate, or fmi2Reset" : "");
        return fmi2Error;
    }
    if (!(h > 0) || !isfinite(h)) {
        log_msg(c, fmi2Discard, "%s: step size %.17g at t = %g is outside (0, inf)", c->name,
                h, t);
        c->st.phase = P_FAILED;
        return fmi2Discard;
    }
    if (!isfinite(t) || !isfinite(t + h)) { /* else t_next = inf would accept any t */
        log_msg(c, fmi2Error, "%s: doStep from t = %g by %g ends at t = %g, not a finite "
                "time", c->name, t, h, t + h);
        return fmi2Error;
    }
    if (c->st.has_t_next) {
        double scale = fabs(c->st.t_next) > h ? fabs(c->st.t_next) : h;
        if (!(fabs(t - c->st.t_next) <= 1e-9 * scale)) {
            log_msg(c, fmi2Error, "%s: doStep at t = %.17g, but the last communication "
                    "point plus the last step is t = %.17g; this FMU steps forward from there "
                    "only (roll back with fmi2SetFMUstate)", c->name, t, c->st.t_next);
            return fmi2Error;
        }
    }
    if (kind_step(c, t, h) != 0) {
        c->st.phase = P_FAILED; /* the state is the last finite one; see fmi2SetFMUstate */
        return fmi2Discard;
    }
    c->st.t_next = t + h;
    c->st.has_t_next = 1;
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c != NULL)
        log_msg(c, fmi2Error, "%s: fmi2CancelStep: doStep never returns fmi2Pending",
                c->name);
    return fmi2Error;
}

/* FMI 2.0 section 4.2.3: the status of the last doStep. doStep never returns
 * fmi2Pending, so fmi2DoStepStatus and fmi2PendingStatus have nothing to report; after
 * an fmi2Discard the FMU wants to end (fmi2Terminated) until a state is restored, and
 * its state is that of fmi2LastSuccessfulTime, the communication point it stayed at. */
static Instance *status_instance(fmi2Component comp, const char *call, const void *value) {
    Instance *c = (Instance *)comp;
    if (c == NULL || value == NULL) return NULL;
    if (c->me) {
        interface_error(c, call, "co-simulation");
        return NULL;
    }
    return c;
}

static fmi2Status no_status(Instance *c, const char *call, fmi2StatusKind s, const char *has) {
    log_msg(c, fmi2Discard, "%s: %s: status kind %d is not available%s%s", c->name, call,
            (int)s, has[0] ? "; this FMU answers " : "", has);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    Instance *c = status_instance(comp, "fmi2GetStatus", value);
    if (c == NULL) return fmi2Error;
    log_msg(c, fmi2Discard, "%s: fmi2GetStatus: doStep never returns fmi2Pending, so there "
            "is no fmi2DoStepStatus or fmi2PendingStatus (kind %d) to ask for", c->name, (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Instance *c = status_instance(comp, "fmi2GetRealStatus", value);
    if (c == NULL) return fmi2Error;
    if (s != fmi2LastSuccessfulTime)
        return no_status(c, "fmi2GetRealStatus", s, "fmi2LastSuccessfulTime (2)");
    if (!c->st.has_t_next) {
        log_msg(c, fmi2Discard, "%s: fmi2GetRealStatus: no time before fmi2SetupExperiment",
                c->name);
        return fmi2Discard;
    }
    *value = c->st.t_next;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Integer *value) {
    Instance *c = status_instance(comp, "fmi2GetIntegerStatus", value);
    if (c == NULL) return fmi2Error;
    return no_status(c, "fmi2GetIntegerStatus", s, "");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    Instance *c = status_instance(comp, "fmi2GetBooleanStatus", value);
    if (c == NULL) return fmi2Error;
    if (s != fmi2Terminated) return no_status(c, "fmi2GetBooleanStatus", s, "fmi2Terminated (3)");
    *value = c->st.phase == P_FAILED ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    Instance *c = status_instance(comp, "fmi2GetStringStatus", value);
    if (c == NULL) return fmi2Error;
    return no_status(c, "fmi2GetStringStatus", s, "");
}

/* ---------------------------------------------------------------- model exchange */
static Instance *me_instance(fmi2Component comp, const char *call) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return NULL;
    if (!c->me) {
        interface_error(c, call, "Model Exchange");
        return NULL;
    }
    return c;
}

static int me_phase(Instance *c, const char *call, int a, int b) {
    if (c->st.phase == a || c->st.phase == b) return 1;
    phase_error(c, call);
    return 0;
}

static int check_nx(Instance *c, const char *call, size_t nx) {
    if (nx == (size_t)KIND_NX) return 1;
    log_msg(c, fmi2Error, "%s: %s: nx = %zu, but this FMU has %d continuous states", c->name,
            call, nx, KIND_NX);
    return 0;
}

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    Instance *c = me_instance(comp, "fmi2EnterEventMode");
    if (c == NULL || !me_phase(c, "fmi2EnterEventMode", P_STEP, P_CONTINUOUS)) return fmi2Error;
    c->st.phase = P_STEP;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    Instance *c = me_instance(comp, "fmi2NewDiscreteStates");
    if (c == NULL || info == NULL) return fmi2Error;
    if (!me_phase(c, "fmi2NewDiscreteStates", P_STEP, P_STEP)) return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False; /* no discrete states, no events */
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    Instance *c = me_instance(comp, "fmi2EnterContinuousTimeMode");
    if (c == NULL || !me_phase(c, "fmi2EnterContinuousTimeMode", P_STEP, P_STEP))
        return fmi2Error;
    c->st.phase = P_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean no_set_prior,
                                       fmi2Boolean *enter_event_mode,
                                       fmi2Boolean *terminate_simulation) {
    (void)no_set_prior;
    Instance *c = me_instance(comp, "fmi2CompletedIntegratorStep");
    if (c == NULL || enter_event_mode == NULL || terminate_simulation == NULL)
        return fmi2Error;
    if (!me_phase(c, "fmi2CompletedIntegratorStep", P_CONTINUOUS, P_CONTINUOUS))
        return fmi2Error;
    *enter_event_mode = fmi2False;
    *terminate_simulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    Instance *c = me_instance(comp, "fmi2SetTime");
    if (c == NULL) return fmi2Error;
    if (!me_phase(c, "fmi2SetTime", P_STEP, P_CONTINUOUS)) return fmi2Error;
    if (!isfinite(time)) {
        log_msg(c, fmi2Error, "%s: fmi2SetTime: time %g is not finite", c->name, time);
        return fmi2Error;
    }
    c->st.time = time;
    kind_set_time(c, time);
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    Instance *c = me_instance(comp, "fmi2SetContinuousStates");
    if (c == NULL || (nx > 0 && x == NULL)) return fmi2Error;
    if (!me_phase(c, "fmi2SetContinuousStates", P_CONTINUOUS, P_CONTINUOUS)) return fmi2Error;
    if (!check_nx(c, "fmi2SetContinuousStates", nx)) return fmi2Error;
#if KIND_NX > 0
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i])) { /* the states stay finite: a serialized state relies on it */
            char b[32];
            log_msg(c, fmi2Error, "%s: fmi2SetContinuousStates: x[%zu] (%s) = %s is not "
                    "finite; the states are unchanged", c->name, i, VAR_NAME[VR_STATE0 + i],
                    num(b, sizeof b, x[i]));
            return fmi2Error;
        }
#endif
    for (size_t i = 0; i < nx; i++) c->st.s[i] = x[i];
    c->st.started = 1; /* the host owns the states from now on */
    c->st.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    Instance *c = me_instance(comp, "fmi2GetContinuousStates");
    if (c == NULL || (nx > 0 && x == NULL)) return fmi2Error;
    if (!c->st.initialized || c->st.phase == P_ERROR)
        return phase_error(c, "fmi2GetContinuousStates");
    if (!check_nx(c, "fmi2GetContinuousStates", nx)) return fmi2Error;
    kind_outputs(c); /* the controller's states follow its inputs until they are set */
    for (size_t i = 0; i < nx; i++) x[i] = c->st.s[i];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t nx) {
    Instance *c = me_instance(comp, "fmi2GetDerivatives");
    if (c == NULL || (nx > 0 && dx == NULL)) return fmi2Error;
    if (!c->st.initialized || c->st.phase == P_ERROR)
        return phase_error(c, "fmi2GetDerivatives");
    if (!check_nx(c, "fmi2GetDerivatives", nx)) return fmi2Error;
#if KIND_NX > 0
    double d[KIND_NX];
    if (kind_derivatives(c, d) != 0) return fmi2Error;
    for (int i = 0; i < KIND_NX; i++) {
        if (!isfinite(d[i])) { /* never a silent NaN */
            log_msg(c, fmi2Error, "%s: fmi2GetDerivatives: the derivative of %s = %g at t = %g "
                    "is not finite (from a non-finite state)", c->name,
                    VAR_NAME[VR_STATE0 + i], d[i], c->st.time);
            return fmi2Error;
        }
        dx[i] = d[i];
    }
#endif
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real z[], size_t nz) {
    (void)z;
    Instance *c = me_instance(comp, "fmi2GetEventIndicators");
    if (c == NULL) return fmi2Error;
    if (nz != 0) {
        log_msg(c, fmi2Error, "%s: fmi2GetEventIndicators: nz = %zu, but this FMU has no event "
                "indicators", c->name, nz);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real nominals[],
                                             size_t nx) {
    Instance *c = me_instance(comp, "fmi2GetNominalsOfContinuousStates");
    if (c == NULL || (nx > 0 && nominals == NULL)) return fmi2Error;
    if (!check_nx(c, "fmi2GetNominalsOfContinuousStates", nx)) return fmi2Error;
    for (size_t i = 0; i < nx; i++) nominals[i] = kind_nominal((int)i);
    return fmi2OK;
}
