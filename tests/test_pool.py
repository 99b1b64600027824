"""The worker pool: in this process, in local processes (one BLAS thread each), results as they finish."""

from __future__ import annotations

import os

import pytest

from flexsim.pool import WORKER_ENVIRONMENT, Pool


def _collect(pool, fn, arguments):
    out = {}
    for batch in pool.batches(fn, arguments):
        for i, value in batch:
            out[i] = value
    return out


def test_in_process_in_order():
    with Pool(0) as pool:
        assert pool.in_process
        assert list(pool.batches(pow, [(2, 3), (3, 2)])) == [[(0, 8)], [(1, 9)]]


def test_spawned_workers_run_one_blas_thread():
    with Pool(2) as pool:
        out = _collect(pool, os.getenv, [("OPENBLAS_NUM_THREADS",), ("OMP_NUM_THREADS",), ("MKL_NUM_THREADS",)])
    assert out == {0: "1", 1: "1", 2: "1"} == {i: WORKER_ENVIRONMENT[k] for i, k in
                                               enumerate(("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))}


def test_forked_workers_run_the_initializer():
    with Pool(2, start="fork", initializer=os.environ.__setitem__, initargs=("FLEXSIM_POOL_TEST", "yes"),
              warm=True) as pool:
        out = _collect(pool, os.getenv, [("FLEXSIM_POOL_TEST",)] * 4)
    assert out == {i: "yes" for i in range(4)}
    assert "FLEXSIM_POOL_TEST" not in os.environ


def test_a_failing_task_raises():
    with Pool(2) as pool:
        with pytest.raises(ValueError, match="invalid literal"):
            _collect(pool, int, [("12",), ("x",)])


def test_unknown_start_method():
    with pytest.raises(ValueError, match="start must be 'fork' or 'spawn'; got 'thread'"):
        Pool(1, start="thread")
