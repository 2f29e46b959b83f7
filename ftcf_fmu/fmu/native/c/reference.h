/* Reference-signal semantics of the native reference FMU (included by fmi2.c via
 * model.h): xd and xd_dot at the current time for the parameter kind. model.h, written
 * from ftcf_fmu.core.reference.SIGNALS (fmu/native/glue.py), gives the kinds' table:
 * REF_FUNCTIONS, the function CasADi generated from each kind's signal, at its code
 * minus REF_KIND_MIN. No kind is named here.
 */
#if KIND_PART == 1
#define KIND_STATE_SIZE 1 /* s[0]: the current time */
#define KIND_NX 0          /* Model Exchange: no continuous state, outputs of time only */

typedef struct {
    int unused;
} KindCache;

#else

typedef int (*ref_signal)(const double **arg, double **res, casadi_int *iw, double *w, int mem);
static const ref_signal REF_TABLE[REF_KIND_COUNT] = REF_FUNCTIONS;

static void reference_eval(const Instance *c, double *xd, double *xd_dot) {
    double p[NPR];
    gather_values(c->st.v, p);
    /* validated when initialization ends; before that, a kind the table does not have
       gives NaN, never another kind's signal */
    int kind = as_int(c->st.v[VR_KIND]) - REF_KIND_MIN;
    if (kind < 0 || kind >= REF_KIND_COUNT) {
        *xd = *xd_dot = NAN;
        return;
    }
    const double t = c->st.s[0];
    const double *arg[REF_SZ_ARG] = {&t, p};
    double *res[REF_SZ_RES] = {xd, xd_dot};
    casadi_int iw[REF_SZ_IW + 1];
    double w[REF_SZ_W + 1];
    REF_TABLE[kind](arg, res, iw, w, 0);
}

static void kind_setup(Instance *c, double t0) { c->st.s[0] = t0; }

static void kind_exit_init(Instance *c) { (void)c; }

static void kind_start(Instance *c) { (void)c; }

static void kind_outputs(Instance *c) {
    reference_eval(c, &c->st.v[VR_OUT[0]], &c->st.v[VR_OUT[1]]);
}

static int kind_step(Instance *c, double t, double h) {
    c->st.s[0] = t + h;
    return 0;
}

static void kind_set_time(Instance *c, double t) { c->st.s[0] = t; }

static double kind_nominal(int i) { (void)i; return 1.0; } /* no states: never called */

#endif
