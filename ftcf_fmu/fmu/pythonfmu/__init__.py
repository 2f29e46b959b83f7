"""The pythonfmu FMUs: the slaves over the core (:mod:`~ftcf_fmu.fmu.pythonfmu.slaves`,
:mod:`~ftcf_fmu.fmu.pythonfmu.baseline_slaves`), each FMU's private copy of the code
(:mod:`~ftcf_fmu.fmu.pythonfmu.private`) and what the FMUs do about pythonfmu's faults
(:mod:`~ftcf_fmu.fmu.pythonfmu.faults`)."""
