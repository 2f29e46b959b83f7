/* A Model Exchange plant FMU (FMI 2.0 or 3.0) stepped between communication points in
   C, over its own function pointers, behind FMI 2.0 co-simulation calls: every loop that
   drives a co-simulation plant FMU through its functions (the kernel, kernel.c, for the
   sampled engine and the master, and its Python loop through ctypes) drives it with
   ftcf_me_do_step / ftcf_me_get_real / ftcf_me_set_real and this struct as the component.
   ftcf_fmu/engines/me_slave.py has loaded, instantiated and initialized the FMU (fmpy),
   run its first event iteration and entered continuous-time mode; it describes the
   method there (module docstring) and keeps the Python rendering of this file for a
   machine without a C compiler, the same calls in the same order.

   Over each doStep(t, h) the inputs are held (set at t, as a co-simulation FMU's are):

   rk4    the classical Runge-Kutta method, core/loop.py's rk4_step generated per component
          (the same operations in the same order: compiled with -ffp-contract=off),
          substeps fixed steps; a state event inside a step located by bisection on the
          step's length.
   cvode  SUNDIALS CVODE as fmpy's CVodeSolver sets it up (BDF, Newton with a dense
          Jacobian by differences, at most 500 steps per piece, atol per state),
          re-initialised at t (the held input jumped there), its root finding locating
          state events.

   Either way a time event ends a piece at its time; at an event the FMU goes through
   event mode and its event iteration (at most max_iterations updates), and the states
   are read again; CompletedIntegratorStep is called after every piece where the FMU
   needs it. A failure ends the step with status 3 and its record (reason, call, status,
   time), which me_slave.py turns into the message naming the FMU, the call and the
   time. */

#include "me_model.h"
#include <math.h>
#include <string.h>

typedef int (*EnterT)(fmi2Component);
typedef struct {
    int needed, terminate, nominals_changed, values_changed, next_defined;
    double next;
} fmi2EventInfo;
typedef int (*NewDiscrete2T)(fmi2Component, fmi2EventInfo *);
typedef int (*Update3T)(fmi2Component, bool *, bool *, bool *, bool *, bool *, double *);

/* reason: what ended a step (0: nothing) */
enum { FAILED_CALL = 1, NON_FINITE, CVODE_FAILED, TERMINATE_STEP, TERMINATE_EVENT,
       NOT_CONVERGED, TIME_EVENT_LOOP };
/* call: the FMU function that failed (me_slave.py, STEPPER_CALLS) */
enum { C_SET_TIME, C_SET_X, C_GET_X, C_GET_DX, C_GET_Z, C_COMPLETED, C_ENTER_EVENT, C_UPDATE,
       C_ENTER_CT };

typedef struct {
    me_model m;                       /* the FMU's component and functions, nx, fmi3 */
    GetVectorT get_states;            /* fmi2GetContinuousStates */
    void *enter_event, *update, *enter_ct; /* EnterEventMode, New/UpdateDiscreteStates,
                                              EnterContinuousTimeMode */
    int nz, needs_completed, rk4, substeps, max_iterations;
    double rtol, atol;
    const cv_api *cv;                 /* NULL for rk4 */
    double *x;                        /* nx: the states after the last step */
    double *work;                     /* ftcf_me_stepper_work(nx, nz) doubles */
    double time, next_event, last_event;
    int has_next;
    long events;                      /* state and time events handled */
    void *ctx, *mem, *A, *LS;         /* CVODE's */
    N_Vector xv, av;
    int reason, call, status, flag;   /* the failure */
    double t_fail;
} ftcf_me_stepper;

static int fail(ftcf_me_stepper *S, int reason, int call, int status, double t) {
    if (!S->reason) { /* the first failure is the cause */
        S->reason = reason;
        S->call = call;
        S->status = status;
        S->t_fail = t;
    }
    return 1;
}

#define TRY(S, call, t, expr)                                                            \
    do {                                                                                 \
        int status_ = (expr);                                                            \
        if (status_ > 1) return fail((S), FAILED_CALL, (call), status_, (t));            \
    } while (0)

static double tol_at(double t) { return 1e-12 * (1.0 + fabs(t)); }

/* The FMU at time t and states x. */
static int put(ftcf_me_stepper *S, double t, const double *x) {
    TRY(S, C_SET_TIME, t, S->m.set_time(S->m.c, t));
    TRY(S, C_SET_X, t, S->m.set_states(S->m.c, x, (size_t)S->m.nx));
    return 0;
}

static int derivatives(ftcf_me_stepper *S, double t, const double *x, double *dx) {
    if (put(S, t, x)) return 1;
    TRY(S, C_GET_DX, t, S->m.get_derivatives(S->m.c, dx, (size_t)S->m.nx));
    return 0;
}

