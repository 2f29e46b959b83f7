/* The sampled engine's loop as one C call (ftcf_fmu/engines/sampled.py, _run).

   The same loop, operation for operation, as the Python one over the same generated
   functions (the law's rhs and init, the plant's one RK4 step: CasADi C in libraries
   of their own, passed in as function pointers), so the result is the Python loop's
   bit for bit (tests/test_sampled_compiled.py). Compiled with -std=c99 -O2 and no
   floating-point contraction, as the generated functions are.

   At t_k: the reference (Reference.scalar), every N steps the controller's sample
   (x + noise, the law's output, u clipped to the loop's u_max), the checks (a
   non-finite u or x: diverged; |u| > u_limit), the record, then the controller's
   hold step (explicit Euler or RK4 with substeps, the first stage the output's
   derivative) and the plant's RK4 step with u held. */

#include <math.h>
#include <stddef.h>
#include <string.h>

typedef long long casadi_int;
typedef int (*cfun)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

typedef struct {
    cfun rhs, init, step;
    double *w_rhs, *w_init, *w_step;
    const double *law_p, *plant_p;
    int n, size, n_out;
} ftcf_functions;

typedef struct {
    int steps, period, rk4, substeps;
    int ref_kind; /* REFERENCE_KINDS: 0 sine, 1 cosine, 2 constant */
    double amplitude, frequency, phase, offset;
    int clip, limit;
    double u_max, u_limit;
} ftcf_options;

static void reference(const ftcf_options *o, double t, double *xd, double *xdd) {
    if (o->ref_kind == 2) {
        *xd = o->offset;
        *xdd = 0.0;
        return;
    }
    double arg = o->frequency * t + o->phase;
    double a = o->amplitude, w = o->frequency;
    if (o->ref_kind == 0) {
        *xd = o->offset + a * sin(arg);
        *xdd = a * w * cos(arg);
    } else {
        *xd = o->offset + a * cos(arg);
        *xdd = -a * w * sin(arg);
    }
}

static void law_rhs(const ftcf_functions *f, const double *s, const double *x, double xd,
                    double xdd, double *ds, double *out) {
    const double *arg[5] = {s, x, &xd, &xdd, f->law_p};
    double *res[2] = {ds, out};
    f->rhs(arg, res, NULL, f->w_rhs, 0);
}

/* Returns 0, or 1 (diverged) or 2 (|u| > u_limit) with *k_fail, x_fail, *u_fail. */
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
        reference(o, t[k], &xd, &xdd);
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
            if (o->clip) u_act = fmin(fmax(u, -o->u_max), o->u_max);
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
