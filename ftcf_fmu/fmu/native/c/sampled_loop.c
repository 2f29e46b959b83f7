/* The sampled engine's loop as one C call (ftcf_fmu/engines/sampled.py, _run), and
   the batch path's fixed-step RK4 of the continuous closed loop (ftcf_batch_loop,
   ftcf_fmu/engines/batch.py) run by run.

   The same loop, operation for operation, as the Python one over the same generated
   functions (the law's rhs and init, the plant's one RK4 step: CasADi C in libraries
   of their own, passed in as function pointers), so the result is the Python loop's
   bit for bit (tests/test_sampled_compiled.py). Compiled with -std=c99 -O2 and no
   floating-point contraction, as the generated functions are.

   At t_k: the reference (the generated Reference.evaluate), every N steps the controller's sample
   (x + noise, the law's output, u clipped to the loop's u_max), the checks (a
   non-finite u or x: diverged; |u| > u_limit), the record, then the controller's
   hold step (explicit Euler or RK4 with substeps, the first stage the output's
   derivative) and the plant's RK4 step with u held. */

#include "loop.h"
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef long long casadi_int;
typedef int (*cfun)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

/* A user's co-simulation plant FMU stepped through its own functions (FMI 2.0 or 3.0,
   loop.h), instantiated and initialized by fmpy: set u, doStep, get x, as the master does. */
typedef struct {
    void *c, *set_real, *get_real, *do_step;
    int fmi3;
    unsigned vr_u;
    const unsigned *vr_x;
    int call, status; /* the failed call (0 set u, 1 doStep, 2 get x) and its status */
} ftcf_fmu_plant;

typedef struct {
    cfun rhs, init, step;
    double *w_rhs, *w_init, *w_step;
    const double *law_p, *plant_p;
    int n, size, n_out;
    cfun prhs; /* the plant's rhs (t, x, u, d_ext, p) -> dx: the batch loop's */
    double *w_prhs;
    ftcf_fmu_plant *fmu; /* not NULL: the plant is this FMU (step unused) */
    cfun ref;            /* the reference (t, p) -> (xd, xd_dot) of the run's kind, */
    const double *ref_p; /* generated from Reference.evaluate (fmu/native/codegen.py) */
} ftcf_functions;

/* The work vector of a generated reference function (compiled.py checks its size). */
#define FTCF_REF_W 16

/* One communication step of the plant FMU with u held: its status (> 1 failed). */
static int fmu_step(ftcf_fmu_plant *p, int n, double t, double h, double u, double *x) {
    int r = ftcf_fmu_rw(p->set_real, p->c, p->fmi3, &p->vr_u, 1, &u);
    if (r > 1) return p->call = 0, p->status = r;
    r = ftcf_fmu_do_step(p->do_step, p->c, p->fmi3, t, h);
    if (r > 1) return p->call = 1, p->status = r;
    r = ftcf_fmu_rw(p->get_real, p->c, p->fmi3, p->vr_x, (size_t)n, x);
    if (r > 1) return p->call = 2, p->status = r;
    return 0;
}

typedef struct {
    int steps, period, rk4, substeps;
    int clip, limit;
    double u_max, u_limit;
} ftcf_options;

static void reference(const ftcf_functions *f, double t, double *xd, double *xdd) {
    const double *arg[2] = {&t, f->ref_p};
    double *res[2] = {xd, xdd};
    double w[FTCF_REF_W];
    f->ref(arg, res, NULL, w, 0);
}

static void law_rhs(const ftcf_functions *f, const double *s, const double *x, double xd,
                    double xdd, double *ds, double *out) {
    const double *arg[5] = {s, x, &xd, &xdd, f->law_p};
    double *res[2] = {ds, out};
    f->rhs(arg, res, NULL, f->w_rhs, 0);
}

/* Returns 0, or 1 (diverged) or 2 (|u| > u_limit) or 3 (a plant FMU's call failed: its
   call and status in f->fmu) with *k_fail, x_fail, *u_fail. */
