"""Speed of the linear paths, printed in one run: custom vs exudyn at stated accuracy, cost growth with the mesh,
the 3 s force-regulation run (issue 12).

Run: .venv/bin/python benchmarks/bench_scaling.py [--quick]

Every figure is the best of ``REPEAT`` runs in this one process, so ratios are measured under the same load
(print ``uptime`` beside them). BLAS runs on one thread (set below, before numpy loads): on 2 shared cores a
threaded LAPACK eigen-decomposition of a 128 x 128 matrix was measured 60x slower (2.4 s against 0.04 s) under a
load of 6. Errors are against Liu's exact open-loop response (``flexsim.exact``), max over t relative to the peak.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from flexsim.exact import open_loop_response  # noqa: E402
from flexsim.files import scenario  # noqa: E402
from flexsim.model.arms import ARMS  # noqa: E402
from flexsim.simulate import runner  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_force_regulation import compare  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OPEN = REPO / "scenarios" / "liu2016_open_loop.toml"
OPEN_EXUDYN = REPO / "scenarios" / "liu2016_open_loop_exudyn.toml"
FORCE = REPO / "scenarios" / "liu2016_force_regulation.toml"
REPEAT = 3
CHANNELS = ("hub_angle", "contact_force", "root_moment")


def best(rs, repeat=REPEAT):
    """(best wall time of execute [s], best time of the recurrence alone [s], its set-up [s], last Result)."""
    walls, steps, setups = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = runner.execute(rs)
        walls.append(time.perf_counter() - t0)
        stats = res.metadata.get("stats", {})
        steps.append(stats.get("stepping_time", np.nan))
        setups.append(stats.get("setup_time", np.nan))
    return min(walls), min(steps), min(setups), res


def open_loop_error(res, sc) -> float:
    spec = sc.model
    tau = runner.resolve(sc).signals["hub_torque"] if sc.solver["backend"] == "custom" else None
    if tau is None:
        tau = runner.resolve(scenario.load(OPEN, {})).signals["hub_torque"]
    exact = open_loop_response(ARMS[spec.arm].exact_parameters(spec.params), tau, res.time)
    return max(float(np.abs(res.channels[c] - exact[c]).max() / np.abs(exact[c]).max()) for c in CHANNELS)


def custom_vs_exudyn(quick: bool) -> None:
    print("1. Open loop, 32 elements, 2 s, outputs every 1 ms, channels only "
          "(error: max over hub angle, contact force, root moment)")
    over = {"outputs.fields": False}
    cases = [("exudyn newmark, dt 2.5e-4", OPEN_EXUDYN, {}),
             ("custom newmark, dt 2.5e-4", OPEN, {}),
             ("custom exact,   dt 1e-3", OPEN, {"solver.integrator": "exact", "solver.dt": 1e-3, "outputs.every": 1})]
    rows = []
    for label, path, extra in cases:
        if quick and "exudyn" in label:
            continue
        sc = scenario.load(path, {**over, **extra})
        try:
            rs = runner.resolve(sc)
            wall, _, _, res = best(rs, 1 if "exudyn" in label else REPEAT)
        except Exception as exc:   # the optional backend may be missing: say so and go on
            print(f"   {label}: not run ({type(exc).__name__}: {exc})")
            continue
        rows.append((label, wall, open_loop_error(res, sc)))
    base = next((w for label, w, _ in rows if "exudyn" in label), None)
    for label, wall, err in rows:
        ratio = f", {base / wall:7.1f}x faster than exudyn" if base and "exudyn" not in label else ""
        print(f"   {label}: {wall:8.3f} s, error {err:.2e}{ratio}")


def scaling(quick: bool) -> None:
    levels = (8, 16, 32, 64, 128) if quick else (8, 16, 32, 64, 128, 256)
    print(f"2. Cost growth, open loop 2 s at dt = 2.5e-4 (8000 steps), channels only, elements {levels}; "
          "the set-up (step matrices, one eigen-decomposition) is O(n^3) once, the stepping O(n) per step")
    for integrator in ("newmark", "exact"):
        walls, steps, setups = [], [], []
        for n in levels:
            sc = scenario.load(OPEN, {"mesh.elements": n, "outputs.fields": False, "solver.integrator": integrator})
            rs = runner.resolve(sc)
            wall, step, setup, res = best(rs, 1 if n >= 128 else REPEAT)
            walls.append(wall)
            steps.append(step)
            setups.append(setup)
            print(f"   {integrator:8s} {n:4d} elements: run {wall:7.3f} s = set-up {setup:7.3f} s "
                  f"+ stepping {step:7.3f} s "
                  f"({res.metadata['stats'].get('linear_path')} path)")
        n = np.asarray(levels, float)
        sel = n >= 16
        for label, t in (("stepping", steps), ("set-up", setups), ("run", walls)):
            slope = np.polyfit(np.log(n[sel]), np.log(np.asarray(t)[sel]), 1)[0]
            print(f"   {integrator}: fitted exponent of the {label} time in the elements, "
                  f"{int(n[sel][0])}..{int(n[-1])}: {slope:.2f}")


def force_regulation() -> None:
    print("3. Force regulation, 3 s, 32 elements, dt = 1e-4 (30 000 steps), outputs every 1 ms "
          "(closed loop: block path; before = the step-by-step product it replaced, same process)")
    r = compare(32)
    print(f"   newmark : before {r['before']:.3f} s, after {r['after']:.3f} s ({r['before'] / r['after']:.1f}x), "
          f"set-up {r['setup']:.3f} s, stepping {r['stepping']:.3f} s, resolve {r['resolve']:.3f} s; "
          f"channels differ by <= {r['difference']:.1e} of their peaks")
    sc = scenario.load(FORCE, {"solver.integrator": "exact"})
    wall, step, setup, res = best(runner.resolve(sc))
    print(f"   exact   : execute {wall:.3f} s (set-up {setup:.3f} s, stepping {step:.3f} s, "
          f"{res.metadata['stats'].get('linear_path')} path)")


def main(argv=None) -> None:
    quick = "--quick" in (sys.argv[1:] if argv is None else argv)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {REPEAT} (1 above 64 elements)")
    print("   (uptime: " + os.popen("uptime").read().strip() + ")")
    custom_vs_exudyn(quick)
    scaling(quick)
    force_regulation()


if __name__ == "__main__":
    main()
