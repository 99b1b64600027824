"""The constrained single flexible link of Liu (2016): hub, Euler-Bernoulli link,
tip pinned against a rigid surface.

Coordinates: the absolute deflection w(x, t) = x θ(t) − v(x, t) of Liu's
eq. 10, in which the link is clamped-rotating at the root (w(0) = 0,
w_x(0) = θ) and pinned at the tip (w(ℓ) = 0); eqs. 11-16. The hub inertia
I_h and the hub torque τ act on the root slope DOF θ (eq. 16). The pin is a
constraint w(ℓ) = 0 whose multiplier is the contact force λ: the surface
pushes the tip with −λ in the +w direction (so λ > 0 while the arm presses on
the surface, the sign of shared/formats/measurement.md); eq. 15.

Outputs are recovered from equilibrium, so that they converge at the rate of
the displacements: λ is the constraint reaction; the root moment
EI v_xx(0, t) is the reaction of the link on the hub, row θ of
(M_link a + K q) — which the hub equation makes equal to τ − I_h θ'' (eq. 7)
— not a second derivative of shape functions. Written on the link side it
holds unchanged when effects act on the hub (friction) or the input (lag),
and it does not depend on the input, so a controller may feed it back
without an algebraic loop.

References
----------
L.-Y. Liu, "Stability analysis for a constrained single-link flexible arm
using linear distributed parameter approach", Appl. Math. Inf. Sci. 10(4), 2016.
"""

from __future__ import annotations

import numpy as np

from flexsim.exact import ConstrainedArmParameters, natural_frequencies
from flexsim.model.arms.base import ChannelDeclaration
from flexsim.model.assembly import assemble_beam, deflection_dof, selection, slope_dof
from flexsim.model.mesh import BeamMesh
from flexsim.model.form import Channel, Model
from flexsim.registry import Parameter

#: arm kind key used in model and measurement files
ARM = "constrained_single_link"

#: parameters of this arm kind (names of shared/formats/measurement.md)
PARAMETERS = (
    Parameter("link.length", "m", "link length ℓ (Liu 2016, sec. 2)"),
    Parameter("link.mass_per_length", "kg/m", "mass per unit length ρ"),
    Parameter("link.EI", "N m^2", "flexural rigidity E·I"),
    Parameter("hub.inertia", "kg m^2", "hub moment of inertia I_h"),
)

#: channels of this arm kind; the measured ones in the order of the format document's table
CHANNELS = (
    ChannelDeclaration("hub_torque", "N m", "input"),
    ChannelDeclaration("hub_angle", "rad"),
    ChannelDeclaration("contact_force", "N"),
    ChannelDeclaration("root_moment", "N m"),
    ChannelDeclaration("contact_force_reference", "N"),
    ChannelDeclaration("hub_rate", "rad/s", measured=False),
    ChannelDeclaration("virtual_contact_force", "N", measured=False),
    ChannelDeclaration("control_input", "N m", measured=False),
    ChannelDeclaration("tip_deflection", "m", measured=False),
)

INPUTS = tuple(c.name for c in CHANNELS if c.role == "input")


def build(params: dict[str, float], elements: int) -> Model:
    """Assemble the constrained arm with ``elements`` Hermite beam elements.

    Parameters
    ----------
    params
        ``link.length`` [m], ``link.mass_per_length`` [kg/m], ``link.EI`` [N m²],
        ``hub.inertia`` [kg m²].
    elements
        Number of beam elements N >= 1.

    Returns
    -------
    Model
        n2 = 2N + 1 coordinates (θ, w_1, w_1', ..., w_N, w_N'), one constraint
        (the pin, multiplier λ), input ``hub_torque``, channels ``hub_angle``,
        ``hub_rate``, ``contact_force``, ``root_moment``, ``tip_deflection``,
        ``hub_torque``.
    """
    length = params["link.length"]
    rho = params["link.mass_per_length"]
    EI = params["link.EI"]
    hub_inertia = params["hub.inertia"]
    mesh = BeamMesh(length, elements)
    M_full, K_full = assemble_beam(mesh, rho, EI)
    n_full = M_full.shape[0]
    keep = np.arange(1, n_full)  # w_0 = 0: the root does not translate
    S = selection(n_full, keep)
    M = (S.T @ M_full @ S).tocsr()
    K = (S.T @ K_full @ S).tocsr()
    n2 = keep.size
    theta = keep.tolist().index(slope_dof(0))
    tip = keep.tolist().index(deflection_dof(elements))
    M_link = M.copy()
    M = M.tolil()
    M[theta, theta] += hub_inertia
    M = M.tocsr()
    C = np.zeros((n2, n2))

    def unit(i: int) -> np.ndarray:
        e = np.zeros(n2)
        e[i] = 1.0
        return e

    B = unit(theta)[:, None]
    G = unit(tip)[None, :]
    F_mu = -unit(tip)[:, None]

    dof_names = ["theta"]
    for node in range(1, elements + 1):
        dof_names += [f"w{node}", f"w{node}'"]

    channels = {
        "hub_angle": Channel("hub_angle", "rad", q=unit(theta), doc="hub angle θ"),
        "hub_rate": Channel("hub_rate", "rad/s", v=unit(theta), doc="hub rate θ'"),
        "contact_force": Channel("contact_force", "N", mu=np.array([1.0]), doc="contact force λ (pin reaction)"),
        "root_moment": Channel(
            "root_moment", "N m", q=K[theta].toarray().ravel(), a=M_link[theta].toarray().ravel(),
            doc="root bending moment EI v_xx(0): link reaction on the hub, = τ − I_h θ'' (Liu eq. 7)",
        ),
        "tip_deflection": Channel(
            "tip_deflection", "m", q=length * unit(theta) - unit(tip), doc="v(ℓ) = ℓθ − w(ℓ)"
        ),
        "hub_torque": Channel("hub_torque", "N m", r=np.array([1.0]), doc="applied hub torque τ"),
    }
    # field output: v(x_i) = x_i θ − w_i at every node
    deflection = np.zeros((elements + 1, n2))
    for node, x in enumerate(mesh.nodes):
        deflection[node, theta] += x
        if node > 0:
            deflection[node, keep.tolist().index(deflection_dof(node))] -= 1.0
    return Model(
        arm=ARM,
        M=M,
        C=C,
        K=K,
        B=B,
        inputs=INPUTS,
        G=G,
        F_mu=F_mu,
        channels=channels,
        dof_names=tuple(dof_names),
        params=dict(params),
        constraint_names=("contact",),
        info={
            "mesh": mesh,
            "theta_dof": theta,
            "tip_dof": tip,
            "beam_stiffness": K.copy(),
            "beam_mass": M_link,
            "hub_inertia": hub_inertia,
            "field_matrices": {"deflection": deflection},
            "field_coordinates": {"deflection": mesh.nodes},
            "elements": elements,
        },
    )


def exact_parameters(params: dict[str, float]):
    """The parameters of the exact solution module (flexsim.exact.liu2016)."""
    return ConstrainedArmParameters(
        length=params["link.length"],
        mass_per_length=params["link.mass_per_length"],
        EI=params["link.EI"],
        hub_inertia=params["hub.inertia"],
    )


def exact_frequencies(params: dict[str, float], count: int) -> np.ndarray:
    """Exact natural frequencies [rad/s] of the constrained arm (roots of Liu eq. 33)."""
    return np.asarray(natural_frequencies(exact_parameters(params), count))
