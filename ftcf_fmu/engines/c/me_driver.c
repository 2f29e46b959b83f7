/* The Model Exchange engine's integration in C (ftcf_fmu/engines/modelexchange.py):
   the closed loop of three Model Exchange FMUs (reference, controller, plant: FMI 2.0,
   or a user's plant in FMI 3.0, whose functions differ in Get/SetFloat64's number of
   values and CompletedIntegratorStep's bool flags), already instantiated and
   initialized by the engine (fmpy), integrated by SUNDIALS CVODE (the libraries fmpy
   ships; their functions come in a table, cv_api, so this file links to nothing) over
   the FMUs' own function pointers.

   One evaluation of the right-hand side at (t, y) is the Python path's: fmi2SetTime on
   every FMU, the states into the plant and the controller, then the connections (the
   plan's calls, loop.h's ftcf_call_make: made by engines/kernel.py from the closed
   loop's wiring, core/loop.py: the reference's xd, xd_dot and the plant's x into the
   controller, its u, clipped to the loop's u_max, into the plant) and
   fmi2GetDerivatives of both. CVODE runs in its
   one-step mode: after each step a user's plant FMU gets fmi2CompletedIntegratorStep,
   and the samples t_k the step passed are CVODE's interpolant (CVodeGetDky) set into
   the FMUs, every output the co-simulation records read there.

   One call integrates one piece, from (t_start, y) to the first of: the last sample,
   the stop time t_stop (the plant's next time event), a zero of one of the plant's event
   indicators (CVODE's root finding locates it), or a step after which the plant asks
   for event mode. The engine handles the event (the FMU's event iteration) and calls
   again from there: code 6 says where this piece ended. */

/* The monolithic oracle (ftcf_fmu/engines/monolithic.py) is integrated here too, by the
   same CVODE set-up and the same step loop (ftcf_loop_run): its closed loop is one
   generated function instead of three FMUs, rhs(t, y, law_p, p) -> dy
   (compiled/codegen.py, loop_functions: core/loop.py's closed_loop traced), and its
   record of sample k is the state y itself. */

#include "loop.h"
#include "me_model.h"
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    me_model m[3]; /* 0 reference, 1 controller, 2 plant */
    int n, nsig;   /* the plant's order; the controller's recorded outputs (u first) */
    const ftcf_call *calls; /* the connections, in order */
    int n_calls;
    const int *call_model, *call_kind; /* each call's FMU (0, 1, 2) and GET_REAL/SET_REAL */
    int width, col_x, col_ref, col_u;  /* the row: its width; x, xd (xd_dot next), u */
    const fmi2ValueReference *vr_sig;
    int needs_completed, nz; /* a user's plant FMU: completed steps, event indicators */
    double rtol;
    const double *atol; /* per state */
    int steps;
    const double *t; /* the sample times t_0 .. t_steps */
    double t_start, t_stop; /* this piece: from t_start to t_stop (<= t_steps) at most */
} me_problem;

/* What ended a piece: code 0 the last sample; 6 an event at t (index 0 an indicator's
   zero, CVODE's root; 1 the plant asked for event mode after a step; 2 t_stop reached),
   with *k_next the next sample to record and y the state there. What stopped a run:
   code 1 an FMI call (model, call: ME_CALLS, index: the status it returned), 2 a
   non-finite state, 3 CVODE failed (index: its flag), 4 the plant asked to terminate. */
typedef struct {
    int code, model, call, index;
    double t;
} me_failure;

enum { SET_TIME, SET_STATES, GET_DERIVATIVES, GET_REAL, SET_REAL, COMPLETED, INDICATORS };

#define CALL(k, what, expr)                                                              \
    do {                                                                                 \
        int status_ = (expr);                                                            \
        if (status_ > 1) {                                                               \
            fail->code = 1;                                                              \
            fail->index = status_;                                                       \
            fail->model = (k);                                                           \
            fail->call = (what);                                                         \
            fail->t = time;                                                              \
            return 1;                                                                    \
        }                                                                                \
    } while (0)

