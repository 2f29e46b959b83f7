/* What the loops' C (kernel.c, me_driver.c) share, written once for C: the actuator
   clip, the same operation as ftcf_fmu.core.ops (NumpyOps.clip for floats,
   CasadiOps.clip in the generated code and the oracle's graph), the calls of an FMU's
   functions, and one call of a plan (engines/kernel.py: the kernel's every point, the
   ME engine's every connection of the loop), with the noise and the clip a set applies
   on its way. */
#ifndef FTCF_LOOP_H
#define FTCF_LOOP_H
#include <math.h>
#include <stddef.h>

/* u clipped to [lo, hi] by ftcf_fmu.core.ops.CLIP_RULE: lo below lo, hi above hi, else
   u + 0 (a NaN stays NaN, -0 reads +0), as numpy's and the generated code's. */
static inline double ftcf_clip_to(double u, double lo, double hi) {
    return u < lo ? lo : (u > hi ? hi : u + 0.0);
}

/* A co-simulation FMU (FMI 2.0 or 3.0) called through its own functions, instantiated
   and initialized by fmpy: the sampled loop's plant FMU, the master's every FMU. */
typedef int (*fmi2_rw)(void *c, const unsigned *vr, size_t nvr, double *v);
typedef int (*fmi3_rw)(void *c, const unsigned *vr, size_t nvr, double *v, size_t nv);
typedef int (*fmi2_do_step)(void *c, double t, double h, int no_set);
typedef int (*fmi3_do_step)(void *c, double t, double h, _Bool no_set, _Bool *event,
                            _Bool *term, _Bool *early, double *last);

/* fmi2GetReal/fmi2SetReal `fn` (fmi3Get/SetFloat64 if fmi3) of n values: its status. */
static inline int ftcf_fmu_rw(void *fn, void *c, int fmi3, const unsigned *vr, size_t n,
                              double *v) {
    if (fmi3) return ((fmi3_rw)fn)(c, vr, n, v, n);
    return ((fmi2_rw)fn)(c, vr, n, v);
}

/* fmi2DoStep `fn` (fmi3DoStep if fmi3, its event flags unused) from t over h. */
static inline int ftcf_fmu_do_step(void *fn, void *c, int fmi3, double t, double h) {
    if (fmi3) {
        _Bool event = 0, term = 0, early = 0;
        double last = 0.0;
        return ((fmi3_do_step)fn)(c, t, h, 1, &event, &term, &early, &last);
    }
    return ((fmi2_do_step)fn)(c, t, h, 1);
}

/* One get or set of a plan. */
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

/* A set's own columns: the source value, plus the noise of point k, clipped. */
static inline void ftcf_transform(const ftcf_call *cl, double *row, long k) {
    for (long i = 0; i < cl->n; i++) {
        double v = row[cl->src + i];
        if (cl->noise[i] != NULL) v += cl->noise[i][k];
        if (cl->limited[i]) v = ftcf_clip_to(v, cl->lo[i], cl->hi[i]);
        row[cl->off + i] = v;
    }
}

/* The call cl at point k over the row: its transform first, then the get or set; its
   status. */
static inline int ftcf_call_make(const ftcf_call *cl, double *row, long k) {
    if (cl->src >= 0) ftcf_transform(cl, row, k);
    return ftcf_fmu_rw(cl->fn, cl->c, cl->fmi3, cl->vr, (size_t)cl->n, row + cl->off);
}

#endif
