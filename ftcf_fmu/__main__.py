import sys

from ftcf_fmu.cli import main

sys.exit(main())
