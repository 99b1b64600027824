"""Wall time and accuracy of ``flexsim diagnose`` on full-size runs (issue 11: a single-effect diagnose of the
example under 15 s, a three-effect search under 60 s, on the 2-core machine).

Run by hand::

    .venv/bin/python benchmarks/bench_diagnose.py --before /tmp/diag-before   # parts 0 and 1, then the study
    .venv/bin/python benchmarks/bench_diagnose.py --before /tmp/diag-before --speed-only --repeat 2
    .venv/bin/python benchmarks/bench_diagnose.py --before /tmp/diag-before --speed-only --example-only --repeat 3
    .venv/bin/python benchmarks/bench_diagnose.py --seeds 3       # three random values per effect
    .venv/bin/python benchmarks/bench_diagnose.py --example-only

Part 0 (with ``--before TREE``, a checkout of an earlier commit, e.g. ``git worktree add --detach
/tmp/diag-before <commit>``) times, in one run and interleaved (before, after, before, after, ...), the whole
command as a new user runs it, ``python -m flexsim diagnose MODEL RUN --json --quiet`` in a fresh process
(start-up included, two worker processes), with each tree's code (``PYTHONPATH``): (a) the example
``shared/data/example_damped.h5`` (one hidden effect), (b) a synthetic three-effect run made here (the example's
torque, 3 s at 2 kHz, its noise levels, 64 elements; hidden: Kelvin-Voigt damping, a contact-force sensor gain
and hub viscous friction). It prints each wall time, the verdict, the effects found and the machine load
(``uptime``) before and after.

Part 1 times the whole command ``flexsim diagnose models/liu2016.toml shared/data/example_damped.h5 -o
REPORT`` (converged mesh, mode identification, report written) with one and with two worker processes.

Part 2 is the study the tests make at small size, at full size: the example's commanded torque (3 s at
2 kHz: ramp, hold, 2-200 Hz chirp), its noise levels, each hidden effect at a random value (seeded) inside
the range where it is visible, the data synthesized on 64 elements and diagnosed from models/liu2016.toml
(32 elements, refined by diagnose until the replay is converged): verdict, recovered parameter, error of
the model with the effect applied (x noise) and wall time.

Part 3 (``--sets N``, alone) draws N random sets of two and of three hidden effects of distinct kinds from
part 2's catalog, at full size as part 2: the chosen set, each value's error, the worst channel of the applied
model and the wall time, and how many sets were found exactly::

    .venv/bin/python benchmarks/bench_diagnose.py --sets 4
    .venv/bin/python benchmarks/bench_diagnose.py --sets 10 --small   # the records of the tests, ~10 s a set
    .venv/bin/python benchmarks/bench_diagnose.py --sets 10 --small --seed 7   # other draws
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flexsim.files import measurement as measurement_mod  # noqa: E402
from flexsim.files import modelfile  # noqa: E402
from flexsim.model.arms import ARMS  # noqa: E402
from flexsim.judge.diagnose import diagnose  # noqa: E402
from flexsim.model.effects import apply_effects  # noqa: E402
from flexsim.pool import blas_threads  # noqa: E402
from flexsim.simulate.replay import synthesize  # noqa: E402

#: shared/ beside the repository, one level up (a worktree), or $FLEXSIM_SHARED (as tests/conftest.py)
SHARED = next((p for p in [Path(os.environ.get("FLEXSIM_SHARED") or REPO.parent / "shared"), REPO.parent / "shared",
                           REPO.parents[1] / "shared"] if p.is_dir()), REPO.parent / "shared")
EXAMPLE = SHARED / "data" / "example_damped.h5"
MODEL = REPO / "models" / "liu2016.toml"


#: the three hidden effects of part 0 (b): distinct kinds, values inside the catalog's bounds, each visible
THREE = [{"name": "kelvin_voigt_damping", "c": 1.2e-3},
         {"name": "sensor_gain", "channel": "contact_force", "gain": 1.1},
         {"name": "hub_viscous_friction", "b": 0.015}]


def _load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip().split("load average:")[-1].strip()


def _command(tree: Path, run: Path) -> tuple[float, dict]:
    """Wall time and JSON of ``python -m flexsim diagnose`` run with the code of ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "flexsim", "diagnose", str(tree / "models" / "liu2016.toml"), str(run),
                           "--json", "--quiet"], cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: flexsim diagnose exited {proc.returncode}: {proc.stderr[-1000:]}")
    return wall, json.loads(proc.stdout)


