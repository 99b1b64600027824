"""End-effector control of the two-link flexible arm (Damaren 1998, secs. 4-5).

Two controllers, both nonlinear: they run on the exudyn backend (called once
per step from its pre-step hook, or from its load user functions) and on the
custom backend's nonlinear two-link arm (``solver.model = "nonlinear"``,
:mod:`flexsim.simulate.two_link_run`: inside the implicit stage equations):

``rigid_inverse_dynamics``
    the feed-forward τ_inv(t) = M_θθ(θ_n) θ_n'' + h(θ_n, θ_n') of the rigid
    arm with the same mass properties (:func:`flexsim.model.kinematics.inverse_dynamics`)
    along the joint-space trajectory of sec. 5, for both joints,

        θ_n(t) = θ_d (t/T − sin(2π t/T)/(2π)),   0 <= t <= T,   θ_n = θ_d after,

    which starts and ends with zero rate and acceleration (Fig. 7: θ_d = π/2, T = 5 s).
``mu_tip_pd``
    that feed-forward plus the μ-tip PD feedback of eq. 39,

        τ = τ_inv − J_θ(θ, 0)^T [K_d (ρ_μ' − ρ_d') + K_p (ρ_μ − ρ_d)],
        ρ_μ = μ ρ + (1 − μ) F(θ, 0),   ρ_μ' = μ ρ' + (1 − μ) J_θ(θ, 0) θ',

    formed from the measured end-effector position ρ and rate ρ' and the joint
    angles and rates only (no elastic coordinates), with ρ_d(t) = F(θ_n(t), 0)
    the rigid end-effector path and ρ_d' = J_θ(θ_n, 0) θ_n' (Fig. 8: μ = 0.96).

Gains, as the paper writes them (sec. 5): K_p = (4 rad/s)² M_θθ(θ_d, 0) and
K_d = (8 rad/s) M_θθ(θ_d, 0), with θ_d = (θ_d, θ_d) the final configuration.
M_θθ is the *joint-space* rigid mass matrix [kg m²], while the gains act on
*task-space* errors [m, m/s]: the products are not dimensionally a force, so
the effective stiffness depends on the unit of length (here SI: m). We
implement what the paper writes. The dimensionally consistent reading would
use the task-space mass M_ρρ = J_θ^{-T} M_θθ J_θ^{-1} (eq. 36) at θ_d, giving
the end-effector error dynamics M_ρρ e'' + K_d e' + K_p e = 0 the natural
frequency 4 rad/s in every direction. With Table 1 (ℓ = 0.5 m) at
θ_d = (π/2, π/2) the eigenvalues of M_ρρ^{-1} M_θθ are 0.495 and 0.126 [m²],
so the gains as written give task-space natural frequencies of 2.8 and
1.4 rad/s and damping rates 4.0 and 1.0 rad/s instead: softer than the
consistent reading, by a factor that depends on the unit of length.

Both controllers also output the rigid path as ``tip_x_reference``,
``tip_y_reference`` [m], so a run records the tracking error of Figs. 7-8.

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678.
"""

from __future__ import annotations

import math

import numpy as np

from flexsim.model import kinematics
from flexsim.registry import Parameter
from flexsim.controllers.base import Controller, register_controller

#: end-effector reference channels written by both controllers, with units
REFERENCE_OUTPUTS = {"tip_x_reference": "m", "tip_y_reference": "m"}