int ftcf_sampled_loop(const ftcf_functions *f, const ftcf_options *o, const double *t,
                      double h, const double *x0, const double *noise, double *work,
                      double *X, double *U, double *XD, double *OUT, int *k_fail,
                      double *x_fail, double *u_fail) {
    int n = f->n, size = f->size, n_out = f->n_out, N = o->period;
    double *x = work, *xm = x + n, *x1 = xm + n, *d0 = x1 + n;
    double *s = d0 + n, *ds = s + size, *k2 = ds + size, *k3 = k2 + size, *k4 = k3 + size;
    double *tmp = k4 + size, *out = tmp + size, *scratch = out + n_out;
    double u = 0.0, u_act = 0.0, sxd = 0.0, sxdd = 0.0, hN = h * (double)N;
    int have_s = 0;
    memcpy(x, x0, sizeof(double) * n);
    memset(d0, 0, sizeof(double) * n);
    for (int k = 0; k <= o->steps; ++k) {
        double xd, xdd;
        reference(f, t[k], &xd, &xdd);
        if (k % N == 0) {
            for (int i = 0; i < n; ++i) xm[i] = noise ? x[i] + noise[(size_t)k * n + i] : x[i];
            if (!have_s) {
                const double *arg[4] = {xm, &xd, &xdd, f->law_p};
                double *res[1] = {s};
                f->init(arg, res, NULL, f->w_init, 0);
                have_s = 1;
            }
            law_rhs(f, s, xm, xd, xdd, ds, out);
            u = out[0];
            sxd = xd;
            sxdd = xdd;
            u_act = u;
            if (o->clip) u_act = ftcf_clip(u, o->u_max);
        }
        int finite = isfinite(u);
        for (int i = 0; i < n && finite; ++i) finite = isfinite(x[i]);
        if (!finite || (o->limit && fabs(u_act) > o->u_limit)) {
            *k_fail = k;
            memcpy(x_fail, x, sizeof(double) * n);
            *u_fail = finite ? u_act : u;
            return finite ? 2 : 1;
        }
        memcpy(X + (size_t)k * n, x, sizeof(double) * n);
        U[k] = u_act;
        XD[2 * (size_t)k] = xd;
        XD[2 * (size_t)k + 1] = xdd;
        memcpy(OUT + (size_t)k * n_out, out, sizeof(double) * n_out);
        if (k == o->steps) break;
        if (k % N == 0) { /* core/law.py: hold_step, ds the first stage */
            double dt = hN / (double)o->substeps;
            for (int j = 0; j < o->substeps; ++j) {
                if (j > 0) law_rhs(f, s, xm, sxd, sxdd, ds, scratch);
                if (!o->rk4) {
                    for (int i = 0; i < size; ++i) s[i] = s[i] + dt * ds[i];
                    continue;
                }
                double half = 0.5 * dt, sixth = dt / 6.0;
                for (int i = 0; i < size; ++i) tmp[i] = s[i] + half * ds[i];
                law_rhs(f, tmp, xm, sxd, sxdd, k2, scratch);
                for (int i = 0; i < size; ++i) tmp[i] = s[i] + half * k2[i];
                law_rhs(f, tmp, xm, sxd, sxdd, k3, scratch);
                for (int i = 0; i < size; ++i) tmp[i] = s[i] + dt * k3[i];
                law_rhs(f, tmp, xm, sxd, sxdd, k4, scratch);
                for (int i = 0; i < size; ++i)
                    s[i] = s[i] + sixth * (ds[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        if (f->fmu) { /* engines/sampled.py: FmuPlant.hold_step */
            if (fmu_step(f->fmu, n, t[k], h, u_act, x1) > 1) {
                *k_fail = k;
                memcpy(x_fail, x, sizeof(double) * n);
                *u_fail = u_act;
                return 3;
            }
            memcpy(x, x1, sizeof(double) * n);
            continue;
        }
        { /* plants/base.py: hold_step, one RK4 step with u held, d_ext = 0 */
            double tk = t[k] + 0.0 * h, hh = h;
            const double *arg[6] = {&tk, x, &u_act, &hh, d0, f->plant_p};
            double *res[1] = {x1};
            f->step(arg, res, NULL, f->w_step, 0);
            memcpy(x, x1, sizeof(double) * n);
        }
    }
    return 0;
}

/* The work vector's length for order n and a law state of size doubles. */
size_t ftcf_sampled_work(int n, int size, int n_out) {
    return (size_t)4 * n + (size_t)6 * size + (size_t)2 * n_out;
}

/* ------------------------------------------------------------------ the batch loop
   engines/batch.py, operation for operation on one run: y = [x, s], classical RK4 at
   t_k = t0 + k h of f(t, y) = [plant rhs(t, x, sat(u)), ds] with (u, ds) = law(s, x,
   xd(t), xd_dot(t)); the first stage's law evaluation is also the record at t_k (the
   numpy path evaluates it twice: the same numbers). Per run b: the law's parameters
   law_p + b * p_stride (0: one set for all), the state x0s + b n. Records at every
   decimate-th step j: T[j], XD[j], and for run b X[(j B + b) n ..], U[j B + b], K, P,
   S likewise (kappa, phi, psi); last_k / last_p[b nb + i]: the last step with
   |kappa_1| / |phi_1| >= bands[i] (-1: none). fail[b]: the step k whose update
   made the state non-finite (-1: none); the run stops there. Runs b0 <= b < b1. */
static void closed_loop(const ftcf_functions *f, const ftcf_options *o, const double *lp,
                        const double *d0, double t, const double *y, double *dy,
                        double *out) {
    int n = f->n;
    double xd, xdd;
    reference(f, t, &xd, &xdd);
    const double *arg[5] = {y + n, y, &xd, &xdd, lp};
    double *res[2] = {dy + n, out};
    f->rhs(arg, res, NULL, f->w_rhs, 0);
    double u = out[0];
    if (o->clip) u = ftcf_clip(u, o->u_max);
    const double *parg[5] = {&t, y, &u, d0, f->plant_p};
    double *pres[1] = {dy};
    f->prhs(parg, pres, NULL, f->w_prhs, 0);
}

int ftcf_batch_loop(const ftcf_functions *f, const ftcf_options *o, int B, int b0, int b1,
                    const double *law_p, int p_stride, double t0, double h,
                    const double *x0s, int decimate, int nb, const double *bands,
                    double *work, double *T, double *XD, double *X, double *U, double *K,
                    double *P, double *S, int *last_k, int *last_p, int *fail) {
    int n = f->n, n_out = f->n_out, m = n + f->size;
    double *y = work, *yt = y + m, *k1 = yt + m, *k2 = k1 + m, *k3 = k2 + m, *k4 = k3 + m;
    double *out = k4 + m, *scratch = out + n_out, *zeros = scratch + n_out;
    memset(zeros, 0, sizeof(double) * n);
    for (int b = b0; b < b1; ++b) {
        const double *lp = law_p + (size_t)b * p_stride;
        int *lk = last_k + (size_t)b * nb, *lpp = last_p + (size_t)b * nb;
        for (int i = 0; i < nb; ++i) lk[i] = lpp[i] = -1;
        fail[b] = -1;
        memcpy(y, x0s + (size_t)b * n, sizeof(double) * n);
        {
            double xd, xdd;
            reference(f, t0, &xd, &xdd);
            const double *arg[4] = {y, &xd, &xdd, lp};
            double *res[1] = {y + n};
            f->init(arg, res, NULL, f->w_init, 0);
        }
        for (int k = 0, j = 0; k <= o->steps; ++k) {
            double t = t0 + (double)k * h;
            closed_loop(f, o, lp, zeros, t, y, k1, out);
            double ak = fabs(out[1]), ap = fabs(out[1 + n]);
            for (int i = 0; i < nb; ++i) {
                if (ak >= bands[i]) lk[i] = k;
                if (ap >= bands[i]) lpp[i] = k;
            }
            if (k % decimate == 0) {
                double xd, xdd, u = out[0];
                reference(f, t, &xd, &xdd);
                if (o->clip) u = ftcf_clip(u, o->u_max);
                size_t r = (size_t)j * B + b;
                T[j] = t;
                XD[j] = xd;
                U[r] = u;
                memcpy(X + r * n, y, sizeof(double) * n);
                memcpy(K + r * n, out + 1, sizeof(double) * n);
                memcpy(P + r * n, out + 1 + n, sizeof(double) * n);
                memcpy(S + r * n, out + 1 + 2 * n, sizeof(double) * n);
                ++j;
            }
            if (k == o->steps) break;
            double half = 0.5 * h, sixth = h / 6.0;
            for (int i = 0; i < m; ++i) yt[i] = y[i] + half * k1[i];
            closed_loop(f, o, lp, zeros, t + 0.5 * h, yt, k2, scratch);
            for (int i = 0; i < m; ++i) yt[i] = y[i] + half * k2[i];
            closed_loop(f, o, lp, zeros, t + 0.5 * h, yt, k3, scratch);
            for (int i = 0; i < m; ++i) yt[i] = y[i] + h * k3[i];
            closed_loop(f, o, lp, zeros, t + h, yt, k4, scratch);
            int finite = 1;
            for (int i = 0; i < m; ++i) {
                y[i] = y[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                finite = finite && isfinite(y[i]);
            }
            if (!finite) {
                fail[b] = k;
                break;
            }
        }
    }
    return 0;
}

/* The batch loop's work vector for order n and a law state of size doubles. */
size_t ftcf_batch_work(int n, int size, int n_out) {
    return (size_t)6 * (n + size) + (size_t)2 * n_out + (size_t)n;
}
