"""Model files: the nominal file loads; bad files exit 2 with one clear line."""

import tomllib

import numpy as np
import pytest

from flexsim.files import modelfile
from flexsim.cli.app import main
from flexsim.errors import ModelFileError
from flexsim.model.form import _dense

from conftest import MODELS

GOOD = """
arm = "constrained_single_link"
[link]
length = 0.9
mass_per_length = 0.405
EI = 2.9046
[hub]
inertia = 0.01
[mesh]
elements = 8
"""


def test_nominal_model_file(liu_model_path):
    spec = modelfile.load(liu_model_path)
    assert spec.arm == "constrained_single_link"
    assert spec.params == {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}
    assert spec.elements == 32


@pytest.mark.parametrize(
    "old,new,match",
    [
        ("EI = 2.9046", "EII = 2.9046", r"link\.EII: unknown parameter \(did you mean 'link\.EI'\?\)"),
        ("EI = 2.9046\n", "", r"required parameters missing: link\.EI \[N m\^2\]"),
        ("length = 0.9", "length = -0.9", r"link\.length: must be > 0 \[m\]; got -0\.9"),
        ("EI = 2.9046", "EI = 0.0", r"link\.EI: must be > 0"),
        ("elements = 8", "elements = 0", r"mesh\.elements: must be a whole number >= 1; got 0"),
        ("[hub]", "[hubb]", r"hubb: unknown key \(did you mean 'hub'\?\)"),
        ('arm = "constrained_single_link"', 'arm = "constrained_single_lnk"', r"arm: unknown arm .*did you mean"),
        ("length = 0.9", 'length = "long"', r"link\.length: must be a number \[m\]"),
    ],
    ids=["unknown-key", "missing", "negative-length", "zero-EI", "zero-elements", "unknown-table", "unknown-arm", "not-number"],
)
def test_bad_model_files(tmp_path, capsys, old, new, match):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(old, new))
    with pytest.raises(ModelFileError, match=match):
        modelfile.load(path)
    code = main(["modes", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err and "Traceback" not in err


def test_missing_and_invalid_toml(tmp_path, capsys):
    assert main(["modes", str(tmp_path / "none.toml")]) == 2
    assert "model file not found" in capsys.readouterr().err
    bad = tmp_path / "x.toml"
    bad.write_text("arm = ")
    assert main(["modes", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_overrides_are_validated(liu_model_path):
    spec = modelfile.load(liu_model_path)
    assert spec.with_overrides({"link.EI": 3.0, "mesh.elements": 4}).params["link.EI"] == 3.0
    with pytest.raises(ModelFileError, match="did you mean 'link.EI'"):
        spec.with_overrides({"link.EJ": 3.0})
    with pytest.raises(ModelFileError, match="must be > 0"):
        spec.with_overrides({"hub.inertia": -1})


@pytest.mark.parametrize("overrides,fault", [
    ({"link.mass_per_length": 1e6, "hub.inertia": 1e-12}, "inertia ratio"),
    ({"link.EI": 1e12, "link.mass_per_length": 1e-6, "link.length": 1e-3}, "inertia ratio"),
    ({"link.EI": 1e-9, "link.mass_per_length": 1e3, "link.length": 1.0}, "frequency scale"),
    ({"link.EI": 1e300}, "physical range"),
    ({"mesh.elements": 100000}, "GiB"),
])
def test_parameters_each_or_together_out_of_bounds(overrides, fault):
    """Each parameter in its physical range, and the arm's dimensionless groups in theirs (docs/model_files.md)."""
    spec = modelfile.load(MODELS / "liu2016.toml")
    with pytest.raises(ModelFileError, match=fault):
        spec.with_overrides(overrides)


def test_arm_table_declares_the_configuration():
    """ARMS is a Registry like the plugin kinds; [configuration] is allowed where an arm declares
    DEFAULT_CONFIGURATION, with one key per joint, and build() uses its defaults for the keys not given."""
    from flexsim.errors import PluginError
    from flexsim.model.arms import ARM_CONFIGURATIONS, ARMS, register
    from flexsim.registry import Registry

    assert isinstance(ARMS, Registry)
    with pytest.raises(PluginError, match="did you mean 'two_link'"):
        ARMS.lookup("two_lnk")
    for arm, module in ARMS.items():
        declared = getattr(module, "DEFAULT_CONFIGURATION", None)
        assert (arm in ARM_CONFIGURATIONS) == (declared is not None)
        if declared is not None:
            assert list(ARM_CONFIGURATIONS[arm].values()) == [float(a) for a in declared]
    damaren = (MODELS / "damaren1998.toml").read_text()
    spec = modelfile.parse(tomllib.loads(damaren + "\n[configuration]\ntheta2 = 1.0\n"), "d.toml")
    model = modelfile.build(spec.with_overrides({"mesh.elements": 2}))
    reference = ARMS["two_link"].build(spec.params, 2, theta=(ARM_CONFIGURATIONS["two_link"]["theta1"], 1.0))
    np.testing.assert_array_equal(_dense(model.K), _dense(reference.K))
    liu = (MODELS / "liu2016.toml").read_text() + "\n[configuration]\ntheta1 = 0.1\n"
    with pytest.raises(ModelFileError, match="not linearized about a configuration"):
        modelfile.parse(tomllib.loads(liu), "l.toml")
    with pytest.raises(PluginError, match="registered twice"):
        register(_module_with_arm("two_link"))


def _module_with_arm(key: str):
    import types

    module = types.ModuleType("other_arm")
    module.ARM = key
    return module
