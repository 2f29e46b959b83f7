/* What the loops' C (sampled_loop.c, me_driver.c) share with the Python engines, written
   once for C: the actuator clip of the loop's [loop] u_max, the same operation as
   ftcf_fmu.core.ops (NumpyOps.clip for floats, CasadiOps.clip in the generated code and
   the oracle's graph). */
#ifndef FTCF_LOOP_H
#define FTCF_LOOP_H
#include <math.h>

/* u clipped to [-u_max, u_max]. */
static double ftcf_clip(double u, double u_max) { return fmin(fmax(u, -u_max), u_max); }

#endif
