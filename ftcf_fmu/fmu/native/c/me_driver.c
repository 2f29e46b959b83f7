/* The Model Exchange engine's integration as one C call (ftcf_fmu/engines/
   modelexchange.py): the closed loop of three Model Exchange FMUs (reference,
   controller, plant: FMI 2.0, or a user's plant in FMI 3.0, whose functions differ in
   Get/SetFloat64's number of values and CompletedIntegratorStep's bool flags),
   already instantiated and initialized by the engine (fmpy), driven
   here through their own function pointers with the Dormand-Prince 5(4) pair, step for
   step scipy's solve_ivp(method="RK45") with t_eval: its initial step, error norm,
   step-size control and dense output, so the Python callback path stays the
   cross-check (tests/test_modelexchange.py compares the two).

   One evaluation of the right-hand side at (t, y) is the Python path's: fmi2SetTime on
   every FMU, the states into the plant and the controller, then the connections (the
   reference's xd, xd_dot and the plant's x into the controller, its u, clipped to the
   loop's u_max, into the plant) and fmi2GetDerivatives of both. After every accepted
   step (and at t0) a user's plant FMU gets fmi2CompletedIntegratorStep and its event
   indicators are compared with the last step's. At every sample time the states are
   set to the dense output and every output the co-simulation records is read.

   No allocation: the caller passes the work vector (ftcf_me_work doubles). */

#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <string.h>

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

static int get_real(const me_model *m, const fmi2ValueReference *vr, size_t n, double *v) {
    if (m->fmi3) return ((GetFloat64T)(void (*)(void))m->get_real)(m->c, vr, n, v, n);
    return m->get_real(m->c, vr, n, v);
}

static int set_real(const me_model *m, const fmi2ValueReference *vr, size_t n,
                    const double *v) {
    if (m->fmi3) return ((SetFloat64T)(void (*)(void))m->set_real)(m->c, vr, n, v, n);
    return m->set_real(m->c, vr, n, v);
}

static int completed(const me_model *m, int *enter, int *terminate) {
    if (m->fmi3) {
        bool e = false, t = false;
        int status = ((Completed3T)(void (*)(void))m->completed)(m->c, true, &e, &t);
        *enter = e;
        *terminate = t;
        return status;
    }
    return m->completed(m->c, 1, enter, terminate);
}

typedef struct {
    me_model m[3]; /* 0 reference, 1 controller, 2 plant */
    int n, nsig;   /* the plant's order; the controller's recorded outputs (u first) */
    const fmi2ValueReference *vr_ref, *vr_px, *vr_cin, *vr_u, *vr_pu, *vr_sig;
    int clip;
    double u_max;
    int hook, needs_completed, nz; /* a user's plant FMU: completed steps, indicators */
    double rtol;
    const double *atol; /* per state */
    int steps;
    const double *t; /* the sample times t_0 .. t_steps */
} me_problem;

/* What stopped a run: code 1 an FMI call (model, call: ME_CALLS in compiled.py, index:
   the status it returned),
   2 a non-finite state, 3 a step below the spacing of doubles, 4 the plant asked for
   event mode (index 0) or termination (1), 5 its event indicator index changed sign. */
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

typedef struct {
    const me_problem *p;
    me_failure *fail;
    double buf_ref[2], *buf_px, *buf_cin, *buf_sig, u;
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

/* The connections: reference and plant outputs into the controller, its u into the
   plant (L->u: clipped). */
static int connect(me_loop *L, double time) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    const me_model *r = &p->m[0], *c = &p->m[1], *pl = &p->m[2];
    int n = p->n;
    CALL(0, GET_REAL, get_real(r, p->vr_ref, 2, L->buf_ref));
    CALL(2, GET_REAL, get_real(pl, p->vr_px, (size_t)n, L->buf_px));
    for (int i = 0; i < n; ++i) L->buf_cin[i] = L->buf_px[i];
    L->buf_cin[n] = L->buf_ref[0];
    L->buf_cin[n + 1] = L->buf_ref[1];
    CALL(1, SET_REAL, set_real(c, p->vr_cin, (size_t)n + 2, L->buf_cin));
    double u;
    CALL(1, GET_REAL, get_real(c, p->vr_u, 1, &u));
    if (p->clip) u = fmin(fmax(u, -p->u_max), p->u_max);
    L->u = u;
    CALL(2, SET_REAL, set_real(pl, p->vr_pu, 1, &u));
    return 0;
}

static int rhs(me_loop *L, double time, const double *y, double *dy) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    int m = p->m[1].nx + p->m[2].nx;
    for (int i = 0; i < m; ++i) {
        if (!isfinite(y[i])) {
            fail->code = 2;
            fail->t = time;
            return 1;
        }
    }
    if (set_states(L, time, y) || connect(L, time)) return 1;
    const me_model *c = &p->m[1], *pl = &p->m[2];
    CALL(2, GET_DERIVATIVES, pl->get_derivatives(pl->c, dy, (size_t)pl->nx));
    CALL(1, GET_DERIVATIVES, c->get_derivatives(c->c, dy + pl->nx, (size_t)c->nx));
    return 0;
}

