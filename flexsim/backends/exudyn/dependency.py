"""exudyn, the optional dependency of this backend: imported on first use, named when missing."""

from __future__ import annotations

import warnings

from flexsim.errors import FlexsimError

#: the exudyn release this adapter is written and tested for
EXUDYN_VERSION = "1.13.6"


class ExudynUnavailable(FlexsimError, ImportError):
    """exudyn is not installed (or not importable): the exudyn backend cannot run."""


#: the exudyn module once imported
_EXU = None


def require_exudyn():
    """Import exudyn (with its ``itemInterface`` and ``beams``) on first use; name the missing dependency clearly.

    exudyn is imported here, lazily, and nowhere else: it is a heavy optional
    dependency (a C++ extension), and flexsim runs without it on the custom backend.

    Raises
    ------
    ExudynUnavailable
        exudyn cannot be imported; the message says how to install it.
    """
    global _EXU
    if _EXU is not None:
        return _EXU
    try:
        # lazy: the optional heavy dependency is loaded by the first exudyn run only
        import exudyn
        import exudyn.beams  # noqa: F401
        import exudyn.itemInterface  # noqa: F401
    except ImportError as exc:
        raise ExudynUnavailable(
            f"solver.backend = \"exudyn\" needs the Python package exudyn=={EXUDYN_VERSION}, which cannot be "
            f"imported ({exc}); install it with: pip install exudyn=={EXUDYN_VERSION}, or run with "
            "solver.backend = \"custom\""
        ) from None
    if getattr(exudyn, "__version__", "") != EXUDYN_VERSION:
        warnings.warn(
            f"the exudyn backend is tested with exudyn {EXUDYN_VERSION}; found {exudyn.__version__}",
            stacklevel=2,
        )
    _EXU = exudyn
    return exudyn
