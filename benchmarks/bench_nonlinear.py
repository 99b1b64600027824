"""Cost of the Newmark Newton path on the hub-Coulomb-friction run of Liu's arm, before and after, (issue 12).

Run: .venv/bin/python benchmarks/bench_nonlinear.py --before PATH [--quick] [--t-end 0.6]
     .venv/bin/python benchmarks/bench_nonlinear.py --two-link
     .venv/bin/python benchmarks/bench_nonlinear.py --solves

The run: Liu's constrained arm (models/liu2016.toml) with hub Coulomb friction T_c = 0.02 N m (v_s = 1e-4 rad/s),
the open-loop scenario (scenarios/liu2016_open_loop.toml: raised-cosine torque ramp to 0.9 N m in 0.5 s, Newmark,
dt = 2.5e-4 s) to ``--t-end`` (default 0.6 s, 2400 steps: the ramp and the first reversals of the hub at 0.52 s),
at 16, 32, 64, 128, 256 elements (``--quick``: 0.3 s, up to 128).

"Before" is the code of another checkout (``--before``, e.g. a worktree of main's commit), "after" this one: each
run is a child process of this script with PYTHONPATH set to its tree, started from a neutral directory, the two
interleaved mesh by mesh (before, after, after with the dense LU of S) so that they share the load; each figure is
the best of ``REPEAT`` runs of ``runner.execute`` (one for "before" above 64 elements). BLAS on one thread (set
before numpy loads). Printed: wall time, Newton iterations and the path, the largest difference of the after's
channels from the before's (relative to each channel's peak) beside that of the after's two factorizations of the
same step matrix (band and dense LU: the round-off of the run), the fitted exponent of the time in the elements,
and the machine load (``uptime``) before and after.

``--solves``: per call, the solve with the step matrix's band LU (:class:`~flexsim.simulate.integrators.
newmark_nonlinear.BandedLU`) and with its dense LU, and the right-hand-side product sparse and dense, at 8-256
elements: the figures behind ``BAND_SHARE`` and ``DENSE_OPERATOR_SIZE``; and the condition number of S.

``--two-link``: where the Newton time of the nonlinear two-link arm goes (:mod:`flexsim.simulate.integrators.nonlinear`,
the 4 s slew replay of ``benchmarks/two_link_nonlinear.py`` at its defaults, compiled): CPU time of the run, of its
factorizations (the Jacobians M, K_t + K_geo, C from the kernel, then the Newton matrix and the two inverses),
and per call the dense linear algebra of a factorization and of an iteration (the product J⁻¹ R), beside the
structured alternative, the Newton matrix block-diagonalized by the eigenvectors of the Butcher matrix (one
complex n x n LU: Hairer & Wanner 1996, sec. IV.8), so that its share of the run is a measured figure.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MESHES = (16, 32, 64, 128, 256)
REPEAT = 3
FRICTION = '\n[[effects]]\nname = "hub_coulomb_friction"\ntorque = 0.02   # T_c [N m]\n'


def write_inputs(folder: Path) -> Path:
    """The friction model and its open-loop scenario, written to ``folder``; the scenario's path."""
    (folder / "model.toml").write_text((REPO / "models" / "liu2016.toml").read_text() + FRICTION)
    text = (REPO / "scenarios" / "liu2016_open_loop.toml").read_text().replace("../models/liu2016.toml", "model.toml")
    path = folder / "friction.toml"
    path.write_text(text)
    return path


def child(args) -> None:
    """One measurement, in the tree on PYTHONPATH: print a JSON line, save the channels."""
    from flexsim.files import scenario
    from flexsim.simulate import runner

    if args.dense:
        from flexsim.simulate.integrators import newmark_nonlinear
        newmark_nonlinear.BAND_SHARE = -1.0
    sc = scenario.load(args.scenario, {"mesh.elements": args.elements, "outputs.fields": False,
                                       "solver.t_end": args.t_end})
    rs = runner.resolve(sc)
    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = runner.execute(rs)
        walls.append(time.perf_counter() - t0)
    np.savez(args.save, **{k: np.asarray(v) for k, v in res.channels.items()})
    stats = res.metadata["stats"]
    import flexsim
    print(json.dumps({"wall": min(walls), "steps": stats["steps"], "newton": stats["newton_iterations"],
                      "path": stats.get("newton_path", "full, dense (before)"), "n2": int(rs.model.n2),
                      "tree": str(Path(flexsim.__file__).parents[1])}))


def measure(tree: Path, scenario_path: Path, elements: int, t_end: float, repeat: int, save: Path,
            dense: bool = False) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--scenario", str(scenario_path),
           "--elements", str(elements), "--t-end", str(t_end), "--repeat", str(repeat), "--save", str(save)]
    if dense:
        cmd.append("--dense")
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"the run in {tree} failed:\n{out.stderr}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    if Path(row["tree"]).resolve() != tree.resolve():
        raise SystemExit(f"the child imported flexsim from {row['tree']}, not {tree}")
    return row


