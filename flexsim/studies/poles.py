"""The assembled closed loop of a scenario: model, poles, and the matching exact solution."""

from __future__ import annotations

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.exact import closed_loop_poles
from flexsim.exact.roots import ExactSolutionError
from flexsim.files import scenario as scenario_mod
from flexsim.linear import statespace
from flexsim.model.arms.constrained_single_link import exact_parameters
from flexsim.simulate.runner import resolve

#: controllers whose loop has the exact solution of Liu (2016), sec. 7
LIU_CONTROLLERS = ("passive_pd", "passive_pd_modal")


def closed_loop(sc: scenario_mod.Scenario):
    """(closed-loop model, signals, controller info) of a scenario, as the runner resolves it."""
    rs = resolve(sc)
    return rs.model, rs.signals, rs.controller_info


def sort_poles(p: np.ndarray) -> np.ndarray:
    """Sorted by |imag|, then |real| (conjugates adjacent, negative imaginary part first)."""
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((np.sign(p.imag), np.abs(p.real), np.round(np.abs(p.imag), 9)))]


def loop_poles(sc: scenario_mod.Scenario) -> dict:
    """Poles [rad/s] of a scenario's assembled linear loop, with the exact ones where known.

    Where Liu's exact solution exists for the scenario's kind but not for its values (k >= 1), the
    reason is ``exact_unavailable`` and ``exact_poles`` is None.
    Eigenvalues whose real part is zero to round-off (|Re| <= 1e-9 |p|) are
    reported apart as ``hidden_poles``: with the FE-beam compensator they are
    the plant-compensator modes at the clamped-pinned frequencies, which
    neither λ_d excites nor λ shows (the cancellation that makes f passive).
    """
    model, _, info = closed_loop(sc)
    p = statespace.poles(model)
    hidden = np.abs(p.real) <= 1e-9 * np.maximum(1.0, np.abs(p))
    visible = sort_poles(p[~hidden])
    out = {
        "elements": sc.model.elements,
        "controller": info.get("name", ""),
        "poles": [[float(z.real), float(z.imag)] for z in visible],
        "hidden_poles": [[float(z.real), float(z.imag)] for z in sort_poles(p[hidden])],
        "exact_poles": None,
    }
    if model.info.get("compensator_elements"):
        out["compensator_elements"] = int(model.info["compensator_elements"])
        out["compensator_modes"] = 2 * int(model.info["compensator_elements"]) - 1
    elif info.get("name") == "passive_pd_modal":
        out["compensator_modes"] = int(info["parameters"].get("compensator_modes", 6))
    try:
        exact = exact_loop_poles(sc, count=max(1, int(np.sum(visible.imag > 0) + np.sum(visible.imag == 0))))
    except ExactSolutionError as exc:   # e.g. k >= 1, outside Liu's eq. 34: the FE loop's poles still stand
        out["exact_unavailable"] = str(exc)
        exact = None
    if exact is not None:
        out["exact_poles"] = [[float(z.real), float(z.imag)] for z in exact]
    return out


def exact_loop_poles(sc: scenario_mod.Scenario, count: int = 20):
    """Exact poles (roots of Liu eq. 56) for a Liu force-control scenario, both signs of imag; else None."""
    if sc.model.arm != "constrained_single_link" or sc.model.effects:
        return None
    if sc.controller.get("name") not in LIU_CONTROLLERS:
        return None
    c = sc.controller
    upper = closed_loop_poles(exact_parameters(sc.model.params), c.get("k", 0.7), c["kp"], c["kd"], count)
    both = np.concatenate([upper, np.conj(upper[upper.imag > 0])])
    return sort_poles(both)


def require_liu(sc: scenario_mod.Scenario) -> None:
    if exact_loop_poles(sc, 1) is None:
        raise FlexsimError(
            f"{sc.path or sc.name}: no exact closed-loop solution for this scenario (needs the constrained arm "
            f"without effects and a controller among {LIU_CONTROLLERS})"
        )
