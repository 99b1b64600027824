"""Damaren's Figs. 7-8 scenarios on both backends: final tip errors, their difference, wall-time ratios.

Usage::

    python benchmarks/damaren1998_runs.py reference [--elements 16 32] [--dt 5e-4]
    python benchmarks/damaren1998_runs.py compare
    python benchmarks/damaren1998_runs.py timing [--repeat 2]

``reference`` runs ``scenarios/damaren1998_feedforward.toml`` and ``damaren1998_mu_tip_pd.toml``
(10 s) on flexsim's exudyn backend, refined: ANCF cable links of ``--elements`` per link, step
``--dt``, the controller evaluated in exudyn's load user functions at every Newton iteration
(``coupling = "implicit"``: no delay) and, for the shipped setting, from the pre-step hook at
h = 1 ms; the axial stiffness EA = 1e8 N and EA/2, extrapolated to the inextensible limit
2·y(EA) − y(EA/2) (``shared/notes/exudyn.md``, sec. c; ``benchmarks/two_link_nonlinear.py``).
The runs are stored under ``/tmp/flexsim_damaren_runs`` (never in the repository).
``timing`` runs each scenario at its own settings on both backends, alternating, ``--repeat`` times, and
prints wall and CPU times and their ratios with the load average.
``compare`` runs the same scenarios on the custom backend (``solver.model = "nonlinear"``:
:mod:`flexsim.simulate.two_link_run`), prints both backends' final tip errors |ρ − ρ_d| at
10 s, the RMS and largest difference of the tip paths, and the wall-time ratio of the two
backends at the scenario's own settings (both run in this process, one after the other).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from flexsim.files import scenario  # noqa: E402
from flexsim.simulate import runner  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"feedforward": ROOT / "scenarios" / "damaren1998_feedforward.toml",
             "mu_tip_pd": ROOT / "scenarios" / "damaren1998_mu_tip_pd.toml"}
REFERENCE_DIR = Path("/tmp/flexsim_damaren_runs")
CHANNELS = ("tip_x", "tip_y", "tip_x_reference", "tip_y_reference", "joint_angle_1", "joint_angle_2",
            "joint_torque_1", "joint_torque_2")
#: outputs every 10 ms, as the scenarios
SAMPLE = 1e-2


def tip_error(channels: dict) -> np.ndarray:
    """|ρ − ρ_d| [m] along a run."""
    return np.hypot(channels["tip_x"] - channels["tip_x_reference"], channels["tip_y"] - channels["tip_y_reference"])


def run_exudyn(case: str, elements: int, dt: float, coupling: str, EA: float | None) -> dict:
    """One exudyn run of a scenario; EA None keeps the backend's default axial stiffness."""
    from flexsim.backends import exudyn as xb

    sc = scenario.load(SCENARIOS[case], {"mesh.elements": elements, "solver.dt": dt,
                                         "outputs.every": int(round(SAMPLE / dt))})
    rs = runner.resolve(sc)
    options = replace(rs.backend_options, coupling=coupling)
    if EA is not None:
        # the absolute Newton tolerance scales with EA (benchmarks/two_link_nonlinear.py)
        options = replace(options, axial_stiffness=EA, newton_absolute_tolerance=1e-4 * EA / 1e8)
    assert isinstance(options, xb.ExudynOptions)
    wall = time.perf_counter()
    result = runner.execute(replace(rs, backend_options=options))
    wall = time.perf_counter() - wall
    out = {"time": result.time, "wall_time": wall, "success": result.success, "message": result.message}
    out.update({name: result.channels[name] for name in CHANNELS})
    return out


def reference_path(case: str, elements: int, dt: float, coupling: str, EA: float | None) -> Path:
    return REFERENCE_DIR / f"{case}_el{elements}_dt{dt:g}_{coupling}_EA{EA or 'default'}.npz"


def cached(case: str, elements: int, dt: float, coupling: str, EA: float | None) -> dict:
    path = reference_path(case, elements, dt, coupling, EA)
    if not path.exists():
        REFERENCE_DIR.mkdir(parents=True, exist_ok=True)
        run = run_exudyn(case, elements, dt, coupling, EA)
        np.savez(path, **run)
        print(f"{path.name}: {run['message']}, {run['wall_time']:.1f} s wall", flush=True)
    return dict(np.load(path))


def inextensible(case: str, elements: int, dt: float, coupling: str, EA: float = 1e8) -> dict:
    """2·y(EA) − y(EA/2) of the channels (module docstring)."""
    a, b = cached(case, elements, dt, coupling, EA), cached(case, elements, dt, coupling, EA / 2)
    out = {"time": a["time"], "wall_time": float(a["wall_time"])}
    out.update({name: 2 * a[name] - b[name] for name in CHANNELS})
    return out