static int indicators_at(ftcf_me_stepper *S, double t, const double *x, double *z) {
    if (put(S, t, x)) return 1;
    TRY(S, C_GET_Z, t, S->m.get_event_indicators(S->m.c, z, (size_t)S->nz));
    return 0;
}

static int read_states(ftcf_me_stepper *S, double t) {
    TRY(S, C_GET_X, t, S->get_states(S->m.c, S->x, (size_t)S->m.nx));
    return 0;
}

/* core/loop.py's rk4_step on one component, generated from it (codegen.py,
   rk4_parts_function; compiled into this library): (t, x, dt, k[4]) -> the times and
   the component of stages 2 to 4, and the step's result. */
typedef long long casadi_int;
int ftcf_me_rk4_parts(const double **arg, double **res, casadi_int *iw, double *w, int mem);

/* One RK4 step of the FMU's derivatives from (t, x) over dt into out, stage by stage:
   the stage's derivative from the FMU, the next stage's point from the generated step. */
static int rk4(ftcf_me_stepper *S, double t, const double *x, double dt, double *out) {
    int nx = S->m.nx;
    double *k = S->work + 3 * nx, *y = k + 4 * nx; /* k: stage s of component i at 4 i + s */
    double *dx = y + nx, tj = t;
    for (int stage = 0; stage < 4; ++stage) {
        if (derivatives(S, tj, stage ? y : x, dx)) return 1;
        for (int i = 0; i < nx; ++i) k[4 * i + stage] = dx[i];
        for (int i = 0; i < nx; ++i) {
            double ts[3], xs[3], x1;
            const double *arg[4] = {&t, x + i, &dt, k + 4 * i};
            double *res[3] = {ts, xs, &x1};
            ftcf_me_rk4_parts(arg, res, NULL, NULL, 0);
            if (stage < 3) {
                y[i] = xs[stage];
                tj = ts[stage];
            } else {
                out[i] = x1;
            }
        }
    }
    return 0;
}

static int crossed(const double *z0, const double *z1, int nz) {
    for (int i = 0; i < nz; ++i)
        if ((z0[i] > 0) != (z1[i] > 0)) return 1;
    return 0;
}

/* CVODE re-initialised at t from the FMU's states (the held input jumped there). */
static int reset(ftcf_me_stepper *S, double t) {
    const cv_api *cv = S->cv;
    double *cx = cv->N_VGetArrayPointer(S->xv), *at = cv->N_VGetArrayPointer(S->av);
    TRY(S, C_GET_X, t, S->get_states(S->m.c, cx, (size_t)S->m.nx));
    for (int i = 0; i < S->m.nx; ++i) at[i] = S->atol / S->rtol * S->rtol; /* fmpy's */
    int flag = cv->CVodeReInit(S->mem, t, S->xv);
    if (flag < 0) return S->flag = flag, fail(S, CVODE_FAILED, 0, 0, t);
    return 0;
}

/* The event iteration at t (event or initialization mode): keeps the next time event. */
static int iterate(ftcf_me_stepper *S, double t) {
    for (int i = 0; i < S->max_iterations; ++i) {
        int needed, terminate, defined;
        double next;
        if (S->m.fmi3) {
            bool nd = false, te = false, nc = false, vc = false, df = false;
            next = 0.0;
            TRY(S, C_UPDATE, t, ((Update3T)S->update)(S->m.c, &nd, &te, &nc, &vc, &df, &next));
            needed = nd, terminate = te, defined = df;
        } else {
            fmi2EventInfo info = {0, 0, 0, 0, 0, 0.0};
            TRY(S, C_UPDATE, t, ((NewDiscrete2T)S->update)(S->m.c, &info));
            needed = info.needed, terminate = info.terminate, defined = info.next_defined;
            next = info.next;
        }
        if (terminate) return fail(S, TERMINATE_EVENT, C_UPDATE, 0, t);
        if (!needed) {
            S->has_next = defined;
            S->next_event = next;
            return 0;
        }
    }
    return fail(S, NOT_CONVERGED, C_UPDATE, 0, t);
}

/* Event mode at t: the event iteration, continuous-time mode, the states read again. */
static int event(ftcf_me_stepper *S, double t) {
    S->events += 1;
    S->last_event = t;
    TRY(S, C_ENTER_EVENT, t, ((EnterT)S->enter_event)(S->m.c));
    if (iterate(S, t)) return 1;
    TRY(S, C_ENTER_CT, t, ((EnterT)S->enter_ct)(S->m.c));
    S->time = t;
    if (read_states(S, t)) return 1;
    return S->cv ? reset(S, t) : 0;
}

/* The time events due at t before a piece starts; one asked for again and again at t
   is an error. */
