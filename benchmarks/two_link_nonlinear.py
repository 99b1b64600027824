"""The nonlinear two-link arm against converged exudyn: errors, observed orders, energy, timings.

Usage::

    python benchmarks/two_link_nonlinear.py reference [--elements 64] [--dt 1.25e-5]
    python benchmarks/two_link_nonlinear.py study
    python benchmarks/two_link_nonlinear.py timing
    python benchmarks/two_link_nonlinear.py settings [--case slew_multisine]

``reference`` runs flexsim's exudyn backend (ANCF cable elements, generalized-α
ρ∞ = 0.9) on the 90° slew of Damaren (1998), 4 s, with and without the
multisine (:mod:`flexsim.simulate.slew`), at EA and EA/2, and stores
the runs under ``/tmp/flexsim_twolink_ref`` (never in the repository; a run of
64 elements per link at h = 1.25e-5 s takes minutes). The inextensible limit is
the extrapolation 2·y(EA) − y(EA/2) (``shared/notes/exudyn.md``, sec. c).
``study`` compares :func:`flexsim.simulate.two_link_nonlinear.simulate_two_link`
with it: RMS errors of the channels, convergence under mode count and step
refinement with observed orders, the energy balance of the free undamped arm,
and the time of one replay as a ratio to exudyn's, measured in the same run.
``timing --before REV`` runs the 4 s replay of a git revision (its source
exported to a temporary directory) and of this source in child processes,
interleaved, and reports CPU and wall medians, their ratio and the load.
``timing`` measures, in one process: the compile time of the numba kernels (in
a child process with an empty cache), one 4 s replay with them, the same replay
with the numpy form of the equations and the Python Newton loop, and exudyn's
converged run (0.1 s timed, scaled to 4 s); wall and CPU time, with the load.
``settings`` times the 4 s replay for meshes, mode counts and Newton tolerances,
interleaved (each setting run ``--repeat`` times in turns, the median kept), with
the largest error of each channel against a finer, tighter replay (``--reference``,
default 32 elements, 14 modes, tol 1e-14) in units of the noise of a record (shared/data/README.md:
1e-5 rad, 1e-5 m, 1e-3 N m): the table from which the defaults are chosen.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# small matrices: threaded BLAS only adds contention on a shared machine (set before numpy loads);
# only when run as a script, so that a test importing this module leaves its environment alone
if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from flexsim.files import modelfile  # noqa: E402
from flexsim.model.flexible.arm import Terms  # noqa: E402
from flexsim.simulate.slew import slew_torques  # noqa: E402
from flexsim.simulate.two_link_nonlinear import simulate_two_link  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = Path("/tmp/flexsim_twolink_ref")
#: channels compared, and the acceptance tolerance on their RMS error (the issue)
TOLERANCES = {"joint_angle_1": 3e-6, "joint_angle_2": 3e-6, "tip_x": 3e-6, "tip_y": 3e-6,
              "root_moment_1": 3e-4, "root_moment_2": 3e-4}
#: cases: name -> multisine RMS on each joint [N m]
CASES = {"slew": 0.0, "slew_multisine": 5e-3}
T_END = 4.0
SAMPLE = 1e-3
#: the converged setting of our replay (the study below decides it)
ELEMENTS, MODES, DT = 24, 14, 1e-3


def params() -> dict[str, float]:
    """Damaren's Table 1 arm (models/damaren1998.toml)."""
    return dict(modelfile.load(ROOT / "models" / "damaren1998.toml").params)


def torques(case: str) -> tuple[np.ndarray, np.ndarray]:
    """Sampled joint torques of a case, 1 kHz over 4 s."""
    return slew_torques(params(), T_END, SAMPLE, multisine_rms=CASES[case])


def reference_path(case: str, elements: int, dt: float, EA: float) -> Path:
    return REFERENCE_DIR / f"{case}_el{elements}_dt{dt:g}_EA{EA:g}.npz"


