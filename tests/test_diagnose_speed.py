"""The speed-ups of diagnose give the values of the full fit.

* The scan of a parameter evaluates every other point of its log grid, then the neighbours of the best and the
  points two away from it: along a grid whose cost falls towards one minimum, the same two start points as the
  scan of every grid point (checked here against that scan, point for point).
* Candidates that cannot win stop after their scan (``flexsim.judge.fit.can_win``): those fitted fully get the
  same values as without the screen (the same computation, from the same start points: equal to rounding), and
  every candidate stopped is one the full fit puts beyond 3 times the best held-out score (the candidates
  within it are refitted on the whole record, so none of them may be stopped).

Runs as tests/test_diagnose.py (1 s at 2 kHz, 6 elements, the example's noise levels, seeded).
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from flexsim.files import modelfile
from flexsim.judge.candidates import candidates
from flexsim.judge.diagnose import diagnose
from flexsim.judge.fit import Problem, Objective, log_grid
from flexsim.model.arms import ARMS
from flexsim.model.effects import apply_effects
from test_diagnose import ELEMENTS, MODEL, NOISE, PARAMS, measured_run

#: one hidden effect, and candidates of different kinds (a rate damping, a friction, a lag, a gain, a stiffness)
HIDDEN = [{"name": "kelvin_voigt_damping", "c": 1.5e-3}]
NAMES = ["kelvin_voigt_damping", "hub_viscous_friction", "actuator_lag", "sensor_gain", "parameter:link.EI"]


@pytest.fixture(scope="module")
def run():
    return measured_run(HIDDEN)


def _whole_grid_starts(obj: Objective, stop: int) -> list[np.ndarray]:
    """The scan over every grid point (the reference): the best point and the best one not next to it."""
    theta = obj.theta0.copy()
    starts = [theta]
    for i, name in enumerate(obj.names):
        grid = np.log(log_grid(*obj.bounds[name]))
        costs = []
        for g in grid:
            trial = theta.copy()
            trial[i] = g
            costs.append(float(np.sum(obj.fun(trial, stop) ** 2)))
        order = np.argsort(costs, kind="stable")
        theta = theta.copy()
        theta[i] = grid[order[0]]
        starts = [theta.copy()]
        second = next((j for j in order[1:] if abs(int(j) - int(order[0])) >= 2), None)
        if second is not None:
            starts.append(theta.copy())
            starts[-1][i] = grid[second]
        obj.last_costs = np.array(costs)
    return starts


def _one_minimum(costs: np.ndarray) -> bool:
    b = int(np.argmin(costs))
    return bool(np.all(np.diff(costs[: b + 1]) <= 0) and np.all(np.diff(costs[b:]) >= 0))


def test_halved_scan_gives_the_whole_grid_starts(run):
    outputs = list(NOISE)
    base = lambda extra: apply_effects(ARMS["constrained_single_link"].build(PARAMS, ELEMENTS), extra)  # noqa: E731
    model0 = base([])
    stop = run.time.size // 3
    problem = Problem(base, run, outputs, {c: run.channels[c].noise_std for c in outputs}, split=run.time.size // 2)
    cands, _ = candidates(model0, outputs, NAMES)
    checked = 0
    for cand in cands:
        reference = Objective(problem, cand, model0)
        whole = _whole_grid_starts(reference, stop)
        if not _one_minimum(reference.last_costs):
            continue  # the halved scan promises the same starts only along a cost with one minimum
        halved = Objective(problem, cand, model0)
        n0 = problem.evaluations
        starts = halved.scan(stop)
        used = problem.evaluations - n0
        assert len(starts) == len(whole) and all(np.array_equal(a, b) for a, b in zip(starts, whole)), cand.label
        size = reference.last_costs.size
        # every other point (ceil(n/2), the last one too), the two neighbours, the two points two away
        assert used <= (size + 1) // 2 + 1 + 4 + 2, f"{cand.label}: {used} replays for a grid of {size}"
        assert used < size
        checked += 1
    assert checked >= 4, f"only {checked} candidates have a cost with one minimum along the grid"


@pytest.fixture(scope="module")
def both(run):
    spec = modelfile.parse(tomllib.loads(MODEL.format(elements=ELEMENTS)), None)
    kw = dict(names=NAMES, refine=False, modes=False, workers=1)
    return diagnose(spec, run, screen=True, **kw), diagnose(spec, run, screen=False, **kw)


def test_screen_keeps_the_full_fit_values(both):
    screened, full = both
    assert screened.verdict == full.verdict == "kelvin_voigt_damping"
    by_key = {f.candidate.key: f for f in full.ranking}
    fitted = [f for f in screened.ranking if not f.stopped]
    stopped = [f for f in screened.ranking if f.stopped]
    assert stopped, "nothing was stopped: the screen saved nothing on this run"
    best = min(f.score for f in full.ranking)
    for f in fitted:
        ref = by_key[f.candidate.key]
        # the same fit from the same start points: equal up to rounding of the same operations
        for name, value in ref.parameters.items():
            assert f.parameters[name] == pytest.approx(value, rel=1e-12), f"{f.candidate.label}.{name}"
        assert f.score == pytest.approx(ref.score, rel=1e-12)
    for f in stopped:
        ref = by_key[f.candidate.key]
        assert ref.score > 3.0 * best, f"{f.candidate.label} was stopped but the full fit puts it within 3x the best"
        assert f.score >= ref.score * (1 - 1e-9) or f.score > 3.0 * best, f.candidate.label
        assert all(math.isinf(u) for u in f.uncertainty.values())
    # the winner's values, refitted on the whole record, are those of the full fit
    assert screened.effects[0].parameters["c"] == pytest.approx(full.effects[0].parameters["c"], rel=1e-12)
    assert screened.effects[0].parameters["c"] == pytest.approx(1.5e-3, rel=0.10)


def test_mode_identification_reports_progress():
    """identify_modes says what it does (compare's mode identification is not a silent wait) and still finds
    the mode: one mode of 12 Hz, damping ratio 0.05, driven by a chirp; noise 1 % of the response."""
    from flexsim.judge.modes import _mode_response, identify_modes

    fs, f0, zeta = 1000.0, 12.0, 0.05
    t = np.arange(0.0, 2.0, 1.0 / fs)
    u = np.sin(2 * np.pi * (1.0 * t + 10.0 * t**2))
    y = _mode_response(2 * np.pi * f0, zeta, 1.0 / fs, u, "linear")[:, :1]
    sigma = 0.01 * float(np.std(y))
    y = y + np.random.default_rng(3).normal(0.0, sigma, y.shape)
    lines: list[str] = []
    found = identify_modes(t, u[:, None], y, np.array([sigma]), [{"frequency_hz": 10.0, "damping_ratio": 0.02}],
                           progress=lines.append)
    assert any("grid pass 1/2" in x for x in lines) and any("grid pass 2/2" in x for x in lines)
    assert any("least squares" in x for x in lines)
    # noise 1 % of the response over 2000 samples: the frequency to well under 1 %, the damping to 10 %
    assert found[0]["frequency_hz"] == pytest.approx(f0, rel=0.01)
    assert found[0]["damping_ratio"] == pytest.approx(zeta, rel=0.10)


@pytest.mark.slow  # two whole diagnoses with a two-effect search (~20 s of CPU); the default suite has the search once
def test_search_in_the_pool_gives_the_same_set(run):
    """The refits and the search's fits in the worker pool give the values of the same fits one after the other."""
    from test_diagnose_sets import LINEAR, SETS

    m = measured_run(SETS["two"])
    spec = modelfile.parse(tomllib.loads(MODEL.format(elements=ELEMENTS)), None)
    kw = dict(names=LINEAR, refine=False, modes=False)
    pooled, alone = diagnose(spec, m, workers=2, **kw), diagnose(spec, m, workers=1, **kw)
    assert [f.candidate.key for f in pooled.effects] == [f.candidate.key for f in alone.effects]
    assert len(pooled.effects) == 2
    for a, b in zip(pooled.effects, alone.effects):
        for name, value in b.parameters.items():
            # the same operations in another process (one BLAS thread each): equal to rounding
            assert a.parameters[name] == pytest.approx(value, rel=1e-12), f"{a.candidate.label}.{name}"
