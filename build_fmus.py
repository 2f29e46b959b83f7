"""Build the FMUs of ftcf-fmu (controller, plants, reference).

Not implemented yet: the FMUs are the next issue. Until then this script says so and
exits with status 1 instead of pretending to build anything.
"""

import sys

if __name__ == "__main__":
    print("build_fmus.py: the FMUs are not built yet (planned in the FMU issue)", file=sys.stderr)
    sys.exit(1)
