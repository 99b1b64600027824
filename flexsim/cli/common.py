"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import json
import sys
import time
import tomllib

import numpy as np

from flexsim.errors import FlexsimError


def parse_assignments(items: list[str] | None, option: str = "--set") -> dict[str, object]:
    """``["link.EI=1.2", "mesh.elements=8"]`` -> ``{"link.EI": 1.2, "mesh.elements": 8}`` (TOML values)."""
    out: dict[str, object] = {}
    for item in items or []:
        if "=" not in item:
            raise FlexsimError(f"{option} {item!r}: expected key=value, e.g. {option} link.EI=2.9")
        key, text = item.split("=", 1)
        key, text = key.strip(), text.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key] = value
    return out


def add_jobs_option(parser, what: str) -> None:
    """``--jobs N``: local worker processes for ``what``; the one default (:func:`flexsim.pool.default_jobs`) is in the help."""
    from flexsim.pool import default_jobs  # the pool module imports nothing heavy

    parser.add_argument("--jobs", type=int, metavar="N",
                        help=f"local worker processes {what} (default: the cores this process may use, "
                             f"{default_jobs()} here)")


def jobs_of(args) -> int:
    """The ``--jobs`` of ``args``, checked (>= 1), or the default (:func:`flexsim.pool.default_jobs`)."""
    from flexsim.pool import default_jobs

    if args.jobs is None:
        return default_jobs()
    if args.jobs < 1:
        raise FlexsimError(f"--jobs must be >= 1; got {args.jobs}")
    return int(args.jobs)


def print_json(data: object) -> None:
    """Print ``data`` as JSON (numpy scalars and arrays converted)."""
    print(json.dumps(data, indent=2, default=_to_builtin))


def _to_builtin(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


class Progress:
    """Progress of a long computation on stderr: percent done, simulated time, wall time and time left.

    On a terminal one line is rewritten in place; in a log (stderr not a
    terminal) a line is printed when the progress is first shown and then at
    each quarter of the work, so a run leaves at most five lines. Nothing is shown for work done within the
    first second. The time left is the linear estimate elapsed · (1 − f)/f
    at the fraction f done.

    Parameters
    ----------
    enabled
        False shows nothing (``--quiet``).
    stream
        Where to write; default ``sys.stderr``.
    """

    #: fractions at which a log gets a line
    LOG_STEPS = (0.25, 0.5, 0.75, 1.0)

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()
        self.shown = False
        self.logged = 0

    def line(self, fraction: float, t: float | None = None) -> str:
        """The progress text at `fraction` done (simulated time `t` [s] if given)."""
        elapsed = time.perf_counter() - self.start
        text = f"  {100 * fraction:5.1f} %"
        if t is not None:
            text += f"  t = {t:.4g} s"
        text += f"  ({elapsed:.1f} s wall"
        if 0 < fraction < 1:
            text += f", about {elapsed * (1 - fraction) / fraction:.0f} s left"
        return text + ")"

    def __call__(self, fraction: float, t: float | None = None) -> None:
        if not self.enabled or time.perf_counter() - self.start < 1.0:
            return
        if self.stream.isatty():
            print(self.line(fraction, t).ljust(72), end="\r", file=self.stream, flush=True)
            self.shown = True
            return
        if not self.shown or (self.logged < len(self.LOG_STEPS) and fraction >= self.LOG_STEPS[self.logged] - 1e-9):
            self.shown = True
            while self.logged < len(self.LOG_STEPS) and fraction >= self.LOG_STEPS[self.logged] - 1e-9:
                self.logged += 1
            print(self.line(fraction, t), file=self.stream, flush=True)

    def close(self) -> None:
        """End the line rewritten in place."""
        if self.shown and self.stream.isatty():
            print(file=self.stream)
