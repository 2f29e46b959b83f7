"""The one law and the loops' pieces traced into C (:mod:`~ftcf_fmu.compiled.codegen`),
the C compilers per platform (:mod:`~ftcf_fmu.compiled.toolchain`) and the generated C
built once and loaded in-process (:mod:`~ftcf_fmu.compiled.cache`): below both the FMU
builder (:mod:`ftcf_fmu.fmu`) and the engines, which share them. Nothing here imports
fmpy or pythonfmu."""
