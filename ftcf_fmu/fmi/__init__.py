"""FMI layer: thin pythonfmu slaves over the FMI-free core, and the FMU builder.

Only this subpackage imports pythonfmu (the slaves) and fmpy (the tests and
the master); ``ftcf_fmu.core`` and ``plants`` never do.
"""