def run_exudyn(case: str, elements: int, dt: float, EA: float, t_end: float = T_END) -> dict:
    """One exudyn run of a case, sampled at 1 kHz; the torques are the first-order hold of the samples."""
    from flexsim.backends import exudyn as xb

    t_s, tau = torques(case)
    # the absolute Newton tolerance scales with EA: the axial forces dominate the residual
    # (shared/notes/exudyn.md, sec. c); 1e-6 fails at the first step at EA = 1e8, 1e-4 converges
    options = xb.ExudynOptions(axial_stiffness=EA, newton_absolute_tolerance=1e-4 * EA / 1e8)
    arm = xb.build("two_link", params(), elements, options)
    signals = {f"joint_torque_{n}": (lambda t, j=n - 1: float(np.interp(t, t_s, tau[:, j]))) for n in (1, 2)}
    every = int(round(SAMPLE / dt))
    wall = time.perf_counter()
    result = xb.simulate(arm, signals, t_end, dt, output_every=every)
    wall = time.perf_counter() - wall
    out = {"time": result.time, "wall_time": wall, "success": result.success, "message": result.message}
    out.update({name: result.channels[name] for name in TOLERANCES})
    return out


def reference(args) -> None:
    REFERENCE_DIR.mkdir(parents=True, exist_ok=True)
    for case in args.cases:
        for EA in (args.EA, args.EA / 2):
            path = reference_path(case, args.elements, args.dt, EA)
            if path.exists():
                print(f"{path} exists", flush=True)
                continue
            run = run_exudyn(case, args.elements, args.dt, EA)
            np.savez(path, **run)
            print(f"{path}: {run['message']}, {run['wall_time']:.1f} s", flush=True)


def load_reference(case: str, elements: int = 64, dt: float = 1.25e-5, EA: float = 1e8) -> dict:
    """The inextensible reference 2·y(EA) − y(EA/2) of a case (module docstring)."""
    a = np.load(reference_path(case, elements, dt, EA))
    b = np.load(reference_path(case, elements, dt, EA / 2))
    out = {"time": a["time"], "wall_time": float(a["wall_time"])}
    for name in TOLERANCES:
        out[name] = 2 * a[name] - b[name]
        out[name + "@EA"] = a[name]
        out[name + "@EA/2"] = b[name]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ref = sub.add_parser("reference", help="run and store the exudyn reference under /tmp")
    ref.add_argument("--elements", type=int, default=64)
    ref.add_argument("--dt", type=float, default=1.25e-5)
    ref.add_argument("--EA", type=float, default=1e8)
    ref.add_argument("--cases", nargs="+", default=list(CASES))
    st = sub.add_parser("study", help="compare with the stored reference")
    st.add_argument("--cases", nargs="+", default=list(CASES))
    st.add_argument("--errors-only", action="store_true", help="only the errors of the converged replay")
    st.add_argument("--modes", type=int, nargs="+", default=[8, 10, 12, 14])
    st.add_argument("--modes-t-end", type=float, default=2.0)
    st.add_argument("--elements", type=int, nargs="+", default=[8, 16, 32])
    st.add_argument("--steps-t-end", type=float, default=0.5)
    st.add_argument("--terms-t-end", type=float, default=2.0)
    se = sub.add_parser("settings", help="time and error of the replay per mesh, modes and Newton tolerance")
    se.add_argument("--case", default="slew", choices=list(CASES))
    se.add_argument("--repeat", type=int, default=2)
    se.add_argument("--reference", default="32/14/1e-14", help="elements/modes/tol of the reference replay")
    se.add_argument("--settings", nargs="+", default=list(SETTINGS),
                    help="elements/modes/tol, e.g. 24/12/1e-12")
    tm = sub.add_parser("timing", help="time one replay: compiled, numpy form, exudyn")
    tm.add_argument("--numpy-t-end", type=float, default=4.0)
    tm.add_argument("--before", metavar="REV", help="instead: the 4 s replay of git revision REV (its defaults, "
                    "24 elements, 12 modes, tol 1e-12) against this source's, in child processes, interleaved")
    tm.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    if args.command == "reference":
        reference(args)
    elif args.command == "timing":
        timing(args)
    elif args.command == "settings":
        settings(args)
    else:
        study(args)
    return 0


def _timed(run) -> tuple[float, float, object]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = run()
    return time.perf_counter() - wall, time.process_time() - cpu, out


