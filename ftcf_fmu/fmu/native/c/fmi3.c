/* FMI 3.0 co-simulation and Model Exchange interface of the native ftcf-fmu FMUs.
 *
 * A thin adapter over the FMI 2.0 wrapper fmi2.c, compiled into the same binary: every
 * fmi3 function maps its arguments to the fmi2 function of the same meaning, so the
 * FMI 3.0 FMU runs the very code (and the same generated law) as the FMI 2.0 one, and
 * one FMI 3 doStep equals one FMI 2 doStep (tests/test_fmi3.py). What FMI 3.0 adds here:
 * the independent variable `time` (value reference FTCF_VR_TIME), read from the
 * adapter. The variables are scalars as in FMI 2.0 (docs/fmus.md, "FMI 3.0": why not
 * arrays). No event mode in co-simulation, no clocks, no intermediate update: those
 * calls are fmi3Error with a message.
 */
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#include "fmi3_model.h"

typedef struct {
    fmi2Component c2;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    fmi2CallbackFunctions cb;
    double time;
    int me;
} Instance3;

/* What fmi3GetFMUState saves: the FMI 2 state and the time. */
typedef struct {
    fmi2FMUstate s2;
    double time;
} State3;

/* The FMI 2.0 names in the inner instance's messages, as an FMI 3.0 host knows them; the
   specific names first, then every other "fmi2..." (fmi2DoStep, fmi2Reset, fmi2Error, ...)
   whose FMI 3.0 name differs only in the digit. */
