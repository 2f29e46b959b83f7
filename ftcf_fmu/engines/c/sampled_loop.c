/* The sampled engine's loop as one C call (ftcf_fmu/engines/sampled.py, _run), and
   the batch path's runs of the generated continuous closed loop (ftcf_batch_loop,
   ftcf_fmu/engines/batch.py) one by one.

   The sampled loop makes the Python loop's calls, in its order, of the same generated
   functions (the law's rhs, init and hold step, the plant's one RK4 step, the
   reference: CasADi C from ftcf_fmu/core and plants/, passed in as function pointers),
   so the result is the Python loop's bit for bit (tests/test_sampled_compiled.py). What
   is written here is the order of the calls, the sampling, the checks and the record;
   no step of an integrator. Compiled with -std=c99 -O2 and no floating-point
   contraction.

   At t_k: the reference, every N steps the controller's sample (x + noise, the law's
   output, u clipped to the loop's u_max), the checks (a non-finite u or x: diverged;
   |u| > u_limit), the record, then the controller's hold step (explicit Euler or RK4
   in substeps, the first stage the output's derivative) and the plant's RK4 step with
   u held. */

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
    ftcf_fmu_plant *fmu; /* not NULL: the plant is this FMU (step unused) */
    cfun ref;            /* the reference (t, p) -> (xd, xd_dot) of the run's kind, */
    const double *ref_p; /* generated from Reference.evaluate (compiled/codegen.py) */
    cfun hold;           /* one substep of the law's hold step by the run's method */
    double *w_hold;      /* (s, ds, x, xd, xd_dot, dt, p) -> s1: core/law.py, hold_step */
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
    int steps, period, substeps;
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
    double *s = d0 + n, *ds = s + size, *tmp = ds + size;
    double *out = tmp + size, *scratch = out + n_out;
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
        if (k % N == 0) { /* core/law.py: hold_step, generated; ds the first stage */
            double dt = hN / (double)o->substeps;
            for (int j = 0; j < o->substeps; ++j) {
                if (j > 0) law_rhs(f, s, xm, sxd, sxdd, ds, scratch);
                const double *arg[7] = {s, ds, xm, &sxd, &sxdd, &dt, f->law_p};
                double *res[1] = {tmp};
                f->hold(arg, res, NULL, f->w_hold, 0);
                memcpy(s, tmp, sizeof(double) * size);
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
    return (size_t)4 * n + (size_t)3 * size + (size_t)2 * n_out;
}

/* ------------------------------------------------------------------ the batch loop
   engines/batch.py run by run: the generated closed loop of the run's structure
   (compiled/codegen.py, loop_functions: ftcf_fmu/core/loop.py's closed_loop and
   rk4_step traced, the loop's one description) stepped from t_k = t0 + k h, and its
   record at t_k kept. Nothing of the loop is written here: init gives y0 = [x0, s0],
   step gives (y1, u, out, xd) (u clipped as the plant receives it). Per run b: the
   law's parameters law_p + b * p_stride (0: one set for all), the state x0s + b n.
   Records at every decimate-th step j: T[j], XD[j], and for run b X[(j B + b) n ..],
   U[j B + b], K, P, S likewise (kappa, phi, psi); last_k / last_p[b nb + i]: the last
   step with |kappa_1| / |phi_1| >= bands[i] (-1: none). fail[b]: the step k whose
   update made the state non-finite (-1: none); the run stops there. Runs b0 <= b < b1. */
typedef struct {
    cfun init, step;
    double *w_init, *w_step; /* their work vectors (one set a thread) */
    const double *p;         /* the plant's, the reference's values and u_max */
    int n, size, n_out;
} ftcf_closed_loop;

int ftcf_batch_loop(const ftcf_closed_loop *f, int steps, int B, int b0, int b1,
                    const double *law_p, int p_stride, double t0, double h,
                    const double *x0s, int decimate, int nb, const double *bands,
                    double *work, double *T, double *XD, double *X, double *U, double *K,
                    double *P, double *S, int *last_k, int *last_p, int *fail) {
    int n = f->n, m = n + f->size;
    double *y = work, *y1 = y + m, *out = y1 + m;
    for (int b = b0; b < b1; ++b) {
        const double *lp = law_p + (size_t)b * p_stride;
        int *lk = last_k + (size_t)b * nb, *lpp = last_p + (size_t)b * nb;
        for (int i = 0; i < nb; ++i) lk[i] = lpp[i] = -1;
        fail[b] = -1;
        {
            const double *arg[4] = {&t0, x0s + (size_t)b * n, lp, f->p};
            double *res[1] = {y};
            f->init(arg, res, NULL, f->w_init, 0);
        }
        for (int k = 0, j = 0; k <= steps; ++k) {
            double t = t0 + (double)k * h, u, xd;
            const double *arg[5] = {&t, y, &h, lp, f->p};
            double *res[4] = {y1, &u, out, &xd};
            f->step(arg, res, NULL, f->w_step, 0);
            double ak = fabs(out[1]), ap = fabs(out[1 + n]);
            for (int i = 0; i < nb; ++i) {
                if (ak >= bands[i]) lk[i] = k;
                if (ap >= bands[i]) lpp[i] = k;
            }
            if (k % decimate == 0) {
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
            if (k == steps) break;
            int finite = 1;
            for (int i = 0; i < m && finite; ++i) finite = isfinite(y1[i]);
            if (!finite) {
                fail[b] = k;
                break;
            }
            memcpy(y, y1, sizeof(double) * m);
        }
    }
    return 0;
}

/* The batch loop's work vector for order n and a law state of size doubles. */
size_t ftcf_batch_work(int n, int size, int n_out) {
    return (size_t)2 * (n + size) + (size_t)n_out;
}
