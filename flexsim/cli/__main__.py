"""``python -m flexsim.cli``: the command line."""

import sys

from flexsim.cli.app import main

sys.exit(main())
