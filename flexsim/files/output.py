"""Output paths: checked before the work starts, guarded by a lock while it runs.

Every command that writes a file calls :func:`check_output` first, so that a
path that cannot be written (a directory, a missing or read-only directory, a
parent that is a regular file, a suffix that does not match the format, an
existing file that is not ours to replace) fails in one line before a
simulation or a fit has run. :class:`OutputLock` holds ``.<name>.lock`` beside
the target for the whole command, so that a second writer to the same path
fails instead of silently winning; :func:`remove_stale_temporaries` removes the
hidden temporary files that killed writers left behind.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

import h5py

from flexsim.errors import ArchiveError, FlexsimError, located

#: the suffixes each written format accepts
SUFFIXES = {"archive": (".h5", ".hdf5"), "measurement": (".h5", ".hdf5", ".csv"), "figure": (".png", ".pdf", ".svg"),
            "json": (".json",)}


def _pid_alive(pid: int) -> bool:
    """True when a process with id ``pid`` exists (signal 0 probes without sending)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def is_flexsim_archive(path: Path) -> bool:
    """True when ``path`` is an HDF5 file whose root attribute ``format`` is a flexsim format."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", b"")
    except (OSError, KeyError, ValueError):
        return False
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    return str(fmt).startswith("flexsim")


def check_output(path: str | os.PathLike, kind: str = "archive", force: bool = False,
                 option: str = "-o") -> Path:
    """Check, before any work, that ``path`` can be written as a file of ``kind``.

    Parameters
    ----------
    path
        The output file.
    kind
        ``"archive"`` (HDF5), ``"measurement"`` (HDF5 or CSV), ``"figure"`` (PNG, PDF or SVG, as matplotlib writes them) or ``"json"``: the
        suffixes allowed (:data:`SUFFIXES`).
    force
        Replace an existing file that is not a flexsim archive (``--force``).
    option
        The command-line option that named the path, for messages.

    Returns
    -------
    Path

    Raises
    ------
    FlexsimError
        One line naming the path, the fault and the fix.
    """
    path = Path(path)
    where = f"{option} {path}"
    suffixes = SUFFIXES[kind]
    if path.exists() and path.is_dir():
        raise FlexsimError(located(where, None, f"is a directory; give a file name, e.g. {path / ('out' + suffixes[0])}"))
    if path.suffix.lower() not in suffixes:
        raise FlexsimError(located(where, None, f"suffix {path.suffix or '(none)'!r} does not match the {kind} "
                                   f"format written; use {' or '.join(suffixes)}"))
    parent = path.parent
    for up in [parent, *parent.parents]:
        if up.exists():
            if not up.is_dir():
                raise FlexsimError(located(where, None, f"{str(up)!r} is a regular file, not a directory"))
            break
    if not parent.is_dir():
        raise FlexsimError(located(where, None, f"directory {str(parent)!r} does not exist; create it first"))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FlexsimError(located(where, None, f"directory {str(parent)!r} is not writable; choose another path"))
    try:  # the real test (a read-only file system, a full disk, rights that os.access does not see)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise FlexsimError(located(where, None, f"cannot write in directory {str(parent)!r} ({exc.strerror}); "
                                   "choose another path")) from None
    if path.exists():
        if not path.is_file():
            raise FlexsimError(located(where, None, "exists and is not a regular file; choose another path"))
        if not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222:  # mode bits: root passes os.access
            raise FlexsimError(located(where, None, "exists and is read-only; choose another path or make it writable"))
        if kind == "archive" and not force and not is_flexsim_archive(path):
            raise FlexsimError(located(where, None, "exists and is not a flexsim archive; refusing to replace it "
                                       "(give --force to replace it, or choose another path)"))
    return path


def check_output_directory(path: str | os.PathLike, option: str = "-o") -> Path:
    """Check, before any work, that the report directory ``path`` exists or can be created, and is writable.

    Raises
    ------
    FlexsimError
        ``path`` is a regular file, lies under one, or its parent is missing or read-only.
    """
    path = Path(path)
    where = f"{option} {path}"
    for up in [path, *path.parents]:
        if up.exists():
            if not up.is_dir():
                raise FlexsimError(located(where, None, f"{str(up)!r} is a regular file, not a directory; "
                                           "give a directory for the report"))
            if not os.access(up, os.W_OK | os.X_OK):
                raise FlexsimError(located(where, None, f"directory {str(up)!r} is not writable; choose another path"))
            break
    return path


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the hidden temporaries ``.<name>.tmp-<pid>`` beside ``path`` whose writer process is gone.

    Returns the files removed.
    """
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file of an output: ``.<name>.lock`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


class OutputLock:
    """Exclusive right to write ``path`` for the life of a command (a ``with`` block).

    The lock is the file ``.<name>.lock`` created with ``O_EXCL`` and holding
    the writer's process id. A lock whose process is gone (killed) is taken over.

    Raises
    ------
    ArchiveError
        Another live process holds the lock.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.lock = lock_path(self.path)
        self.held = False

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    pid = int(self.lock.read_text().strip() or "0")
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and _pid_alive(pid):
                    raise ArchiveError(located(self.path, None, f"another flexsim process (pid {pid}) is writing this "
                                               "file; wait for it or choose another path")) from None
                self.lock.unlink(missing_ok=True)  # its writer is gone
                continue
            except OSError as exc:
                if exc.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
                    raise ArchiveError(located(self.path, None, f"cannot write beside it ({exc.strerror})")) from None
                raise
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            self.held = True
            return
        raise ArchiveError(located(self.path, None, "cannot take the write lock; remove " + str(self.lock)))

    def release(self) -> None:
        if self.held:
            self.lock.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> "OutputLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
