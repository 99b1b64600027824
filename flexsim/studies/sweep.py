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

Points run in worker processes on the local cores (:class:`concurrent.futures.ProcessPoolExecutor`,
``spawn``) or on an existing Dask cluster (``scheduler="tcp://HOST:PORT"``; needs the
optional ``dask[distributed]``). A point is a pure function of its task
(:func:`~flexsim.studies.sweep_point.evaluate_point`), and both kinds of worker run one BLAS thread (Dask's
nannies set it by default, :data:`WORKER_ENVIRONMENT` does it locally), so both
give the same numbers to the bit.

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

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
from pathlib import Path
from typing import Callable

import numpy as np

from flexsim.errors import SweepError, located
from flexsim.files.sweep_archive import FORMAT, FORMAT_VERSION, SweepArchive, load, write
from flexsim.studies.sweep_plan import Sweep, parse_values, plan, scale_of
from flexsim.studies.sweep_point import evaluate_point

__all__ = ["FORMAT", "FORMAT_VERSION", "Sweep", "SweepArchive", "SweepError", "parse_values", "scale_of", "plan",
           "evaluate_point", "run", "write", "load"]

#: how long to wait for a Dask scheduler to answer
CONNECT_TIMEOUT = "10s"


def _new_archive(sweep: Sweep, path: Path) -> SweepArchive:
    n = len(sweep.values)
    assignments = {key: np.array([sweep.assignments(i)[key] for i in range(n)], dtype=float) for key in sweep.keys}
    return SweepArchive(path=path, spec=sweep.spec(), spec_hash=sweep.spec_hash, values=np.array(sweep.values),
                        assignments=assignments, done=np.zeros(n, bool), errors=[""] * n, wall_time=np.zeros(n))


#: progress(done, total, reused) callback
Progress = Callable[[int, int, int], None]


#: environment of the local worker processes: one BLAS thread each, as Dask's nannies set by default
#: (``distributed.nanny.pre-spawn-environ``), so that the cores are not oversubscribed and both run alike
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """Set environment variables for the processes started inside the block, then restore them."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _in_process_batches(tasks: list[dict]):
    """Yield the points one by one, computed in this process."""
    for task in tasks:
        yield [evaluate_point(task)]


def _local_batches(tasks: list[dict], jobs: int):
    """Yield lists of finished points, computed by ``jobs`` local worker processes."""
    # spawn: fresh workers, no inherited threads or locks (fork of a threaded parent is unsafe);
    # the workers read the environment when they start, all of them on the first submissions
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context) as pool:
        with _environment(WORKER_ENVIRONMENT):
            pending = {pool.submit(evaluate_point, task) for task in tasks}
        try:
            while pending:
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                yield [f.result() for f in done]
        finally:
            for f in pending:
                f.cancel()


def _dask_batches(tasks: list[dict], scheduler: str):
    try:  # lazy: dask.distributed is optional and slow to import; only --scheduler needs it
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs dask.distributed, which is not installed; "
                         "install it with: pip install 'flexsim[dask]'") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
    try:
        futures = client.map(evaluate_point, tasks, pure=False)
        try:
            for batch in as_completed(futures, loop=client.loop).batches():
                yield [f.result() for f in batch]
        finally:
            client.cancel(futures)
    finally:
        client.close()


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
        (:data:`WORKER_ENVIRONMENT`), as Dask's workers have by default.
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
        if scheduler:
            batches = _dask_batches(todo, scheduler)
        elif in_process:
            batches = _in_process_batches(todo)
        else:
            batches = _local_batches(todo, max(1, int(jobs or os.cpu_count() or 1)))
        for batch in batches:
            for point in batch:
                state.store(point)
            write(state)
            if progress:
                progress(int(state.done.sum()), total, reused)
    return state