def difference(a: Path, b: Path) -> tuple[float, str]:
    """Largest difference of the channels of two runs, relative to each channel's peak, and its channel."""
    x, y = np.load(a), np.load(b)
    return max((float(np.abs(x[k] - y[k]).max() / max(np.abs(y[k]).max(), 1e-300)), k) for k in y.files)


def per_call(fn, repeat: int = 2000) -> float:
    """CPU time of one call of ``fn`` [s], the best of 5 batches."""
    best = np.inf
    for _ in range(5):
        t0 = time.process_time()
        for _ in range(repeat):
            fn()
        best = min(best, (time.process_time() - t0) / repeat)
    return best


def solves() -> None:
    """Per-call times of the step's solve and right-hand side, band/dense and sparse/dense (``--solves``)."""
    import scipy.linalg as la
    import scipy.sparse as sp

    from flexsim.files import scenario
    from flexsim.simulate import runner
    from flexsim.simulate.integrators import Newmark
    from flexsim.simulate.integrators.newmark_nonlinear import BandedLU

    print("load: " + os.popen("uptime").read().strip())
    print(f"{'elements':>8} {'n':>5} {'kl, ku':>7} | {'band LU [us]':>12} {'dense LU [us]':>13} | "
          f"{'rhs sparse [us]':>15} {'rhs dense [us]':>14} {'entries':>8} | cond(S)")
    with tempfile.TemporaryDirectory() as tmp:
        path = write_inputs(Path(tmp))
        for elements in (8, 16, 32, 48, 64, 128, 256):
            rs = runner.resolve(scenario.load(path, {"mesh.elements": elements, "outputs.fields": False,
                                                     "solver.t_end": 0.01}))
            stepper = Newmark(rs.model, rs.dt, lambda t: np.zeros((np.size(t), 1)))
            S = stepper.S
            b = np.random.default_rng(0).normal(size=S.shape[0])
            band, dense = BandedLU(S), stepper.lu
            op = stepper._newton.rhs_op
            op_sparse = sp.csr_array(op)
            op_dense = op_sparse.toarray()
            u = np.random.default_rng(1).normal(size=op_dense.shape[1])
            print(f"{elements:8d} {S.shape[0]:5d} {band.kl:3d}, {band.ku:d} | "
                  f"{1e6 * per_call(lambda: band.solve(b)):12.1f} "
                  f"{1e6 * per_call(lambda: la.lu_solve(dense, b, check_finite=False)):13.1f} | "
                  f"{1e6 * per_call(lambda: op_sparse @ u):15.1f} {1e6 * per_call(lambda: op_dense @ u):14.1f} "
                  f"{op_dense.size:8d} | {np.linalg.cond(S):.1e}", flush=True)