typedef long long casadi_int;
typedef int (*cfun)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

/* The oracle's closed loop: the generated right-hand side, its work vector and values. */
typedef struct {
    cfun rhs;
    double *w;
    const double *law_p, *p;
} gen_loop;

typedef struct {
    const me_problem *p;
    const cv_api *cv;
    me_failure *fail;
    double *row, *buf_sig, u;
    const gen_loop *gen; /* not NULL: the oracle's loop, not the FMUs */
} me_loop;

/* The states y = [plant's, controller's] into the FMUs at time t. */
static int set_states(me_loop *L, double time, const double *y) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    for (int k = 0; k < 3; ++k) CALL(k, SET_TIME, p->m[k].set_time(p->m[k].c, time));
    const me_model *c = &p->m[1], *pl = &p->m[2];
    CALL(2, SET_STATES, pl->set_states(pl->c, y, (size_t)pl->nx));
    CALL(1, SET_STATES, c->set_states(c->c, y + pl->nx, (size_t)c->nx));
    return 0;
}

/* The connections: the plan's calls over the row (L->u: the u the plant gets). */
static int connect(me_loop *L, double time) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    for (int j = 0; j < p->n_calls; ++j)
        CALL(p->call_model[j], p->call_kind[j], ftcf_call_make(p->calls + j, L->row, 0));
    L->u = L->row[p->col_u];
    return 0;
}

/* At (t, y): the FMUs set and connected; 1 with *fail set where a call failed or a
   state is not finite. */
static int at(me_loop *L, double time, const double *y) {
    int m = L->p->m[1].nx + L->p->m[2].nx;
    for (int i = 0; i < m; ++i) {
        if (!isfinite(y[i])) {
            L->fail->code = 2;
            L->fail->t = time;
            return 1;
        }
    }
    if (L->gen) return 0;
    return set_states(L, time, y) || connect(L, time);
}

/* CVODE's right-hand side; -1 (unrecoverable) after a failure, which *fail names. */
static int rhs(double time, N_Vector yv, N_Vector dyv, void *data) {
    me_loop *L = data;
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    const double *y = L->cv->N_VGetArrayPointer(yv);
    double *dy = L->cv->N_VGetArrayPointer(dyv);
    if (at(L, time, y)) return -1;
    if (L->gen) {
        const double *arg[4] = {&time, y, L->gen->law_p, L->gen->p};
        double *res[1] = {dy};
        return L->gen->rhs(arg, res, NULL, L->gen->w, 0) ? -1 : 0;
    }
    const me_model *c = &p->m[1], *pl = &p->m[2];
    int status = pl->get_derivatives(pl->c, dy, (size_t)pl->nx), who = 2;
    if (status <= 1) {
        status = c->get_derivatives(c->c, dy + pl->nx, (size_t)c->nx);
        who = 1;
    }
    if (status > 1) { /* the CALL macro's record, for the FMU that failed */
        fail->code = 1;
        fail->index = status;
        fail->model = who;
        fail->call = GET_DERIVATIVES;
        fail->t = time;
        return -1;
    }
    return 0;
}

/* CVODE's root function: the plant's event indicators at (t, y). */
static int roots(double time, N_Vector yv, double *g, void *data) {
    me_loop *L = data;
    me_failure *fail = L->fail;
    const me_model *pl = &L->p->m[2];
    if (at(L, time, L->cv->N_VGetArrayPointer(yv))) return -1;
    int status = pl->get_event_indicators(pl->c, g, (size_t)L->p->nz);
    if (status > 1) {
        fail->code = 1;
        fail->index = status;
        fail->model = 2;
        fail->call = INDICATORS;
        fail->t = time;
        return -1;
    }
    return 0;
}

/* The record of sample k at (t_k, y): time, the plant's x, xd, xd_dot, the plant's u,
   then the controller's outputs after u (ncols = 1 + n + 3 + nsig - 1). */
