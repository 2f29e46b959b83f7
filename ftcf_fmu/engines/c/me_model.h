/* A Model Exchange FMU's functions (FMI 2.0, or FMI 3.0 cast back where the signatures
   differ) and SUNDIALS CVODE's, as a table of the libraries fmpy ships: what the ME
   engine's integration (me_driver.c) and the Model Exchange plant stepper
   (me_stepper.c) share. Nothing here links to SUNDIALS or an FMU. */
#ifndef FTCF_ME_MODEL_H
#define FTCF_ME_MODEL_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int (*SetTimeT)(fmi2Component, double);
typedef int (*SetStatesT)(fmi2Component, const double *, size_t);
typedef int (*GetVectorT)(fmi2Component, double *, size_t);
typedef int (*GetRealT)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef int (*SetRealT)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
typedef int (*CompletedT)(fmi2Component, int, int *, int *);
/* FMI 3.0's (a user's plant FMU): the number of values after the values, bool flags */
typedef int (*GetFloat64T)(fmi2Component, const fmi2ValueReference *, size_t, double *, size_t);
typedef int (*SetFloat64T)(fmi2Component, const fmi2ValueReference *, size_t, const double *,
                           size_t);
typedef int (*Completed3T)(fmi2Component, bool, bool *, bool *);

/* SUNDIALS 7 (sunrealtype double, sunindextype int64_t): the functions called here,
   by the names of its headers. */
typedef void *N_Vector;
typedef int (*CVRhsFn)(double t, N_Vector y, N_Vector ydot, void *user_data);
typedef int (*CVRootFn)(double t, N_Vector y, double *gout, void *user_data);
typedef struct {
    int (*SUNContext_Create)(int comm, void **ctx);
    int (*SUNContext_Free)(void **ctx);
    int (*SUNContext_ClearErrHandlers)(void *ctx);
    N_Vector (*N_VMake_Serial)(int64_t length, double *data, void *ctx);
    void (*N_VDestroy)(N_Vector v);
    double *(*N_VGetArrayPointer)(N_Vector v);
    void *(*SUNNonlinSol_FixedPoint)(N_Vector y, int m, void *ctx);
    int (*SUNNonlinSolFree)(void *NLS);
    void *(*CVodeCreate)(int lmm, void *ctx);
    int (*CVodeInit)(void *mem, CVRhsFn f, double t0, N_Vector y0);
    int (*CVodeSVtolerances)(void *mem, double reltol, N_Vector abstol);
    int (*CVodeSetNonlinearSolver)(void *mem, void *NLS);
    int (*CVodeSetUserData)(void *mem, void *user_data);
    int (*CVodeSetMaxNumSteps)(void *mem, long mxsteps);
    int (*CVodeSetStopTime)(void *mem, double tstop);
    int (*CVodeRootInit)(void *mem, int nrtfn, CVRootFn g);
    int (*CVodeSetNoInactiveRootWarn)(void *mem);
    int (*CVode)(void *mem, double tout, N_Vector yout, double *tret, int itask);
    int (*CVodeGetDky)(void *mem, double t, int k, N_Vector dky);
    int (*CVodeGetNumSteps)(void *mem, long *n);
    int (*CVodeGetNumRhsEvals)(void *mem, long *n);
    void (*CVodeFree)(void **mem);
    /* the Model Exchange plant stepper's (me_stepper.c): BDF with Newton's iteration and
       a dense Jacobian by differences, fmpy's CVodeSolver's set-up */
    int (*CVodeReInit)(void *mem, double t0, N_Vector y0);
    void *(*SUNDenseMatrix)(int64_t m, int64_t n, void *ctx);
    void *(*SUNLinSol_Dense)(N_Vector y, void *A, void *ctx);
    int (*CVodeSetLinearSolver)(void *mem, void *LS, void *A);
    void (*SUNMatDestroy)(void *A);
    int (*SUNLinSolFree)(void *LS);
    /* CVODE's warnings (t + h = t, ...) are the run's record, not lines on stderr */
    int (*SUNContext_GetLogger)(void *ctx, void **logger);
    int (*SUNLogger_SetWarningFilename)(void *logger, const char *name);
} cv_api;

/* A SUNDIALS context that prints nothing: its errors are the caller's codes, its
   warnings off. */
static inline int ftcf_quiet_context(const cv_api *cv, void **ctx) {
    void *logger = NULL;
    if (cv->SUNContext_Create(0, ctx) || !*ctx) return 1;
    cv->SUNContext_ClearErrHandlers(*ctx);
    if (!cv->SUNContext_GetLogger(*ctx, &logger) && logger)
        cv->SUNLogger_SetWarningFilename(logger, "");
    return 0;
}

enum { CV_ADAMS = 1, CV_BDF = 2, CV_NORMAL = 1, CV_ONE_STEP = 2 };
enum { CV_TSTOP_RETURN = 1, CV_ROOT_RETURN = 2 };

typedef struct {
    fmi2Component c;
    SetTimeT set_time;
    SetStatesT set_states;
    GetVectorT get_derivatives, get_event_indicators;
    GetRealT get_real;
    SetRealT set_real;
    CompletedT completed;
    int nx;
    int fmi3; /* the functions are FMI 3.0's: get_real, set_real, completed cast back */
} me_model;

static inline int get_real(const me_model *m, const fmi2ValueReference *vr, size_t n, double *v) {
    if (m->fmi3) return ((GetFloat64T)(void (*)(void))m->get_real)(m->c, vr, n, v, n);
    return m->get_real(m->c, vr, n, v);
}

static inline int set_real(const me_model *m, const fmi2ValueReference *vr, size_t n,
                    const double *v) {
    if (m->fmi3) return ((SetFloat64T)(void (*)(void))m->set_real)(m->c, vr, n, v, n);
    return m->set_real(m->c, vr, n, v);
}

static inline int completed(const me_model *m, int *enter, int *terminate) {
    if (m->fmi3) {
        bool e = false, t = false;
        int status = ((Completed3T)(void (*)(void))m->completed)(m->c, true, &e, &t);
        *enter = e;
        *terminate = t;
        return status;
    }
    return m->completed(m->c, 1, enter, terminate);
}

#endif
