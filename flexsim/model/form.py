"""The assembled model: a linear second-order system with constraints, first-order
states, named inputs and named output channels.

Every arm, with its effects and (after closing the loop) its controller, is
brought to this one form, which the integrators step::

    M a + C v + K q = F_mu mu + F_z z + B r(t) + f_nl(t, q, v)     (n2 rows)
    G q = 0                                                          (m_pos rows)
    H_q q + H_a a + H_mu mu + H_z z = H_r r(t)                       (m_alg rows)
    z' = A_z z + A_zq q + A_zv v + A_za a + A_zmu mu + B_z r(t)       (n1 rows)
    y  = C_q q + C_v v + C_a a + C_mu mu + C_z z + D r(t)            (outputs)

q, v = q', a = q'' are the second-order coordinates, mu the constraint
multipliers (reactions of the position constraints G, then the unknowns of
the algebraic constraints H, e.g. an actuator command defined implicitly), z first-order states (actuator lag, controller
states, filters), r the named external inputs. Matrices may be sparse or
dense; the integrators convert as needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
import scipy.sparse as sp

#: f_nl(t, q, v) -> (force shape (n2,), dF/dq shape (n2, n2) or None, dF/dv or None)
NonlinearForce = Callable[[float, np.ndarray, np.ndarray], tuple]


def _dense(a) -> np.ndarray:
    return a.toarray() if sp.issparse(a) else np.asarray(a, dtype=float)


@dataclass(frozen=True)
class Channel:
    """A named output: y = C_q q + C_v v + C_a a + C_mu mu + C_z z + D r.

    Each row vector has the length of its block; missing blocks are zero.
    """

    name: str
    unit: str
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    a: np.ndarray | None = None
    mu: np.ndarray | None = None
    z: np.ndarray | None = None
    r: np.ndarray | None = None
    doc: str = ""


@dataclass(frozen=True)
class Model:
    """A linear(ized) arm model in the form of the module docstring.

    Attributes
    ----------
    arm
        Arm kind (``"constrained_single_link"``, ``"two_link"``).
    M, C, K
        Second-order matrices, shape (n2, n2).
    B
        Input matrix, shape (n2, n_r): generalized force per unit input.
    inputs
        Names of the external inputs r (e.g. ``("hub_torque",)``), in column order.
    G
        Constraint Jacobian, shape (m, n2) (homogeneous: G q = 0).
    F_mu
        How the multipliers enter the dynamics, shape (n2, m); default G^T.
    channels
        Output channels by name.
    dof_names
        Names of the second-order coordinates, e.g. ``("theta", "w1", "w1'", ...)``.
    params
        Physical parameters by dotted name, as resolved.
    A_z, A_zq, A_zv, A_za, A_zmu, B_z, F_z
        First-order block (n1 states), see the module docstring.
    state_names
        Names of the first-order states.
    nonlinear_forces
        Callables f_nl(t, q, v) -> (f, dF/dq, dF/dv).
    info
        Arm-specific data (mesh, DOF indices, exact solution hooks, effects applied).
    """

    arm: str
    M: object
    C: object
    K: object
    B: np.ndarray
    inputs: tuple[str, ...]
    G: np.ndarray
    channels: dict[str, Channel]
    dof_names: tuple[str, ...]
    params: dict[str, float]
    F_mu: np.ndarray | None = None
    A_z: np.ndarray | None = None
    A_zq: np.ndarray | None = None
    A_zv: np.ndarray | None = None
    A_za: np.ndarray | None = None
    A_zmu: np.ndarray | None = None
    B_z: np.ndarray | None = None
    F_z: np.ndarray | None = None
    H_q: np.ndarray | None = None
    H_a: np.ndarray | None = None
    H_mu: np.ndarray | None = None
    H_z: np.ndarray | None = None
    H_r: np.ndarray | None = None
    state_names: tuple[str, ...] = ()
    constraint_names: tuple[str, ...] = ()
    nonlinear_forces: tuple[NonlinearForce, ...] = ()
    info: dict = field(default_factory=dict)

    # ----- sizes -------------------------------------------------------------
    @property
    def n2(self) -> int:
        """Number of second-order coordinates."""
        return self.M.shape[0]

    @property
    def m_pos(self) -> int:
        """Number of position constraints G q = 0."""
        return np.shape(self.G)[0]

    @property
    def m_alg(self) -> int:
        """Number of algebraic constraints (rows of H)."""
        for name in ("H_mu", "H_q", "H_a", "H_z", "H_r"):
            value = getattr(self, name)
            if value is not None:
                return np.shape(value)[0]
        return 0

    @property
    def m(self) -> int:
        """Number of multipliers: position constraints, then algebraic constraints."""
        return self.m_pos + self.m_alg

    @property
    def n1(self) -> int:
        """Number of first-order states."""
        return len(self.state_names)

    @property
    def nr(self) -> int:
        """Number of external inputs."""
        return len(self.inputs)

    @property
    def is_linear(self) -> bool:
        """True when the model has no nonlinear forces."""
        return not self.nonlinear_forces

    # ----- blocks with defaults ----------------------------------------------
    def block(self, name: str) -> np.ndarray:
        """The named matrix as a dense array, zeros of the right shape when absent."""
        n2, m, n1, nr = self.n2, self.m, self.n1, self.nr
        ma = self.m_alg
        shapes = {
            "M": (n2, n2), "C": (n2, n2), "K": (n2, n2), "B": (n2, nr), "G": (self.m_pos, n2),
            "H_q": (ma, n2), "H_a": (ma, n2), "H_mu": (ma, m), "H_z": (ma, n1), "H_r": (ma, nr),
            "F_mu": (n2, m), "F_z": (n2, n1), "A_z": (n1, n1), "A_zq": (n1, n2),
            "A_zv": (n1, n2), "A_za": (n1, n2), "A_zmu": (n1, m), "B_z": (n1, nr),
        }
        value = getattr(self, name)
        if value is None:
            if name == "F_mu":
                if self.m_alg:
                    raise ValueError("a model with algebraic constraints must give F_mu")
                return _dense(self.G).T.copy()
            return np.zeros(shapes[name])
        value = _dense(value)
        if value.shape != shapes[name]:
            raise ValueError(f"model block {name} has shape {value.shape}; expected {shapes[name]}")
        return value

    def channel_matrix(self, names: Sequence[str] | None = None) -> tuple[list[str], dict[str, np.ndarray]]:
        """Stack the output rows of the channels ``names`` (all when None).

        Returns the names and a dict of blocks ``q, v, a, mu, z, r``, each of
        shape (len(names), block size).
        """
        names = list(self.channels) if names is None else list(names)
        sizes = {"q": self.n2, "v": self.n2, "a": self.n2, "mu": self.m, "z": self.n1, "r": self.nr}
        blocks = {key: np.zeros((len(names), size)) for key, size in sizes.items()}
        for i, name in enumerate(names):
            ch = self.channels[name]
            for key in sizes:
                row = getattr(ch, key)
                if row is not None:
                    blocks[key][i] = row
        return names, blocks

    def with_channel(self, channel: Channel) -> "Model":
        """A copy with ``channel`` added or replaced."""
        channels = dict(self.channels)
        channels[channel.name] = channel
        return replace(self, channels=channels)

    def add_first_order_states(
        self,
        names: Sequence[str],
        A_z: np.ndarray,
        A_zq: np.ndarray | None = None,
        A_zv: np.ndarray | None = None,
        A_za: np.ndarray | None = None,
        A_zmu: np.ndarray | None = None,
        B_z: np.ndarray | None = None,
        F_z: np.ndarray | None = None,
    ) -> "Model":
        """A copy with first-order states appended (blocks given for the new states only).

        ``A_z`` is either the (k, k) block of the new states among themselves or
        their full rows, shape (k, n1 + k), when they also read the existing
        states. The new states do not drive the old ones except through
        ``F_z`` (n2, k).
        """
        k = len(names)
        n1, n2, m, nr = self.n1, self.n2, self.m, self.nr

        def grow(old: str, new, cols: int) -> np.ndarray:
            top = self.block(old)
            bottom = np.zeros((k, cols)) if new is None else np.asarray(new, dtype=float).reshape(k, cols)
            return np.vstack([top, bottom])

        A_old = self.block("A_z")
        A_new = np.zeros((n1 + k, n1 + k))
        A_new[:n1, :n1] = A_old
        rows = np.asarray(A_z, dtype=float)
        if rows.size == k * (n1 + k) and n1:
            A_new[n1:] = rows.reshape(k, n1 + k)
        else:
            A_new[n1:, n1:] = rows.reshape(k, k)
        F_old = self.block("F_z")
        F_new = np.hstack([F_old, np.zeros((n2, k)) if F_z is None else np.asarray(F_z, float).reshape(n2, k)])
        channels = {
            name: replace(ch, z=None if ch.z is None else np.concatenate([ch.z, np.zeros(k)]))
            for name, ch in self.channels.items()
        }
        H_z = None
        if self.m_alg:
            H_z = np.hstack([self.block("H_z"), np.zeros((self.m_alg, k))])
        return replace(
            self,
            H_z=H_z,
            A_z=A_new,
            A_zq=grow("A_zq", A_zq, n2),
            A_zv=grow("A_zv", A_zv, n2),
            A_za=grow("A_za", A_za, n2),
            A_zmu=grow("A_zmu", A_zmu, m),
            B_z=grow("B_z", B_z, nr),
            F_z=F_new,
            state_names=tuple(self.state_names) + tuple(names),
            channels=channels,
        )

    def input_index(self, name: str) -> int:
        """Column of input ``name`` in B."""
        try:
            return self.inputs.index(name)
        except ValueError:
            raise KeyError(f"model has no input {name!r}; inputs are {list(self.inputs)}") from None
