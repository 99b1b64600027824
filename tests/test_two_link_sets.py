"""Diagnose with two hidden effects at once on two-link slews at large motion (flexsim.judge.large_motion).

The slews are synthesized as in tests/test_two_link_measurement.py (Damaren's slew with the example's multisine,
1 s at 1 kHz, a 32-element truth, white noise of the example's sizes) with two hidden effects of distinct kinds
drawn at random (seeded) from the two-link list, each at a random value in its range (the ranges of
``HIDDEN``: a few noise_std of effect at the low end). Diagnose must end with exactly those effects (kind and
option: the joint, link or input), each parameter within 10 %, and the applied model within 1.5 noise_std in
every channel (the chosen set's criterion, ``flexsim.judge.verdict.LEFT``).

The search's trials run in worker processes; the fit replays there carry the fit mesh's correction, which the
parent polishes (the winner's values, then each set's): ``test_workers_use_the_parents_correction`` checks that
the workers' fits see the parent's current correction, not the one of their first task.
"""

from __future__ import annotations

import uuid
from dataclasses import replace

import numpy as np
import pytest

from test_two_link_measurement import HIDDEN, NOISE, _slew, _spec

from flexsim.judge import large_motion
from flexsim.judge.candidates import candidates
from flexsim.judge.combine import screen_set
from flexsim.judge.fit import Job, channel_ratio, fit_stops
from flexsim.simulate.replay import input_matrix, simulate_outputs

#: the kinds the pairs are drawn from (``HIDDEN`` keys): gravity, joint viscous friction, Kelvin-Voigt damping,
#: actuator lag, a tip mass
KINDS = ("gravity", "viscous_joint_1", "viscous_all", "kelvin_voigt_link_2", "lag_all", "tip2_mass")


def _pair(seed: int) -> list[dict]:
    """Two hidden effects of distinct kinds (registry names), each at a log-uniform value in its range."""
    rng = np.random.default_rng(seed)
    while True:
        a, b = (KINDS[i] for i in rng.choice(len(KINDS), size=2, replace=False))
        if HIDDEN[a][0]["name"] != HIDDEN[b][0]["name"]:
            break
    out = []
    for case in (a, b):
        declaration, key, (lo, hi) = HIDDEN[case]
        out.append({**declaration, key: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))})
    return out


def _check_set(d, hidden, meas=None, spec=None):
    """Exactly the hidden set (kinds and options), each parameter within 10 %, the applied model within 1.5 noise."""
    def options(declaration):
        return {k: v for k, v in declaration.items() if k != "name" and not isinstance(v, float)}

    found = {f.candidate.name: f for f in d.effects}
    assert set(found) == {h["name"] for h in hidden}, f"hidden {hidden}: found {list(found)}; {d.description}"
    for h in hidden:
        fit = found[h["name"]]
        assert {k: fit.candidate.options.get(k) for k in options(h)} == options(h)
        for key, true in h.items():
            if isinstance(true, float):
                assert fit.parameters[key] == pytest.approx(true, rel=0.10), f"{h}: {fit.parameters}"
    assert all(ch.error_noise < 1.5 for ch in d.final.channels.values()), {
        c: ch.error_noise for c, ch in d.final.channels.items()}
    # the error falls step by step
    scores = [st.score for st in d.selection.steps]
    assert all(b < a for a, b in zip(scores, scores[1:]))
    if meas is not None:  # the applied model, compared on its own, is within 1.5 noise_std too
        from flexsim.judge.compare import compare_spec

        applied = replace(spec, effects=tuple(spec.effects) + tuple(f.declaration() for f in d.effects))
        comparison, _ = compare_spec(applied, meas, modes=False, max_elements=32)
        assert all(ch.error_noise < 1.5 for ch in comparison.channels.values())


def test_workers_use_the_parents_correction():
    """The search's fits in worker processes see the correction the parent holds now (after a polish), not the
    nominal one the workers built their problem with at their first task."""
    from flexsim.judge.diagnose import _Runner, _start_pool

    spec = _spec(4)
    hidden = [{"name": "gravity", "g": 1.0}]
    meas = _slew(spec, 0.2, hidden, elements=8)
    outputs = list(NOISE)
    large = large_motion.LargeMotion(spec, large_motion.ModelChoice("nonlinear", True, (0, 0), {}, ""),
                                     large_motion.InitialAngles((0.0, 0.0), how="stated"))
    fine = large_motion.nonlinear_model(spec, 8, (0.0, 0.0))
    converged = dict(zip(outputs, simulate_outputs(
        fine, meas.time, input_matrix(fine, meas), outputs, meas.input_hold)[0].T))
    settings = large_motion.fit_settings(large, meas, outputs, converged, elements=4, fine_elements=8)
    R0 = np.column_stack([(meas.channels[n].values - converged[n]) / NOISE[n] for n in outputs])
    split = 120
    stops = fit_stops(np.sum(np.clip(R0**2 - 1, 0, None), axis=1), split + 1)
    job = Job(spec=spec, measurement=meas, outputs=outputs, sigma=dict(NOISE), split=split, stops=stops,
              elements=8, heldout0=channel_ratio(R0[split:]), full0=channel_ratio(R0), large_motion=settings)
    problem = job.problem()
    model0 = problem.base_build([])
    cands = {c.name: c for c in candidates(model0, outputs, ["gravity", "kelvin_voigt_damping"])[0]}
    items = [([cands["gravity"]], [{"g": 0.9}]), ([cands["kelvin_voigt_damping"]], [{"c": 1e-4}])]

    def here():
        return [screen_set(job, problem, model0, members, tables) for members, tables in items]

    pool = _start_pool(2)
    if pool is None:
        pytest.skip("no worker processes in this environment")
    try:
        runner = _Runner(job, problem, model0, pool, uuid.uuid4().hex, lambda text: None)
        nominal = runner("screen", items)  # the workers build their problem, with the nominal correction
        assert nominal == here()
        # the correction at the gravity fitted (as large_motion.polish leaves it in the parent's problem)
        problem.settings.correction = large_motion.correction_at(problem, [{"name": "gravity", "g": 1.0}])
        polished = here()
        assert polished != nominal  # the correction changes the fits: the test can tell them apart
        assert runner("screen", items) == polished
        assert runner.pool is not None  # the results came from the workers
    finally:
        pool.close()


