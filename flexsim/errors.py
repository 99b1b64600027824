"""Exception classes of flexsim, and the one ``did_you_mean`` of its messages.

Every error that a user can cause with a file or an argument is one of these;
the command-line interface prints its message on one line and exits with 2.
Each message names the file (when there is one), the field, what was
expected and, when obvious, the fix.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class FlexsimError(Exception):
    """Base class of the errors that the command line reports as user errors."""


class ModelFileError(FlexsimError, ValueError):
    """A model file is missing, unreadable or invalid."""


class ScenarioError(FlexsimError, ValueError):
    """A scenario file is missing, unreadable or invalid."""


class MeasurementFormatError(FlexsimError, ValueError):
    """A measurement file does not follow ``shared/formats/measurement.md``."""


class ArchiveError(FlexsimError, ValueError):
    """A result archive is missing, incomplete or not a flexsim archive."""


class SweepError(FlexsimError, ValueError):
    """A sweep specification or archive is invalid."""


class IntegrationError(FlexsimError, RuntimeError):
    """A time integration failed (unstable step, non-finite state, singular system)."""


class PluginError(FlexsimError, ValueError):
    """An effect, controller, integrator or signal plugin is unknown or misused."""


def located(path: object, field: str | None, message: str) -> str:
    """Format ``"<path>: <field>: <message>"``, leaving out the parts that are None."""
    parts = [str(p) for p in (path, field) if p not in (None, "")]
    parts.append(message)
    return ": ".join(parts)


def did_you_mean(word: object, names: Iterable[str], template: str = " (did you mean {!r}?)", cutoff: float = 0.5) -> str:
    """``template`` filled with the known name nearest to ``word`` (difflib), or ``""`` when none is near.

    Parameters
    ----------
    word
        What the user wrote.
    names
        The known names.
    template
        Text around the suggestion; ``"; did you mean {!r}?"`` after a list of the known names.
    cutoff
        Similarity in [0, 1] below which nothing is suggested (``difflib.get_close_matches``).
    """
    near = difflib.get_close_matches(str(word), [str(n) for n in names], n=1, cutoff=cutoff)
    return template.format(near[0]) if near else ""
