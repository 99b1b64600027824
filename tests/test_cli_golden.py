"""The command line's results before and after a change of the code's layout: the JSON outputs and the archived
channels of the shipped models, scenarios and the example measurement, held against stored snapshots.

The snapshots in ``tests/golden/`` were made by the code of 2026-12-17 before the package was regrouped into
stage folders (issue "One pipeline you can see"); a change that alters a number must say why and regenerate them
with ``python tests/test_cli_golden.py --regenerate``. Tolerance: 1e-5 relative to the larger magnitude (plus
1e-12 absolute). The same arithmetic reordered moves least-squares fits and identified modes by less than 1e-7;
the eigenvalues of the non-normal closed loop move by 1.5e-6 relative when only the BLAS thread count changes
(measured: ``poles_force`` with OPENBLAS_NUM_THREADS=1 against the default); a change of the physics or of the
numerical method moves them by more (the FE loop's poles differ from the exact ones by 6e-5 at 32 elements).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "golden"
SHARED = next((p / "data" for p in (REPO.parent / "shared", REPO.parents[1] / "shared") if (p / "data").is_dir()),
              REPO.parent / "shared" / "data")
RTOL, ATOL = 1e-5, 1e-12
#: keys whose values depend on the machine, the clock or the working directory
VOLATILE = {"measurement", "model_path", "wall_time", "elapsed", "path", "seconds", "created"}

#: keys added to a JSON after its golden file was stored (2026-12-17: diagnose's chosen set of effects and
#: the correlations of its joint fit); accepted when the golden file lacks them, compared when it has them
ADDED = {"effects", "correlation", "alternatives"}

#: name -> (arguments of ``flexsim``, needs shared/, slow)
JSON_CASES = {
    "modes_liu2016": (["modes", "models/liu2016.toml", "--json"], False, False),
    "modes_damaren1998": (["modes", "models/damaren1998.toml", "--json"], False, False),
    "modes_damaren_cfg": (["modes", "models/damaren1998.toml", "--config", "theta2=90deg", "--json"], False, False),
    "modes_oakley_cannon": (["modes", "models/oakley_cannon.toml", "--json"], False, False),
    "poles_force": (["poles", "scenarios/liu2016_force_regulation.toml", "--json"], False, False),
    "converge_liu": (["converge", "models/liu2016.toml", "--json"], False, False),
    "converge_force": (["converge", "scenarios/liu2016_force_regulation.toml", "--json"], False, False),
    "compare_liu": (["compare", "models/liu2016.toml", "{shared}/example_damped.h5", "--json", "--quiet"], True, True),
    "compare_two_link": (["compare", "models/damaren1998.toml", "{shared}/two_link_example.h5", "--json", "--quiet"],
                         True, True),
    "diagnose_liu": (["diagnose", "models/liu2016.toml", "{shared}/example_damped.h5", "--json", "--quiet"],
                     True, True),
}

#: scenario -> t_end of the shortened run whose archived channels are compared
RUN_CASES = {
    "liu2016_open_loop": 0.5,
    "liu2016_force_regulation": 0.3,
    "liu2016_disturbance": 0.3,
    "liu2016_open_loop_exudyn": 0.05,
    "damaren1998_feedforward": 0.2,
    "damaren1998_mu_tip_pd": 0.2,
}


def _flexsim(args: list[str], cwd: Path = REPO) -> str:
    args = [a.replace("{shared}", str(SHARED)) for a in args]
    proc = subprocess.run([sys.executable, "-m", "flexsim", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"flexsim {' '.join(args)} exited {proc.returncode}: {proc.stderr[-2000:]}"
    return proc.stdout


def _run_channels(name: str, t_end: float, out: Path) -> dict:
    _flexsim(["run", f"scenarios/{name}.toml", "--quiet", "--set", f"solver.t_end={t_end}", "-o", str(out)])
    with h5py.File(out, "r") as f:
        return {"time": f["time"][()].tolist(),
                **{k: f["channels"][k][()].tolist() for k in sorted(f["channels"])}}


def assert_same(new, old, where: str = "") -> None:
    """Equal structure; equal text; numbers within RTOL of the larger magnitude."""
    if isinstance(old, dict):
        assert isinstance(new, dict), f"{where}: not a table"
        keys = set(old) - VOLATILE
        added = set(new) - VOLATILE - (ADDED - set(old))
        assert keys == added, f"{where}: keys {sorted(keys ^ added)} differ"
        for k in sorted(keys):
            assert_same(new[k], old[k], f"{where}.{k}")
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), f"{where}: length {len(new)} != {len(old)}"
        if old and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in old) and \
                all(isinstance(x, (int, float)) for x in new):
            a, b = np.asarray(new, float), np.asarray(old, float)
            scale = max(np.max(np.abs(b[np.isfinite(b)]), initial=0.0), 1e-300)
            same_nan = np.array_equal(np.isnan(a), np.isnan(b))
            ok = same_nan and np.all(np.abs(np.nan_to_num(a) - np.nan_to_num(b)) <= RTOL * scale + ATOL)
            assert ok, f"{where}: max difference {np.nanmax(np.abs(a - b)):.3g} of {scale:.3g}"
        else:
            for i, (x, y) in enumerate(zip(new, old)):
                assert_same(x, y, f"{where}[{i}]")
    elif isinstance(old, bool) or old is None or isinstance(old, str):
        if isinstance(old, str) and isinstance(new, str) and any(ch.isdigit() for ch in old):
            assert _numbers_of(new) == pytest.approx(_numbers_of(old), rel=1e-3, abs=1e-12), \
                f"{where}: {new!r} != {old!r}"
            assert _words_of(new) == _words_of(old), f"{where}: {new!r} != {old!r}"
        else:
            assert new == old, f"{where}: {new!r} != {old!r}"
    else:
        assert isinstance(new, (int, float)), f"{where}: {new!r} is not a number"
        if math.isnan(old):
            assert math.isnan(new), f"{where}: {new} != nan"
        else:
            assert abs(new - old) <= RTOL * max(abs(new), abs(old)) + ATOL, f"{where}: {new!r} != {old!r}"


def _numbers_of(text: str) -> list[float]:
    import re
    return [float(x) for x in re.findall(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?", text)]


def _words_of(text: str) -> str:
    import re
    return re.sub(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?", "#", text)


def _marks(needs_shared: bool, slow: bool):
    marks = [pytest.mark.slow] if slow else []
    if needs_shared:
        marks.append(pytest.mark.skipif(not SHARED.is_dir(), reason="shared/data not beside the repository"))
    return marks


@pytest.mark.parametrize("name", [pytest.param(n, marks=_marks(*JSON_CASES[n][1:]), id=n) for n in JSON_CASES])
def test_json_output_unchanged(name: str) -> None:
    new = json.loads(_flexsim(JSON_CASES[name][0]))
    old = json.loads((GOLDEN / f"{name}.json").read_text())
    assert_same(new, old, name)


@pytest.mark.parametrize("name", list(RUN_CASES))
def test_archived_channels_unchanged(name: str, tmp_path: Path) -> None:
    new = _run_channels(name, RUN_CASES[name], tmp_path / f"{name}.h5")
    old = json.loads((GOLDEN / f"run_{name}.json").read_text())
    assert_same(new, old, name)


def regenerate() -> None:
    import tempfile
    GOLDEN.mkdir(exist_ok=True)
    for name, (args, needs_shared, _) in JSON_CASES.items():
        (GOLDEN / f"{name}.json").write_text(_flexsim(args))
        print("wrote", name, file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        for name, t_end in RUN_CASES.items():
            data = _run_channels(name, t_end, Path(tmp) / f"{name}.h5")
            (GOLDEN / f"run_{name}.json").write_text(json.dumps(data))
            print("wrote run", name, file=sys.stderr)


if __name__ == "__main__":
    if sys.argv[1:] == ["--regenerate"]:
        regenerate()
    else:
        sys.exit("usage: python tests/test_cli_golden.py --regenerate")