def test_correction_at_makes_the_fit_replay_the_fine_one():
    """At the parameters it was evaluated at, the corrected fit-mesh replay equals the fine replay (to round-off):
    the fixed point of the defect correction (large_motion.polish)."""
    spec = _spec(4)
    meas = _slew(spec, 0.2, elements=8)
    outputs = list(NOISE)
    large = large_motion.LargeMotion(spec, large_motion.ModelChoice("nonlinear", True, (0, 0), {}, ""),
                                     large_motion.InitialAngles((0.0, 0.0), how="stated"))
    fine = large_motion.nonlinear_model(spec, 8, (0.0, 0.0))
    U = input_matrix(fine, meas)
    converged = dict(zip(outputs, simulate_outputs(fine, meas.time, U, outputs, meas.input_hold)[0].T))
    settings = large_motion.fit_settings(large, meas, outputs, converged, elements=4, fine_elements=8)
    job = Job(spec=spec, measurement=meas, outputs=outputs, sigma=dict(NOISE), split=100, stops=[100],
              elements=8, heldout0=np.ones(6), full0=np.ones(6), large_motion=settings)
    problem = job.problem()
    effects = [{"name": "gravity", "g": 1.5}, {"name": "kelvin_voigt_damping", "link": "all", "c": 5e-4}]
    Y_fine, _ = simulate_outputs(settings.fine(effects), meas.time, U, outputs, meas.input_hold)
    scale = np.max(np.abs(Y_fine), axis=0)
    nominal_error = np.max(np.abs(problem.simulate(problem.base_build(effects)) - Y_fine), axis=0)
    problem.settings.correction = large_motion.correction_at(problem, effects)
    error = np.max(np.abs(problem.simulate(problem.base_build(effects)) - Y_fine), axis=0)
    assert np.all(error <= 1e-12 * scale)  # an identity: (y_fit + y_fine - y_fit) - y_fine, round-off only
    assert np.all(nominal_error > 1e3 * error)  # and the nominal correction was off at these parameters


def _gravity_and_joint_2_viscous():
    """A 0.5 s slew with gravity and viscous friction at joint 2 (values drawn in the ranges of ``HIDDEN``)."""
    rng = np.random.default_rng(2)
    hidden = []
    for declaration, key, (lo, hi) in (HIDDEN["gravity"], ({"name": "joint_viscous_friction", "joint": "2"}, "b",
                                                            HIDDEN["viscous_joint_1"][2])):
        hidden.append({**declaration, key: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))})
    spec = _spec(8)
    return hidden, spec, _slew(spec, 0.5, hidden)


#: the candidates of the default case: gravity and joint viscous friction (joint 1, 2 or all: the variants
#: compete for the second place)
PAIR_CANDIDATES = ["gravity", "joint_viscous_friction"]


@pytest.mark.slow(reason="a 0.5 s slew through the two-link search: 13 s on the idle 2-core machine")
def test_diagnose_finds_gravity_and_viscous_friction_at_joint_2():
    """The default suite's case (10-20 s on the 2-core machine at load 1-5)."""
    from flexsim.judge.diagnose import diagnose

    hidden, spec, meas = _gravity_and_joint_2_viscous()
    d = diagnose(spec, meas, names=PAIR_CANDIDATES, max_elements=32)
    _check_set(d, hidden)
    assert [st.action for st in d.selection.steps] == ["add gravity", "add joint_viscous_friction at joint 2"]


@pytest.mark.slow(reason="the default case diagnosed twice, in one process and on two workers: 32-48 s at load 5")
def test_the_set_does_not_depend_on_the_workers():
    """The search's tasks give the same numbers in the worker processes as in this one (the correction each
    task carries is the parent's): the same set, values and uncertainties to the last bit."""
    from flexsim.judge.diagnose import diagnose

    _, spec, meas = _gravity_and_joint_2_viscous()
    found = []
    for workers in (1, 2):
        d = diagnose(spec, meas, names=PAIR_CANDIDATES, max_elements=32, workers=workers)
        found.append([(f.candidate.key, f.parameters, f.uncertainty) for f in d.effects] + [d.selection.score])
    assert found[0] == found[1]


#: seeds of the drawn pairs (``_pair``), each a slow case
SLOW_PAIRS = (1, 2, 3)


@pytest.mark.slow(reason="a 1 s slew with two hidden effects through the whole two-link catalog: 30-60 s each on "
                         "the 2-core machine at load 2-3")
@pytest.mark.parametrize("seed", SLOW_PAIRS)
def test_diagnose_finds_two_hidden_two_link_effects(seed):
    from flexsim.judge.diagnose import diagnose

    hidden = _pair(seed)
    spec = _spec(8)
    meas = _slew(spec, 1.0, hidden)
    d = diagnose(spec, meas, max_elements=32)
    _check_set(d, hidden, meas, spec)