#: a child process that replays the 4 s slew with the flexsim found first on sys.path and prints its times
_CHILD = """
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
import flexsim
from flexsim.files import modelfile
from flexsim.simulate.slew import slew_torques
from flexsim.simulate.two_link_nonlinear import simulate_two_link
assert flexsim.__file__.startswith(sys.argv[1]), flexsim.__file__
p = dict(modelfile.load(sys.argv[2]).params)
t, tau = slew_torques(p, 4.0, 1e-3)
kw = json.loads(sys.argv[3])
simulate_two_link(p, (t, tau), 0.01, 1e-3, **kw)  # load (or compile) the kernels
w, c = time.perf_counter(), time.process_time()
r = simulate_two_link(p, (t, tau), 4.0, 1e-3, **kw)
w, c = time.perf_counter() - w, time.process_time() - c
np.savez(sys.argv[4], **{k: r.channels[k] for k in ("joint_angle_1", "joint_angle_2", "tip_x", "tip_y",
                                                     "root_moment_1", "root_moment_2")})
print(json.dumps({"wall_s": w, "cpu_s": c, "stats": r.metadata["stats"]}))
"""


def timing_before_after(args) -> None:
    """The 4 s replay of revision ``args.before`` (24 elements, 12 modes, tol 1e-12) and of this source (its
    defaults, :class:`~flexsim.model.flexible.description.NonlinearTwoLink`), each in child processes with
    one BLAS thread, interleaved ``args.repeat`` times; medians, the load, and the largest difference of the
    outputs in noise units."""
    import subprocess
    import tempfile

    from flexsim.model.flexible.description import NonlinearTwoLink

    defaults = NonlinearTwoLink({})
    after_kw = {"elements": defaults.elements, "modes": defaults.modes}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "before"
        old.mkdir()
        archive = subprocess.run(["git", "archive", args.before, "flexsim"], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        runs = {"before": (str(old), {"elements": 24, "modes": 12, "tol": 1e-12}), "after": (str(ROOT), after_kw)}
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        out = {name: [] for name in runs}
        load = [os.getloadavg()]
        for i in range(args.repeat):
            for name, (source, kw) in runs.items():
                env["NUMBA_CACHE_DIR"] = str(tmp / f"cache_{name}") if name == "before" else env.get("NUMBA_CACHE_DIR", "")
                if not env["NUMBA_CACHE_DIR"]:
                    del env["NUMBA_CACHE_DIR"]
                done = subprocess.run([sys.executable, "-c", _CHILD, source, str(ROOT / "models" / "damaren1998.toml"),
                                       json.dumps(kw), str(tmp / f"{name}.npz")], cwd=tmp, env=env,
                                      capture_output=True, text=True)
                if done.returncode:
                    raise SystemExit(f"{name}: {done.stderr.strip().splitlines()[-1]}")
                out[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
        load.append(os.getloadavg())
        y = {name: np.load(tmp / f"{name}.npz") for name in runs}
        diff = {k: float(np.abs(y["after"][k] - y["before"][k]).max() / NOISE[k]) for k in NOISE}
    report = {"load_average": load, "settings": {k: v[1] for k, v in runs.items()}, "runs": out,
              "max_difference_noise_units": diff}
    print(f"4 s replay of the slew at 1 kHz, {args.repeat} interleaved runs each; load average {load[0][0]:.1f} "
          f"before, {load[1][0]:.1f} after")
    for name, (source, kw) in runs.items():
        cpu = np.median([r["cpu_s"] for r in out[name]])
        wall = np.median([r["wall_s"] for r in out[name]])
        label = args.before if name == "before" else "this source"
        every = ", ".join(f"{r['cpu_s']:.2f}" for r in out[name])
        print(f"  {name} ({label}, {kw}): CPU {cpu:.2f} s, wall {wall:.2f} s (median; all CPU {every}); "
              f"{out[name][-1]['stats']}")
    ratio = (np.median([r["cpu_s"] for r in out["before"]]) / np.median([r["cpu_s"] for r in out["after"]]),
             np.median([r["wall_s"] for r in out["before"]]) / np.median([r["wall_s"] for r in out["after"]]))
    print(f"  ratio before/after: {ratio[0]:.2f}x CPU, {ratio[1]:.2f}x wall; largest output difference "
          + ", ".join(f"{k} {v:.3f}" for k, v in diff.items()) + " noise_std")
    REFERENCE_DIR.mkdir(exist_ok=True)
    (REFERENCE_DIR / "timing_before_after.json").write_text(json.dumps(report, indent=1, default=str))


def timing(args) -> None:
    """Timings of one 4 s replay in this process (module docstring)."""
    import subprocess
    import tempfile

    if args.before:
        return timing_before_after(args)

    from flexsim.model.flexible.arm import TwoLinkArm

    report = {"load_average_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as cache:
        code = ("import time; w = time.perf_counter(); import numpy as np; "
                "from flexsim.simulate.two_link_nonlinear import simulate_two_link; "
                "import sys; sys.path.insert(0, 'benchmarks'); import two_link_nonlinear as b; "
                "simulate_two_link(b.params(), lambda t: np.zeros(2), 0.002, 1e-3); "
                "print(time.perf_counter() - w)")
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        first = float(subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                                     check=True).stdout)
        cached = float(subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                                      text=True, check=True).stdout)
    report["compile"] = {"first_process_s": first, "cached_process_s": cached}
    print(f"import and a 2-step run in a fresh process: {first:.1f} s with an empty numba cache (compiling), "
          f"{cached:.1f} s from the cache")
    replay("slew", t_end=0.01)  # load the kernels in this process
    wall, cpu, res = _timed(lambda: replay("slew"))
    err = errors_against_reference("slew", res) if reference_path("slew", 64, 1.25e-5, 1e8).exists() else {}
    report["compiled"] = {"wall_s": wall, "cpu_s": cpu, "stats": res.metadata["stats"], "errors": err}
    print(f"compiled: 4 s replay {wall:.2f} s wall, {cpu:.2f} s CPU; {res.metadata['stats']}")
    if err:
        print("  RMS against the exudyn reference: " + ", ".join(f"{k} {v:.2e}" for k, v in err.items()))
    saved = TwoLinkArm.newton_stages, TwoLinkArm.corrected_acceleration, TwoLinkArm._inertia, TwoLinkArm.run_steps
    try:
        TwoLinkArm.newton_stages = lambda self, *a: None
        TwoLinkArm.corrected_acceleration = lambda self, *a: None
        TwoLinkArm.run_steps = lambda self, *a: None
        TwoLinkArm._inertia = lambda self, q, v, a: TwoLinkArm._inertia_numpy(
            self, *(np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a)))
        nwall, ncpu, nres = _timed(lambda: replay("slew", t_end=args.numpy_t_end))
    finally:
        TwoLinkArm.newton_stages, TwoLinkArm.corrected_acceleration, TwoLinkArm._inertia, TwoLinkArm.run_steps = saved
    scale = T_END / args.numpy_t_end
    report["numpy"] = {"t_end": args.numpy_t_end, "wall_s": nwall, "cpu_s": ncpu,
                       "difference_rad": float(max(np.abs(nres.channels[k] - res.channels[k][:nres.time.size]).max()
                                                   for k in ("joint_angle_1", "joint_angle_2")))}
    print(f"numpy form, Python Newton loop: {args.numpy_t_end:g} s replay {nwall:.2f} s wall, {ncpu:.2f} s CPU "
          f"(x {scale:g} per 4 s); compiled is {nwall * scale / wall:.1f}x faster (wall), "
          f"{ncpu * scale / cpu:.1f}x (CPU); max joint-angle difference {report['numpy']['difference_rad']:.1e} rad")
    ex = run_exudyn("slew", 64, 1.25e-5, 1e8, t_end=0.1)
    exudyn = ex["wall_time"] * T_END / 0.1
    report["exudyn"] = {"wall_0.1s": ex["wall_time"], "wall_4s_estimated": exudyn, "ratio": exudyn / wall}
    report["load_average_after"] = os.getloadavg()
    print(f"exudyn, 64 ANCF elements per link, h = 1.25e-5 s: {ex['wall_time']:.1f} s wall for 0.1 s, "
          f"{exudyn:.0f} s per 4 s (x 40): {exudyn / wall:.0f}x the compiled replay (one run; twice for the EA pair)")
    print(f"load average before {report['load_average_before']}, after {report['load_average_after']}")
    out = REFERENCE_DIR / "timing.json"
    out.write_text(json.dumps(report, indent=1, default=str))
    print(f"written {out}")


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


