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
from dataclasses import replace as _replace

import numpy as np
import scipy.linalg as la

from flexsim.errors import PluginError
from flexsim.exact.roots import beta_roots, delta_roots
from flexsim.model.assembly import assemble_beam
from flexsim.model.elements import linear_load
from flexsim.model.form import Channel, Model
from flexsim.model.mesh import BeamMesh
from flexsim.registry import Parameter
from flexsim.controllers.base import Controller, LinearRealization, register_controller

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


@register_controller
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


@register_controller
class PassivePD(Controller):
    """Passive PD on f with the parallel compensator truncated to N_c modes of Table 1.

    The literal construction of the paper: T_Nc from the exact poles ω_βn and
    zeros ω_δn, its static gain matched (module docstring). On the undamped FE
    plant the modes above N_c are not compensated and the loop spills over
    (docs/controllers.md gives the measured growth rates); ``passive_pd``
    realizes T without truncation.
    """

    name = "passive_pd_modal"
    parameters = (
        Parameter("k", "1", "virtual contact force parameter k of eq. 34 (passive for k < 0.730)", 0.7, positive=False),
        Parameter("kp", "1", "proportional gain k_p of eq. 44 (dimensionless)"),
        Parameter("kd", "1", "derivative gain k_d of eq. 44 (dimensionless)"),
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


def _compensator_beam(plant: Model, elements: int):
    """Clamped-pinned FE beam of the plant's link, loaded by ρ x u / I_h.

    Returns (M, K, load per unit u, tip DOF index) on the DOFs
    (w_1, w_1', ..., w_N, w_N') (root clamped).
    """
    p = plant.params
    length, rho, EI, Ih = p["link.length"], p["link.mass_per_length"], p["link.EI"], p["hub.inertia"]
    mesh = BeamMesh(length, elements)
    M, K = assemble_beam(mesh, rho, EI)
    load = np.zeros(M.shape[0])
    x = mesh.nodes
    for e in range(elements):
        load[2 * e : 2 * e + 4] += linear_load(mesh.h, x[e], rho * x[e] / Ih, rho * x[e + 1] / Ih)
    keep = np.arange(2, M.shape[0])
    return M[keep][:, keep].toarray(), K[keep][:, keep].toarray(), load[keep], keep.size - 2


@register_controller
class PassivePDBeamCompensator(Controller):
    """Passive PD on the virtual contact force (Liu eqs. 8, 34, 44) with the parallel
    compensator T realized as a finite-element beam.

    T u = f − λ = (1 − k)(y_x − λ), where y_x = K_tip(s) ℓ θ is the force of a
    clamped-free link whose tip is held on the rigid-rotation line, and
    y_x − λ is minus the pin reaction of a clamped-pinned link loaded by its own
    rotation inertia ρ x θ'' = ρ x u / I_h (superposition in v = x θ − w).
    So T is realized exactly by a clamped-pinned FE beam under the consistent
    load of ρ x u / I_h, its pin reaction scaled by −(1 − k): its poles are the
    clamped-pinned frequencies ω_βn and its zeros the ω_δn of Table 1 as the
    mesh is refined, and its static gain is exactly 11(1 − k)/(40 ℓ ε) on any
    mesh (the propped cantilever under a triangular load: prop reaction
    11 q0 ℓ / 40). On the plant's own mesh (the default) it matches the FE
    plant exactly, so f has the passive transfer function of the FE model and
    the loop has no spillover.

    The PD law u = −ℓε[k_p (f − λ_d) + k_d t_s (f' − λ_d')] is imposed as
    ζ = c_d (f − λ_d), ζ' = −u − (k_p/(k_d t_s)) ζ (c_d = ℓ ε k_d t_s): an
    algebraic constraint that defines u, whose feedthrough (f responds to u
    through the accelerations) makes it solvable at each implicit step: no
    derivative of a measured signal is formed.
    """

    name = "passive_pd"
    parameters = (
        Parameter("k", "1", "virtual contact force parameter k of eq. 34 (passive for k < 0.730)", 0.7, positive=False),
        Parameter("kp", "1", "proportional gain k_p of eq. 44 (dimensionless)"),
        Parameter("kd", "1", "derivative gain k_d of eq. 44 (dimensionless)"),
        Parameter("compensator_elements", "1", "elements of the compensator beam (0: those of the plant)", 0, positive=False),
    )
    sensors = ("contact_force", "root_moment")
    references = ("contact_force_reference",)
    actuators = ("hub_torque",)
    warnings = PassivePD.warnings

    def augment(self, plant: Model) -> Model:
        """The closed loop: plant + compensator beam + PD constraint (class docstring)."""

        k, kp, kd = float(self.params["k"]), float(self.params["kp"]), float(self.params["kd"])
        if not kd > 0:
            raise PluginError("passive_pd needs kd > 0")
        ne = int(self.params.get("compensator_elements") or plant.info["elements"])
        length, eps, ts = _arm_constants(plant)
        c_d, c_p = length * eps * kd * ts, length * eps * kp
        b = plant.block
        n2, mp, ma, n1, nr = plant.n2, plant.m_pos, plant.m_alg, plant.n1, plant.nr
        if ma:
            raise PluginError("passive_pd: the plant already has algebraic constraints")
        Mc, Kc, load, tip_c = _compensator_beam(plant, ne)
        nc = Mc.shape[0]
        j_tau = plant.inputs.index("hub_torque")
        ext = [j for j in range(nr) if j != j_tau]
        N2 = n2 + nc
        # multipliers: plant pins (mp), compensator pin (1), u (1)
        M_ = np.zeros((N2 + 0, N2)); K_ = np.zeros((N2, N2)); C_ = np.zeros((N2, N2))
        M_[:n2, :n2], K_[:n2, :n2], C_[:n2, :n2] = b("M"), b("K"), b("C")
        M_[n2:, n2:], K_[n2:, n2:] = Mc, Kc
        B_tau = b("B")[:, j_tau]
        rm = plant.channels["root_moment"]
        pad = lambda row, n: np.zeros(n) if row is None else np.asarray(row, dtype=float)  # noqa: E731
        # tau = u + root moment: move the root-moment terms of the hub row to the left
        M_[:n2, :n2] -= np.outer(B_tau, pad(rm.a, n2))
        C_[:n2, :n2] -= np.outer(B_tau, pad(rm.v, n2))
        K_[:n2, :n2] -= np.outer(B_tau, pad(rm.q, n2))
        m_new = mp + 2
        F_mu = np.zeros((N2, m_new))
        F_mu[:n2, :mp] = b("F_mu") + np.outer(B_tau, pad(rm.mu, mp))
        F_mu[n2 + tip_c, mp] = -1.0  # the compensator pin pushes its tip with -mu_c
        F_mu[:n2, mp + 1] = B_tau  # u drives the hub ...
        F_mu[n2:, mp + 1] = load  # ... and loads the compensator beam with rho x / I_h
        F_z = np.zeros((N2, n1 + 1))
        F_z[:n2, :n1] = b("F_z") + np.outer(B_tau, pad(rm.z, n1))
        B_ = np.zeros((N2, len(ext) + 1))
        B_[:n2, : len(ext)] = b("B")[:, ext] + np.outer(B_tau, pad(rm.r, nr)[ext])
        G = np.zeros((mp + 1, N2))
        G[:mp, :n2] = b("G")
        G[mp, n2 + tip_c] = 1.0
        # first-order states: the plant's, then zeta
        A_z = np.zeros((n1 + 1, n1 + 1))
        A_z[:n1, :n1] = b("A_z")
        A_z[n1, n1] = -c_p / c_d
        A_zq = np.zeros((n1 + 1, N2)); A_zv = np.zeros((n1 + 1, N2)); A_za = np.zeros((n1 + 1, N2))
        A_zmu = np.zeros((n1 + 1, m_new))
        Bz_tau = b("B_z")[:, j_tau]
        A_zq[:n1, :n2] = b("A_zq") + np.outer(Bz_tau, pad(rm.q, n2))
        A_zv[:n1, :n2] = b("A_zv") + np.outer(Bz_tau, pad(rm.v, n2))
        A_za[:n1, :n2] = b("A_za") + np.outer(Bz_tau, pad(rm.a, n2))
        A_zmu[:n1, :mp] = b("A_zmu") + np.outer(Bz_tau, pad(rm.mu, mp))
        A_zmu[:n1, mp + 1] = Bz_tau
        A_z[:n1, :n1] += np.outer(Bz_tau, pad(rm.z, n1))
        A_zmu[n1, mp + 1] = -1.0  # zeta' = -u - (kp/(kd ts)) zeta
        B_z = np.zeros((n1 + 1, len(ext) + 1))
        B_z[:n1, : len(ext)] = b("B_z")[:, ext] + np.outer(Bz_tau, pad(rm.r, nr)[ext])
        # f = lambda + T u, T u = (1 - k) mu_c (static check: T(0) = 11(1 - k)/(40 l eps))
        lam = plant.channels["contact_force"]
        f_q = np.concatenate([pad(lam.q, n2), np.zeros(nc)])
        f_a = np.concatenate([pad(lam.a, n2), np.zeros(nc)])
        f_mu = np.concatenate([pad(lam.mu, mp), [1.0 - k, 0.0]])
        f_z = np.concatenate([pad(lam.z, n1), [0.0]])
        if lam.v is not None and np.any(lam.v):
            raise PluginError("passive_pd: a contact force that reads velocities is not supported")
        f_r_ext = pad(lam.r, nr)[ext]
        # algebraic row: f - zeta / c_d = lambda_d
        H_q, H_a, H_mu = f_q[None, :], f_a[None, :], f_mu[None, :]
        H_z = (f_z - np.concatenate([np.zeros(n1), [1.0 / c_d]]))[None, :]
        H_r = np.concatenate([-f_r_ext, [1.0]])[None, :]

        def embed(ch: Channel) -> Channel:
            r_old = pad(ch.r, nr)
            t = r_old[j_tau]
            return _replace(
                ch,
                q=np.concatenate([pad(ch.q, n2) + t * pad(rm.q, n2), np.zeros(nc)]),
                v=np.concatenate([pad(ch.v, n2) + t * pad(rm.v, n2), np.zeros(nc)]),
                a=np.concatenate([pad(ch.a, n2) + t * pad(rm.a, n2), np.zeros(nc)]),
                mu=np.concatenate([pad(ch.mu, mp) + t * pad(rm.mu, mp), [0.0, t]]),
                z=np.concatenate([pad(ch.z, n1) + t * pad(rm.z, n1), [0.0]]),
                r=np.concatenate([r_old[ext] + t * pad(rm.r, nr)[ext], [0.0]]),
            )

        channels = {name: embed(ch) for name, ch in plant.channels.items()}
        n_in = len(ext) + 1
        e_ref = np.zeros(n_in); e_ref[-1] = 1.0
        u_mu = np.zeros(m_new); u_mu[mp + 1] = 1.0
        channels["control_input"] = Channel("control_input", "N m", mu=u_mu, doc="u = tau - root moment (Liu eq. 8)")
        channels["virtual_contact_force"] = Channel(
            "virtual_contact_force", "N", q=f_q, a=f_a, mu=f_mu, z=f_z, r=np.concatenate([f_r_ext, [0.0]]),
            doc="f = lambda + T u (Liu eq. 34)")
        channels["contact_force_reference"] = Channel("contact_force_reference", "N", r=e_ref, doc="lambda_d")
        comp_names = tuple(f"compensator.{n}" for n in range(nc))
        return _replace(
            plant, M=M_, C=C_, K=K_, B=B_, inputs=tuple(plant.inputs[j] for j in ext) + ("contact_force_reference",),
            G=G, F_mu=F_mu, F_z=F_z, A_z=A_z, A_zq=A_zq, A_zv=A_zv, A_za=A_za, A_zmu=A_zmu, B_z=B_z,
            H_q=H_q, H_a=H_a, H_mu=H_mu, H_z=H_z, H_r=H_r,
            state_names=tuple(plant.state_names) + ("pd.zeta",),
            constraint_names=tuple(plant.constraint_names) + ("compensator_pin", "control_input"),
            dof_names=tuple(plant.dof_names) + comp_names, channels=channels,
            info={**plant.info, "controller": "passive_pd", "compensator_elements": ne,
                  "controller_initializer": _bumpless_zeta(c_d)},
        )


def _bumpless_zeta(c_d: float):
    """Initializer of ζ so that the loop starts with u(0) = 0 (bumpless start).

    ζ(0) = c_d (f(0) − λ_d(0)) with f(0) evaluated from the initial state at
    u = 0: the PD law's derivative then acts on an error that is continuous at
    t = 0, so a perturbed initial state (e.g. Fig. 6) does not produce the
    impulse that an ideal derivative of a step would.
    """

    def initialize(model: Model, q0: np.ndarray, v0: np.ndarray, z0: np.ndarray, r0: np.ndarray) -> np.ndarray:

        b = model.block
        n2, mp, n1 = model.n2, model.m_pos, model.n1
        F = b("F_mu")[:, : mp + 0]
        # position multipliers only: the compensator pin is among them; u = 0
        A = np.block([[b("M"), -F], [b("G"), np.zeros((mp, mp))]])
        rhs = np.concatenate([b("B") @ r0 - b("C") @ v0 - b("K") @ q0 + b("F_z") @ z0, np.zeros(mp)])
        x = la.solve(A, rhs)
        a, mu = x[:n2], np.concatenate([x[n2:], [0.0]])
        H_z = b("H_z")[0].copy()
        H_z[n1 - 1] = 0.0  # leave zeta out of f
        f0 = b("H_q")[0] @ q0 + b("H_a")[0] @ a + b("H_mu")[0] @ mu + H_z @ z0
        lam_d0 = b("H_r")[0] @ r0
        z = z0.copy()
        z[n1 - 1] = c_d * (f0 - lam_d0)
        return z

    return initialize
