"""Effect options: their kind is checked when the effect registers, not later inside diagnose."""

from __future__ import annotations

import pytest

from flexsim.errors import PluginError
from flexsim.model.effects import EFFECTS
from flexsim.model.effects.base import Effect
from flexsim.model.effects.registry import OPTION_KINDS, register_effect
from flexsim.registry import Parameter


def effect_with_option(option):
    return type("Probe", (Effect,), {"name": "probe_option_kind", "parameters": (), "options": (option,)})


@pytest.mark.parametrize("option", [
    ("mode", "", "a", "how it acts", "string"),                         # a tuple with an unknown kind
    Parameter("values", "", "several numbers", (1.0,), kind="numbers"),  # a registry kind effects do not take
], ids=["tuple", "parameter"])
def test_wrong_option_kind_fails_at_registration(option):
    with pytest.raises(PluginError, match=r"option '(mode|values)' has kind '(string|numbers)'; an option's kind "
                                          r"must be one of 'number', 'text'"):
        register_effect(effect_with_option(option))
    assert "probe_option_kind" not in EFFECTS


def test_option_kinds_are_the_two_the_model_file_reader_converts():
    assert OPTION_KINDS == ("number", "text")
    # every built-in effect's options use them
    assert {o.kind for cls in EFFECTS.values() for o in cls.options} <= set(OPTION_KINDS)