static int record(me_loop *L, int k, const double *y, double *R) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    double time = p->t[k];
    const me_model *c = &p->m[1];
    if (at(L, time, y)) return 1;
    if (L->gen) { /* the oracle's record: the state */
        int m = p->m[1].nx + p->m[2].nx;
        memcpy(R + (size_t)k * m, y, sizeof(double) * m);
        return 0;
    }
    CALL(1, GET_REAL, get_real(c, p->vr_sig, (size_t)p->nsig, L->buf_sig));
    int n = p->n, cols = 1 + n + 3 + p->nsig - 1;
    double *row = R + (size_t)k * cols;
    row[0] = time;
    for (int i = 0; i < n; ++i) row[1 + i] = L->row[p->col_x + i];
    row[1 + n] = L->row[p->col_ref];
    row[2 + n] = L->row[p->col_ref + 1];
    row[3 + n] = L->u;
    for (int i = 1; i < p->nsig; ++i) row[3 + n + i] = L->buf_sig[i];
    return 0;
}

/* After a step to (t, y): fmi2CompletedIntegratorStep where a user's plant needs it.
   Returns 1 with *fail (a failure, or termination: code 4), else 0 with *enter. */
static int step_done(me_loop *L, double time, const double *y, int *enter) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    *enter = 0;
    if (!p->needs_completed) return 0;
    if (at(L, time, y)) return 1;
    int terminate = 0;
    CALL(2, COMPLETED, completed(&p->m[2], enter, &terminate));
    if (terminate) {
        fail->code = 4;
        fail->t = time;
        return 1;
    }
    return 0;
}

/* One piece (the file's comment). y: m doubles, the state at t_start in, at the piece's
   end out; tmp: m doubles; R: (steps + 1) x ncols. Returns 0 (code 0 or 6 in *fail)
   or 1 with *fail. */
static int piece(me_loop *L, void *mem, N_Vector yv, N_Vector tv, double *R, int *k_next,
                 long *n_steps) {
    const me_problem *p = L->p;
    const cv_api *cv = L->cv;
    me_failure *fail = L->fail;
    double *y = cv->N_VGetArrayPointer(yv), *tmp = cv->N_VGetArrayPointer(tv);
    double t_bound = p->t[p->steps], t = p->t_start;
    int k = *k_next;
    while (k <= p->steps && p->t[k] <= t) { /* samples at the start: y itself */
        if (record(L, k, y, R)) return 1;
        ++k;
    }
    if (cv->CVodeSetStopTime(mem, p->t_stop) < 0) return fail->code = 3, 1;
    while (k <= p->steps) {
        double t_ret = t;
        int flag = cv->CVode(mem, p->t_stop, yv, &t_ret, CV_ONE_STEP);
        if (flag < 0) {
            if (!fail->code) {
                fail->code = 3;
                fail->index = flag;
                fail->t = t_ret;
            }
            return 1;
        }
        ++*n_steps;
        for (; k <= p->steps && p->t[k] <= t_ret; ++k) {
            if (cv->CVodeGetDky(mem, p->t[k], 0, tv) < 0) return fail->code = 3, 1;
            if (record(L, k, tmp, R)) return 1;
        }
        t = t_ret;
        int enter = 0;
        if (step_done(L, t, y, &enter)) return 1;
        int event = flag == CV_ROOT_RETURN ? 0 : enter ? 1 : -1;
        if (event < 0 && flag == CV_TSTOP_RETURN && t < t_bound) event = 2;
        if (event >= 0 && k <= p->steps) {
            fail->code = 6;
            fail->index = event;
            fail->t = t;
            break;
        }
    }
    *k_next = k;
    return 0;
}

