"""Wall time of the 10 s μ-tip run (Damaren 1998, Fig. 8) per backend and mesh (run by hand).

    .venv/bin/python benchmarks/bench_mu_tip.py [--elements 2 4 8 16] [--dt 1e-3] [--implicit]

Runs scenarios/damaren1998_mu_tip_pd.toml (rigid feed-forward + μ-tip PD, μ = 0.96, 10 s,
h = 1 ms) on the exudyn backend with ANCF cable links and with geometrically exact links, for
each mesh, the controller called from the pre-step hook (and, with ``--implicit``, from load
user functions at every Newton iteration). Prints the wall time, steps per second, Newton
iterations per step, Jacobian updates and the end-effector error at 10 s. The custom backend's
nonlinear two-link arm runs the same scenario (``solver.backend = "custom"``, ``solver.model =
"nonlinear"``); its comparison with a refined exudyn run and the wall-time ratio are printed by
``benchmarks/damaren1998_runs.py`` (docs/two_link_nonlinear.md, "Closed-loop runs").
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import flexsim.controllers.damaren1998  # noqa: F401  (registers the controllers)
from flexsim.backends import exudyn as fx
from flexsim.files import scenario
from flexsim.simulate import runner

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "damaren1998_mu_tip_pd.toml"


def run(elements: int, beam: str, coupling: str, dt: float) -> dict:
    sc = scenario.load(SCENARIO, {"mesh.elements": elements, "solver.dt": dt})
    wall0 = time.perf_counter()
    resolved = runner.resolve(sc)
    resolved = replace(resolved, backend_options=replace(resolved.backend_options, beam=beam, coupling=coupling))
    result = runner.execute(resolved)
    wall = time.perf_counter() - wall0
    stats = result.metadata["stats"]
    error = np.hypot(result.channels["tip_x"][-1] - result.channels["tip_x_reference"][-1],
                     result.channels["tip_y"][-1] - result.channels["tip_y_reference"][-1])
    steps = max(1, stats.get("steps", 1) - 1)
    return {"wall": wall, "steps_per_s": steps / wall, "newton": stats.get("newton_iterations", 0) / steps,
            "jacobians": stats.get("jacobians", 0), "error": error, "success": result.success}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--implicit", action="store_true", help="also time the implicit (load user function) coupling")
    args = parser.parse_args(argv)
    couplings = ["prestep"] + (["implicit"] if args.implicit else [])
    print(f"10 s mu-tip run (Damaren 1998 Fig. 8), dt = {args.dt:g} s; custom backend: not applicable (see docstring)")
    print(f"{'backend':8} {'beam':5} {'coupling':9} {'N/link':>6} {'wall [s]':>9} {'steps/s':>8} "
          f"{'Newton/step':>11} {'Jacobians':>9} {'error@10s [m]':>13}")
    for coupling in couplings:
        for beam in fx.BEAMS:
            for n in args.elements:
                r = run(n, beam, coupling, args.dt)
                flag = "" if r["success"] else "  FAILED"
                print(f"{'exudyn':8} {beam:5} {coupling:9} {n:6d} {r['wall']:9.2f} {r['steps_per_s']:8.0f} "
                      f"{r['newton']:11.2f} {r['jacobians']:9d} {r['error']:13.3e}{flag}")


if __name__ == "__main__":
    main()