static const char *const RENAMED[][2] = {
    {"fmi2GetReal", "fmi3GetFloat64"},
    {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2GetInteger", "fmi3GetInt32"},
    {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2GetDerivatives", "fmi3GetContinuousStateDerivatives"},
    {"fmi2NewDiscreteStates", "fmi3UpdateDiscreteStates"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"},
    {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2", "fmi3"},
};

/* ``in`` with the FMI 2.0 names renamed, into ``out`` (of ``size`` bytes, truncated). */
static void fmi3_names(const char *in, char *out, size_t size) {
    size_t k = 0;
    while (*in != '\0' && k + 1 < size) {
        size_t j, n = sizeof RENAMED / sizeof RENAMED[0];
        for (j = 0; j < n; j++) {
            size_t len = strlen(RENAMED[j][0]);
            if (strncmp(in, RENAMED[j][0], len) == 0) break;
        }
        if (j < n) {
            const char *to = RENAMED[j][1];
            while (*to != '\0' && k + 1 < size) out[k++] = *to++;
            in += strlen(RENAMED[j][0]);
        } else {
            out[k++] = *in++;
        }
    }
    out[k] = '\0';
}

/* The fmi2 logger of the inner instance: format, name the FMI 3.0 functions, then hand
   to the FMI 3 callback. */
static void forward_log(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    (void)name;
    Instance3 *i = (Instance3 *)env;
    if (i == NULL || i->log == NULL) return;
    char buf[4096], named[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    fmi3_names(buf, named, sizeof named);
    i->log(i->env, (fmi3Status)status, category, named);
}

static void log3(Instance3 *i, fmi3Status status, const char *fmt, ...) {
    if (i == NULL || i->log == NULL) return;
    char buf[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    i->log(i->env, status, status == fmi3OK ? "logStatusOK" : "logStatusError", buf);
}

static fmi3Status unsupported(fmi3Instance inst, const char *call, const char *why) {
    log3((Instance3 *)inst, fmi3Error, "%s: %s", call, why);
    return fmi3Error;
}

static Instance3 *make(fmi3String name, fmi3String token, fmi3String resources,
                       fmi3Boolean visible, fmi3Boolean logging_on,
                       fmi3InstanceEnvironment env, fmi3LogMessageCallback log, int me) {
    Instance3 *i = (Instance3 *)calloc(1, sizeof(Instance3));
    if (i == NULL) return NULL;
    i->env = env;
    i->log = log;
    i->me = me;
    i->cb.logger = forward_log;
    i->cb.allocateMemory = calloc;
    i->cb.freeMemory = free;
    i->cb.componentEnvironment = i;
    i->c2 = fmi2Instantiate(name, me ? fmi2ModelExchange : fmi2CoSimulation, token, resources,
                            &i->cb, visible ? fmi2True : fmi2False,
                            logging_on ? fmi2True : fmi2False);
    if (i->c2 == NULL) {
        free(i);
        return NULL;
    }
    return i;
}

#define C2(inst) (((Instance3 *)(inst))->c2)
#define ST(x) ((fmi3Status)(x))

/* ------------------------------------------------------------------- instance life */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance inst, fmi3Boolean on, size_t n,
                               const fmi3String categories[]) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2SetDebugLogging(C2(inst), on ? fmi2True : fmi2False, n, categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging_on, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    return make(name, token, resources, visible, logging_on, env, log, 1);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
    fmi3Boolean logging_on, fmi3Boolean event_mode_used, fmi3Boolean early_return_allowed,
    const fmi3ValueReference required[], size_t n_required, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback intermediate_update) {
    (void)early_return_allowed, (void)required, (void)n_required, (void)intermediate_update;
    if (event_mode_used) {
        if (log != NULL)
            log(env, fmi3Error, "logStatusError",
                "fmi3InstantiateCoSimulation: eventModeUsed is true, but this FMU has no "
                "event mode (hasEventMode = false)");
        return NULL;
    }
    return make(name, token, resources, visible, logging_on, env, log, 0);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
    fmi3Boolean logging_on, fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
    fmi3ClockUpdateCallback clock_update, fmi3LockPreemptionCallback lock,
    fmi3UnlockPreemptionCallback unlock) {
    (void)name, (void)token, (void)resources, (void)visible, (void)logging_on;
    (void)clock_update, (void)lock, (void)unlock;
    if (log != NULL)
        log(env, fmi3Error, "logStatusError",
            "fmi3InstantiateScheduledExecution: this FMU has no scheduled-execution interface");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance inst) {
    if (inst == NULL) return;
    fmi2FreeInstance(C2(inst));
    free(inst);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance inst, fmi3Boolean tol_defined,
                                       fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stop_defined, fmi3Float64 stop) {
    if (inst == NULL) return fmi3Error;
    fmi2Status s = fmi2SetupExperiment(C2(inst), tol_defined ? fmi2True : fmi2False, tol, start,
                                       stop_defined ? fmi2True : fmi2False, stop);
    if (s > fmi2Warning) return ST(s);
    ((Instance3 *)inst)->time = start;
    return ST(fmi2EnterInitializationMode(C2(inst)));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance inst) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2ExitInitializationMode(C2(inst)));
}

fmi3Status fmi3EnterEventMode(fmi3Instance inst) {
    if (inst == NULL) return fmi3Error;
    if (!((Instance3 *)inst)->me)
        return unsupported(inst, "fmi3EnterEventMode", "this co-simulation has no event mode");
    return ST(fmi2EnterEventMode(C2(inst)));
}

fmi3Status fmi3Terminate(fmi3Instance inst) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2Terminate(C2(inst)));
}

fmi3Status fmi3Reset(fmi3Instance inst) {
    if (inst == NULL) return fmi3Error;
    ((Instance3 *)inst)->time = 0.0;
    return ST(fmi2Reset(C2(inst)));
}

/* ------------------------------------------------------------------------ variables */
static fmi3Status scalar_count(fmi3Instance inst, const char *call, size_t nvr, size_t nv) {
    if (nvr == nv) return fmi3OK;
    log3((Instance3 *)inst, fmi3Error, "%s: nValues = %zu for %zu value references: every "
         "variable of this FMU is a scalar", call, nv, nvr);
    return fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3GetFloat64", nvr, nv) != fmi3OK)
        return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == FTCF_VR_TIME) {
            values[k] = ((Instance3 *)inst)->time;
            continue;
        }
        fmi2ValueReference v = vr[k];
        fmi2Status s = fmi2GetReal(C2(inst), &v, 1, &values[k]);
        if (s > fmi2Warning) return ST(s);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3SetFloat64", nvr, nv) != fmi3OK)
        return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == FTCF_VR_TIME)
            return unsupported(inst, "fmi3SetFloat64", "time is the independent variable; "
                               "it cannot be set");
        fmi2ValueReference v = vr[k];
        fmi2Status s = fmi2SetReal(C2(inst), &v, 1, &values[k]);
        if (s > fmi2Warning) return ST(s);
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3GetInt32", nvr, nv) != fmi3OK) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference v = vr[k];
        fmi2Integer x;
        fmi2Status s = fmi2GetInteger(C2(inst), &v, 1, &x);
        if (s > fmi2Warning) return ST(s);
        values[k] = (fmi3Int32)x;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3SetInt32", nvr, nv) != fmi3OK) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference v = vr[k];
        fmi2Integer x = values[k];
        fmi2Status s = fmi2SetInteger(C2(inst), &v, 1, &x);
        if (s > fmi2Warning) return ST(s);
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3GetBoolean", nvr, nv) != fmi3OK)
        return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference v = vr[k];
        fmi2Boolean x;
        fmi2Status s = fmi2GetBoolean(C2(inst), &v, 1, &x);
        if (s > fmi2Warning) return ST(s);
        values[k] = x != fmi2False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nv) {
    if (inst == NULL || scalar_count(inst, "fmi3SetBoolean", nvr, nv) != fmi3OK)
        return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference v = vr[k];
        fmi2Boolean x = values[k] ? fmi2True : fmi2False;
        fmi2Status s = fmi2SetBoolean(C2(inst), &v, 1, &x);
        if (s > fmi2Warning) return ST(s);
    }
    return fmi3OK;
}

