/* The co-simulation master's stepping loop in C (ftcf_fmu/engines/master.py, Master._loop):
   the FMUs were loaded, instantiated and initialized by fmpy, the calls of a
   communication point planned (Master._call_plan: the order of the transfers, Gauss-Seidel
   or Jacobi, and of the record) and bound to the FMUs' own functions; this file makes
   those calls, over function pointers, for every communication point.

   At t_k = t0 + k h: every call of the plan in order whose instance is due (k % period
   == 0): a get reads outputs into the row buffer, a set sets inputs from it (a set with
   a transform first writes its own columns: the source value, plus the noise of point k,
   clipped to [lo, hi] as Python's min(max(v, lo), hi) does, NaN kept); the row is copied
   into the record; then, but at the last point, every due instance's doStep from t_k over
   period * h. The Python loop (Master._loop) makes the same calls in the same order with
   the same arithmetic, so the two give the same rows bit for bit; it runs where there is
   no C compiler, or FTCF_NO_COMPILED=1.

   The progress block is what the master's watchdog thread reads while a call has not
   returned (ctypes releases the GIL for this call): the index of the call in progress
   (the plan's calls, then the doSteps), the communication point and the rows recorded.
   A call that returns a status > 1 (discard, error, fatal, pending) ends the loop: the
   status is returned, the progress block says which call at which point. */

#include "loop.h"
#include <stddef.h>
#include <string.h>

/* One get or set of a communication point. */
typedef struct {
    void *fn, *c;         /* fmi2GetReal/fmi2SetReal (fmi3Get/SetFloat64 if fmi3), instance */
    const unsigned *vr;   /* the value references */
    long n;               /* how many */
    long off;             /* the first column of the values in the row */
    long period;          /* the instance's period in communication steps (>= 1) */
    int fmi3;
    long src;             /* a set with a transform: the source column, else -1 */
    const double **noise; /* n pointers to one value per point, NULL where none */
    const int *limited;   /* n flags: clip to [lo, hi] */
    const double *lo, *hi;
} ftcf_call;

/* One instance's doStep. */
typedef struct {
    void *fn, *c;
    long period;
    int fmi3;
} ftcf_do_step;

typedef struct {
    volatile long call; /* the call in progress: calls 0..n_calls-1, then the doSteps */
    volatile long k;    /* the communication point */
    volatile long rows; /* the rows recorded */
} ftcf_progress;

static void transform(const ftcf_call *cl, double *row, long k) {
    for (long i = 0; i < cl->n; i++) {
        double v = row[cl->src + i];
        if (cl->noise[i] != NULL) v += cl->noise[i][k];
        if (cl->limited[i]) v = ftcf_clip_to(v, cl->lo[i], cl->hi[i]);
        row[cl->off + i] = v;
    }
}

/* The communication points k0 <= k < k1 of a run whose last point is `last` (its steps):
   0, or the status of the call that failed. `data` holds width values a point. */
int ftcf_master_loop(const ftcf_call *calls, long n_calls, const ftcf_do_step *steps,
                     long n_steps, double *row, long width, double *data, double t0,
                     double h, long k0, long k1, long last, ftcf_progress *p) {
    for (long k = k0; k < k1; k++) {
        double t = t0 + (double)k * h;
        p->k = k;
        for (long j = 0; j < n_calls; j++) {
            const ftcf_call *cl = calls + j;
            if (k % cl->period) continue;
            if (cl->src >= 0) transform(cl, row, k);
            p->call = j;
            double *v = row + cl->off;
            int r = ftcf_fmu_rw(cl->fn, cl->c, cl->fmi3, cl->vr, (size_t)cl->n, v);
            if (r > 1) return r;
        }
        memcpy(data + k * width, row, (size_t)width * sizeof(double));
        p->rows = k + 1;
        if (k == last) break;
        for (long j = 0; j < n_steps; j++) {
            const ftcf_do_step *s = steps + j;
            if (k % s->period) continue;
            p->call = n_calls + j;
            int r = ftcf_fmu_do_step(s->fn, s->c, s->fmi3, t, h * (double)s->period);
            if (r > 1) return r;
        }
    }
    return 0;
}
