"""The exact roots of Liu (2016) over every inertia ratio, and one clear error where a root is not computed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsim.exact.roots import K_MAX, ExactSolutionError, _g_theta, alpha_roots, beta_roots, theta_roots


@pytest.mark.parametrize("eps", [1e-6, 1e-3, 3.387e-2, 1.0, 1e3, 1e6])
def test_theta_roots_interlace_and_change_sign(eps):
    """Over the range of docs/model_files.md: c_{n-1} < β_n < nπ (the interlacing of the Notes), and eq. 33
    changes sign across each root (a relative step of 1e-10, far above the 4-eps tolerance of brentq)."""
    count = 60
    b = theta_roots(eps, count)
    c = np.concatenate([[0.0], beta_roots(count - 1)])
    n = np.arange(1, count + 1)
    assert np.all(b > c) and np.all(b < n * math.pi)
    for root in b[1:]:  # the first root is solved on the scaled small-β form; checked by its limit below
        assert np.sign(_g_theta(root * (1 - 1e-10), eps)) != np.sign(_g_theta(root * (1 + 1e-10), eps))


@pytest.mark.parametrize("eps", [1e-300, 1e-20, 1e-12])
def test_hub_free_limit(eps):
    """ε → 0: β_n = nπ − ε(nπ)³/2 to first order (the pinned-pinned link); its next term is O(ε²)."""
    n = np.arange(1, 41)
    expected = n * math.pi - 0.5 * eps * (n * math.pi) ** 3
    np.testing.assert_allclose(theta_roots(eps, 40), expected, rtol=1e-13)


@pytest.mark.parametrize("eps", [1e12, 1e20, 1e300])
def test_hub_clamped_limit(eps):
    """ε → ∞: β_1 = (3/ε)^¼ (the hub on the root stiffness 3EI/ℓ) and β_n = c_{n−1} + 1/(ε c_{n−1}³)."""
    b = theta_roots(eps, 40)
    c = beta_roots(39)
    np.testing.assert_allclose(b[0], (3.0 / eps) ** 0.25, rtol=1e-6 if eps < 1e16 else 1e-15)
    np.testing.assert_allclose(b[1:], c + 1.0 / (eps * c**3), rtol=1e-13)


def test_alpha_roots_bound_on_k():
    """k up to K_MAX = 0.999 is solved (zeros move out to β ≈ k/(1 − k)); above it one clear error names k."""
    roots = alpha_roots(K_MAX, 3)
    assert roots[0] > K_MAX / (1 - K_MAX)
    with pytest.raises(ExactSolutionError, match=r"k = 0\.9995.*0 <= k <= 0\.999"):
        alpha_roots(0.9995, 3)
    assert issubclass(ExactSolutionError, ValueError)
