"""The engines that run a scenario's closed loop: the co-simulation master on fmpy
(:mod:`~ftcf_fmu.engines.master`, :mod:`~ftcf_fmu.engines.cosim`), the monolithic oracle,
the Model Exchange engine, the sampled engine and the batch path. They run FMUs that are
already built (:mod:`ftcf_fmu.fmu.build` builds them); none of them builds."""

#: The :func:`scipy.integrate.solve_ivp` methods the continuous-time engines take as
#: their cross-check (beside their own compiled method: cvode).
SOLVE_IVP_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