def two_link() -> None:
    """The Newton time of the nonlinear two-link arm (module docstring, ``--two-link``)."""
    import scipy.linalg as la

    sys.path.insert(0, str(REPO / "benchmarks"))
    import two_link_nonlinear as slew
    from flexsim.simulate.integrators import nonlinear

    spent = {"factor": 0.0, "jacobians": 0.0}
    matrices = {}
    factor, jacobians = nonlinear.GaussLegendre._factor, nonlinear.GaussLegendre.jacobians

    def timed_factor(self, q):
        t0 = time.process_time()
        factor(self, q)
        spent["factor"] += time.process_time() - t0

    def timed_jacobians(self, *args):
        t0 = time.process_time()
        out = jacobians(self, *args)
        spent["jacobians"] += time.process_time() - t0
        matrices["last"] = out
        return out

    nonlinear.GaussLegendre._factor, nonlinear.GaussLegendre.jacobians = timed_factor, timed_jacobians
    try:
        slew.replay("slew", t_end=0.1)  # the kernels loaded from the cache
        spent.update(factor=0.0, jacobians=0.0)
        t0, c0 = time.perf_counter(), time.process_time()
        res = slew.replay("slew")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        nonlinear.GaussLegendre._factor, nonlinear.GaussLegendre.jacobians = factor, jacobians
    stats = res.metadata["stats"]
    M, Kt, Ct = matrices["last"]
    n, h = M.shape[0], slew.DT
    A, A2 = nonlinear.A, nonlinear.A2
    J = np.block([[(i == j) * M + h * A[i, j] * Ct + h * h * A2[i, j] * Kt for j in range(2)] for i in range(2)])
    J_inv = la.inv(J)
    R = np.random.default_rng(0).normal(size=2 * n)
    inverses = per_call(lambda: (la.inv(J, check_finite=False), la.inv(M, check_finite=False)), 500)
    product = per_call(lambda: J_inv @ R, 20000)
    lam = np.linalg.eigvals(A)[0]  # the complex pair of eigenvalues of the Butcher matrix: one n x n LU serves both
    Mc = M + h * lam * Ct + h * h * lam * lam * Kt
    complex_lu = per_call(lambda: la.lu_factor(Mc, check_finite=False), 500)
    lu = la.lu_factor(Mc)
    Rc = R[:n] + 1j * R[n:]
    complex_solve = per_call(lambda: la.lu_solve(lu, Rc, check_finite=False), 20000)
    F, I = stats["factorizations"], stats["newton_iterations"]
    print("load: " + os.popen("uptime").read().strip())
    print(f"two-link slew, 4 s, dt = {h:g} s, {slew.ELEMENTS} elements, {slew.MODES} modes per link: n = {n}, "
          f"Newton matrix {2 * n} x {2 * n}; {stats['steps']} steps, {I} Newton iterations, {F} factorizations")
    print(f"   run: {cpu:.3f} s CPU ({wall:.3f} s wall)")
    print(f"   factorizations: {spent['factor']:.3f} s CPU ({100 * spent['factor'] / cpu:.1f} %), of which the "
          f"Jacobians (kernel: M, K_t + K_geo, C) {spent['jacobians']:.3f} s")
    print(f"   dense linear algebra per factorization (inverses of J and M): {1e6 * inverses:.1f} us, "
          f"x {F} = {F * inverses:.4f} s ({100 * F * inverses / cpu:.2f} % of the run)")
    print(f"   per iteration (J^-1 R, one product): {1e6 * product:.2f} us, x {I} = {I * product:.4f} s "
          f"({100 * I * product / cpu:.2f} % of the run)")
    print(f"   structured alternative (Butcher's eigenvectors): complex LU {1e6 * complex_lu:.1f} us per "
          f"factorization, saving at most {F * (inverses - complex_lu):.4f} s "
          f"({100 * F * (inverses - complex_lu) / cpu:.1f} % of the run); per iteration its two complex triangular "
          f"solves are n^2 complex multiply-adds, 8 n^2 real flops, as many as the product's (2n)^2 real ones "
          f"(timed from Python, call overhead included: {1e6 * complex_solve:.2f} us): no saving there")
    print("   the rest (the compiled residuals of the stages, the accelerations at the outputs, Python per step): "
          f"{cpu - spent['factor'] - I * product:.3f} s")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, help="the tree of the code before (a checkout of main's commit)")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--two-link", action="store_true", help="where the two-link arm's Newton time goes")
    parser.add_argument("--solves", action="store_true", help="per-call times of the step's solves and products")
    parser.add_argument("--t-end", type=float, default=None)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--dense", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--scenario", help=argparse.SUPPRESS)
    parser.add_argument("--elements", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--repeat", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--save", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child(args)
        return
    if args.two_link:
        two_link()
        return
    if args.solves:
        solves()
        return
    if args.before is None:
        parser.error("--before PATH is required (e.g. git worktree add ../before <main's commit>)")
    t_end = args.t_end if args.t_end is not None else (0.3 if args.quick else 0.6)
    meshes = MESHES[:-1] if args.quick else MESHES
    print("load: " + os.popen("uptime").read().strip())
    print(f"hub Coulomb friction (T_c = 0.02 N m), open loop, Newmark dt = 2.5e-4 s, {t_end:g} s "
          f"({round(t_end / 2.5e-4)} steps); before = {args.before}, after = {REPO}")
    print(f"{'elements':>8} {'n2':>5} | {'before [s]':>10} {'after [s]':>9} {'ratio':>6} {'dense LU [s]':>12} | "
          f"{'Newton before':>13} {'after':>6} | {'after - before':>28} | {'banded - dense':>14} | after's path")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = write_inputs(folder)
        for n in meshes:
            saves = {key: folder / f"{key}{n}.npz" for key in ("before", "after", "dense")}
            before = measure(args.before, path, n, t_end, 1 if n > 64 else REPEAT, saves["before"])
            after = measure(REPO, path, n, t_end, REPEAT, saves["after"])
            dense = measure(REPO, path, n, t_end, REPEAT, saves["dense"], dense=True)
            diff, channel = difference(saves["after"], saves["before"])
            yardstick = difference(saves["after"], saves["dense"])[0]  # round-off: two LUs of one S
            rows.append((n, before["wall"], after["wall"], dense["wall"]))
            print(f"{n:8d} {after['n2']:5d} | {before['wall']:10.3f} {after['wall']:9.3f} "
                  f"{before['wall'] / after['wall']:6.1f} {dense['wall']:12.3f} | {before['newton']:13d} "
                  f"{after['newton']:6d} | {diff:8.1e} ({channel:>17s}) | {yardstick:14.1e} | {after['path']}",
                  flush=True)
    n = np.array([r[0] for r in rows], dtype=float)
    for label, col in (("before", 1), ("after", 2), ("after, dense LU", 3)):
        slope = np.polyfit(np.log(n), np.log([r[col] for r in rows]), 1)[0]
        print(f"fitted exponent of the wall time in the elements, {int(n[0])}..{int(n[-1])}, {label}: {slope:.2f}")
    print("load: " + os.popen("uptime").read().strip())


if __name__ == "__main__":
    main()
