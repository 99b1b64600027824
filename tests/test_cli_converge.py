"""``flexsim converge`` on models and scenarios without an exact solution: refinement against the finest mesh."""

from __future__ import annotations

import json
from pathlib import Path

from flexsim.cli.app import main

REPO = Path(__file__).resolve().parents[1]


def test_two_link_model_is_refined_against_its_finest_mesh(capsys):
    assert main(["converge", str(REPO / "models" / "damaren1998.toml"), "--elements", "2,4,8", "--json",
                 "--quiet"]) == 0
    study = json.loads(capsys.readouterr().out)["self_refinement_study"]
    assert study["elements"] == [2, 4, 8]
    diff = study["relative_difference"]
    assert diff[-1] == [None] * 4 and all(0 < e < 1e-3 for e in diff[0])
    # cubic Hermite elements: eigenvalue error O(h^4) (Strang & Fix 1973, sec. 6.3); against a reference only
    # twice as fine the 2->4 estimate reads steeper, here 4.0-4.6 (see flexsim.studies.refinement)
    assert all(3.5 < order < 5.0 for order in study["observed_order"][0])


def test_scenario_without_exact_solution_studies_its_model(capsys):
    code = main(["converge", str(REPO / "scenarios" / "damaren1998_mu_tip_pd.toml"), "--elements", "1,2",
                 "--set", "link1.EI=2.0"])
    captured = capsys.readouterr()
    assert code == 0
    assert "no exact closed-loop solution" in captured.err
    assert "against its finest mesh, N = 2" in captured.out


def test_bad_elements_is_one_line_exit_2(capsys):
    assert main(["converge", str(REPO / "models" / "liu2016.toml"), "--elements", "8,4"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("flexsim converge: error: --elements '8,4': expected at least two increasing counts >= 1, "
                   "e.g. 2,4,8,16")
