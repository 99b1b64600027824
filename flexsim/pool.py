"""The one worker pool: independent tasks in local processes with one BLAS thread each, or on a Dask cluster.

Diagnose fits its candidates with it, and sweeps evaluate their points with
it. The matrices flexsim works with are small (tens to hundreds of states):
BLAS threads cost more than they give, and two processes on two cores beat
one process with two threads. So every worker runs one BLAS thread, set for
its whole life when it starts: through :class:`blas_threads` (OpenBLAS
already loaded in a forked worker) and :data:`WORKER_ENVIRONMENT` (read by a
spawned worker's BLAS when it loads); Dask's nannies set the same
variables by default (``distributed.nanny.pre-spawn-environ``), so local
and Dask workers give the same numbers to the bit.

API
---
:class:`Pool` ``(workers=None, *, scheduler=None, start="spawn", initializer=None, initargs=(), warm=False)``
    ``workers`` local processes (default: the CPU count); ``scheduler="tcp://HOST:PORT"`` uses a
    running Dask scheduler instead (needs the optional ``dask[distributed]``); ``workers=0`` runs
    every task in the calling process, in order (debugging, tests, one core).
    ``start="fork"`` forks where the platform allows it (Linux): the workers inherit the
    parent's memory (user plugins loaded, large read-only state) with no re-import;
    ``"spawn"`` starts fresh interpreters (no inherited threads or locks; the calling script
    must be guarded by ``if __name__ == "__main__":``). ``initializer(*initargs)`` runs once in
    every worker (on every Dask worker, through ``Client.run``). ``warm=True`` starts the local
    processes now, so that they are ready when the first tasks come.
``pool.batches(fn, arguments)`` -> iterator of lists of ``(index, result)``
    Calls ``fn(*arguments[i])`` for every i in the workers and yields the results in the order
    they finish, those finishing together in one list (so that a caller storing results can
    write once per list). An exception of a task is raised from the iterator; tasks not yet
    started are cancelled when the iterator is closed or raises.
``pool.close()``, or ``with Pool(...) as pool:``
    Cancels what has not started, waits for the rest, stops the workers (closes the Dask client).
:func:`default_jobs` ``()``
    The one default of ``--jobs`` (every command that has it): the cores this process may run on.

``fn`` and its arguments cross processes: module-level functions and picklable data.

Raises :class:`flexsim.errors.FlexsimError` when Dask is asked for but not installed, or its
scheduler cannot be reached.

Examples
--------
A sweep (points are pure functions of their task; spawned workers or Dask give the same bits)::

    with Pool(0 if in_process else min(jobs, len(todo)), scheduler=scheduler) as pool:
        for batch in pool.batches(evaluate_point, [(task,) for task in todo]):
            for _, point in batch:
                state.store(point)
            write(state)                 # one archive write per batch

Diagnose (forked workers inherit the loaded user effects; each caches its problem by a token)::

    pool = Pool(2, start="fork", initializer=_worker_init, initargs=(files,), warm=True)
    for batch in pool.batches(_worker_fit, [(token, job, c.name, c.options) for c in order]):
        ...
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
from typing import Callable, Iterator, Sequence

from flexsim.errors import FlexsimError

#: environment of the local worker processes: one BLAS thread each, as Dask's nannies set by default
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: how long to wait for a Dask scheduler before giving up
CONNECT_TIMEOUT = "10s"


def default_jobs() -> int:
    """Worker processes when the command line does not say (``--jobs``): the cores this process may run on.

    ``os.sched_getaffinity`` where the platform has it (a container or ``taskset`` limits it), else the CPU count.
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, int(os.cpu_count() or 1))


