"""The old FMI layer's import paths (``ftcf_fmu.fmi.slaves``, ``...native_build``, ...),
kept for the 0.x releases: each module moved to :mod:`ftcf_fmu.fmu` (docs/api.md)."""