/* The types this FMU has no variable of: refused, naming the type. */
#define NO_TYPE(NAME, T, CONST)                                                               \
    fmi3Status fmi3Get##NAME(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,    \
                             T values[], size_t nv) {                                         \
        (void)vr, (void)values, (void)nv;                                                     \
        if (nvr == 0) return fmi3OK;                                                          \
        return unsupported(inst, "fmi3Get" #NAME, "this FMU has no " #NAME " variables");     \
    }                                                                                         \
    fmi3Status fmi3Set##NAME(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,    \
                             CONST T values[], size_t nv) {                                   \
        (void)vr, (void)values, (void)nv;                                                     \
        if (nvr == 0) return fmi3OK;                                                          \
        return unsupported(inst, "fmi3Set" #NAME, "this FMU has no " #NAME " variables");     \
    }

NO_TYPE(Float32, fmi3Float32, const)
NO_TYPE(Int8, fmi3Int8, const)
NO_TYPE(UInt8, fmi3UInt8, const)
NO_TYPE(Int16, fmi3Int16, const)
NO_TYPE(UInt16, fmi3UInt16, const)
NO_TYPE(UInt32, fmi3UInt32, const)
NO_TYPE(Int64, fmi3Int64, const)
NO_TYPE(UInt64, fmi3UInt64, const)
NO_TYPE(String, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                         size_t sizes[], fmi3Binary values[], size_t nv) {
    (void)vr, (void)sizes, (void)values, (void)nv;
    if (nvr == 0) return fmi3OK;
    return unsupported(inst, "fmi3GetBinary", "this FMU has no Binary variables");
}

fmi3Status fmi3SetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                         const size_t sizes[], const fmi3Binary values[], size_t nv) {
    (void)vr, (void)sizes, (void)values, (void)nv;
    if (nvr == 0) return fmi3OK;
    return unsupported(inst, "fmi3SetBinary", "this FMU has no Binary variables");
}

fmi3Status fmi3GetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr, (void)values;
    if (nvr == 0) return fmi3OK;
    return unsupported(inst, "fmi3GetClock", "this FMU has no clocks");
}

fmi3Status fmi3SetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr, (void)values;
    if (nvr == 0) return fmi3OK;
    return unsupported(inst, "fmi3SetClock", "this FMU has no clocks");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance inst, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr, (void)n;
    return unsupported(inst, "fmi3GetNumberOfVariableDependencies",
                       "the dependencies are in the modelDescription only");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance inst, fmi3ValueReference dependent,
                                       size_t element_indices[], fmi3ValueReference independents[],
                                       size_t independent_indices[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent, (void)element_indices, (void)independents, (void)independent_indices;
    (void)kinds, (void)n;
    return unsupported(inst, "fmi3GetVariableDependencies",
                       "the dependencies are in the modelDescription only");
}

/* ------------------------------------------------------------------------ FMU state */
fmi3Status fmi3GetFMUState(fmi3Instance inst, fmi3FMUState *state) {
    if (inst == NULL || state == NULL) return fmi3Error;
    State3 *s = (State3 *)*state;
    if (s == NULL) {
        s = (State3 *)calloc(1, sizeof(State3));
        if (s == NULL) return fmi3Error;
    }
    fmi2Status st = fmi2GetFMUstate(C2(inst), &s->s2);
    if (st > fmi2Warning) {
        if (*state == NULL) free(s);
        return ST(st);
    }
    s->time = ((Instance3 *)inst)->time;
    *state = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance inst, fmi3FMUState state) {
    if (inst == NULL || state == NULL) return fmi3Error;
    State3 *s = (State3 *)state;
    fmi2Status st = fmi2SetFMUstate(C2(inst), s->s2);
    if (st <= fmi2Warning) ((Instance3 *)inst)->time = s->time;
    return ST(st);
}

