"""Diagnose with several hidden effects at once, and with one the catalog lacks.

Runs are synthesized as in tests/test_diagnose.py (1 s at 2 kHz, 6 elements in the synthesis and the fit,
seeded noise at the example's levels) with two or three hidden effects of distinct kinds drawn at random
(seeded) from the catalog, each inside a range where it is visible above the noise. The loop diagnose ->
apply -> diagnose again must end with exactly the hidden set, each parameter within 10 %, every channel of
the applied model within 1.5 x noise, and the second diagnosis "none". A first-order low-pass filter on one
sensor (no candidate describes it) must give "unexplained" naming that channel as sensor-only.

The fits try the linear candidates (the nonlinear Coulomb friction replays take ~20 s of each diagnosis on
this record); the full catalog is in the slow test.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from flexsim.files import modelfile
from flexsim.files.measurement import Channel, Measurement
from flexsim.judge.combine import alternatives
from flexsim.judge.diagnose import LEFT, diagnose
from test_diagnose import ELEMENTS, MODEL, measured_run

#: the linear candidates tried by the fast tests
LINEAR = ["kelvin_voigt_damping", "hub_viscous_friction", "contact_compliance", "tip_rotary_inertia", "actuator_lag",
          "sensor_gain", "parameter:hub.inertia", "parameter:link.EI", "parameter:link.mass_per_length"]

rng = np.random.default_rng(20261217)


def _log_uniform(lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _factor():
    return float(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.08, 0.2))


#: kind -> (draw of a declaration, the parameter checked); ranges as tests/test_diagnose.py
DRAWS = {
    "kelvin_voigt_damping": (lambda: {"c": _log_uniform(5e-4, 3e-3)}, "c"),
    "hub_viscous_friction": (lambda: {"b": _log_uniform(5e-3, 3e-2)}, "b"),
    "contact_compliance": (lambda: {"stiffness": _log_uniform(300.0, 3e3)}, "stiffness"),
    "actuator_lag": (lambda: {"time_constant": _log_uniform(5e-4, 3e-3)}, "time_constant"),
    "sensor_gain": (lambda: {"gain": _factor(), "channel": str(rng.choice(["contact_force", "root_moment"]))}, "gain"),
    "parameter:link.EI": (lambda: {"value": 2.9046 * _factor()}, "value"),
}


def _hidden(count: int) -> list[dict]:
    kinds = rng.choice(sorted(DRAWS), size=count, replace=False)
    return [{"name": str(k), **DRAWS[str(k)][0]()} for k in kinds]


SETS = {"two": _hidden(2), "three": _hidden(3)}

#: a hub inertia 15 % high that a tip rotary inertia mimics alone: the greedy path takes the tip inertia first and
#: then refuses the hub inertia as correlated with it; the swap step replaces it
MIMICKED = [{"name": "kelvin_voigt_damping", "c": 1e-3}, {"name": "actuator_lag", "time_constant": 1.5e-3},
            {"name": "parameter:hub.inertia", "value": 0.0115}]


@pytest.fixture(scope="module")
def spec():
    return modelfile.parse(tomllib.loads(MODEL.format(elements=ELEMENTS)), None)


def _declared(fit) -> dict:
    return fit.declaration()


@pytest.mark.parametrize("case", [pytest.param(c, id=c, marks=pytest.mark.slow if c == "three" else ())
                                  for c in SETS])  # the random three-effect search: ~10 s, with -m slow
def test_hidden_set_found(spec, case):
    hidden = SETS[case]
    m = measured_run(hidden)
    d = diagnose(spec, m, names=LINEAR, refine=False, modes=False)
    found = {f.candidate.name: f for f in d.effects}
    assert set(found) == {h["name"] for h in hidden}, f"hidden {hidden}: found {list(found)}; {d.description}"
    assert d.verdict == d.effects[0].candidate.name
    for h in hidden:
        key = DRAWS[h["name"]][1]
        fit = found[h["name"]]
        if h["name"] == "sensor_gain":
            assert fit.candidate.options["channel"] == h["channel"]
        assert fit.parameters[key] == pytest.approx(h[key], rel=0.10), f"{h['name']}: {fit.parameters}"
    for channel, ch in d.final.channels.items():
        assert ch.error_noise <= 1.5, f"{channel}: {ch.error_noise:.3g} x noise with {list(found)} applied"
    # the error falls step by step and the JSON lists the set in the order chosen
    scores = [st.score for st in d.selection.steps]
    assert all(b < a for a, b in zip(scores, scores[1:]))
    data = d.to_json()
    assert [e["effect"] for e in data["effects"]] == [f.candidate.name for f in d.effects]
    # diagnosing the applied model: nothing is missing
    applied = replace(spec, effects=tuple(spec.effects) + tuple(_declared(f) for f in d.effects))
    again = diagnose(applied, m, names=LINEAR, refine=False, modes=False)
    assert again.verdict == "none", again.description


@pytest.mark.slow(reason="12 s on the idle 2-core machine; test_sensor_low_pass_that_pulls_the_set_is_named covers "
                         "the verdict and the naming in the default suite")
def test_sensor_low_pass_is_unexplained(spec):
    """A first-order low-pass (time constant 3 ms, 53 Hz) on the contact-force sensor: no candidate describes it."""
    m = measured_run([])
    channels = dict(m.channels)
    c = channels["contact_force"]
    dt = float(m.time[1] - m.time[0])
    a = math.exp(-dt / 3e-3)
    filtered = np.empty_like(c.values)
    filtered[0] = c.values[0]
    for k in range(1, c.values.size):  # exact discretization of y' = (u - y)/tau for a held sample
        filtered[k] = a * filtered[k - 1] + (1 - a) * c.values[k]
    channels["contact_force"] = Channel("contact_force", filtered, c.unit, "output", c.noise_std)
    m = Measurement(time=m.time, channels=channels, arm=m.arm, parameters=m.parameters)
    d = diagnose(spec, m, names=LINEAR, refine=False, modes=False)
    assert d.verdict == "unexplained" and d.winner is None and d.effects == []
    assert "contact_force" in d.description and "sensor-only effect on contact_force" in d.description, d.description
    assert d.final is not None and d.final.channels["contact_force"].error_noise > LEFT


def test_apply_writes_the_whole_set(tmp_path):
    """--apply's text for a set: every member as an [[effects]] table, in order; the file loads and builds."""
    from flexsim.judge.apply import applied_model_text
    from flexsim.judge.candidates import Candidate, CandidateFit
    from flexsim.model.effects import get_effect

    model = tmp_path / "nominal.toml"
    model.write_text(MODEL.format(elements=ELEMENTS))
    spec = modelfile.load(model)
    fits = []
    for name, options, values in [("kelvin_voigt_damping", {}, {"c": 1.5e-3}),
                                  ("sensor_gain", {"channel": "contact_force"}, {"gain": 0.9})]:
        effect = get_effect(name)()
        options = effect.option_values(options)
        fits.append(CandidateFit(Candidate(effect, options, effect.key(options), effect.label(options)),
                                 parameters=values, uncertainty={k: 0.01 * v for k, v in values.items()}))
    target = tmp_path / "nominal+kelvin_voigt_damping+sensor_gain.toml"
    target.write_text(applied_model_text(spec, fits, "run.h5", name=target.stem, target=target))
    applied = modelfile.load(target)
    assert [e["name"] for e in applied.effects] == ["kelvin_voigt_damping", "sensor_gain"]
    assert applied.effects[0]["c"] == 1.5e-3 and applied.effects[1]["gain"] == 0.9
    assert applied.effects[1]["channel"] == "contact_force" and applied.name == target.stem
    modelfile.build(applied)


