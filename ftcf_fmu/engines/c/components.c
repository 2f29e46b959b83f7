/* The generated law, plant and reference as components of the kernel (kernel.c): each
   a state struct behind FMI 2.0 co-simulation-shaped get, set and doStep functions, so
   that the sampled engine is the kernel over them as the master is the kernel over
   FMUs. No arithmetic of the loop is written here: the law's right-hand side, initial
   state and hold step, the plant's RK4 step and the reference are the CasADi C
   generated from ftcf_fmu/core and plants/ (compiled/codegen.py), passed in as function
   pointers. Value references: the law's inputs 0..n-1 (x), n (xd), n+1 (xd_dot), its
   outputs n+2.. (u, then the signals, compiled/cache.py's output order); the plant's
   outputs 0..n-1 (x), its input n (u); the reference's outputs 0 (xd), 1 (xd_dot). A
   reference out of range is status 3 (error). */

#include <stddef.h>
#include <string.h>

typedef long long casadi_int;
typedef int (*cfun)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

typedef struct {
    cfun rhs, init, hold;               /* core/law.py: Law.rhs, initial_state, hold_step */
    double *w_rhs, *w_init, *w_hold;    /* their work vectors */
    const double *p;                    /* the law's values */
    int n, size, n_out, substeps;
    double *in, *s, *ds, *tmp, *out, *scratch; /* n + 2, size x 3, n_out x 2 */
    int have_s, fresh;                  /* the state initialized; out and ds are in's */
} ftcf_law;

static void law_rhs(ftcf_law *c, double *out) {
    const double *arg[5] = {c->s, c->in, c->in + c->n, c->in + c->n + 1, c->p};
    double *res[2] = {c->ds, out};
    c->rhs(arg, res, NULL, c->w_rhs, 0);
}

/* The law at its inputs: its state at the first sample (init), then the output and the
   derivative the hold step starts from. */
static void law_eval(ftcf_law *c) {
    if (!c->have_s) {
        const double *arg[4] = {c->in, c->in + c->n, c->in + c->n + 1, c->p};
        double *res[1] = {c->s};
        c->init(arg, res, NULL, c->w_init, 0);
        c->have_s = 1;
    }
    law_rhs(c, c->out);
    c->fresh = 1;
}

int ftcf_law_set(void *cv, const unsigned *vr, size_t nvr, const double *v) {
    ftcf_law *c = cv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= (unsigned)c->n + 2) return 3;
        c->in[vr[i]] = v[i];
    }
    c->fresh = 0;
    return 0;
}

int ftcf_law_get(void *cv, const unsigned *vr, size_t nvr, double *v) {
    ftcf_law *c = cv;
    unsigned first = (unsigned)c->n + 2;
    if (!c->fresh) law_eval(c);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] < first || vr[i] >= first + (unsigned)c->n_out) return 3;
        v[i] = c->out[vr[i] - first];
    }
    return 0;
}

/* Over h with the inputs held: `substeps` steps of the generated hold step, the first
   from the derivative of the output (core/law.py, hold_step). */
int ftcf_law_do_step(void *cv, double t, double h, int no_set) {
    ftcf_law *c = cv;
    (void)t, (void)no_set;
    if (!c->fresh) law_eval(c);
    int n = c->n;
    double dt = h / (double)c->substeps;
    for (int j = 0; j < c->substeps; ++j) {
        if (j > 0) law_rhs(c, c->scratch);
        const double *arg[7] = {c->s, c->ds, c->in, c->in + n, c->in + n + 1, &dt, c->p};
        double *res[1] = {c->tmp};
        c->hold(arg, res, NULL, c->w_hold, 0);
        memcpy(c->s, c->tmp, sizeof(double) * (size_t)c->size);
    }
    c->fresh = 0;
    return 0;
}

typedef struct {
    cfun step;          /* plants/base.py: hold_step, one RK4 step with u held, generated */
    double *w_step;
    const double *p;    /* the plant's values */
    int n;
    double *x, *x1, *d0; /* n each; d0 zeros (no external disturbance) */
    double u;
} ftcf_plant;

int ftcf_plant_set(void *cv, const unsigned *vr, size_t nvr, const double *v) {
    ftcf_plant *c = cv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != (unsigned)c->n) return 3;
        c->u = v[i];
    }
    return 0;
}

int ftcf_plant_get(void *cv, const unsigned *vr, size_t nvr, double *v) {
    ftcf_plant *c = cv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= (unsigned)c->n) return 3;
        v[i] = c->x[vr[i]];
    }
    return 0;
}

int ftcf_plant_do_step(void *cv, double t, double h, int no_set) {
    ftcf_plant *c = cv;
    (void)no_set;
    double tk = t + 0.0 * h, hh = h;
    const double *arg[6] = {&tk, c->x, &c->u, &hh, c->d0, c->p};
    double *res[1] = {c->x1};
    c->step(arg, res, NULL, c->w_step, 0);
    memcpy(c->x, c->x1, sizeof(double) * (size_t)c->n);
    return 0;
}

/* The work vector of a generated reference function (loops.py checks its size). */
#define FTCF_REF_W 16

typedef struct {
    cfun ref;          /* (t, p) -> (xd, xd_dot) of the run's kind: Reference.evaluate */
    const double *p;
    double t0, h;      /* t_k = t0 + k h, the kernel's own time */
    long k;
    double v[2];
    int fresh;
} ftcf_reference;

int ftcf_reference_get(void *cv, const unsigned *vr, size_t nvr, double *v) {
    ftcf_reference *c = cv;
    if (!c->fresh) {
        double t = c->t0 + (double)c->k * c->h, w[FTCF_REF_W];
        const double *arg[2] = {&t, c->p};
        double *res[2] = {c->v, c->v + 1};
        c->ref(arg, res, NULL, w, 0);
        c->fresh = 1;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] > 1) return 3;
        v[i] = c->v[vr[i]];
    }
    return 0;
}

/* The reference has no input: every set is an error. */
int ftcf_reference_set(void *cv, const unsigned *vr, size_t nvr, const double *v) {
    (void)cv, (void)vr, (void)v;
    return nvr ? 3 : 0;
}

/* One communication step (its period is 1: h is the kernel's). */
int ftcf_reference_do_step(void *cv, double t, double h, int no_set) {
    ftcf_reference *c = cv;
    (void)t, (void)h, (void)no_set;
    c->k += 1;
    c->fresh = 0;
    return 0;
}
