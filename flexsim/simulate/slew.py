"""The joint torques of Damaren's 90° slew, sampled, with an optional multisine on top.

The verification case of the nonlinear two-link arm (``shared/data/README.md``,
``two_link_example``): the rigid-arm inverse-dynamics torques
τ_inv = M_θθ(θ) θ'' + h(θ, θ') (:func:`flexsim.model.kinematics.inverse_dynamics`)
along θ_n(t) = θ_d (t/T − sin(2πt/T)/(2π)), both joints alike
(:func:`flexsim.controllers.damaren1998.joint_trajectory`), held at θ_d after T,
plus on each joint an optional multisine of 79 components 1-40 Hz, 0.5 Hz apart,
random phases (seeded), faded in over 0.25 s by a raised cosine. The torques
are returned as samples; the arm sees the straight line between them
(first-order hold, ``shared/formats/measurement.md``).

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, sec. 5.
"""

from __future__ import annotations

import numpy as np

from flexsim.controllers.damaren1998 import joint_trajectory
from flexsim.model import kinematics

#: multisine of the example record (shared/data/README.md): frequencies [Hz]
MULTISINE_FREQUENCIES = np.arange(1.0, 40.0 + 1e-9, 0.5)
#: fade-in of the multisine [s]
MULTISINE_FADE = 0.25


def slew_torques(params: dict[str, float], t_end: float = 4.0, sample: float = 1e-3, duration: float = 2.0,
                 theta_d: float = np.pi / 2, multisine_rms: float = 0.0, seed: int = 1998) -> tuple[np.ndarray, np.ndarray]:
    """Sampled joint torques of the slew (module docstring).

    Parameters
    ----------
    params
        Two-link parameters by dotted name (``models/damaren1998.toml``) [SI].
    t_end
        Record length [s].
    sample
        Sample interval [s]; must divide ``t_end``.
    duration
        Slew time T [s].
    theta_d
        Final angle of both joints [rad].
    multisine_rms
        RMS of the multisine on each joint [N m]; 0 for none.
    seed
        Seed of the random phases (joint 2 draws after joint 1).

    Returns
    -------
    time : numpy.ndarray
        Sample times [s], shape (k,).
    torques : numpy.ndarray
        (τ1, τ2) [N m], shape (k, 2).
    """
    steps = int(round(t_end / sample))
    if steps < 1 or abs(steps * sample - t_end) > 1e-9 * t_end:
        raise ValueError(f"sample = {sample!r} s must divide t_end = {t_end!r} s into whole steps")
    time = np.linspace(0.0, t_end, steps + 1)
    props = kinematics.TwoLinkProperties.from_params(params)
    angle, rate, acc = joint_trajectory(time, theta_d, duration)
    pair = lambda x: np.stack([x, x], axis=-1)  # noqa: E731
    torques = kinematics.inverse_dynamics(props, pair(angle), pair(rate), pair(acc))
    if multisine_rms > 0:
        rng = np.random.default_rng(seed)
        f = MULTISINE_FREQUENCIES
        amplitude = multisine_rms / np.sqrt(f.size / 2)  # RMS of a sum of sines: a sqrt(k/2)
        fade = 0.5 * (1 - np.cos(np.pi * np.clip(time / MULTISINE_FADE, 0.0, 1.0)))
        for j in range(2):
            phases = rng.uniform(0.0, 2 * np.pi, f.size)
            torques[:, j] += fade * amplitude * np.sin(2 * np.pi * f[None, :] * time[:, None] + phases).sum(axis=1)
    return time, torques
