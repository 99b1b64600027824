"""Contact-force control of the constrained arm (Liu 2016, sections 5-7).

Three pieces, each a linear system:

* the root-moment input (eq. 8): τ = u + EI v_xx(0, t), so that I_h θ'' = u (eq. 9);
* the parallel compensator T(ŝ, k) (eq. 37), making the virtual contact force
  f = λ + T u with the passive transfer function G_fu of eq. 34. It is
  realized with N_c modes from its exact zeros ω_δn and poles ω_βn (Table 1)
  and its exact static gain T(0) = 11(1 − k)/(40 ℓ ε):
  T_Nc(ŝ) = T(0) Π_{n≤Nc} (1 + ŝ²/ω_δn²) / (1 + ŝ²/ω_βn²);
* the passive PD law on f (eq. 44): u = −(k_p + k_d ŝ) ℓ ε (f − λ_d), with
  ŝ = t_s s and t_s = sqrt(ρ ℓ⁴/EI) (eq. 21): in physical time
  u = −ℓ ε [k_p (f − λ_d) + k_d t_s (f' − λ_d')].

The PD law is improper, but its loop with the compensator is not: with
e = λ − λ_d + y_T and the compensator's feedthrough T_∞ = T_Nc(∞) ≠ 0, the
state ζ = κ u + c_d (λ − λ_d), c_d = ℓ ε k_d t_s, κ = c_d T_∞, obeys

    ζ' = −u − ℓ ε k_p e − c_d C_T x_T',     u = (ζ − c_d (λ − λ_d)) / κ,

which is the PD law multiplied out (differentiate ζ and substitute). So the
whole controller is a proper linear system from (λ, root moment, λ_d) to τ,
assembled into the plant and integrated implicitly, with no derivative of a
measured signal.
"""

from __future__ import annotations

import warnings as _warnings

import numpy as np

from ..errors import PluginError
from ..model import Model
from ..params import Parameter
from .base import Controller, LinearRealization

#: k at which the passivity of ŝ G_fu is lost (Liu 2016, sec. 6)
PASSIVITY_LIMIT_K = 0.730


def _arm_constants(plant: Model) -> tuple[float, float, float]:
    """(ℓ, ε, t_s) of the constrained arm."""
    p = plant.params
    length, rho, EI, Ih = p["link.length"], p["link.mass_per_length"], p["link.EI"], p["hub.inertia"]
    return length, Ih / (rho * length**3), np.sqrt(rho * length**4 / EI)


def compensator_realization(plant: Model, k: float, modes: int):
    """(A_T, B_T, C_T, D_T) of T_Nc in physical time: a cascade of ``modes`` biquads.

    Each section (p²/z²)(ŝ² + z²)/(ŝ² + p²) = (p²/z²)[1 + (z² − p²)/(t_s² (s² + p²/t_s²))],
    p = ω_βn, z = ω_δn, has the states (x1, x1') with x1'' = −(p/t_s)² x1 + input.
    """
    from ..exact.roots import beta_roots, delta_roots

    if modes < 1:
        raise PluginError(f"compensator_modes must be >= 1; got {modes}")
    length, eps, ts = _arm_constants(plant)
    poles = beta_roots(modes) ** 4  # ω_βn² (dimensionless; ω_βn = c_n², Table 1)
    zeros = delta_roots(modes) ** 4  # ω_δn²
    gain = 11.0 * (1.0 - k) / (40.0 * length * eps)
    n = 2 * modes
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((1, n))
    D = np.array([[gain]])
    # series connection: section i takes the previous section's output
    # y_i = g_i (u_i + c_i x1_i), g_i = p²/z², c_i = (z² − p²)/t_s², u_{i+1} = y_i
    in_C = np.zeros((1, n))  # input of the current section as C_in x + D_in u
    in_D = 1.0
    for i, (p2, z2) in enumerate(zip(poles, zeros)):
        j = 2 * i
        A[j, j + 1] = 1.0
        A[j + 1, j] = -p2 / ts**2
        A[j + 1] += in_C[0]
        B[j + 1, 0] += in_D
        g, c = p2 / z2, (z2 - p2) / ts**2
        out_C = g * in_C.copy()
        out_C[0, j] += g * c
        in_C, in_D = out_C, g * in_D
    C = gain * in_C
    D = np.array([[gain * in_D]])
    return A, B, C, D


class RootMomentInput(Controller):
    """Root-moment input (Liu eq. 8): τ = u(t) + EI v_xx(0, t), so that I_h θ'' = u.

    The new input u [N m] is the reference ``control_input``.
    """

    name = "root_moment_input"
    sensors = ("root_moment",)
    references = ("control_input",)
    actuators = ("hub_torque",)

    def realization(self, plant: Model) -> LinearRealization:
        return LinearRealization(
            A=np.zeros((0, 0)), B_y=np.zeros((0, 1)), B_r=np.zeros((0, 1)), C=np.zeros((1, 0)),
            D_y=np.array([[1.0]]), D_r=np.array([[1.0]]), sensors=self.sensors, references=self.references,
            actuators=self.actuators, state_names=(),
        )


