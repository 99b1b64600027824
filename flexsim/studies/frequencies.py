"""Natural frequencies of a model file's arm beside the exact ones; for the two-link arm also J_α (Damaren 1998).

For the two-link arm the frequencies are those of the unconstrained modes at a
configuration θ̄ (default θ̄ = (0, 90°)), with the tip-motion ratio J_α of each
mode (eq. 33). The tables are plain data (JSON-compatible), as ``flexsim modes`` prints them.
"""

from __future__ import annotations

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.files import modelfile
from flexsim.linear import modal
from flexsim.model import kinematics
from flexsim.model.arms import ARMS, two_link

__all__ = ["frequencies"]


def _finite_or_none(values) -> list:
    """Values as a list, with infinities as None (JSON has no infinity)."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(values, dtype=float)]


def frequencies(spec: modelfile.ModelSpec, count: int, theta=None, basis: str | None = None, mu: float = 1.0) -> dict:
    """FE and exact natural frequencies [Hz] of a model spec; for two_link also J_α and the configuration.

    Parameters
    ----------
    spec
        The model.
    count
        How many modes.
    theta
        Two-link configuration θ̄ [rad] (default (0, π/2)).
    basis
        Two-link link discretization (default ``hermite``).
    mu
        μ of the c_α vectors (two-link).
    """
    if spec.arm == "two_link":
        return _two_link_frequencies(spec, count, theta, basis or "hermite", mu)
    if theta is not None or basis is not None:
        raise FlexsimError(f"--config and --basis apply to two_link models; {spec.name} is {spec.arm}")
    model = modelfile.build(spec)
    omega, _ = modal.natural_frequencies(model, count)
    exact = None
    arm = ARMS[spec.arm]
    if hasattr(arm, "exact_frequencies") and not spec.effects:
        exact = arm.exact_frequencies(spec.params, count)
    return {
        "model": spec.name,
        "elements": spec.elements,
        "frequencies_hz": (omega / (2 * np.pi)).tolist(),
        "exact_frequencies_hz": None if exact is None else (np.asarray(exact) / (2 * np.pi)).tolist(),
    }


def _two_link_frequencies(spec: modelfile.ModelSpec, count: int, theta, basis: str, mu: float) -> dict:
    if spec.effects:
        raise FlexsimError(f"{spec.name}: modes of a two_link model with effects are not supported; remove [[effects]]")
    theta = two_link.DEFAULT_CONFIGURATION if theta is None else tuple(theta)
    elements = 1 if basis == "linear" else spec.elements
    try:
        mq = two_link.modal_quantities(spec.params, elements, theta, mu=mu, basis=basis)
    except ValueError as exc:
        raise FlexsimError(f"{spec.name}: {exc}") from None
    k = slice(0, count)
    return {
        "model": spec.name,
        "arm": spec.arm,
        "elements": elements,
        "basis": basis,
        "configuration_rad": {"theta1": theta[0], "theta2": theta[1]},
        "tip_position_m": kinematics.forward(mq.arm.props, theta).tolist(),
        "mu": mu,
        "frequencies_hz": _finite_or_none(mq.frequencies_hz[k]),
        "J_alpha": mq.J_alpha[k].tolist(),
        "b_alpha": mq.b_alpha[:, k].T.tolist(),
        "c_alpha": mq.c_alpha[:, k].T.tolist(),
        "exact_frequencies_hz": None,
    }