/* After an accepted step (and at t0): what FMI 2.0 asks of an integrator for a user's
   plant FMU. signs: the last indicators' signs (have: whether there are any yet). */
static int hook(me_loop *L, double time, const double *y, double *z, int *signs, int *have) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    const me_model *pl = &p->m[2];
    if (set_states(L, time, y) || connect(L, time)) return 1;
    if (p->needs_completed) {
        int enter = 0, terminate = 0;
        CALL(2, COMPLETED, completed(pl, &enter, &terminate));
        if (enter || terminate) {
            fail->code = 4;
            fail->index = enter ? 0 : 1;
            fail->t = time;
            return 1;
        }
    }
    if (p->nz) {
        CALL(2, INDICATORS, pl->get_event_indicators(pl->c, z, (size_t)p->nz));
        for (int i = 0; i < p->nz; ++i) {
            int s = z[i] > 0;
            if (*have && s != signs[i]) {
                fail->code = 5;
                fail->index = i;
                fail->t = time;
                return 1;
            }
            signs[i] = s;
        }
        *have = 1;
    }
    return 0;
}

/* scipy.integrate._ivp.common.norm: the RMS norm of x / scale. */
static double rms(const double *x, const double *scale, int m) {
    double s = 0.0;
    for (int i = 0; i < m; ++i) {
        double v = x[i] / scale[i];
        s += v * v;
    }
    return sqrt(s) / sqrt((double)m);
}

/* scipy's RK45 tableau (Dormand and Prince; dense output with Shampine's c6). */
static const double C[6] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};
static const double A[6][5] = {
    {0, 0, 0, 0, 0},
    {1.0 / 5, 0, 0, 0, 0},
    {3.0 / 40, 9.0 / 40, 0, 0, 0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}};
static const double Bw[6] = {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784,
                             11.0 / 84};
static const double E[7] = {-71.0 / 57600, 0, 71.0 / 16695, -71.0 / 1920,
                            17253.0 / 339200, -22.0 / 525, 1.0 / 40};