def part0(before: Path, repeat: int, example_only: bool = False) -> None:
    spec = modelfile.load(MODEL)
    t, tau, noise = example_torque()
    true = apply_effects(ARMS[spec.arm].build(spec.params, 64), THREE)
    with blas_threads(1):
        m = synthesize(true, t, {"hub_torque": tau}, noise, seed=11)
    print("Part 0: python -m flexsim diagnose models/liu2016.toml RUN --json --quiet, before "
          f"({before}) and after ({REPO}), interleaved, {repeat} time(s) each")
    print(f"  load average at the start: {_load()}")
    with tempfile.TemporaryDirectory() as tmp:
        three = Path(tmp) / "three_effects.h5"
        measurement_mod.write(m, three)
        hidden = ", ".join(f"{h['name']}" for h in THREE)
        cases = [("(a) example_damped.h5 (kelvin_voigt_damping)", EXAMPLE),
                 (f"(b) three hidden effects ({hidden})", three)]
        for label, run in cases[:1] if example_only else cases:
            print(f"  {label}")
            walls: dict[str, list[float]] = {"before": [], "after": []}
            for _ in range(repeat):
                for name, tree in (("before", before), ("after", REPO)):
                    wall, out = _command(tree, run)
                    walls[name].append(wall)
                    found = "; ".join(f"{e['effect']} " + ", ".join(f"{k} = {v:.5g}"
                                                                     for k, v in e["parameters"].items())
                                      for e in out.get("effects", [])) or "-"
                    print(f"    {name:6s} {wall:6.1f} s  verdict {out['verdict']}; effects: {found}", flush=True)
            b, a = min(walls["before"]), min(walls["after"])
            print(f"    best of {repeat}: before {b:.1f} s, after {a:.1f} s, ratio {b / a:.2f}")
    print(f"  load average at the end: {_load()}")


def part1() -> None:
    import contextlib
    import io

    from flexsim.cli import diagnose as command

    print("Part 1: flexsim diagnose models/liu2016.toml shared/data/example_damped.h5 -o REPORT (whole command)")
    for jobs in (1, 2):
        parser = argparse.ArgumentParser()
        command.add_parser(parser.add_subparsers())
        with tempfile.TemporaryDirectory() as tmp:
            args = parser.parse_args(["diagnose", str(MODEL), str(EXAMPLE), "-o", str(Path(tmp) / "report"),
                                      "--quiet", "--jobs", str(jobs)])
            out = io.StringIO()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(out):
                command.run(args)
            wall = time.perf_counter() - t0
        lines = out.getvalue().splitlines()
        print(f"  {jobs} worker process(es): {wall:6.1f} s  {lines[0]}; {lines[1].strip()}")


def example_torque():
    m = measurement_mod.read(EXAMPLE)
    return m.time, m.channels["hub_torque"].values, {n: m.channels[n].noise_std for n in m.outputs}


#: the log-uniform spreads of the hidden effects, (parameter, low, high), and the spread of a relative error
#: (+-, low, high), at full size (part 2) and at the tests' small size, where each is visible on the 1 s record
SPREADS = {
    "full": ({"kelvin_voigt_damping": ("c", 3e-4, 5e-3), "hub_viscous_friction": ("b", 3e-3, 5e-2),
              "hub_coulomb_friction": ("torque", 3e-3, 5e-2), "contact_compliance": ("stiffness", 300.0, 3e4),
              "tip_rotary_inertia": ("inertia", 5e-4, 1e-2), "actuator_lag": ("time_constant", 3e-4, 5e-3)},
             (0.05, 0.25)),
    "small": ({"kelvin_voigt_damping": ("c", 5e-4, 3e-3), "hub_viscous_friction": ("b", 5e-3, 3e-2),
               "contact_compliance": ("stiffness", 300.0, 3e3), "tip_rotary_inertia": ("inertia", 1e-3, 1e-2),
               "actuator_lag": ("time_constant", 5e-4, 3e-3)},
              (0.08, 0.2)),
}


