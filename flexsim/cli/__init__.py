"""The command line: parse arguments, call the library, print. ``flexsim = "flexsim.cli:main"``."""

from flexsim.cli.app import main

__all__ = ["main"]
