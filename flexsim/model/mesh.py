"""One-dimensional beam meshes."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class BeamMesh:
    """A uniform mesh of a straight beam on [0, length].

    Attributes
    ----------
    length
        Beam length ℓ [m], > 0.
    elements
        Number of elements N, >= 1.
    """

    #: beam length ℓ [m]
    length: float
    #: number of elements N
    elements: int

    def __post_init__(self) -> None:
        if not (self.length > 0 and np.isfinite(self.length)):
            raise ValueError(f"mesh length must be a positive finite number [m]; got {self.length!r}")
        if int(self.elements) != self.elements or self.elements < 1:
            raise ValueError(f"mesh elements must be a whole number >= 1; got {self.elements!r}")

    @property
    def h(self) -> float:
        """Element length h = ℓ/N [m]."""
        return self.length / self.elements

    @property
    def nodes(self) -> np.ndarray:
        """Node coordinates x_i = i h [m], shape (N + 1,)."""
        return np.linspace(0.0, self.length, self.elements + 1)

    def refined(self, factor: int = 2) -> "BeamMesh":
        """The mesh with each element split into ``factor`` equal elements."""
        return replace(self, elements=self.elements * int(factor))
