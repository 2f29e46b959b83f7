/* The sampled loop, once: the co-simulation master's stepping loop (engines/master.py,
   Master._loop) and the sampled engine's (engines/sampled.py), both as this one loop
   over components called through FMI 2.0 co-simulation-shaped functions (get, set,
   doStep). The master's components are the FMUs (loaded, instantiated and initialized
   by fmpy; a Model Exchange FMU integrated by me_stepper.c); the sampled engine's are
   the generated law, plant and reference (components.c), or a plant FMU.

   At t_k = t0 + k h: every call of the plan in order whose instance is due (k % period
   == 0): a get reads outputs into the row buffer, a set sets inputs from it (a set with
   a transform first writes its own columns: the source value, plus the noise of point
   k, clipped to [lo, hi]: loop.h's ftcf_call_make); the guard (columns that must be
   finite, a column whose magnitude must stay within a limit); the row is copied into
   the record; then, but at the last point, every due instance's doStep from t_k over
   period * h. engines/kernel.py's Python loop (run, in_c=False) makes the same calls
   in the same order with the same arithmetic, where there is no C compiler.

   The progress block is what the master's watchdog thread reads while a call has not
   returned (ctypes releases the GIL for this call): the index of the call in progress
   (the plan's calls, then the doSteps), the communication point and the rows recorded.
   A call that returns a status > 1 (discard, error, fatal, pending) ends the loop: the
   status is returned, the progress block says which call at which point. A guard that
   fails ends it with FTCF_NOT_FINITE or FTCF_ABOVE_LIMIT, the point in the progress
   block and its values in the row buffer (not recorded). */

#include "loop.h"
#include <stddef.h>
#include <string.h>

/* One instance's doStep. */
typedef struct {
    void *fn, *c;
    long period;
    int fmi3;
} ftcf_do_step;

/* What every recorded point must satisfy (NULL: nothing). */
typedef struct {
    const long *finite; /* columns that must be finite */
    long n_finite;
    long limit_col;     /* the column whose magnitude must not pass limit, or -1 */
    double limit;
} ftcf_guard;

enum { FTCF_NOT_FINITE = -1, FTCF_ABOVE_LIMIT = -2 };

typedef struct {
    volatile long call; /* the call in progress: calls 0..n_calls-1, then the doSteps */
    volatile long k;    /* the communication point */
    volatile long rows; /* the rows recorded */
} ftcf_progress;

static int guard(const ftcf_guard *g, const double *row) {
    for (long i = 0; i < g->n_finite; i++)
        if (!isfinite(row[g->finite[i]])) return FTCF_NOT_FINITE;
    if (g->limit_col >= 0 && fabs(row[g->limit_col]) > g->limit) return FTCF_ABOVE_LIMIT;
    return 0;
}

/* The communication points k0 <= k < k1 of a run whose last point is `last` (its steps):
   0, the status of the call that failed, or the guard's code. `data` holds width values
   a point. */
int ftcf_kernel(const ftcf_call *calls, long n_calls, const ftcf_do_step *steps, long n_steps,
                const ftcf_guard *g, double *row, long width, double *data, double t0,
                double h, long k0, long k1, long last, ftcf_progress *p) {
    for (long k = k0; k < k1; k++) {
        double t = t0 + (double)k * h;
        p->k = k;
        for (long j = 0; j < n_calls; j++) {
            const ftcf_call *cl = calls + j;
            if (k % cl->period) continue;
            p->call = j;
            int r = ftcf_call_make(cl, row, k);
            if (r > 1) return r;
        }
        if (g != NULL) {
            int r = guard(g, row);
            if (r) return r;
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
