"""The native FMUs: the one law traced into C (:mod:`~ftcf_fmu.compiled.codegen`), the
hand-written FMI 2.0/3.0 wrapper (``c/``), the compilers per platform
(:mod:`~ftcf_fmu.compiled.toolchain`), the builder (:mod:`~ftcf_fmu.fmu.native.build`)
and the generated C loaded in-process (:mod:`~ftcf_fmu.compiled.cache`)."""
