"""Wall time of the 3 s Liu force-regulation run (issue 4: under 2 s at 32 elements on 2 cores).

Run: .venv/bin/python benchmarks/bench_force_regulation.py
Times the whole run (model assembly, closed-loop assembly, factorization, 30 000 steps) and,
separately, the stepping alone; best of 5.
"""

from __future__ import annotations

import time
from pathlib import Path

from flexsim.simulate import runner
from flexsim.files import scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "liu2016_force_regulation.toml"


def main() -> None:
    for elements in (16, 32, 64):
        sc = scenario.load(SCENARIO, {"mesh.elements": elements})
        walls, steps = [], []
        for _ in range(5):
            t0 = time.perf_counter()
            res = runner.run(sc)
            walls.append(time.perf_counter() - t0)
            steps.append(res.metadata["stats"]["wall_time"])
        print(f"{elements:3d} elements, dt = {sc.solver['dt']:g} s, {res.metadata['stats']['steps']} steps: "
              f"run {min(walls):.3f} s (stepping {min(steps):.3f} s), best of 5")


if __name__ == "__main__":
    main()
