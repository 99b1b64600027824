"""Speed of the linear paths, printed in one run: custom vs exudyn at equal accuracy, cost growth with the mesh,
the 3 s force-regulation run (issue 12).

Run: .venv/bin/python benchmarks/bench_scaling.py [--quick]   (--quick: no exudyn, meshes up to 128 elements)

Every custom figure is the best of ``REPEAT`` runs in this one process (exudyn: one run each), so ratios are measured
under the same load (``uptime`` is printed beside them). BLAS runs on one thread (set below, before numpy loads): on
2 shared cores a threaded LAPACK eigen-decomposition of a 128 x 128 matrix was measured 60x slower (2.4 s against
0.04 s) under a load of 6. Errors are against Liu's exact open-loop response (``flexsim.exact``), max over t of
hub angle, contact force and root moment, relative to each one's peak.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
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


def open_loop_error(res, overrides: dict) -> float:
    """Largest error of the three channels against Liu's exact response to the scenario's own torque."""
    custom = scenario.load(OPEN, overrides)   # the same model and torque, resolved without the backend
    spec = custom.model
    exact = open_loop_response(ARMS[spec.arm].exact_parameters(spec.params),
                               runner.resolve(custom).signals["hub_torque"], res.time)
    return max(float(np.abs(res.channels[c] - exact[c]).max() / np.abs(exact[c]).max()) for c in CHANNELS)


#: the grid on which each backend's cheapest run of a given accuracy is sought: (elements, dt [s]); outputs 1 ms
CUSTOM_GRID = [(n, dt) for n in (2, 4, 8, 16, 32) for dt in (1e-3, 5e-4, 2.5e-4)]
EXUDYN_GRID = [(n, 1e-3) for n in (4, 8, 16, 32)] + [(32, 5e-4), (32, 2.5e-4), (32, 1.25e-4)]


def _open_run(path, elements, dt, integrator="newmark"):
    """(wall [s], error) of the open loop at ``elements`` and ``dt``, outputs every 1 ms, channels only."""
    over = {"outputs.fields": False, "mesh.elements": elements, "solver.dt": dt, "outputs.every": int(round(1e-3 / dt)),
            "solver.integrator": integrator}
    rs = runner.resolve(scenario.load(path, over))
    wall, _, _, res = best(rs, 1 if path == OPEN_EXUDYN else 2 * REPEAT)
    return wall, open_loop_error(res, over)


def custom_vs_exudyn(quick: bool) -> None:
    print("1. Open loop (0.9 N m ramp, 2 s, outputs every 1 ms, channels only): custom against exudyn at equal accuracy "
          "(goal: >= 100x)")
    try:
        exu = {key: _open_run(OPEN_EXUDYN, *key) for key in EXUDYN_GRID} if not quick else {}
    except Exception as exc:   # the optional backend may be missing: say so and go on
        print(f"   exudyn: not run ({type(exc).__name__}: {exc})")
        exu = {}
    custom = {(integ, *key): _open_run(OPEN, *key, integ) for integ in ("newmark", "exact") for key in CUSTOM_GRID}
    if exu:
        print("   exudyn (elements, dt -> wall, error): " + "; ".join(
            f"{n}, {dt:g} s -> {w:.3f} s, {e:.2e}" for (n, dt), (w, e) in exu.items()))
        print("   its error does not fall with the step: the geometric nonlinearity of exudyn's arm against the linear "
              "theory (docs/exudyn_backend.md), so no finer exudyn step reaches the custom errors")
    for integ in ("newmark", "exact"):
        print(f"   custom {integ} (elements, dt -> wall, error): " + "; ".join(
            f"{n}, {dt:g} -> {w * 1e3:.1f} ms, {e:.1e}" for (i, n, dt), (w, e) in custom.items() if i == integ))
    if not exu:
        return
    # (a) the scenario's mesh, each backend at its largest step that keeps the 1 ms outputs
    w_exu, e_exu = exu[(32, 1e-3)]
    for integ in ("newmark", "exact"):
        w, e = custom[(integ, 32, 1e-3)]
        print(f"   (a) 32 elements, dt 1 ms: exudyn {w_exu:.3f} s (error {e_exu:.2e}), custom {integ} {w * 1e3:.1f} ms "
              f"(error {e:.1e}): {w_exu / w:.0f}x faster and {e_exu / e:.0f}x more accurate")
    # (b) each backend's cheapest grid point within 5 % of exudyn's lowest error
    target = 1.05 * min(e for _, e in exu.values())
    (n_x, dt_x), (w_x, e_x) = min(((k, v) for k, v in exu.items() if v[1] <= target), key=lambda kv: kv[1][0])
    (i_c, n_c, dt_c), (w_c, e_c) = min(((k, v) for k, v in custom.items() if v[1] <= target), key=lambda kv: kv[1][0])
    print(f"   (b) error <= {target:.2e} (exudyn's lowest + 5 %), the cheapest run of each: exudyn {n_x} elements, dt "
          f"{dt_x:g} s: {w_x:.3f} s (error {e_x:.2e}); custom {i_c} {n_c} elements, dt {dt_c:g} s: {w_c * 1e3:.1f} ms "
          f"(error {e_c:.1e}): {w_x / w_c:.0f}x faster")


def scaling(quick: bool) -> None:
    levels = (8, 16, 32, 64, 128) if quick else (8, 16, 32, 64, 128, 256)
    print(f"2. Cost growth, open loop 2 s at dt = 2.5e-4 (8000 steps), channels only, elements {levels}; "
          "the set-up (step matrices, one eigen-decomposition) is O(n^3) once, the stepping O(n) per step "
          "(goal: stepping exponent <= 1.2 from 16 to 256 elements)")
    for integrator in ("newmark", "exact"):
        walls, steps, setups = [], [], []
        for n in levels:
            sc = scenario.load(OPEN, {"mesh.elements": n, "outputs.fields": False, "solver.integrator": integrator})
            rs = runner.resolve(sc)
            wall, step, setup, res = best(rs, 2 if n >= 256 else REPEAT)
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
          "(closed loop: block path; before = the step-by-step product it replaced, same process; goal: < 0.1 s)")
    r = compare(32)
    print(f"   newmark : resolve {r['resolve']:.3f} s + execute {r['after']:.3f} s (before {r['before']:.3f} s, "
          f"{r['before'] / r['after']:.1f}x): set-up {r['setup']:.3f} s (of which the stability check "
          f"{r['stability']:.3f} s), stepping {r['stepping']:.3f} s; channels differ by <= {r['difference']:.1e} "
          "of their peaks")
    sc = scenario.load(FORCE, {"solver.integrator": "exact"})
    wall, step, setup, res = best(runner.resolve(sc))
    print(f"   exact   : execute {wall:.3f} s (set-up {setup:.3f} s, stepping {step:.3f} s, "
          f"{res.metadata['stats'].get('linear_path')} path)")


def main(argv=None) -> None:
    quick = "--quick" in (sys.argv[1:] if argv is None else argv)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {REPEAT} runs (section 1: "
          f"{2 * REPEAT}, exudyn 1; section 2: 2 at 256 elements)")
    print("   (uptime: " + os.popen("uptime").read().strip() + ")")
    custom_vs_exudyn(quick)
    scaling(quick)
    force_regulation()


if __name__ == "__main__":
    main()
