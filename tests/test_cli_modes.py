"""``flexsim modes`` against the exact roots of Liu (2016) eq. 33 over the hub-to-link inertia ratio ε."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import MODELS
from flexsim.cli.app import main
from flexsim.exact.roots import theta_roots
from flexsim.linear.modal import natural_frequencies, rigid_mode_count
from flexsim.files import modelfile

LIU = MODELS / "liu2016.toml"


@pytest.mark.parametrize("ratio", [1e-3, 1e-2, 1e-1, 1.0, 10.0, 30.0, 100.0, 1e3])
def test_modes_follow_the_exact_roots_over_the_inertia_ratio(capsys, ratio):
    """ε = I_h/(ρℓ³) from 1e-3 (hub free: β_n → nπ) to 1e3 (hub on the root stiffness: β_1 → (3/ε)^¼).

    32 Hermite elements converge the first four frequencies to 1e-5 (docs/model_files.md: 1e-6 for the first
    modes at the nominal ε); they bound them from above (Rayleigh-Ritz), up to the round-off of the
    eigensolver, 1e-9 relative. Above ε ≈ 10 the lowest mode used to be dropped as a rigid-body zero.
    """
    spec = modelfile.load(LIU)
    rho, length, ei = (spec.params[k] for k in ("link.mass_per_length", "link.length", "link.EI"))
    inertia = ratio * rho * length**3
    assert main(["modes", str(LIU), "--set", f"hub.inertia={inertia!r}", "--count", "4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    fe = np.array(data["frequencies_hz"])
    exact = theta_roots(ratio, 4) ** 2 / np.sqrt(rho * length**4 / ei) / (2 * np.pi)
    np.testing.assert_allclose(np.array(data["exact_frequencies_hz"]), exact, rtol=1e-12)
    assert fe.shape == (4,)
    rel = (fe - exact) / exact
    assert np.all(rel < 1e-5), rel
    assert np.all(rel > -1e-9), rel


def test_heavy_hub_first_mode_is_the_hub_on_the_root_stiffness():
    """At ε = 1e3 ω_1² → 3EI/(ℓ I_h) (Liu 2016, theta_roots Notes), eleven decades below the highest FE mode."""
    spec = modelfile.load(LIU)
    rho, length, ei = (spec.params[k] for k in ("link.mass_per_length", "link.length", "link.EI"))
    inertia = 1e3 * rho * length**3
    omega, _ = natural_frequencies(modelfile.build(spec.with_overrides({"hub.inertia": inertia})), None)
    assert omega[0] ** 2 / omega[-1] ** 2 < 1e-10
    # the first correction of β⁴ = 3/ε is of relative order 1/ε: 1e-3
    np.testing.assert_allclose(omega[0] ** 2, 3 * ei / (length * inertia), rtol=2e-3)


def test_rigid_modes_are_the_null_space_of_the_stiffness():
    """The two-link arm's joint angles are free: two rigid modes, whatever the mesh; the constrained link has none."""
    damaren = modelfile.load(MODELS / "damaren1998.toml")
    for elements in (1, 4, 16):
        model = modelfile.build(damaren.with_overrides({"mesh.elements": elements}))
        omega, _ = natural_frequencies(model, None, include_rigid=True)
        assert np.count_nonzero(omega == 0) == 2
        assert natural_frequencies(model, None)[0].size == omega.size - 2
    liu = modelfile.build(modelfile.load(LIU))
    assert natural_frequencies(liu, None)[0].size == natural_frequencies(liu, None, include_rigid=True)[0].size
    # a free-free spring of two masses: one rigid mode, found whatever the units of its coordinates
    k = 1e-12 * np.array([[1.0, -1.0], [-1.0, 1.0]])
    assert rigid_mode_count(k) == 1
    assert rigid_mode_count(np.diag([1e-12, 1e12])) == 0