static int time_events_due(ftcf_me_stepper *S, double t) {
    for (int i = 0; i < S->max_iterations; ++i) {
        if (!S->has_next || S->next_event > t + tol_at(t)) return 0;
        if (event(S, t)) return 1;
    }
    return fail(S, TIME_EVENT_LOOP, C_UPDATE, 0, t);
}

/* Where the next piece ends: t_end, or an earlier time event (*timed). */
static double piece_end(const ftcf_me_stepper *S, double t_end, int *timed) {
    *timed = S->has_next && S->next_event <= t_end + tol_at(t_end);
    return *timed ? fmin(S->next_event, t_end) : t_end;
}

/* CompletedIntegratorStep where the FMU needs it: *enter (termination is a failure). */
static int step_completed(ftcf_me_stepper *S, double t, int *enter) {
    *enter = 0;
    if (!S->needs_completed) return 0;
    int terminate = 0;
    TRY(S, C_COMPLETED, t, completed(&S->m, enter, &terminate));
    return terminate ? fail(S, TERMINATE_STEP, C_COMPLETED, 0, t) : 0;
}

/* After a piece ends at t: an event where one is due or the FMU asks for it. */
static int piece_done(ftcf_me_stepper *S, double t, int event_due) {
    int enter;
    if (step_completed(S, t, &enter)) return 1;
    return (enter || event_due) ? event(S, t) : 0;
}

/* The first sign change of an indicator in (t, *b]: *b just after it, x_out there. */
static int locate(ftcf_me_stepper *S, double t, const double *x, double *b, const double *z0,
                  double *x_out) {
    int nx = S->m.nx;
    double *x_mid = S->work + 10 * nx, *zm = x_mid + nx + 2 * S->nz;
    double lo = 0.0, hi = *b - t;
    if (rk4(S, t, x, hi, x_out)) return 1;
    while (hi - lo > tol_at(t)) {
        double mid = (lo + hi) / 2;
        if (rk4(S, t, x, mid, x_mid) || indicators_at(S, t + mid, x_mid, zm)) return 1;
        if (crossed(z0, zm, S->nz)) {
            hi = mid;
            memcpy(x_out, x_mid, sizeof(double) * nx);
        } else {
            lo = mid;
        }
    }
    *b = t + hi;
    return 0;
}

static int advance_rk4(ftcf_me_stepper *S, double t, double t_end, double dt) {
    int nx = S->m.nx;
    double *x_new = S->work + 2 * nx, *z0 = S->work + 11 * nx, *z1 = z0 + S->nz;
    double tol = tol_at(t_end);
    while (t < t_end - tol) {
        if (time_events_due(S, t)) return 1;
        int timed;
        double stop = piece_end(S, t_end, &timed);
        double b = fmin(t + dt, stop);
        if (stop - b < tol) b = stop; /* no sliver of a step before the piece's end */
        if (rk4(S, t, S->x, b - t, x_new)) return 1;
        int found = 0;
        if (S->nz) {
            if (indicators_at(S, t, S->x, z0) || indicators_at(S, b, x_new, z1)) return 1;
            if (crossed(z0, z1, S->nz)) {
                if (locate(S, t, S->x, &b, z0, x_new)) return 1;
                found = 1;
            }
        }
        if (put(S, b, x_new)) return 1;
        S->time = t = b;
        memcpy(S->x, x_new, sizeof(double) * nx);
        if (piece_done(S, t, found || (timed && fabs(t - stop) <= tol))) return 1;
    }
    return 0;
}

static int advance_cvode(ftcf_me_stepper *S, double t, double t_end) {
    const cv_api *cv = S->cv;
    double *cx = cv->N_VGetArrayPointer(S->xv), tol = tol_at(t_end);
    if (reset(S, t)) return 1;
    while (t < t_end - tol) {
        if (time_events_due(S, t)) return 1;
        int timed;
        double stop = piece_end(S, t_end, &timed), t_ret = t;
        /* cx holds the FMU's states: reset read them, and a piece ends by setting them */
        int flag = cv->CVode(S->mem, stop, S->xv, &t_ret, CV_NORMAL);
        TRY(S, C_SET_X, t_ret, S->m.set_states(S->m.c, cx, (size_t)S->m.nx));
        if (S->reason) return 1; /* a call inside CVODE's functions failed */
        if (flag < 0) return S->flag = flag, fail(S, CVODE_FAILED, 0, 0, t);
        t = t_ret;
        TRY(S, C_SET_TIME, t, S->m.set_time(S->m.c, t));
        S->time = t;
        if (read_states(S, t)) return 1;
        for (int i = 0; i < S->m.nx; ++i)
            if (!isfinite(S->x[i])) return fail(S, NON_FINITE, 0, 0, t);
        if (piece_done(S, t, flag > 0 || (timed && fabs(t - stop) <= tol))) return 1;
    }
    return 0;
}