def _assert_found(d, hidden: list[dict], rel: float) -> None:
    """The diagnosis ``d`` chose exactly the ``hidden`` effects, each value within ``rel``, and the applied model
    matches within 1.5 x noise."""
    found = {f.candidate.name: f for f in d.effects}
    assert set(found) == {h["name"] for h in hidden}, d.description
    for h in hidden:
        key = next(k for k in h if k != "name")
        assert found[h["name"]].parameters[key] == pytest.approx(h[key], rel=rel)
    assert max(ch.error_noise for ch in d.final.channels.values()) <= 1.5


def test_a_mimicked_effect_is_swapped_out(spec):
    """MIMICKED among five candidates (the three hidden, the tip inertia that mimics the hub inertia, and hub
    friction): the search takes the tip inertia first, swaps it for the hub inertia and ends with the hidden
    set, each value within 10 %, the applied model within 1.5 x noise."""
    names = [h["name"] for h in MIMICKED] + ["tip_rotary_inertia", "hub_viscous_friction"]
    d = diagnose(spec, measured_run(MIMICKED), names=names, refine=False, modes=False)
    actions = [st.action for st in d.selection.steps]
    assert actions[0] == "add tip_rotary_inertia", actions  # the trap: the mimic is the best single candidate
    assert "swap tip_rotary_inertia for parameter:hub.inertia" in actions, actions
    _assert_found(d, MIMICKED, rel=0.10)


#: a set the first two starts miss (benchmarks/bench_diagnose.py --sets 10 --small, seed 20261218): the compliance
#: mimics the softer link and the link mass the tip inertia; the third start, from the tip inertia, finds it
THIRD_START = [{"name": "parameter:link.EI", "value": 2.473}, {"name": "hub_viscous_friction", "b": 0.01339},
               {"name": "tip_rotary_inertia", "inertia": 0.007303}]