#: the noise of a record per channel (shared/data/README.md): errors are judged in these units
NOISE = {"joint_angle_1": 1e-5, "joint_angle_2": 1e-5, "tip_x": 1e-5, "tip_y": 1e-5, "root_moment_1": 1e-3,
         "root_moment_2": 1e-3}
#: settings elements/modes/tol of ``settings`` (the first: the defaults before this study)
SETTINGS = ("24/12/1e-12", "24/12/1e-10", "24/12/1e-9", "24/12/1e-8", "20/12/1e-10", "16/12/1e-10", "20/10/1e-10",
            "16/10/1e-10", "12/10/1e-10")


def settings(args) -> None:
    """Time and error of the 4 s replay per setting (module docstring)."""
    from flexsim.simulate.two_link_nonlinear import simulate_two_link as run

    case = args.case
    time_, tau = torques(case)

    def replay_with(elements, modes, tol):
        return run(params(), (time_, tau), T_END, DT, elements, modes, tol=tol)

    load = [os.getloadavg()]
    replay_with(4, 4, 1e-12)  # load the kernels
    ref_setting = tuple(f(x) for f, x in zip((int, int, float), args.reference.split("/")))
    ref = replay_with(*ref_setting)
    parsed = [(int(e), int(m), float(t)) for e, m, t in (x.split("/") for x in args.settings)]
    times = {p: [] for p in parsed}
    results = {}
    for _ in range(args.repeat):  # interleaved: every setting once per round
        for p in parsed:
            wall, cpu, res = _timed(lambda: replay_with(*p))
            times[p].append((wall, cpu))
            results[p] = res
    load.append(os.getloadavg())
    print(f"case {case}, 4 s at dt = {DT:g} s; errors: max |y − y_ref| over the run in noise units (reference "
          f"{ref_setting[0]} elements, {ref_setting[1]} modes, tol {ref_setting[2]:g}); load average {load[0][0]:.1f} "
          f"before, {load[1][0]:.1f} after")
    print("| elements | modes | tol | CPU [s] | wall [s] | Newton iterations | joint angles | tip | root moments |")
    print("|---|---|---|---|---|---|---|---|---|  (each: max / RMS over the run)")
    rows = []
    for p in parsed:
        res = results[p]
        err = {k: float(np.abs(res.channels[k] - ref.channels[k]).max() / NOISE[k]) for k in NOISE}
        err_rms = {k: rms(res.channels[k] - ref.channels[k]) / NOISE[k] for k in NOISE}
        wall, cpu = (float(np.median([t[i] for t in times[p]])) for i in (0, 1))
        rows.append({"setting": p, "cpu_s": cpu, "wall_s": wall, "stats": res.metadata["stats"], "errors": err,
                     "errors_rms": err_rms})

        def pair(a, b):
            return f"{max(err[a], err[b]):.3f} / {max(err_rms[a], err_rms[b]):.3f}"

        print(f"| {p[0]} | {p[1]} | {p[2]:g} | {cpu:.2f} | {wall:.2f} | {res.metadata['stats']['newton_iterations']} | "
              f"{pair('joint_angle_1', 'joint_angle_2')} | {pair('tip_x', 'tip_y')} | "
              f"{pair('root_moment_1', 'root_moment_2')} |")
    REFERENCE_DIR.mkdir(exist_ok=True)
    out = REFERENCE_DIR / f"settings_{case}.json"
    out.write_text(json.dumps({"load": load, "rows": rows}, indent=1, default=str))
    print(f"written {out}")


