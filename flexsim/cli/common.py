"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import inspect
import json
import math
import re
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


def _about(seconds: float) -> str:
    """A rough duration: ``about 12 s``, ``about 3 min``, ``under 1 s``."""
    if seconds < 1:
        return "under 1 s"
    return f"about {seconds:.0f} s" if seconds < 120 else f"about {seconds / 60:.0f} min"


class StageProgress:
    """Lines of progress on stderr, with the elapsed time and, for the stages that can be estimated, the time left.

    Called with the lines of :func:`flexsim.judge.compare.compare_spec` and :func:`flexsim.judge.diagnose.diagnose`
    (their ``progress`` callback). Two kinds of stage get an estimate:

    * the mesh refinement (``mesh n vs 2n elements: max difference d noise_std``): while d is above the
      tolerance and the mesh below its limit (the defaults of ``compare_spec``), the next stage replays
      4n elements. It is estimated as the stage just done times 2^p, with p the growth exponent of the
      replay time with the mesh (time ∝ N^p) measured from the last two stages, clipped to [1, 3], and
      p = 2 before two stages are known (a dense state of about 4N coordinates, O(N²) per sample);
    * the candidate fits (``[i/N] ...``): the candidates left at the mean time per candidate so far.

    Parameters
    ----------
    enabled
        False shows nothing (``--quiet``).
    stream
        Where to write; default ``sys.stderr``.
    """

    MESH = re.compile(r"mesh (\d+) vs (\d+) elements: max difference ([-+0-9.eE]+|nan|inf)")
    FIT = re.compile(r"\[(\d+)/(\d+)\]")

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()
        self.last = self.start  # time of the previous line
        self.stages: list[float] = []  # durations of the mesh stages so far [s]
        self.fits_start: float | None = None

    @staticmethod
    def _refinement_limits() -> tuple[float, int]:
        """(tolerance [noise_std], max_elements) of the refinement, as compare_spec declares them."""
        from flexsim.judge.compare import compare_spec  # loaded already when its lines arrive

        parameters = inspect.signature(compare_spec).parameters
        return float(parameters["tolerance"].default), int(parameters["max_elements"].default)

    def estimate(self, text: str, now: float) -> str:
        """The time-left note of a progress line (empty when the line's stage cannot be estimated)."""
        mesh = self.MESH.search(text)
        if mesh:
            self.stages.append(now - self.last)
            fine, difference = int(mesh.group(2)), float(mesh.group(3))
            tolerance, max_elements = self._refinement_limits()
            if not (difference > tolerance and fine < max_elements):
                return ""
            p = 2.0
            if len(self.stages) >= 2 and self.stages[-2] > 0:
                p = min(3.0, max(1.0, math.log2(max(self.stages[-1], 1e-9) / self.stages[-2])))
            return f"next: {fine} vs {2 * fine} elements, {_about(self.stages[-1] * 2**p)}"
        fit = self.FIT.search(text)
        if fit:
            done, total = int(fit.group(1)), int(fit.group(2))
            if self.fits_start is None:
                self.fits_start = self.last  # the first fit began after the line before it
            if 0 < done < total:
                return f"{_about((now - self.fits_start) * (total - done) / done)} left for the candidates"
        return ""

    def __call__(self, text: str) -> None:
        now = time.perf_counter()
        note = self.estimate(text, now)
        self.last = now
        if self.enabled:
            print(f"[{now - self.start:6.1f} s] {text}" + (f"  ({note})" if note else ""), file=self.stream, flush=True)
