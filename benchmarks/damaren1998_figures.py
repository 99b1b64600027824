"""Damaren (1998), Figs. 2-5, with `flexsim.sweep`, and the time a sweep takes in-process, on local worker
processes and on a Dask cluster (run by hand: ``.venv/bin/python benchmarks/damaren1998_figures.py``).

Figs. 2-5 use the paper's discretization (two exact cantilever modes per link, sec. 5), J_t = J_r = 0 and
θ̄2 = π/2 unless swept; Table 1 otherwise (m_t/m_ℓ = 10). The timing sweep is Fig. 2 on the FE model
(``--timing-elements`` Hermite elements per link). Without ``--scheduler`` a LocalCluster is started on
127.0.0.1 when dask.distributed is installed.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from flexsim.plots import sweep as sweep_figure
from flexsim.studies import sweep

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "damaren1998.toml"
ZERO = {"tip1.inertia": 0, "tip2.inertia": 0, "rotor1.inertia": 0, "rotor2.inertia": 0}
PAPER = {"basis": "cantilever", "count": 4}

FIGURES = {
    # name: (keys, values, spacing, per, overrides)
    "fig2_mass_ratio": (("tip1.mass", "tip2.mass"), np.geomspace(0.1, 100, 31), "log", "link1.mass", ZERO),
    "fig3_theta2": (("config.theta2",), np.linspace(5, 175, 35), "lin", "deg", ZERO),
    "fig4_tip_inertia": (("tip1.inertia", "tip2.inertia"), np.geomspace(1e-3, 10, 41), "log",
                         "tip1.mass*link1.length^2", {"rotor1.inertia": 0, "rotor2.inertia": 0}),
    "fig5_rotor_inertia": (("rotor1.inertia", "rotor2.inertia"), np.geomspace(1e-4, 10, 41), "log",
                           "tip1.mass*link1.length^2", {"tip1.inertia": 0, "tip2.inertia": 0}),
}


def figures(out: Path) -> None:
    for name, (keys, values, spacing, per, overrides) in FIGURES.items():
        sw = sweep.plan(MODEL, keys, values, spacing=spacing, per=per, overrides={**overrides, "mesh.elements": 2},
                        name=name, **PAPER)
        state = sweep.run(sw, out / f"{name}.h5", in_process=True, overwrite=True)
        sweep_figure.plot(state, out / f"{name}.png")
        J = state.results["J_alpha"]
        fmt = lambda a: " ".join(f"{v:.3g}" for v in a)  # noqa: E731
        print(f"{name}: J_alpha per mode: max {fmt(J.max(axis=0))}; min {fmt(J.min(axis=0))}")


def timing(out: Path, elements: int, points: int, scheduler: str | None) -> None:
    sw = sweep.plan(MODEL, ("tip1.mass", "tip2.mass"), np.geomspace(0.1, 100, points), spacing="log",
                    per="link1.mass", overrides={**ZERO, "mesh.elements": elements}, count=4, name="timing")
    runs = {"local processes (jobs=1)": dict(jobs=1), f"local processes (jobs={os.cpu_count()})": dict(jobs=os.cpu_count()),
            "in this process": dict(in_process=True)}
    cluster = None
    if scheduler is None:
        try:  # lazy: dask.distributed is optional; without it the benchmark times the local pools only
            from distributed import LocalCluster

            cluster = LocalCluster(n_workers=os.cpu_count(), threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0")
            scheduler = cluster.scheduler_address
        except ImportError:
            print("dask.distributed not installed: no Dask timing")
    if scheduler:
        runs = {f"dask ({scheduler})": dict(scheduler=scheduler), **runs}
    reference = None
    try:
        for label, kw in runs.items():
            path = out / f"timing_{len(label)}.h5"
            path.unlink(missing_ok=True)
            t0 = time.perf_counter()
            state = sweep.run(sw, path, **kw)
            wall = time.perf_counter() - t0
            same = "" if reference is None else (
                "identical" if all(np.array_equal(reference.results[k], state.results[k]) for k in state.results)
                else "DIFFERENT")
            reference = reference or state
            print(f"{label:<40} {points} points x {elements} el./link: {wall:7.2f} s wall, "
                  f"{state.wall_time.sum():7.2f} s in points  {same}")
    finally:
        if cluster is not None:
            cluster.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "results" / "damaren1998"), help="output folder")
    parser.add_argument("--scheduler", help="existing Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--timing-elements", type=int, default=48)
    parser.add_argument("--timing-points", type=int, default=64)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures(out)
    timing(out, args.timing_elements, args.timing_points, args.scheduler)


if __name__ == "__main__":
    main()