def joint_trajectory(t, theta_d: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """θ_n(t), θ_n'(t), θ_n''(t) of Damaren's sec. 5 [rad, rad/s, rad/s²], the same for both joints.

    θ_n = θ_d (s − sin(2π s)/(2π)), s = t/T, for 0 <= t <= T; 0 before, θ_d after.
    Returns arrays of the shape of ``t`` (floats for a scalar ``t``).
    """
    t = np.asarray(t, dtype=float)
    s = np.clip(t / duration, 0.0, 1.0)
    inside = (t > 0.0) & (t < duration)
    angle = theta_d * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    rate = np.where(inside, theta_d / duration * (1.0 - np.cos(2 * np.pi * s)), 0.0)
    acc = np.where(inside, theta_d / duration**2 * 2 * np.pi * np.sin(2 * np.pi * s), 0.0)
    if t.ndim == 0:
        return float(angle), float(rate), float(acc)
    return angle, rate, acc


def _pair(x):
    return np.stack([x, x], axis=-1)


@register_controller
class RigidInverseDynamics(Controller):
    """Rigid inverse-dynamics feed-forward τ_inv(t) along θ_n(t) (Damaren 1998, sec. 5, Fig. 7).

    ``params`` of :meth:`output` hold the controller parameters and the
    plant's physical parameters by dotted name (both backends pass both),
    from which the rigid arm's mass properties are taken.
    """

    name = "rigid_inverse_dynamics"
    parameters = (
        Parameter("theta_d", "rad", "final angle θ_d of both joints (sec. 5: π/2)", math.pi / 2, positive=False),
        Parameter("duration", "s", "slew time T of θ_n(t) (sec. 5: 5 s)", 5.0),
    )
    sensors = ()
    references = ()
    actuators = ("joint_torque_1", "joint_torque_2")
    output_units = dict(REFERENCE_OUTPUTS)

    def __init__(self, params: dict[str, float]) -> None:
        super().__init__({p.name: p.default for p in self.parameters} | dict(params))
        self._cache: dict = {}

    def _cached(self, what: str, params: dict, make):
        # the backend passes the same params dict at every step: compute once per dict
        entry = self._cache.get(what)
        if entry is None or entry[0] is not params:
            entry = (params, make())
            self._cache[what] = entry
        return entry[1]

    def props(self, params: dict) -> kinematics.TwoLinkProperties:
        """The rigid arm's mass properties, from the plant parameters in ``params`` (cached)."""
        return self._cached("props", params, lambda: kinematics.TwoLinkProperties.from_params(params))

    def trajectory(self, t: float, params: dict):
        """(θ_n, θ_n', θ_n'') as arrays shape (2,), and ρ_d, ρ_d' [m, m/s] of the rigid arm."""
        theta_d, T = float(params["theta_d"]), float(params["duration"])
        a, r, acc = joint_trajectory(t, theta_d, T)
        theta, rate, accel = np.array([a, a]), np.array([r, r]), np.array([acc, acc])
        props = self.props(params)
        rho_d = kinematics.forward(props, theta)
        rho_d_rate = kinematics.jacobian(props, theta) @ rate
        return theta, rate, accel, rho_d, rho_d_rate

    def _inverse_dynamics(self, props, theta, rate, accel) -> np.ndarray:
        # kinematics.inverse_dynamics for one point: M θ'' + h, without its einsum, which costs
        # ~0.1 ms per call at this size (the controller runs at every step)
        return kinematics.mass_matrix(props, theta) @ accel + kinematics.coriolis(props, theta, rate)

    def feedforward(self, t: float, params: dict) -> np.ndarray:
        """τ_inv(t) [N m], shape (2,): :func:`flexsim.model.kinematics.inverse_dynamics` along θ_n(t)."""
        theta, rate, accel, _, _ = self.trajectory(t, params)
        return self._inverse_dynamics(self.props(params), theta, rate, accel)

    def along(self, t: float, params: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(τ_inv, ρ_d, ρ_d') at t, kept for the last few times: an implicit integrator asks for the
        same stage times at every Newton iteration (a function of t and ``params`` only)."""
        times = self._cached("along", params, dict)
        entry = times.get(t)
        if entry is None:
            theta, rate, accel, rho_d, rho_d_rate = self.trajectory(t, params)
            entry = (self._inverse_dynamics(self.props(params), theta, rate, accel), rho_d, rho_d_rate)
            if len(times) >= 8:
                times.clear()
            times[t] = entry
        return entry

    def output(self, t: float, xc: np.ndarray, y: dict, params: dict) -> dict:
        tau, rho_d, _ = self.along(t, params)
        return {"joint_torque_1": tau[0], "joint_torque_2": tau[1],
                "tip_x_reference": rho_d[0], "tip_y_reference": rho_d[1]}


@register_controller
class MuTipPD(RigidInverseDynamics):
    """Rigid feed-forward plus μ-tip PD feedback, eq. 39 (Damaren 1998, sec. 5, Fig. 8).

    K_p = ω_p² M_θθ(θ_d, 0) and K_d = ω_d M_θθ(θ_d, 0) as written in the
    paper (joint-space mass on task-space errors; module docstring).
    """

    name = "mu_tip_pd"
    parameters = RigidInverseDynamics.parameters + (
        Parameter("mu", "1", "μ of the μ-tip output, eq. 3 (sec. 5: 0.96; 1 is the true tip)", 0.96, positive=False),
        Parameter("omega_p", "rad/s", "K_p = omega_p² M_θθ(θ_d, 0) (sec. 5: 4 rad/s)", 4.0),
        Parameter("omega_d", "rad/s", "K_d = omega_d M_θθ(θ_d, 0) (sec. 5: 8 rad/s)", 8.0, positive=False),
    )
    sensors = ("joint_angle_1", "joint_angle_2", "joint_rate_1", "joint_rate_2",
               "tip_x", "tip_y", "tip_x_rate", "tip_y_rate")

    def gains(self, params: dict) -> tuple[np.ndarray, np.ndarray]:
        """(K_p, K_d), shape (2, 2) each, from M_θθ(θ_d, 0) of the rigid arm."""

        def make():
            theta_d = float(params["theta_d"])
            M = kinematics.mass_matrix(self.props(params), np.array([theta_d, theta_d]))
            return float(params["omega_p"]) ** 2 * M, float(params["omega_d"]) * M

        return self._cached("gains", params, make)

    def mu_tip(self, y: dict, params: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ρ_μ, ρ_μ', J_θ(θ, 0)) from the measured tip and joints (eq. 39's approximations)."""
        mu = float(params["mu"])
        props = self.props(params)
        t1, t2 = float(y["joint_angle_1"]), float(y["joint_angle_2"])
        rate = np.array([y["joint_rate_1"], y["joint_rate_2"]])
        rho = np.array([y["tip_x"], y["tip_y"]])
        rho_rate = np.array([y["tip_x_rate"], y["tip_y_rate"]])
        # F(θ, 0) and J_θ(θ, 0) of kinematics.forward and .jacobian, in scalars: the controller runs at
        # every Newton iteration of an implicit step, where the array versions cost ~0.2 ms a call
        l1, l2 = props.length
        c1, s1, c12, s12 = math.cos(t1), math.sin(t1), math.cos(t1 + t2), math.sin(t1 + t2)
        F = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12])
        J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        rho_mu = mu * rho + (1.0 - mu) * F
        rho_mu_rate = mu * rho_rate + (1.0 - mu) * (J @ rate)
        return rho_mu, rho_mu_rate, J

    def output(self, t: float, xc: np.ndarray, y: dict, params: dict) -> dict:
        tau, rho_d, rho_d_rate = self.along(t, params)
        rho_mu, rho_mu_rate, J = self.mu_tip(y, params)
        Kp, Kd = self.gains(params)
        tau = tau - J.T @ (Kd @ (rho_mu_rate - rho_d_rate) + Kp @ (rho_mu - rho_d))
        return {"joint_torque_1": tau[0], "joint_torque_2": tau[1],
                "tip_x_reference": rho_d[0], "tip_y_reference": rho_d[1]}


__all__ = ["MuTipPD", "REFERENCE_OUTPUTS", "RigidInverseDynamics", "joint_trajectory"]
