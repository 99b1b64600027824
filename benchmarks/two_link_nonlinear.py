"""The nonlinear two-link arm against converged exudyn: errors, observed orders, energy, timings.

Usage::

    python benchmarks/two_link_nonlinear.py reference [--elements 64] [--dt 1.25e-5]
    python benchmarks/two_link_nonlinear.py study

``reference`` runs flexsim's exudyn backend (ANCF cable elements, generalized-α
ρ∞ = 0.9) on the 90° slew of Damaren (1998), 4 s, with and without the
multisine (:mod:`flexsim.model.flexible.slew`), at EA and EA/2, and stores
the runs under ``/tmp/flexsim_twolink_ref`` (never in the repository; a run of
64 elements per link at h = 1.25e-5 s takes minutes). The inextensible limit is
the extrapolation 2·y(EA) − y(EA/2) (``shared/notes/exudyn.md``, sec. c).
``study`` compares :func:`flexsim.simulate.two_link_nonlinear.simulate_two_link`
with it: RMS errors of the channels, convergence under mode count and step
refinement with observed orders, the energy balance of the free undamped arm,
and the time of one replay as a ratio to exudyn's, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from flexsim.files import modelfile
from flexsim.model.flexible.slew import slew_torques

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = Path("/tmp/flexsim_twolink_ref")
#: channels compared, and the acceptance tolerance on their RMS error (the issue)
TOLERANCES = {"joint_angle_1": 3e-6, "joint_angle_2": 3e-6, "tip_x": 3e-6, "tip_y": 3e-6,
              "root_moment_1": 3e-4, "root_moment_2": 3e-4}
#: cases: name -> multisine RMS on each joint [N m]
CASES = {"slew": 0.0, "slew_multisine": 5e-3}
T_END = 4.0
SAMPLE = 1e-3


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
    sub.add_parser("study", help="compare with the stored reference")
    args = parser.parse_args(argv)
    if args.command == "reference":
        reference(args)
    else:
        study(args)
    return 0


def study(args) -> None:  # filled in below
    raise NotImplementedError


if __name__ == "__main__":
    sys.exit(main())