def reference(args) -> None:
    for case in args.cases:
        cached(case, 4, 1e-3, "prestep", None)  # the scenario as shipped
        for elements in args.elements:
            inextensible(case, elements, args.dt, "implicit")


def run_custom(case: str, overrides: dict | None = None, coupling: str = "implicit"):
    sc = scenario.load(SCENARIOS[case], {"solver.backend": "custom", **(overrides or {})})
    rs = runner.resolve(sc)
    rs = replace(rs, backend_options=replace(rs.backend_options, coupling=coupling))
    wall = time.perf_counter()
    result = runner.execute(rs)
    return result, time.perf_counter() - wall


def compare(args) -> None:
    print(f"load: {os.getloadavg()}")
    for case in args.cases:
        refs = {n: inextensible(case, n, args.dt, "implicit") for n in args.elements}
        ref = refs[args.elements[-1]]
        # the two backends at the scenario's own settings, timed one after the other in this process
        ours, wall_ours = run_custom(case)
        t0 = time.perf_counter()
        theirs = runner.run(scenario.load(SCENARIOS[case]))
        wall_theirs = time.perf_counter() - t0
        sampled, wall_sampled = run_custom(case, coupling="sampled")
        fine, wall_fine = run_custom(case, {"mesh.elements": 24, "solver.modes": 12})
        rows = {"exudyn, shipped (4 ANCF, 1 ms, prestep)": theirs.channels}
        rows.update({f"exudyn, {n} ANCF, {args.dt:g} s, implicit, EA -> inf": r for n, r in refs.items()})
        rows.update({"custom, shipped (4 el., 8 modes, 1 ms), implicit": ours.channels,
                     "custom, shipped, sampled": sampled.channels,
                     "custom, 24 el., 12 modes, 1 ms, implicit": fine.channels})
        print(f"\n{case}: final tip error |rho - rho_d| at 10 s; its difference to the finest exudyn run's; "
              "the tip path against the finest exudyn run's")
        e_ref = tip_error(ref)
        for label, ch in rows.items():
            e = tip_error(ch)
            d = np.hypot(ch["tip_x"] - ref["tip_x"], ch["tip_y"] - ref["tip_y"])
            print(f"  {label:52} {e[-1] * 1e3:9.4f} mm   diff {abs(e[-1] - e_ref[-1]) * 1e3:9.2e} mm   "
                  f"|tip - tip_ref| RMS {np.sqrt(np.mean(d ** 2)):8.2e} m, max {d.max():8.2e} m")
        print(f"  wall: custom implicit {wall_ours:.2f} s, sampled {wall_sampled:.2f} s, 24/12 {wall_fine:.2f} s; "
              f"exudyn {wall_theirs:.2f} s (shipped settings): custom implicit / exudyn {wall_ours / wall_theirs:.2f}")
        print(f"  custom: {ours.message}; stats {ours.metadata.get('stats')}")
    print(f"load: {os.getloadavg()}")


def timing(args) -> None:
    for case in args.cases:
        walls: dict[str, list] = {"custom": [], "exudyn": []}
        cpus: dict[str, list] = {"custom": [], "exudyn": []}
        for _ in range(args.repeat):
            for backend in ("exudyn", "custom"):
                load = os.getloadavg()[0]
                sc = scenario.load(SCENARIOS[case], {"solver.backend": backend})
                w, c = time.perf_counter(), time.process_time()
                result = runner.run(sc)
                w, c = time.perf_counter() - w, time.process_time() - c
                walls[backend].append(w), cpus[backend].append(c)
                print(f"{case:12} {backend:7} wall {w:7.2f} s  CPU {c:7.2f} s  load {load:.1f}  {result.message}",
                      flush=True)
        print(f"{case}: custom / exudyn: wall {np.mean(walls['custom']) / np.mean(walls['exudyn']):.2f}, "
              f"CPU {np.mean(cpus['custom']) / np.mean(cpus['exudyn']):.2f} (means of {args.repeat})", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=("reference", "compare", "timing"))
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--elements", type=int, nargs="+", default=[16, 32])
    parser.add_argument("--dt", type=float, default=5e-4)
    parser.add_argument("--cases", nargs="+", default=list(SCENARIOS))
    args = parser.parse_args(argv)
    {"reference": reference, "compare": compare, "timing": timing}[args.command](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
