"""Wall time of the 3 s Liu force-regulation run (30 000 steps), before and after the block recurrence (issue 12).

Run: .venv/bin/python benchmarks/bench_force_regulation.py

The closed loop has no modal basis (its eigenvectors have cond 1.7e8 at 32 elements: the compensator repeats the
plant's clamped-pinned frequencies), so it steps on the block path (:mod:`flexsim.simulate.integrators.blocks`).
"Before" is the step-by-step product x <- P x + w that this path replaced, timed in the same process on the same
step matrices, interleaved with "after"; best of ``REPEAT``. BLAS runs on one thread (set before numpy loads), as in
bench_scaling.py. Printed beside the times: the largest difference of the two paths' channels, relative to each
channel's peak (the round-off of the ill-conditioned loop, see tests/test_closed_loop_paths.py).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from flexsim.files import scenario  # noqa: E402
from flexsim.simulate import runner  # noqa: E402
from flexsim.simulate.integrators import newmark  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "liu2016_force_regulation.toml"
REPEAT = 3


def _step_by_step(self, P, Q0, Q1, s0, R, every, project, lift, progress=None):
    """The path before the block recurrence: s_{k+1} = P s_k + Q0 r_k + Q1 r_{k+1}, one product per step."""
    W = R[:-1] @ Q0.T + R[1:] @ Q1.T
    s, out = s0.copy(), [s0.copy()]
    for k in range(W.shape[0]):
        s = P @ s + W[k]
        if (k + 1) % every == 0:
            out.append(s)
    X = np.array(out)
    if project is not None:
        X = X @ (project @ lift[0] if lift is not None else project).T
    return X, s


@contextmanager
def step_by_step():
    """Run the Newmark linear path as before the block recurrence (for a before/after ratio in one run)."""
    saved = newmark.NewmarkFamily._block_recurrence
    newmark.NewmarkFamily._block_recurrence = _step_by_step
    try:
        yield
    finally:
        newmark.NewmarkFamily._block_recurrence = saved


def timed(rs):
    t0 = time.perf_counter()
    res = runner.execute(rs)
    return time.perf_counter() - t0, res


def compare(elements: int, integrator: str = "newmark", repeat: int = REPEAT) -> dict:
    """Best execute times before / after, the stepping alone, the largest relative difference of the channels."""
    sc = scenario.load(SCENARIO, {"mesh.elements": elements, "solver.integrator": integrator})
    t0 = time.perf_counter()
    rs = runner.resolve(sc)
    resolve = time.perf_counter() - t0
    before, after, stepping = [], [], []
    for _ in range(repeat):   # interleaved: the load changes alike for both
        with step_by_step():
            wall, old = timed(rs)
        before.append(wall)
        wall, new = timed(rs)
        after.append(wall)
        stepping.append(new.metadata["stats"]["stepping_time"])
    diff = max(float(np.abs(new.channels[c] - old.channels[c]).max() / max(np.abs(old.channels[c]).max(), 1e-300))
               for c in new.channels)
    return {"resolve": resolve, "before": min(before), "after": min(after), "stepping": min(stepping),
            "setup": new.metadata["stats"]["setup_time"], "path": new.metadata["stats"]["linear_path"],
            "stability": new.metadata["stats"].get("stability_check_time", float("nan")),
            "steps": new.metadata["stats"]["steps"], "difference": diff}


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {REPEAT}, "
          "before/after interleaved")
    for elements in (16, 32, 64):
        r = compare(elements)
        print(f"{elements:3d} elements, {r['steps']} steps: before {r['before']:.3f} s, after {r['after']:.3f} s "
              f"({r['before'] / r['after']:.1f}x; {r['path']} path: set-up {r['setup']:.3f} s (stability check "
              f"{r['stability']:.3f} s), stepping "
              f"{r['stepping']:.3f} s; resolve {r['resolve']:.3f} s); channels differ by <= {r['difference']:.1e} "
              "of their peaks")


if __name__ == "__main__":
    main()