class blas_threads:
    """Context manager: run OpenBLAS with ``n`` threads inside, restore on exit.

    The replay's matrices are small (tens to hundreds of states): threads
    cost more than they give (a 6000-sample replay of 32 elements runs about
    5x faster on one thread on a 2-core machine). Done as threadpoolctl
    does, by calling ``openblas_set_num_threads`` of the loaded OpenBLAS
    libraries through ctypes; a no-op where none is found.
    """

    def __init__(self, n: int = 1) -> None:
        self.n = int(n)
        self.saved: list = []

    @staticmethod
    def _libraries():
        found = []
        try:
            with open("/proc/self/maps") as fh:
                paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and ".so" in line})
        except OSError:
            return found
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for prefix in ("scipy_openblas", "openblas"):
                for suffix in ("64_", "_64_", "", "_"):
                    get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    if get is not None and put is not None:
                        found.append((get, put))
                        break
                else:
                    continue
                break
        return found

    def __enter__(self):
        try:
            for get, put in self._libraries():
                self.saved.append((put, int(get())))
                put(self.n)
        except Exception:  # never let a speed-up break a run
            self.saved = []
        return self

    def __exit__(self, *exc):
        for put, n in self.saved:
            try:
                put(n)
            except Exception:
                pass
        self.saved = []
        return False


@contextlib.contextmanager
def environment(values: dict[str, str]):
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


def _start_worker(initializer: Callable | None, initargs: tuple) -> None:
    """Every worker's start: one BLAS thread for its whole life, then the caller's initializer."""
    blas_threads(1).__enter__()
    if initializer is not None:
        initializer(*initargs)


def _ready() -> bool:
    return True


class Pool:
    """Local worker processes (one BLAS thread each) or a Dask cluster (module docstring)."""

    def __init__(self, workers: int | None = None, *, scheduler: str | None = None, start: str = "spawn",
                 initializer: Callable | None = None, initargs: tuple = (), warm: bool = False) -> None:
        if start not in ("fork", "spawn"):
            raise ValueError(f"start must be 'fork' or 'spawn'; got {start!r}")
        self.scheduler = scheduler
        self.workers = int(os.cpu_count() or 1) if workers is None else max(0, int(workers))
        self._executor = None
        self._client = None
        if scheduler:
            self._client = _dask_client(scheduler)
            if initializer is not None:
                self._client.run(_start_worker, initializer, tuple(initargs))
        elif self.workers > 0:
            if start == "fork" and "fork" not in multiprocessing.get_all_start_methods():
                start = "spawn"
            context = multiprocessing.get_context(start)
            self._executor = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=context,
                                                    initializer=_start_worker, initargs=(initializer, tuple(initargs)))
            if warm:
                with environment(WORKER_ENVIRONMENT):
                    for _ in range(self.workers):
                        self._executor.submit(_ready)
        elif initializer is not None:
            initializer(*initargs)

    @property
    def in_process(self) -> bool:
        """True when the tasks run in the calling process."""
        return self._executor is None and self._client is None

    def batches(self, fn: Callable, arguments: Sequence[tuple]) -> Iterator[list[tuple[int, object]]]:
        """Results ``(index, fn(*arguments[index]))`` in the order they finish, in lists (module docstring)."""
        arguments = [tuple(a) for a in arguments]
        if self.in_process:
            for i, args in enumerate(arguments):
                yield [(i, fn(*args))]
            return
        if self._client is not None:
            yield from self._dask_batches(fn, arguments)
            return
        # the workers read the environment when they start, all of them on the first submissions
        with environment(WORKER_ENVIRONMENT):
            index = {self._executor.submit(fn, *args): i for i, args in enumerate(arguments)}
        pending = set(index)
        try:
            while pending:
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                yield [(index[f], f.result()) for f in sorted(done, key=index.get)]
        finally:
            for f in pending:
                f.cancel()

    def _dask_batches(self, fn: Callable, arguments: list[tuple]):
        from distributed import as_completed  # optional dependency, imported with the client

        futures = [self._client.submit(fn, *args, pure=False) for args in arguments]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for batch in as_completed(futures, loop=self._client.loop).batches():
                yield [(index[f.key], f.result()) for f in batch]
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        """Cancel the tasks not started, wait for the others, stop the workers."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> "Pool":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


def _dask_client(scheduler: str):
    """A client of the Dask scheduler at ``scheduler`` (``tcp://HOST:PORT``)."""
    try:
        from distributed import Client  # optional dependency: only a Dask pool needs it
    except ImportError:
        raise FlexsimError("--scheduler needs dask.distributed, which is not installed; "
                           "install it with: pip install 'flexsim[dask]'") from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise FlexsimError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
