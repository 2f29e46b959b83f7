/* The batch path's loop (engines/batch.py), run by run. Not the kernel (kernel.c): the
   batch steps the continuous closed loop, the law evaluated at every RK4 stage, a method
   of its own (docs/decisions.md), not the sampled loop's held u. The generated closed
   loop of the run's structure (compiled/codegen.py, loop_functions: core/loop.py's
   closed_loop and rk4_step traced, the loop's one description) stepped from
   t_k = t0 + k h, and its record at t_k kept. Nothing of the loop is written here: init gives y0 = [x0, s0],
   step gives (y1, u, out, xd) (u clipped as the plant receives it). Per run b: the
   law's parameters law_p + b * p_stride (0: one set for all), the state x0s + b n.
   Records at every decimate-th step j: T[j], XD[j], and for run b X[(j B + b) n ..],
   U[j B + b], K, P, S likewise (kappa, phi, psi); last_k / last_p[b nb + i]: the last
   step with |kappa_1| / |phi_1| >= bands[i] (-1: none). fail[b]: the step k whose
   update made the state non-finite (-1: none); the run stops there. Runs b0 <= b < b1. */

#include <math.h>
#include <stddef.h>
#include <string.h>

typedef long long casadi_int;
typedef int (*cfun)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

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