static const double P[7][4] = {
    {1, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608,
     -12715105075.0 / 11282082432},
    {0, 0, 0, 0},
    {0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933,
     87487479700.0 / 32700410799},
    {0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304,
     -10690763975.0 / 1880347072},
    {0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408,
     701980252875.0 / 199316789632},
    {0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
    {0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423}};

/* The record of sample k at (t_k, y): time, the plant's x, xd, xd_dot, the plant's u,
   then the controller's outputs after u (ncols = 1 + n + 3 + nsig - 1). */
static int record(me_loop *L, int k, const double *y, double *R) {
    const me_problem *p = L->p;
    me_failure *fail = L->fail;
    double time = p->t[k];
    const me_model *c = &p->m[1];
    if (set_states(L, time, y) || connect(L, time)) return 1;
    CALL(1, GET_REAL, get_real(c, p->vr_sig, (size_t)p->nsig, L->buf_sig));
    int n = p->n, cols = 1 + n + 3 + p->nsig - 1;
    double *row = R + (size_t)k * cols;
    row[0] = time;
    for (int i = 0; i < n; ++i) row[1 + i] = L->buf_px[i];
    row[1 + n] = L->buf_ref[0];
    row[2 + n] = L->buf_ref[1];
    row[3 + n] = L->u;
    for (int i = 1; i < p->nsig; ++i) row[3 + n + i] = L->buf_sig[i];
    return 0;
}

/* Integrates from y0 at t[0] to t[steps]; R: (steps + 1) x ncols. Returns 0, or 1 with
   *fail. *n_rhs: right-hand-side evaluations, *n_steps: accepted steps. */
int ftcf_me_run(const me_problem *p, const double *y0, double *work, double *R,
                me_failure *fail, long *n_rhs, long *n_steps) {
    int m = p->m[1].nx + p->m[2].nx, n = p->n;
    double *y = work, *y_new = y + m, *f = y_new + m, *K = f + m; /* K: 7 x m */
    double *tmp = K + 7 * m, *scale = tmp + m, *err = scale + m, *Q = err + m; /* Q: m x 4 */
    double *buf_px = Q + 4 * m, *buf_cin = buf_px + n, *buf_sig = buf_cin + n + 2;
    double *z = buf_sig + p->nsig;
    int *signs = (int *)(z + (p->nz > 0 ? p->nz : 1)), have = 0;
    me_loop L = {p, fail, {0.0, 0.0}, buf_px, buf_cin, buf_sig, 0.0};
    double t0 = p->t[0], t_bound = p->t[p->steps], t = t0;
    memset(fail, 0, sizeof *fail);
    *n_rhs = 0;
    *n_steps = 0;
    memcpy(y, y0, sizeof(double) * m);
    if (rhs(&L, t, y, f)) return 1;
    ++*n_rhs;
    /* select_initial_step (scipy.integrate._ivp.common), order 4 */
    double h_abs = 0.0;
    if (t_bound != t0) {
        double interval = fabs(t_bound - t0);
        for (int i = 0; i < m; ++i) scale[i] = p->atol[i] + fabs(y[i]) * p->rtol;
        double d0 = rms(y, scale, m), d1 = rms(f, scale, m), h0;
        h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        if (h0 > interval) h0 = interval;
        for (int i = 0; i < m; ++i) tmp[i] = y[i] + h0 * f[i];
        if (rhs(&L, t0 + h0, tmp, K)) return 1;
        ++*n_rhs;
        for (int i = 0; i < m; ++i) err[i] = K[i] - f[i];
        double d2 = rms(err, scale, m) / h0, h1;
        if (d1 <= 1e-15 && d2 <= 1e-15)
            h1 = fmax(1e-6, h0 * 1e-3);
        else
            h1 = pow(0.01 / fmax(d1, d2), 1.0 / 5.0);
        h_abs = fmin(fmin(100 * h0, h1), interval);
    }
    if (p->hook && hook(&L, t, y, z, signs, &have)) return 1;
    if (p->steps == 0) return record(&L, 0, y, R); /* one sample: no step to take */
    int k_eval = 0; /* the next sample to record */
    while (t < t_bound) {
        double min_step = 10 * fabs(nextafter(t, INFINITY) - t), h = 0.0, t_new = t;
        int accepted = 0, rejected = 0;
        while (!accepted) {
            if (h_abs < min_step) {
                fail->code = 3;
                fail->t = t;
                return 1;
            }
            t_new = t + h_abs;
            if (t_new - t_bound > 0) t_new = t_bound;
            h = t_new - t;
            h_abs = fabs(h);
            /* rk_step */
            memcpy(K, f, sizeof(double) * m);
            for (int s = 1; s < 6; ++s) {
                for (int i = 0; i < m; ++i) {
                    double dy = 0.0;
                    for (int j = 0; j < s; ++j) dy += K[j * m + i] * A[s][j];
                    tmp[i] = y[i] + dy * h;
                }
                if (rhs(&L, t + C[s] * h, tmp, K + s * m)) return 1;
                ++*n_rhs;
            }
            for (int i = 0; i < m; ++i) {
                double dy = 0.0;
                for (int j = 0; j < 6; ++j) dy += K[j * m + i] * Bw[j];
                y_new[i] = y[i] + h * dy;
            }
            if (rhs(&L, t + h, y_new, K + 6 * m)) return 1;
            ++*n_rhs;
            for (int i = 0; i < m; ++i) {
                double e = 0.0;
                for (int j = 0; j < 7; ++j) e += K[j * m + i] * E[j];
                err[i] = e * h;
                scale[i] = p->atol[i] + fmax(fabs(y[i]), fabs(y_new[i])) * p->rtol;
            }
            double norm = rms(err, scale, m);
            if (norm < 1) {
                double factor = norm == 0 ? 10.0 : fmin(10.0, 0.9 * pow(norm, -1.0 / 5.0));
                if (rejected) factor = fmin(1.0, factor);
                h_abs *= factor;
                accepted = 1;
            } else {
                h_abs *= fmax(0.2, 0.9 * pow(norm, -1.0 / 5.0));
                rejected = 1;
            }
        }
        ++*n_steps;
        /* the dense output of this step: Q = K^T P */
        for (int i = 0; i < m; ++i) {
            for (int c = 0; c < 4; ++c) {
                double q = 0.0;
                for (int j = 0; j < 7; ++j) q += K[j * m + i] * P[j][c];
                Q[i * 4 + c] = q;
            }
        }
        double t_old = t;
        /* y_old stays in y until the samples in [t_old, t_new] are recorded */
        memcpy(f, K + 6 * m, sizeof(double) * m);
        if (p->hook && hook(&L, t_new, y_new, z, signs, &have)) return 1;
        while (k_eval <= p->steps && p->t[k_eval] <= t_new) {
            double x = (p->t[k_eval] - t_old) / h, pw[4];
            pw[0] = x;
            for (int c = 1; c < 4; ++c) pw[c] = pw[c - 1] * x;
            for (int i = 0; i < m; ++i) {
                double s = 0.0;
                for (int c = 0; c < 4; ++c) s += Q[i * 4 + c] * pw[c];
                tmp[i] = h * s + y[i];
            }
            if (record(&L, k_eval, tmp, R)) return 1;
            ++k_eval;
        }
        memcpy(y, y_new, sizeof(double) * m);
        t = t_new;
    }
    return 0;
}

/* The work vector's length in doubles for m states, order n, nsig recorded outputs and
   nz event indicators (the indicator signs are ints stored after the doubles). */
size_t ftcf_me_work(int m, int n, int nsig, int nz) {
    size_t nzd = nz > 0 ? (size_t)nz : 1;
    return (size_t)17 * m + (size_t)2 * n + 2 + (size_t)nsig + nzd + nzd;
}
