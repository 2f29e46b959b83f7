"""Other tools' formats: the SSP export, the FMU container and the FMI cross-check
material."""
