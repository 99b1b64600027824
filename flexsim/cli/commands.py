"""Sub-commands of the ``flexsim`` command line, one module each.

Each module has ``add_parser(subparsers)`` which registers the command and
sets ``func(args) -> int``.
"""

from flexsim.cli import compare, converge, diagnose, export, info, listing, modes, plot, poles, run, sweep

COMMANDS = [modes, converge, run, plot, info, export, poles, sweep, compare, diagnose, listing]