def replay(case: str, elements: int = ELEMENTS, modes: int | None = MODES, dt: float = DT, t_end: float = T_END,
           terms: Terms = Terms()):
    """Our replay of a case (the sampled torques, first-order hold), outputs at 1 kHz."""
    return simulate_two_link(params(), torques(case), t_end, dt, elements, modes, terms,
                             output_every=int(round(SAMPLE / dt)))


def errors_against_reference(case: str, result=None, which: str = "") -> dict[str, float]:
    """RMS of (ours − exudyn) per channel over the run; ``which`` = "" (extrapolated), "@EA" or "@EA/2"."""
    ref = load_reference(case)
    result = replay(case) if result is None else result
    n = result.time.size
    return {name: rms(result.channels[name] - ref[name + which][:n]) for name in TOLERANCES}


def _slopes(levels, errors) -> dict[str, float]:
    """Observed order: slope of log(error) against log(level) (the last level is the finest)."""
    out = {}
    for name in TOLERANCES:
        e = np.array([err[name] for err in errors])
        out[name] = float(np.polyfit(np.log(levels), np.log(e), 1)[0]) if np.all(e > 0) else float("nan")
    return out


def _table(title: str, rows: dict) -> None:
    print(f"\n{title}")
    print(f"{'':>18s}" + "".join(f"{name:>15s}" for name in TOLERANCES))
    for label, values in rows.items():
        print(f"{label:>18s}" + "".join(f"{values[name]:15.2e}" for name in TOLERANCES))


