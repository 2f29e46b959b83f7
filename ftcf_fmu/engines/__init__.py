"""The engines that run a scenario's closed loop: the co-simulation master on fmpy
(:mod:`~ftcf_fmu.engines.master`, :mod:`~ftcf_fmu.engines.cosim`), the monolithic oracle,
the Model Exchange engine, the sampled engine and the batch path. They run FMUs that are
already built (:mod:`ftcf_fmu.fmu.build` builds them); none of them builds."""
