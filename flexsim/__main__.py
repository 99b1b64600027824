"""``python -m flexsim``: the command line."""

import sys

from flexsim.cli.app import main

sys.exit(main())