fmi3Status fmi3FreeFMUState(fmi3Instance inst, fmi3FMUState *state) {
    if (inst == NULL || state == NULL) return fmi3Error;
    State3 *s = (State3 *)*state;
    if (s != NULL) {
        fmi2FreeFMUstate(C2(inst), &s->s2);
        free(s);
    }
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance inst, fmi3FMUState state, size_t *size) {
    if (inst == NULL || state == NULL || size == NULL) return fmi3Error;
    size_t n2;
    fmi2Status st = fmi2SerializedFMUstateSize(C2(inst), ((State3 *)state)->s2, &n2);
    if (st > fmi2Warning) return ST(st);
    *size = sizeof(double) + n2;
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance inst, fmi3FMUState state, fmi3Byte data[],
                                 size_t size) {
    if (inst == NULL || state == NULL || data == NULL || size < sizeof(double))
        return fmi3Error;
    State3 *s = (State3 *)state;
    memcpy(data, &s->time, sizeof(double));
    return ST(fmi2SerializeFMUstate(C2(inst), s->s2, (fmi2Byte *)data + sizeof(double),
                                    size - sizeof(double)));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance inst, const fmi3Byte data[], size_t size,
                                   fmi3FMUState *state) {
    if (inst == NULL || data == NULL || state == NULL) return fmi3Error;
    double time;
    if (size < sizeof time) {
        log3((Instance3 *)inst, fmi3Error, "fmi3DeserializeFMUState: refused, nothing "
             "changed: %zu bytes are fewer than a state's header", size);
        return fmi3Error;
    }
    memcpy(&time, data, sizeof time);
    if (!isfinite(time)) {
        log3((Instance3 *)inst, fmi3Error, "fmi3DeserializeFMUState: refused, nothing "
             "changed: the state's time is not finite");
        return fmi3Error;
    }
    State3 *s = (State3 *)*state;
    int fresh = s == NULL;
    if (fresh) {
        s = (State3 *)calloc(1, sizeof(State3));
        if (s == NULL) return fmi3Error;
    }
    fmi2Status st = fmi2DeSerializeFMUstate(C2(inst), (const fmi2Byte *)data + sizeof(double),
                                            size - sizeof(double), &s->s2);
    if (st > fmi2Warning) {
        if (fresh) free(s);
        return ST(st);
    }
    s->time = time;
    *state = s;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance inst, const fmi3ValueReference u[],
                                        size_t nu, const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sens[], size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sens, (void)nsens;
    return unsupported(inst, "fmi3GetDirectionalDerivative",
                       "providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance inst, const fmi3ValueReference u[],
                                    size_t nu, const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
                                    size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sens, (void)nsens;
    return unsupported(inst, "fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance inst) {
    return unsupported(inst, "fmi3EnterConfigurationMode", "this FMU has no structural "
                       "parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance inst) {
    return unsupported(inst, "fmi3ExitConfigurationMode", "this FMU has no structural "
                       "parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)vr, (void)n, (void)intervals, (void)q;
    return unsupported(inst, "fmi3GetIntervalDecimal", "this FMU has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier q[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions, (void)q;
    return unsupported(inst, "fmi3GetIntervalFraction", "this FMU has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)vr, (void)n, (void)shifts;
    return unsupported(inst, "fmi3GetShiftDecimal", "this FMU has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    return unsupported(inst, "fmi3GetShiftFraction", "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr, (void)n, (void)intervals;
    return unsupported(inst, "fmi3SetIntervalDecimal", "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    return unsupported(inst, "fmi3SetIntervalFraction", "this FMU has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)n, (void)shifts;
    return unsupported(inst, "fmi3SetShiftDecimal", "this FMU has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    return unsupported(inst, "fmi3SetShiftFraction", "this FMU has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance inst) {
    return unsupported(inst, "fmi3EvaluateDiscreteStates", "this FMU has no discrete states");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance inst, fmi3Boolean *need_update,
                                    fmi3Boolean *terminate, fmi3Boolean *nominals_changed,
                                    fmi3Boolean *values_changed, fmi3Boolean *next_defined,
                                    fmi3Float64 *next_time) {
    if (inst == NULL || need_update == NULL || terminate == NULL || nominals_changed == NULL ||
        values_changed == NULL || next_defined == NULL || next_time == NULL)
        return fmi3Error;
    if (!((Instance3 *)inst)->me)
        return unsupported(inst, "fmi3UpdateDiscreteStates", "this co-simulation has no "
                           "event mode");
    fmi2EventInfo info;
    fmi2Status s = fmi2NewDiscreteStates(C2(inst), &info);
    if (s > fmi2Warning) return ST(s); /* refused: info was not written, nor are the outputs */
    *need_update = info.newDiscreteStatesNeeded != fmi2False;
    *terminate = info.terminateSimulation != fmi2False;
    *nominals_changed = info.nominalsOfContinuousStatesChanged != fmi2False;
    *values_changed = info.valuesOfContinuousStatesChanged != fmi2False;
    *next_defined = info.nextEventTimeDefined != fmi2False;
    *next_time = info.nextEventTime;
    return ST(s);
}

/* ------------------------------------------------------------------ model exchange */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance inst) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2EnterContinuousTimeMode(C2(inst)));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance inst, fmi3Boolean no_set_prior,
                                       fmi3Boolean *enter_event_mode, fmi3Boolean *terminate) {
    if (inst == NULL || enter_event_mode == NULL || terminate == NULL) return fmi3Error;
    fmi2Boolean e = fmi2False, t = fmi2False;
    fmi2Status s = fmi2CompletedIntegratorStep(C2(inst), no_set_prior ? fmi2True : fmi2False,
                                               &e, &t);
    *enter_event_mode = e != fmi2False;
    *terminate = t != fmi2False;
    return ST(s);
}

fmi3Status fmi3SetTime(fmi3Instance inst, fmi3Float64 time) {
    if (inst == NULL) return fmi3Error;
    fmi2Status s = fmi2SetTime(C2(inst), time);
    if (s <= fmi2Warning) ((Instance3 *)inst)->time = time;
    return ST(s);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance inst, const fmi3Float64 x[], size_t nx) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2SetContinuousStates(C2(inst), x, nx));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance inst, fmi3Float64 dx[], size_t nx) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2GetDerivatives(C2(inst), dx, nx));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance inst, fmi3Float64 z[], size_t nz) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2GetEventIndicators(C2(inst), z, nz));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance inst, fmi3Float64 x[], size_t nx) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2GetContinuousStates(C2(inst), x, nx));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance inst, fmi3Float64 nominals[],
                                             size_t nx) {
    if (inst == NULL) return fmi3Error;
    return ST(fmi2GetNominalsOfContinuousStates(C2(inst), nominals, nx));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance inst, size_t *n) {
    if (inst == NULL || n == NULL) return fmi3Error;
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance inst, size_t *n) {
    if (inst == NULL || n == NULL) return fmi3Error;
    *n = FTCF_NX;
    return fmi3OK;
}

