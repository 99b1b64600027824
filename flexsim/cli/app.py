"""Command line: ``flexsim <command> ...``; parses and calls library functions.

Every user error (a bad file, a bad argument) is printed on one line and
exits with code 2; a failed run exits with 1.

The sub-commands are one module each (:data:`COMMANDS`); each has
``add_parser(subparsers)``, which registers the command and sets
``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import os
import sys

from flexsim import __version__
from flexsim.cli import compare, converge, diagnose, export, info, listing, modes, plot, poles, run, sweep
from flexsim.errors import FlexsimError
from flexsim.registry import LOADED_FILES

#: The sub-commands, in the order ``flexsim --help`` lists them.
COMMANDS = [modes, converge, run, plot, info, export, poles, sweep, compare, diagnose, listing]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexsim",
        description="Simulate flexible robot arms, check them against exact solutions, hold them against measurements.",
    )
    parser.add_argument("--version", action="version", version=f"flexsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexsim`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    already_loaded = len(LOADED_FILES)
    try:
        return int(args.func(args) or 0)
    except FlexsimError as exc:
        print(f"flexsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # raised by a plugin's code while the command ran
        print(f"flexsim {args.command}: error: a plugin called SystemExit({exc.code!r}) while the command ran; "
              "plugins must return values or raise exceptions", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flexsim {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a reader that stopped early (| head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        for kind, path, names in LOADED_FILES[already_loaded:]:  # loading a plugin file ran its code: say so
            print(f"flexsim: loaded {kind} file {path} (its code ran): {', '.join(names) or 'nothing registered'}",
                  file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
