"""``flexsim poles`` says what it shows for each kind of scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexsim.cli import poles
from flexsim.cli.app import main

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("controller,closed,exact,kind", [
    ("", "", False, "open_loop"),
    ("mu_tip_pd", "", False, "not_linear"),
    ("passive_pd", "passive_pd", True, "liu"),
    ("pd", "pd", False, "closed_loop"),
])
def test_scope_per_scenario_kind(controller, closed, exact, kind):
    got, text = poles.scope(controller, closed, exact)
    assert got == kind
    assert ("eq. 56" in text) == exact


def test_open_loop_shows_the_plant_modes(capsys):
    assert main(["poles", str(REPO / "scenarios" / "liu2016_open_loop.toml"), "--count", "2",
                 "--set", "mesh.elements=8"]) == 0
    out = capsys.readouterr().out
    assert "open loop (no controller)" in out and "exact (eq. 56)" not in out
    assert "cancellation" not in out
    rows = [line for line in out.splitlines() if line.strip().startswith(("1 ", "2 "))]
    assert len(rows) == 2  # not an empty table
    # first mode of the constrained arm: 3.795 Hz at 32 elements (flexsim modes); 8 elements within 1e-3
    assert float(rows[0].split()[-1]) == pytest.approx(3.795, rel=1e-3)


def test_exudyn_only_controller_is_named_and_no_exudyn_advice(capsys):
    assert main(["poles", str(REPO / "scenarios" / "damaren1998_mu_tip_pd.toml"), "--count", "2"]) == 0
    out = capsys.readouterr().out
    assert "'mu_tip_pd' runs only on the nonlinear arm" in out
    assert "solver.backend" not in out and "exact (eq. 56)" not in out
