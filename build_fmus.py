"""Build the FMUs of ftcf-fmu into build/fmus/ (same as ``ftcf build``).

    python build_fmus.py [--out DIR] [--order N ...]

Builds the controller FMU for n = 2 and for every order given (default 3), the
three plant FMUs and the reference FMU, post-processes their modelDescription.xml
(units, dependencies, InitialUnknowns, DefaultExperiment; ftcf_fmu/fmu/build.py)
and checks each with fmpy's checks (ftcf_fmu/fmu/validation.py: validate_fmu's,
with a fast first match of the variable names).
"""

import sys

from ftcf_fmu.cli import main

if __name__ == "__main__":
    sys.exit(main(["build", *sys.argv[1:]]))