def catalog(rng, size: str = "full") -> list:
    """(effect, values, the parameter to check) of every hidden effect at a random value (``rng``) inside its
    spread (:data:`SPREADS`): the log-uniform ones, a sensor gain on a random channel, then the relative errors
    of the hub inertia, the link stiffness and the link mass."""
    spreads, (lo_err, hi_err) = SPREADS[size]

    def factor():
        return float(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(lo_err, hi_err))

    out = [(name, {key: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))}, key)
           for name, (key, lo, hi) in spreads.items()]
    out.append(("sensor_gain", {"gain": factor(), "channel": str(rng.choice(["hub_angle", "contact_force",
                                                                                "root_moment"]))}, "gain"))
    out += [(name, {"value": nominal * factor()}, "value") for name, nominal in
            (("parameter:hub.inertia", 0.01), ("parameter:link.EI", 2.9046), ("parameter:link.mass_per_length", 0.405))]
    return out


def hidden_cases(rng):
    """The catalog at full size, with the case of no hidden effect first."""
    return [("none", {}, None)] + catalog(rng, "full")


def part2(seeds: int, only: list[str] | None) -> None:
    spec = modelfile.load(MODEL)
    t, tau, noise = example_torque()
    print(f"\nPart 2: hidden effects, {t.size} samples ({t[-1]:.3g} s), data on 64 elements, model {spec.name} "
          f"({spec.elements} elements, refined by diagnose)")
    print(f"  {'hidden effect':32s} {'value':>12s} {'verdict':32s} {'recovered':>10s} {'after [x noise]':>22s} {'wall':>6s}")
    failures = 0
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        for name, values, key in hidden_cases(rng):
            if only and name not in only:
                continue
            true = ARMS[spec.arm].build(spec.params, 64)
            if name != "none":
                true = apply_effects(true, [{"name": name, **values}])
            with blas_threads(1):
                m = synthesize(true, t, {"hub_torque": tau}, noise, seed=seed)
            t0 = time.perf_counter()
            d = diagnose(spec, m)
            wall = time.perf_counter() - t0
            ok = d.verdict == name
            rec = ""
            if key and ok:
                err = d.winner.parameters[key] / values[key] - 1.0
                rec = f"{100 * err:+.3f} %"
                ok = abs(err) <= 0.10
            after = ", ".join(f"{c.error_noise:.2f}" for c in d.final.channels.values()) if d.final else "-"
            if d.final is not None:
                ok = ok and all(c.error_noise <= 1.5 for c in d.final.channels.values())
            failures += not ok
            shown = f"{values[key]:.4g}" if key else "-"
            print(f"  {name:32s} {shown:>12s} {d.verdict:32s} {rec:>10s} {after:>22s} {wall:5.1f}s{'' if ok else '  <-- FAIL'}",
                  flush=True)
    print(f"  {failures} failure(s)")


