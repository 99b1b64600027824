"""Parameter sweeps: one scalar (or several tied together) over a range, points in parallel, one archive.

A sweep varies the keys ``keys`` together through the values x_i ·
``scale`` (``scale`` from :func:`scale_of` of a ``per`` expression, so that
x can be a ratio such as m_t/m_ℓ), and at each point evaluates either

* ``kind = "modes"`` (the target is a model file): natural frequencies [Hz]
  and, for the two-link arm, J_α (Damaren 1998, eq. 33) at the configuration
  θ̄; keys are model parameters (``tip1.mass``), ``mesh.elements`` or
  ``config.theta1`` / ``config.theta2`` [rad];
* ``kind = "run"`` (the target is a scenario file): the run's summary figures,
  final value, peak |.| and RMS of every channel, and whether it succeeded;
  keys are anything ``flexsim run --set`` takes (model parameters,
  ``solver.dt``, controller parameters).

Points run in the one worker pool, :class:`flexsim.pool.Pool`: spawned processes on the local cores or
an existing Dask cluster (``scheduler="tcp://HOST:PORT"``; needs the optional ``dask[distributed]``). A
point is a pure function of its task (:func:`~flexsim.studies.sweep_point.evaluate_point`), and both kinds
of worker run one BLAS thread, so both give the same numbers to the bit.

The sweep is planned by :mod:`flexsim.studies.sweep_plan`, each point
evaluated by :mod:`flexsim.studies.sweep_point`, the state kept in the sweep
archive of :mod:`flexsim.files.sweep_archive` and drawn by
:mod:`flexsim.plots.sweep`; this module runs the points. Every finished point
is stored as it completes (points finishing together in one write), so the
file on disk is always a whole sweep state. A sweep started again with the
same specification (same ``spec_hash``: target text, keys, values, overrides,
options) reuses the points already done.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from flexsim.errors import SweepError, located
from flexsim.files.sweep_archive import FORMAT, FORMAT_VERSION, SweepArchive, load, write
from flexsim.pool import Pool
from flexsim.studies.sweep_plan import Sweep, parse_values, plan, scale_of
from flexsim.studies.sweep_point import evaluate_point

__all__ = ["FORMAT", "FORMAT_VERSION", "Sweep", "SweepArchive", "SweepError", "parse_values", "scale_of", "plan",
           "evaluate_point", "run", "write", "load"]


def _new_archive(sweep: Sweep, path: Path) -> SweepArchive:
    n = len(sweep.values)
    assignments = {key: np.array([sweep.assignments(i)[key] for i in range(n)], dtype=float) for key in sweep.keys}
    return SweepArchive(path=path, spec=sweep.spec(), spec_hash=sweep.spec_hash, values=np.array(sweep.values),
                        assignments=assignments, done=np.zeros(n, bool), errors=[""] * n, wall_time=np.zeros(n))


#: progress(done, total, reused) callback
Progress = Callable[[int, int, int], None]


def run(sweep: Sweep, path: str | os.PathLike, *, jobs: int | None = None, scheduler: str | None = None,
        overwrite: bool = False, progress: Progress | None = None, in_process: bool = False) -> SweepArchive:
    """Evaluate the points of ``sweep`` not yet in the archive at ``path``, storing each as it completes.

    Parameters
    ----------
    sweep
        From :func:`plan`.
    path
        The sweep archive (its directory must exist). If it holds this sweep
        (equal ``spec_hash``), its finished points are reused.
    jobs
        Local worker processes (default: the number of cores), each with one BLAS thread
        (:data:`flexsim.pool.WORKER_ENVIRONMENT`), as Dask's workers have by default.
    scheduler
        Address of a running Dask scheduler, ``tcp://HOST:PORT``; the points then run there
        (the workers must have flexsim installed; run sweeps read their scenario and model
        files at the paths given, so the workers must see the same files).
    overwrite
        Discard an archive at ``path`` that holds another sweep (otherwise an error).
    progress
        Called as progress(done, total, reused) after each stored batch.
    in_process
        Evaluate the points one after the other in this process (no workers; for debugging
        and tests). This process's BLAS may run several threads, whose different order of
        summation can change the last bits of large models (48 elements per link) against
        the workers'.

    Returns
    -------
    SweepArchive
        The final state (also on disk).

    Raises
    ------
    SweepError
        The archive holds another sweep and ``overwrite`` is false, or the scheduler is unreachable.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise SweepError(located(path, None, f"directory {str(path.parent)!r} does not exist; create it first"))
    state = None
    if path.exists():
        try:
            old = load(path)
        except SweepError:
            if not overwrite:
                raise
            old = None
        if old is not None and old.spec_hash == sweep.spec_hash:
            state = old
        elif old is not None and not overwrite:
            raise SweepError(located(path, None, "holds another sweep (different target, keys, values or options); "
                                     "give another -o or pass --overwrite to discard it"))
    if state is None:
        state = _new_archive(sweep, path)
        write(state)
    state.path = path
    todo = [sweep.task(i) for i in range(len(sweep.values)) if not state.done[i]]
    reused = int(state.done.sum())
    total = len(sweep.values)
    if progress:
        progress(reused, total, reused)
    if todo:
        workers = 0 if in_process and not scheduler else min(max(1, int(jobs or os.cpu_count() or 1)), len(todo))
        with Pool(workers, scheduler=scheduler) as pool:
            for batch in pool.batches(evaluate_point, [(task,) for task in todo]):
                for _, point in batch:
                    state.store(point)
                write(state)
                if progress:
                    progress(int(state.done.sum()), total, reused)
    return state