static int run(const me_problem *p, const gen_loop *gen, const cv_api *cv, double *y,
               double *work, double *R, me_failure *fail, int *k_next, long *n_rhs,
               long *n_steps) {
    int m = p->m[1].nx + p->m[2].nx;
    double *tmp = work, *atol = tmp + m, *row = atol + m, *buf_sig = row + p->width;
    me_loop L = {p, cv, fail, row, buf_sig, 0.0, gen};
    memset(fail, 0, sizeof *fail);
    *n_rhs = 0;
    *n_steps = 0;
    memcpy(atol, p->atol, sizeof(double) * m);
    if (p->steps == 0 || p->t_start >= p->t[p->steps]) { /* nothing to integrate */
        int k = *k_next;
        for (; k <= p->steps; ++k)
            if (record(&L, k, y, R)) return 1;
        *k_next = k;
        return 0;
    }
    void *ctx = NULL, *mem = NULL, *NLS = NULL;
    N_Vector yv = NULL, tv = NULL, av = NULL;
    int status = 1;
    if (ftcf_quiet_context(cv, &ctx)) return fail->code = 3, 1; /* its codes, no prints */
    yv = cv->N_VMake_Serial(m, y, ctx);
    tv = cv->N_VMake_Serial(m, tmp, ctx);
    av = cv->N_VMake_Serial(m, atol, ctx);
    mem = cv->CVodeCreate(CV_ADAMS, ctx);
    /* Adams with fixed-point (functional) iteration, CVODE's non-stiff pairing: no
       Jacobian and no linear solve (Newton's dense factorisation and back-substitution
       were 13% of the oracle's whole process on ex2_case1, docs/decisions.md row 47) */
    if (yv && tv && av && mem) NLS = cv->SUNNonlinSol_FixedPoint(yv, 0, ctx);
    /* the initial state is checked (and the FMUs set to it) before CVODE sees it */
    if (NLS && !at(&L, p->t_start, y) && !cv->CVodeInit(mem, rhs, p->t_start, yv) &&
        !cv->CVodeSVtolerances(mem, p->rtol, av) && !cv->CVodeSetNonlinearSolver(mem, NLS) &&
        !cv->CVodeSetUserData(mem, &L) && !cv->CVodeSetMaxNumSteps(mem, 1000000) &&
        !(p->nz && (cv->CVodeRootInit(mem, p->nz, roots) ||
                    cv->CVodeSetNoInactiveRootWarn(mem)))) {
        status = piece(&L, mem, yv, tv, R, k_next, n_steps);
        cv->CVodeGetNumRhsEvals(mem, n_rhs);
    } else if (!fail->code) {
        fail->code = 3;
        fail->t = p->t_start;
    }
    if (mem) cv->CVodeFree(&mem);
    if (NLS) cv->SUNNonlinSolFree(NLS);
    if (av) cv->N_VDestroy(av);
    if (tv) cv->N_VDestroy(tv);
    if (yv) cv->N_VDestroy(yv);
    cv->SUNContext_Free(&ctx);
    return status;
}

/* Integrates one piece from y (m states at p->t_start) in place; R: (steps + 1) x
   ncols; work: ftcf_me_work doubles. Returns 0 (fail->code 0: the run is done; 6: an
   event, fail->t its time, y the state there, *k_next the next sample), or 1 with
   *fail. *n_rhs and *n_steps count this piece's right-hand sides and steps. */
int ftcf_me_run(const me_problem *p, const cv_api *cv, double *y, double *work, double *R,
                me_failure *fail, int *k_next, long *n_rhs, long *n_steps) {
    return run(p, NULL, cv, y, work, R, fail, k_next, n_rhs, n_steps);
}

/* The oracle's run: ftcf_me_run's with the loop gen instead of the FMUs (p's models
   give only the sizes: m[2].nx the plant's states, m[1].nx the law's; no events), and R
   (steps + 1) x m, the state at every sample. */
int ftcf_loop_run(const me_problem *p, const gen_loop *gen, const cv_api *cv, double *y,
                  double *work, double *R, me_failure *fail, int *k_next, long *n_rhs,
                  long *n_steps) {
    return run(p, gen, cv, y, work, R, fail, k_next, n_rhs, n_steps);
}

/* The work vector's length in doubles for m states, a row of width and nsig recorded
   outputs. */
size_t ftcf_me_work(int m, int width, int nsig) {
    return (size_t)2 * m + (size_t)width + (size_t)nsig;
}