def part3(draws: int, sizes: list[int], small: bool = False, seed: int = 20261218) -> None:
    """Several hidden effects at once: ``draws`` random sets of each size, distinct kinds from part 2's catalog
    (``small``: the 1 s records, 6 elements and linear candidates of ``tests/test_diagnose_sets.py``)."""
    if small:
        sys.path.insert(0, str(REPO / "tests"))
        from test_diagnose import ELEMENTS, MODEL as SMALL_MODEL, measured_run
        from test_diagnose_sets import LINEAR
        import tomllib

        spec = modelfile.parse(tomllib.loads(SMALL_MODEL.format(elements=ELEMENTS)), None)
        print(f"\nPart 3 (small): sets of hidden effects on the 1 s records of tests/test_diagnose_sets.py "
              f"({ELEMENTS} elements, {len(LINEAR)} linear candidates); load average {_load()}")
    else:
        spec = modelfile.load(MODEL)
        t, tau, noise = example_torque()
        print(f"\nPart 3: sets of hidden effects, {t.size} samples ({t[-1]:.3g} s), data on 64 elements, model "
              f"{spec.name} ({spec.elements} elements, refined by diagnose); load average {_load()}")
    failures = total = 0
    for size in sizes:
        rng = np.random.default_rng(seed + size)
        for draw in range(draws):
            cases = catalog(rng, "small" if small else "full")
            picked = [cases[i] for i in rng.choice(len(cases), size=size, replace=False)]
            hidden = [{"name": name, **values} for name, values, _ in picked]
            t0 = time.perf_counter()
            if small:
                d = diagnose(spec, measured_run(hidden), names=LINEAR, refine=False, modes=False)
            else:
                true = apply_effects(ARMS[spec.arm].build(spec.params, 64), hidden)
                with blas_threads(1):
                    m = synthesize(true, t, {"hub_torque": tau}, noise, seed=draw)
                d = diagnose(spec, m)
            wall = time.perf_counter() - t0
            found = {f.candidate.name: f for f in d.effects}
            ok = set(found) == {h["name"] for h in hidden}
            errors = []
            for name, values, key in picked:
                if name in found:
                    err = found[name].parameters[key] / values[key] - 1.0
                    errors.append(f"{name} {values[key]:.4g} ({100 * err:+.2f} %)")
                    ok = ok and abs(err) <= 0.10
                else:
                    errors.append(f"{name} {values[key]:.4g} (missed)")
            after = max((c.error_noise for c in d.final.channels.values()), default=np.inf) if d.final else np.inf
            ok = ok and after <= 1.5
            failures += not ok
            total += 1
            also = d.selection.alternatives if d.selection is not None else []
            print(f"  {size} hidden: {'; '.join(errors)}\n     verdict {d.verdict}, chosen "
                  f"{' + '.join(found) or '-'}, worst channel after {after:.2f} x noise, {wall:.1f} s"
                  f"{'' if ok else '  <-- FAIL'}"
                  + "".join(f"\n     as consistent: {' + '.join(a['effects'])} ({a['score']:.3g} x noise)" for a in also),
                  flush=True)
    print(f"  {total - failures} of {total} sets found exactly (each value within 10 %, every channel within 1.5 x "
          f"noise); load average {_load()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1, help="random values per effect (default 1)")
    parser.add_argument("--example-only", action="store_true", help="the example only: part 1 (with --speed-only: case (a) of part 0)")
    parser.add_argument("--study-only", action="store_true", help="part 2 only")
    parser.add_argument("--effects", help="comma-separated hidden effects of part 2 (default: all)")
    parser.add_argument("--before", type=Path, help="a checkout of an earlier commit: part 0 times it against this one")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each command in part 0 (default 1)")
    parser.add_argument("--speed-only", action="store_true", help="part 0 only")
    parser.add_argument("--sets", type=int, metavar="N",
                        help="part 3 only: N random sets of each size (--set-sizes) of hidden effects")
    parser.add_argument("--set-sizes", default="2,3", help="sizes of the sets of part 3 (default 2,3)")
    parser.add_argument("--small", action="store_true", help="part 3 at the tests' small size (1 s, 6 elements)")
    parser.add_argument("--seed", type=int, default=20261218, help="part 3: seed of the draws (+ the set size)")
    args = parser.parse_args()
    if args.sets:
        part3(args.sets, [int(x) for x in args.set_sizes.split(",")], args.small, args.seed)
        return
    if args.before is not None:
        part0(args.before.resolve(), args.repeat, args.example_only)
        if args.speed_only:
            return
    if not args.study_only:
        part1()
    if not args.example_only:
        part2(args.seeds, args.effects.split(",") if args.effects else None)


if __name__ == "__main__":
    main()