/* CVODE's right-hand side and root function: -1 (unrecoverable) after a failed call. */
static int cv_rhs(double t, N_Vector yv, N_Vector dyv, void *data) {
    ftcf_me_stepper *S = data;
    const double *y = S->cv->N_VGetArrayPointer(yv);
    return derivatives(S, t, y, S->cv->N_VGetArrayPointer(dyv)) ? -1 : 0;
}

static int cv_roots(double t, N_Vector yv, double *g, void *data) {
    ftcf_me_stepper *S = data;
    return indicators_at(S, t, S->cv->N_VGetArrayPointer(yv), g) ? -1 : 0;
}

/* The work vector's length in doubles for nx states and nz event indicators. */
size_t ftcf_me_stepper_work(int nx, int nz) { return (size_t)11 * nx + (size_t)3 * nz; }

void ftcf_me_stepper_free(ftcf_me_stepper *S) {
    const cv_api *cv = S->cv;
    if (!cv) return;
    if (S->mem) cv->CVodeFree(&S->mem);
    if (S->LS) cv->SUNLinSolFree(S->LS);
    if (S->A) cv->SUNMatDestroy(S->A);
    if (S->av) cv->N_VDestroy(S->av);
    if (S->xv) cv->N_VDestroy(S->xv);
    if (S->ctx) cv->SUNContext_Free(&S->ctx);
    S->mem = S->LS = S->A = S->xv = S->av = S->ctx = NULL;
}

/* Ready for the first doStep at S->time (continuous-time mode, the next time event in
   has_next/next_event): the states read, CVODE set up. 0, or 1 with the failure. */
int ftcf_me_stepper_init(ftcf_me_stepper *S) {
    int nx = S->m.nx;
    double t = S->time;
    S->reason = 0;
    if (read_states(S, t)) return 1;
    if (S->rk4) return 0;
    const cv_api *cv = S->cv;
    double *cx = S->work, *at = S->work + nx;
    if (ftcf_quiet_context(cv, &S->ctx)) return fail(S, CVODE_FAILED, 0, 0, t);
    memcpy(cx, S->x, sizeof(double) * nx);
    for (int i = 0; i < nx; ++i) at[i] = S->atol / S->rtol * S->rtol;
    S->xv = cv->N_VMake_Serial(nx, cx, S->ctx);
    S->av = cv->N_VMake_Serial(nx, at, S->ctx);
    S->mem = cv->CVodeCreate(CV_BDF, S->ctx);
    if (S->xv && S->av && S->mem) S->A = cv->SUNDenseMatrix(nx, nx, S->ctx);
    if (S->A) S->LS = cv->SUNLinSol_Dense(S->xv, S->A, S->ctx);
    if (!S->LS || cv->CVodeInit(S->mem, cv_rhs, t, S->xv) ||
        cv->CVodeSVtolerances(S->mem, S->rtol, S->av) || cv->CVodeSetUserData(S->mem, S) ||
        cv->CVodeRootInit(S->mem, S->nz, cv_roots) ||
        cv->CVodeSetLinearSolver(S->mem, S->LS, S->A) || cv->CVodeSetMaxNumSteps(S->mem, 500) ||
        cv->CVodeSetNoInactiveRootWarn(S->mem)) {
        ftcf_me_stepper_free(S);
        return fail(S, CVODE_FAILED, 0, 0, t);
    }
    return 0;
}

/* After the states were set from outside (the probe): read them again at t, CVODE
   re-initialised there. */
int ftcf_me_stepper_sync(ftcf_me_stepper *S, double t) {
    S->reason = 0;
    S->time = t;
    if (read_states(S, t)) return 1;
    return S->cv ? reset(S, t) : 0;
}

/* fmi2DoStep's signature, S the component: integrate over [t, t + h] with the inputs
   held; 0, or 3 with the failure's record. */
int ftcf_me_do_step(ftcf_me_stepper *S, double t, double h, int no_set) {
    (void)no_set;
    S->reason = 0;
    int failed = S->rk4 ? advance_rk4(S, t, t + h, h / S->substeps)
                        : advance_cvode(S, t, t + h);
    return failed ? 3 : 0;
}

/* fmi2GetReal's and fmi2SetReal's signatures, S the component. */
int ftcf_me_get_real(ftcf_me_stepper *S, const unsigned *vr, size_t n, double *v) {
    return get_real(&S->m, vr, n, v);
}

int ftcf_me_set_real(ftcf_me_stepper *S, const unsigned *vr, size_t n, const double *v) {
    return set_real(&S->m, vr, n, v);
}
