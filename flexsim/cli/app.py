"""Command line: ``flexsim <command> ...``; parses and calls library functions.

Every user error (a bad file, a bad argument) is printed on one line and
exits with code 2; a failed run exits with 1.

The sub-commands are one module each (:data:`COMMANDS`); each has
``add_parser(subparsers)``, which registers the command and sets
``func(args) -> int``. So that ``flexsim --help`` answers at once, only the
module of the command being run is imported (it imports what it needs: NumPy,
SciPy, the arms, matplotlib, exudyn); the others appear in the command list by
their one-line help (:data:`SUMMARIES`), without being imported.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import warnings
from types import ModuleType

from flexsim import __version__
from flexsim.errors import FlexsimError
from flexsim.registry import LOADED_FILES

#: The sub-commands, in the order ``flexsim --help`` lists them: module names (or modules).
COMMANDS: list[str | ModuleType] = [
    "flexsim.cli.modes", "flexsim.cli.converge", "flexsim.cli.run", "flexsim.cli.plot", "flexsim.cli.info",
    "flexsim.cli.export", "flexsim.cli.poles", "flexsim.cli.sweep", "flexsim.cli.compare",
    "flexsim.cli.diagnose", "flexsim.cli.listing",
]

#: Command name and one-line help of each module, shown by ``flexsim --help`` without importing it
#: (``tests/test_cli_startup.py`` checks that they match the modules' own ``add_parser``).
SUMMARIES: dict[str, tuple[str, str]] = {
    "flexsim.cli.modes": ("modes", "natural frequencies [Hz] of a model, beside the exact ones where known"),
    "flexsim.cli.converge": ("converge", "refinement study (mesh and step) against the exact solution"),
    "flexsim.cli.run": ("run", "run a scenario file and write its HDF5 archive"),
    "flexsim.cli.plot": ("plot", "figure of archived runs, measurements or a sweep (.png, .pdf, .svg)"),
    "flexsim.cli.info": ("info", "provenance and content of a result archive"),
    "flexsim.cli.export": ("export", "write an archived run as a measurement file (.h5 or .csv)"),
    "flexsim.cli.poles": ("poles", "closed-loop poles [rad/s] of a scenario's linear loop, beside the exact ones"),
    "flexsim.cli.sweep": ("sweep", "sweep model or scenario parameters over a range; one archive and a figure"),
    "flexsim.cli.compare": ("compare", "replay a measurement's inputs through a model; error per channel, "
                                       "where in time and frequency it fails"),
    "flexsim.cli.diagnose": ("diagnose", "fit every candidate effect, judge it on held-out data, "
                                         "rank them; --apply writes the model with the winner"),
    "flexsim.cli.listing": ("list", "list registered controllers, effects, integrators, arm kinds, input signals or backends"),
}


def _module_name(entry: str | ModuleType) -> str:
    return entry if isinstance(entry, str) else entry.__name__


def _commands() -> list[str | ModuleType]:
    """:data:`COMMANDS` without repeats (a module given both by name and as a module counts once)."""
    seen: dict[str, str | ModuleType] = {}
    for entry in COMMANDS:
        seen.setdefault(_module_name(entry), entry)
    return list(seen.values())


def _requested(argv: list[str]) -> str | None:
    """The command word of ``argv`` (its first argument that is not an option), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = None, load_all: bool = False) -> argparse.ArgumentParser:
    """The parser; the modules of ``command`` (and of commands without a summary) are imported, the others not.

    Parameters
    ----------
    command
        Command word about to be run; its module is imported and its full
        arguments declared.
    load_all
        Import every command module and declare every command in full.
    """
    parser = argparse.ArgumentParser(
        prog="flexsim",
        description="Simulate flexible robot arms, check them against exact solutions, hold them against measurements.",
    )
    parser.add_argument("--version", action="version", version=f"flexsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for entry in _commands():
        name = _module_name(entry)
        summary = SUMMARIES.get(name)
        if load_all or summary is None or summary[0] == command or not isinstance(entry, str):
            module = importlib.import_module(entry) if isinstance(entry, str) else entry
            module.add_parser(sub)
        else:
            sub.add_parser(summary[0], help=summary[1])
    return parser


def _is_exact_solution_error(exc: BaseException) -> bool:
    """True for :class:`flexsim.exact.roots.ExactSolutionError` (a reference asked outside its range).

    Looked up among the loaded modules: when :mod:`flexsim.exact` was never imported, nothing raised it,
    and ``flexsim --help`` does not pay for importing it.
    """
    roots = sys.modules.get("flexsim.exact.roots")
    return roots is not None and isinstance(exc, roots.ExactSolutionError)


def _with_set_hint(message: str, args: argparse.Namespace) -> str:
    """``message``, with a hint for each ``--set KEY=TEXT`` it names whose value is not of the kind the check wanted.

    ``--set`` reads its values as TOML; text that is not TOML (``solver.dt=abc``, ``solver.dt=1e-3s``) is
    taken as a string, so that bare names work (``controller.name=hub_pd``). Where the check then wanted a
    number, a whole number or an array (its message says so before "got"), and the value is not one (that
    text, a TOML string, a boolean, ...), the hint says how one is written, with an example.
    """
    hints = []
    for key, text, value in _assignments(getattr(args, "set", None)):
        group, _, last = key.rpartition(".")
        named = key in message or (group and f"{group}: {last}" in message)
        example = _example(key, text, value, message)
        if not (key and named and example):
            continue
        read = (f"is not a TOML value, so it was read as the text {text!r}" if value is _NOT_TOML
                else f"is a TOML {_TOML_KINDS.get(type(value), type(value).__name__)}")
        hints.append(f"--set {key}={text} {read}; {example}")
    return message if not hints else f"{message} ({'; '.join(hints)})"


#: the value of a --set text that is not TOML (it is then used as a string)
_NOT_TOML = object()
_TOML_KINDS = {str: "string", bool: "boolean", int: "integer", float: "float", list: "array", dict: "table"}


def _example(key: str, text: str, value: object, message: str) -> str | None:
    """How to write the value the check in ``message`` expected, when ``value`` is not of that kind; else None."""
    if "got" not in message:  # not a check of the value's kind (those quote what they got)
        return None
    expected = message.split("got")[0]
    shown = text.strip("\"'") or "hub_angle"
    if re.search(r"\b(array|list)\b", expected):
        if not isinstance(value, list):
            return f"an array is written in brackets, e.g. --set {key}='[\"{shown}\"]'"
    elif re.search(r"\b(number|float)\b", expected) and "whole number" not in expected:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"a number is written bare, e.g. --set {key}=0.001"
    elif re.search(r"\b(whole number|int|integer)\b", expected):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"a whole number is written bare, e.g. --set {key}=8"
    return None  # text was expected, or the kind was right and the value is wrong (the check says why)


def _assignments(items) -> list[tuple[str, str, object]]:
    """(key, text, TOML value or :data:`_NOT_TOML`) of the ``KEY=TEXT`` items of ``--set``."""
    import tomllib  # small, and needed only on the way out of an error

    out = []
    for item in items or []:
        if not isinstance(item, str) or "=" not in item:
            continue
        key, text = (part.strip() for part in item.split("=", 1))
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = _NOT_TOML
        out.append((key, text, value))
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexsim`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_requested(argv))
    args = parser.parse_args(argv)
    already_loaded = len(LOADED_FILES)
    format_warning = warnings.formatwarning  # a warning is one line too, while the command runs
    warnings.formatwarning = lambda message, category, *rest: f"flexsim {args.command}: warning: {message}\n"
    try:
        return int(args.func(args) or 0)
    except FlexsimError as exc:
        print(f"flexsim {args.command}: error: {_with_set_hint(str(exc), args)}", file=sys.stderr)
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
    except Exception as exc:  # last: only an exact solution asked outside its range is a user error
        if not _is_exact_solution_error(exc):
            raise
        print(f"flexsim {args.command}: error: the exact solution cannot be computed here: {exc}", file=sys.stderr)
        return 2
    finally:
        warnings.formatwarning = format_warning
        for kind, path, names in LOADED_FILES[already_loaded:]:  # loading a plugin file ran its code: say so
            print(f"flexsim: loaded {kind} file {path} (its code ran): {', '.join(names) or 'nothing registered'}",
                  file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