@pytest.mark.slow(reason="8.5 s on the idle 2-core machine, beyond the default suite's budget")
def test_a_set_the_first_two_starts_miss_is_found_from_the_third(spec):
    """THIRD_START among five candidates: the searches from the contact compliance and from the link mass end off
    (hundreds x noise held out); the one from the tip rotary inertia finds the hidden set, each value within 1 %."""
    names = ["contact_compliance", "parameter:link.mass_per_length", "tip_rotary_inertia", "parameter:link.EI",
             "hub_viscous_friction"]
    d = diagnose(spec, measured_run(THIRD_START), names=names, refine=False, modes=False)
    assert [st.action for st in d.selection.steps][0] == "add tip_rotary_inertia", d.selection.steps
    assert any("the search started from contact_compliance" in n and "from parameter:link.mass_per_length" in n
               for n in d.selection.notes), d.selection.notes
    _assert_found(d, THIRD_START, rel=0.01)


def test_alternatives_are_the_other_sets_within_the_noise_of_the_chosen_score():
    """combine.alternatives: other member sets only, every held-out channel within LEFT, a score within
    3 / sqrt(2 n_b p) of the chosen one's (600 held-out samples, 3 channels: 5 %); the best of each set."""
    job = SimpleNamespace(measurement=SimpleNamespace(time=np.zeros(1000)), split=400,
                          outputs=["hub_angle", "contact_force", "root_moment"])
    cand = {k: SimpleNamespace(key=k, label=k) for k in "abcde"}

    def trial(score, worst=1.0):
        return {"score": score, "heldout": {"hub_angle": worst, "contact_force": 1.0, "root_moment": 1.0},
                "tables": [{"x": score}]}

    judged = [([cand["a"], cand["b"]], trial(1.10)),          # the chosen set itself
              ([cand["a"], cand["c"]], trial(1.14)),          # within 5 %: kept
              ([cand["a"], cand["c"]], trial(1.12)),          # the same set judged better: this one is kept
              ([cand["a"], cand["d"]], trial(1.16)),          # 5.5 % above: not
              ([cand["b"], cand["e"]], trial(1.05, worst=1.6)),   # a channel above LEFT: not
              ([cand["c"], cand["b"], cand["a"]], trial(1.09))]   # another set, better: kept, first
    out = alternatives(job, [cand["a"], cand["b"]], 1.10, judged)
    assert [a["effects"] for a in out] == [["c", "b", "a"], ["a", "c"]]
    assert [a["score"] for a in out] == [1.09, 1.12] and out[1]["parameters"] == [{"x": 1.12}]


#: three hidden effects (benchmarks/bench_diagnose.py --sets 10 --small --seed 7) that another set fits as well
AMBIGUOUS = [{"name": "sensor_gain", "gain": 0.8373156224262642, "channel": "hub_angle"},
             {"name": "parameter:link.EI", "value": 3.4705064723556776},
             {"name": "parameter:link.mass_per_length", "value": 0.3561627358138814}]


@pytest.mark.slow(reason="6 s on the idle 2-core machine, beyond the default suite's budget")
def test_a_set_the_data_cannot_tell_from_another_is_said_so(spec):
    """AMBIGUOUS: link stiffness, hub inertia and a hub-angle gain, and link stiffness, hub inertia and link mass,
    both fit to 1.12 x noise held out (a stiffness and a mass scaled together shift the frequencies as the hub
    inertia does); the search names the one it did not choose beside the one it did."""
    d = diagnose(spec, measured_run(AMBIGUOUS), names=LINEAR, refine=False, modes=False)
    chosen = {f.candidate.name for f in d.effects}
    assert max(ch.error_noise for ch in d.final.channels.values()) <= 1.5
    assert d.selection.alternatives, d.description
    other = set(d.selection.alternatives[0]["effects"])
    assert other != chosen and {"parameter:link.EI", "parameter:hub.inertia"} <= other | chosen
    assert "do not tell the chosen set from" in d.description


def test_sensor_low_pass_that_pulls_the_set_is_named(spec):
    """A 2 ms low-pass on the hub-angle sensor on top of Kelvin-Voigt damping: the set chosen to follow it
    spreads the error over the other channels; refitted without the hub angle it matches them (within 1.5
    noise), so the report names the hub angle as a sensor-only effect (flexsim.judge.sensor_only)."""
    m = measured_run([{"name": "kelvin_voigt_damping", "c": 1e-3}])
    channels = dict(m.channels)
    c = channels["hub_angle"]
    a = math.exp(-float(m.time[1] - m.time[0]) / 2e-3)
    filtered = np.empty_like(c.values)
    filtered[0] = c.values[0]
    for k in range(1, c.values.size):
        filtered[k] = a * filtered[k - 1] + (1 - a) * c.values[k]
    channels["hub_angle"] = Channel("hub_angle", filtered, c.unit, "output", c.noise_std)
    m = Measurement(time=m.time, channels=channels, arm=m.arm, parameters=m.parameters)
    # the candidates whose joint fit the filter pulls (damping, a lag), a hub friction and the sensor gains
    names = ["kelvin_voigt_damping", "actuator_lag", "hub_viscous_friction", "sensor_gain"]
    d = diagnose(spec, m, names=names, refine=False, modes=False)
    assert d.verdict == "unexplained" and d.effects == []
    assert "sensor-only effect on hub_angle" in d.description, d.description
