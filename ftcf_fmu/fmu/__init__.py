"""The FMUs: the pythonfmu slaves and their packaging (:mod:`~ftcf_fmu.fmu.pythonfmu`),
the native FMUs' code generation and C (:mod:`~ftcf_fmu.fmu.native`), and the builder
(:mod:`~ftcf_fmu.fmu.build`) with where built FMUs live (:mod:`~ftcf_fmu.paths`).

Only this subpackage imports pythonfmu; ``ftcf_fmu.core`` and ``plants`` never do.
"""
