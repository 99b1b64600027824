"""Mesh refinement against the finest mesh: the convergence study for models without an exact solution.

The natural frequencies f_i(N) [Hz] are computed on meshes of N elements per
link; each level's relative difference |f_i(N) − f_i(N_max)| / f_i(N_max)
from the finest mesh N_max estimates its discretization error, and the
observed order between consecutive levels is
log(e_k / e_{k+1}) / log(N_{k+1} / N_k). For conforming cubic (Hermite) beam
elements the eigenvalue error falls as h^4 (Strang & Fix, *An Analysis of the
Finite Element Method*, 1973, sec. 6.3), so the frequencies' observed order
tends to 4 until the finest mesh's own error (or round-off) is reached; the
level just below the finest reads too steep, as in any self-convergence study.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from flexsim.files import modelfile
from flexsim.studies.convergence import observed_orders
from flexsim.studies.frequencies import frequencies

__all__ = ["LEVELS", "frequency_self_study"]

#: mesh levels [elements per link]; the last is the reference
LEVELS = (2, 4, 8, 16, 32)


def frequency_self_study(spec: modelfile.ModelSpec, levels: Sequence[int] = LEVELS, modes: int = 4,
                         progress: Callable[[float, None], None] | None = None, **options) -> dict:
    """Frequencies per mesh level and their relative difference from the finest level.

    Parameters
    ----------
    spec
        The model (any arm kind; its effects are kept).
    levels
        Elements per link, increasing; the last is the reference.
    modes
        How many modes.
    progress
        Called with the fraction of levels done.
    options
        Passed to :func:`flexsim.studies.frequencies.frequencies` (two-link ``theta``, ``basis``, ``mu``).

    Returns
    -------
    dict
        ``elements``, ``frequencies_hz`` [level][mode], ``relative_difference``
        [level][mode] (None for the reference level and missing modes),
        ``observed_order`` [level pair][mode].
    """
    levels = [int(n) for n in levels]
    if len(levels) < 2 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ValueError(f"levels must be at least two increasing element counts; got {levels}")
    table = []
    for k, n in enumerate(levels):
        f = frequencies(spec.with_overrides({"mesh.elements": n}), modes, **options)["frequencies_hz"]
        table.append([None if v is None else float(v) for v in f] + [None] * (modes - len(f)))
        if progress is not None:
            progress((k + 1) / len(levels), None)
    finest = table[-1]
    diff = [[None if (v is None or r is None or k == len(levels) - 1) else abs(v - r) / r
             for v, r in zip(row, finest)] for k, row in enumerate(table)]
    h = 1.0 / np.asarray(levels[:-1], dtype=float)
    orders = np.array([observed_orders(h, [row[m] for row in diff[:-1]]) for m in range(modes)], dtype=object).T
    return {"elements": levels, "frequencies_hz": table, "relative_difference": diff,
            "observed_order": orders.tolist() if orders.size else []}
