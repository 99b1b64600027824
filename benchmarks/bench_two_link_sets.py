"""Wall time of ``flexsim diagnose`` on two-link slews with two hidden effects (the search for a set on the
nonlinear arm, ``flexsim.judge.large_motion``).

Run by hand::

    .venv/bin/python benchmarks/bench_two_link_sets.py                       # this tree, each run once
    .venv/bin/python benchmarks/bench_two_link_sets.py --before /tmp/before --repeat 2

The runs are synthesized as in ``tests/test_two_link_sets.py``: Damaren's 2 s slew with the example's multisine,
recorded 1 s at 1 kHz from a 32-element truth, white noise of the example's sizes, both joint angles 0 at t = 0
(stated in the description). Each is diagnosed by the whole command as a new user runs it,
``python -m flexsim diagnose models/damaren1998.toml RUN --json --quiet`` in a fresh process (two worker
processes, every registered candidate; the data need 32 elements), with this tree's code and, with
``--before TREE`` (a checkout of an earlier commit), with that tree's, interleaved (before, after, before,
after, ...). It prints each wall time, the verdict, the effects found with their values and the machine load
(``uptime``) before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flexsim.files import measurement as measurement_mod  # noqa: E402
from flexsim.files import modelfile  # noqa: E402
from flexsim.judge.large_motion import nonlinear_model  # noqa: E402
from flexsim.simulate.replay import synthesize  # noqa: E402
from flexsim.simulate.slew import slew_torques  # noqa: E402

NOISE = {"joint_angle_1": 1e-5, "joint_angle_2": 1e-5, "tip_x": 1e-5, "tip_y": 1e-5, "root_moment_1": 1e-3,
         "root_moment_2": 1e-3}
#: the hidden pairs: name -> declarations
RUNS = {
    "gravity+viscous": [{"name": "gravity", "g": 0.8}, {"name": "joint_viscous_friction", "joint": "all", "b": 4e-3}],
    "kelvin_voigt+lag": [{"name": "kelvin_voigt_damping", "c": 5e-4},
                         {"name": "actuator_lag", "input": "all", "time_constant": 2e-3}],
}


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip().split("load average:")[-1].strip()


def record(hidden: list[dict], path: Path) -> None:
    spec = modelfile.load(REPO / "models" / "damaren1998.toml")
    time_, tau = slew_torques(spec.params, t_end=1.0, sample=1e-3, duration=2.0, multisine_rms=5e-3)
    truth = nonlinear_model(spec, 32, (0.0, 0.0), hidden)
    m = synthesize(truth, time_, {"joint_torque_1": tau[:, 0], "joint_torque_2": tau[:, 1]}, NOISE, seed=3)
    measurement_mod.write(replace(m, description="synthetic slew; both joint angles 0 at t = 0"), path)


def run(tree: Path, path: Path) -> tuple[float, dict]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "flexsim", "diagnose", str(REPO / "models" / "damaren1998.toml"),
                           str(path), "--json", "--quiet"], capture_output=True, text=True, env=env, cwd=tree)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: diagnose failed\n{proc.stderr[-2000:]}")
    return seconds, json.loads(proc.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, help="a checkout of an earlier commit, timed interleaved")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--runs", default=",".join(RUNS), help=f"comma-separated, of {', '.join(RUNS)}")
    args = parser.parse_args(argv)
    trees = ([("before", args.before)] if args.before else []) + [("after", REPO)]
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.runs.split(","):
            path = Path(tmp) / f"{name}.h5"
            record(RUNS[name], path)
            print(f"{name}: hidden {RUNS[name]}")
            for _ in range(args.repeat):
                for label, tree in trees:
                    before = load()
                    seconds, out = run(tree, path)
                    found = "; ".join(f"{e['effect']} {e['parameters']}" for e in out["effects"])
                    print(f"  {label}: {seconds:.1f} s, verdict {out['verdict']}, effects {found or '-'} "
                          f"(load {before} -> {load()})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