def study(args) -> None:
    report: dict = {}
    cases = [c for c in args.cases if all(reference_path(c, 64, 1.25e-5, EA).exists() for EA in (1e8, 5e7))]
    if not cases:
        raise SystemExit("no stored reference: run `python benchmarks/two_link_nonlinear.py reference` first")
    # 1. the converged replay against the inextensible exudyn reference
    for case in cases:
        res = replay(case)
        rows = {"ours - extrap.": errors_against_reference(case, res),
                "ours - EA=1e8": errors_against_reference(case, res, "@EA"),
                "EA=1e8 - extrap.": {n: rms(load_reference(case)[n + "@EA"] - load_reference(case)[n])
                                     for n in TOLERANCES},
                "tolerance": TOLERANCES}
        _table(f"{case}: RMS over 4 s, {ELEMENTS} elements, {MODES} modes per link, dt = {DT:g} s "
               f"({res.metadata['stats']['wall_time']:.1f} s)", rows)
        report[case] = rows
    out = REFERENCE_DIR / f"study_{'_'.join(cases)}{'_errors' if args.errors_only else ''}.json"
    if args.errors_only:
        out.write_text(json.dumps(report, indent=1))
        print(f"\nwritten {out}")
        return
    case = cases[0]
    # 2. mode count (self-convergence against the finest, and against exudyn)
    levels = list(args.modes)
    runs = [replay(case, modes=m, t_end=args.modes_t_end) for m in levels]
    finest = runs[-1]
    self_err = [{n: rms(r.channels[n] - finest.channels[n]) for n in TOLERANCES} for r in runs[:-1]]
    ref_err = [errors_against_reference(case, r) for r in runs]
    _table(f"{case}: modes per link, RMS against exudyn over {args.modes_t_end:g} s",
           dict(zip(map(str, levels), ref_err)))
    _table(f"{case}: modes per link, RMS against {levels[-1]} modes", dict(zip(map(str, levels[:-1]), self_err)))
    slopes = _slopes(np.array(levels[:-1], dtype=float), self_err)
    _table("observed order in the mode count (slope of log error against log modes)", {"order": slopes})
    report["modes"] = {"levels": levels, "against_reference": ref_err, "self": self_err, "order": slopes}
    # 2b. mesh under the modes (the same mode count from finer Hermite meshes)
    levels = list(args.elements)
    runs = [replay(case, elements=e, t_end=args.modes_t_end) for e in levels]
    diffs = [{n: rms(runs[i].channels[n] - runs[i + 1].channels[n]) for n in TOLERANCES} for i in range(len(runs) - 1)]
    _table(f"{case}: elements per link ({MODES} modes), RMS of the difference to the next finer mesh",
           {f"{a}-{b}": d for a, b, d in zip(levels, levels[1:], diffs)})
    if len(diffs) > 1:
        order = {n: float(np.log2(diffs[-2][n] / diffs[-1][n])) for n in TOLERANCES}
        _table("observed order in the element size (log2 of successive differences)", {"order": order})
    else:
        order = {}
    report["mesh"] = {"levels": levels, "differences": diffs, "order": order,
                      "against_reference": [errors_against_reference(case, r) for r in runs]}
    # 3. step refinement on the first second (self-convergence, steps dividing the 1 ms samples)
    steps = [1e-3, 5e-4, 2.5e-4]
    runs = [replay(case, dt=h, t_end=args.steps_t_end) for h in steps]
    diffs = [{n: rms(runs[i].channels[n] - runs[-1].channels[n]) for n in TOLERANCES} for i in range(2)]
    order = {n: float(np.log2(diffs[0][n] / diffs[1][n])) if diffs[1][n] > 0 else float("nan") for n in TOLERANCES}
    _table(f"{case}: step, first {args.steps_t_end:g} s, RMS against dt = {steps[-1]:g} s",
           dict(zip(map(str, steps[:2]), diffs)))
    _table("observed order in dt (log2 of the ratio; Richardson with the finest as reference)", {"order": order})
    report["steps"] = {"dt": steps, "self": diffs, "order": order}
    # 4. which geometric terms matter: each dropped in turn
    rows, reached = {}, {}
    for label, terms in (("exact (kept)", Terms()), ("quadratic", Terms("quadratic")), ("linear", Terms("linear")),
                         ("no Coriolis", Terms(coriolis=False))):
        res = replay(case, terms=terms, t_end=args.terms_t_end)
        rows[label] = errors_against_reference(case, res)
        reached[label] = {"t": float(res.time[-1]), "message": res.message}
    _table(f"{case}: geometric terms, RMS against exudyn over {args.terms_t_end:g} s (or until the run failed)", rows)
    for label, r in reached.items():
        print(f"{label:>18s}: ran to t = {r['t']:.3f} s: {r['message']}")
    report["terms"] = {"rms": rows, "reached": reached}
    # 5. energy of the free undamped arm (torque pulses for 0.1 s, then none)
    t = np.linspace(0.0, 1.0, 1001)
    tau = np.zeros((t.size, 2))
    on = t <= 0.1
    # (pulses twice as strong spin the arm to 43 rad/s, and Newton stops converging at 0.29 s)
    tau[on] = np.stack([0.75 * np.sin(np.pi * t[on] / 0.1), -0.4 * np.sin(2 * np.pi * t[on] / 0.1)], axis=-1)
    res = simulate_two_link(params(), (t, tau), 1.0, DT, ELEMENTS, MODES, theta0=(0.0, np.pi / 2), energy=True,
                            output_every=10, tol=1e-13)
    E = (res.channels["kinetic_energy"] + res.channels["potential_energy"])[res.time >= 0.1]
    report["energy_drift"] = float(np.abs(E / E[0] - 1).max())
    print(f"\nfree undamped arm, after the pulses to t = {res.time[-1]:.3f} s ({res.message}; Newton tol 1e-13): "
          f"max |E/E0 - 1| = {report['energy_drift']:.2e}")
    # 6. timings in this process: one replay of 4 s against exudyn's converged run (0.1 s timed, x 40, x 2 runs)
    wall = time.perf_counter()
    replay(case)
    ours = time.perf_counter() - wall
    ex = run_exudyn(case, 64, 1.25e-5, 1e8, t_end=0.1)
    exudyn = ex["wall_time"] * T_END / 0.1
    report["timing"] = {"ours_4s": ours, "exudyn_64el_4s_estimated": exudyn, "ratio_one_run": exudyn / ours,
                        "ratio_extrapolated_pair": 2 * exudyn / ours}
    print(f"\ntiming: ours {ours:.1f} s per 4 s replay; exudyn 64 el, h = 1.25e-5 s: {exudyn:.0f} s per run "
          f"(0.1 s timed x 40); ratio {exudyn / ours:.0f} (one run), {2 * exudyn / ours:.0f} (the EA pair)")
    out.write_text(json.dumps(report, indent=1))
    print(f"\nwritten {out}")


if __name__ == "__main__":
    sys.exit(main())