/* ------------------------------------------------------------------- co-simulation */
fmi3Status fmi3EnterStepMode(fmi3Instance inst) {
    return unsupported(inst, "fmi3EnterStepMode", "this co-simulation has no event mode: it "
                       "is in step mode after fmi3ExitInitializationMode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance inst, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 order[], fmi3Float64 values[],
                                    size_t nv) {
    (void)vr, (void)nvr, (void)order, (void)values, (void)nv;
    return unsupported(inst, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3DoStep(fmi3Instance inst, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set_prior,
                      fmi3Boolean *event_handling_needed, fmi3Boolean *terminate,
                      fmi3Boolean *early_return, fmi3Float64 *last_successful_time) {
    if (inst == NULL || event_handling_needed == NULL || terminate == NULL ||
        early_return == NULL || last_successful_time == NULL)
        return fmi3Error;
    fmi2Status s = fmi2DoStep(C2(inst), t, h, no_set_prior ? fmi2True : fmi2False);
    *event_handling_needed = false;
    *early_return = false;
    /* FMI 2.0's status calls answer what FMI 3.0 returns here: after a discarded step the
     * FMU wants to end (until a state is restored) and stayed at its last communication
     * point; a refused call (fmi2Error) left the instance as it was, at t. */
    fmi2Boolean ended = fmi2False;
    fmi2Real last = t;
    if (s <= fmi2Discard) {
        fmi2GetBooleanStatus(C2(inst), fmi2Terminated, &ended);
        fmi2GetRealStatus(C2(inst), fmi2LastSuccessfulTime, &last);
    }
    *terminate = ended != fmi2False;
    *last_successful_time = last;
    if (s <= fmi2Warning) ((Instance3 *)inst)->time = t + h;
    return ST(s);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance inst, fmi3ValueReference clock,
                                      fmi3Float64 time) {
    (void)clock, (void)time;
    return unsupported(inst, "fmi3ActivateModelPartition", "this FMU has no scheduled "
                       "execution");
}