class PassivePD(Controller):
    """Passive PD on the virtual contact force with parallel compensation (Liu eqs. 8, 37, 44).

    See the module docstring for the realization.
    """

    name = "passive_pd"
    parameters = (
        Parameter("k", "1", "virtual contact force parameter k of eq. 34 (passive for k < 0.730)", 0.7, positive=False),
        Parameter("kp", "1", "proportional gain k_p of eq. 44 (dimensionless)", None),
        Parameter("kd", "1", "derivative gain k_d of eq. 44 (dimensionless)", None),
        Parameter("compensator_modes", "1", "modes N_c of the finite compensator T_Nc", 6),
    )
    sensors = ("contact_force", "root_moment")
    references = ("contact_force_reference",)
    actuators = ("hub_torque",)

    def realization(self, plant: Model) -> LinearRealization:
        k, kp, kd = float(self.params["k"]), float(self.params["kp"]), float(self.params["kd"])
        modes = int(self.params.get("compensator_modes", 6))
        length, eps, ts = _arm_constants(plant)
        A_T, B_T, C_T, D_T = compensator_realization(plant, k, modes)
        T_inf = float(D_T[0, 0])
        c_d = length * eps * kd * ts
        c_p = length * eps * kp
        if not (kd > 0 and T_inf != 0):
            raise PluginError("passive_pd needs kd > 0 (the realization divides by kd * T(inf))")
        kappa = c_d * T_inf
        nT = A_T.shape[0]
        # controller states (x_T, zeta); sensors (lambda, root_moment); reference lambda_d
        # u = (zeta - c_d (lambda - lambda_d)) / kappa
        u_x = np.concatenate([np.zeros(nT), [1.0 / kappa]])
        u_y = np.array([-c_d / kappa, 0.0])
        u_r = np.array([c_d / kappa])
        # x_T' = A_T x_T + B_T u
        A = np.zeros((nT + 1, nT + 1))
        By = np.zeros((nT + 1, 2))
        Br = np.zeros((nT + 1, 1))
        A[:nT, :nT] = A_T
        A[:nT] += np.outer(B_T[:, 0], u_x)
        By[:nT] = np.outer(B_T[:, 0], u_y)
        Br[:nT] = np.outer(B_T[:, 0], u_r)
        # e = lambda - lambda_d + C_T x_T + T_inf u
        e_x = np.concatenate([C_T[0], [0.0]]) + T_inf * u_x
        e_y = np.array([1.0, 0.0]) + T_inf * u_y
        e_r = np.array([-1.0]) + T_inf * u_r
        # zeta' = -u - c_p e - c_d C_T x_T'
        xdot_x, xdot_y, xdot_r = A[:nT], By[:nT], Br[:nT]
        A[nT] = -u_x - c_p * e_x - c_d * (C_T[0] @ xdot_x)
        By[nT] = -u_y - c_p * e_y - c_d * (C_T[0] @ xdot_y)
        Br[nT] = -u_r - c_p * e_r - c_d * (C_T[0] @ xdot_r)
        # tau = u + root_moment
        C = u_x[None, :]
        Dy = (u_y + np.array([0.0, 1.0]))[None, :]
        Dr = u_r[None, :]
        f_x, f_y, f_r = e_x, e_y, e_r + 1.0  # f = e + lambda_d
        states = tuple(f"compensator.x{i}" for i in range(nT)) + ("pd.zeta",)
        return LinearRealization(
            A=A, B_y=By, B_r=Br, C=C, D_y=Dy, D_r=Dr, sensors=self.sensors, references=self.references,
            actuators=self.actuators, state_names=states,
            extra_outputs={
                "virtual_contact_force": ("N", f_x, f_y, f_r),
                "control_input": ("N m", u_x, u_y, u_r),
            },
        )

    def warnings(self, plant: Model, references: dict) -> list[str]:
        out = []
        k = float(self.params["k"])
        if k >= PASSIVITY_LIMIT_K:
            out.append(f"passive_pd: k = {k} >= {PASSIVITY_LIMIT_K}: s*G_fu is no longer passive (Liu 2016, sec. 6)")
        p = plant.params
        limit = 0.3 * p["link.EI"] / p["link.length"] ** 2
        lam = references.get("contact_force_reference")
        if lam is not None:
            t = np.linspace(0.0, 10.0, 2001)
            peak = float(np.abs(np.asarray(lam(t))).max())
            if peak > limit:
                out.append(
                    f"passive_pd: contact_force_reference reaches {peak:.4g} N > 0.3 EI/l^2 = {limit:.4g} N, "
                    "the small-deflection limit (Liu 2016, sec. 3)"
                )
            theta = peak * p["link.length"] ** 2 / (3.0 * p["link.EI"])
            if theta > 0.1:
                out.append(f"passive_pd: static hub angle {theta:.4g} rad > 0.1 rad leaves the small-deflection range")
        return out


def warn(messages: list[str]) -> None:
    for msg in messages:
        _warnings.warn(msg, stacklevel=3)
