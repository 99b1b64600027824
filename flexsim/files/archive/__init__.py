"""Write and read HDF5 result archives (layout: ``docs/archive.md``, format version 1).

An archive holds one run: its time base, named channels, optional field
data, resolved parameters and the provenance that says how it was obtained
(scenario and model text, solver settings, flexsim version, git commit and
platform), after EXUDYN's ``processing.GetVersionPlatformString`` and SfePy's
``HDF5MeshIO``.

:func:`write` is atomic: it writes a temporary file beside the target, sets
the root attribute ``completed`` as its very last action and only then
renames the file onto the target, so an archive at a path is always whole.
:func:`load` refuses files that are missing, not HDF5, not flexsim archives,
of an unknown version, incomplete, or inconsistent, with a one-line
:class:`~flexsim.errors.ArchiveError` ``"<path>: <fault>; <fix>"``.

Examples
--------
>>> path = write(result, "results/step.h5", provenance={"name": "step"})   # doctest: +SKIP
>>> archive = load(path)                                                     # doctest: +SKIP
>>> archive.channels["contact_force"][-1]                                    # doctest: +SKIP
"""

from flexsim.files.archive.layout import (
    BOOKKEEPING,
    FORMAT,
    FORMAT_VERSION,
    ROOT_METADATA,
    git_commit,
    platform_string,
)
from flexsim.files.archive.reader import Archive, load
from flexsim.files.archive.writer import temporary_path, write

__all__ = ["BOOKKEEPING", "FORMAT", "FORMAT_VERSION", "ROOT_METADATA", "Archive", "git_commit", "load",
           "platform_string", "temporary_path", "write"]
