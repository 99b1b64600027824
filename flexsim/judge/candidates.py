"""The candidate effects diagnose tries on a model, and the record of each candidate's fit.

Every registered effect that applies to the arm and is not in the model yet
is a candidate, once per set of options it offers (a sensor gain once per
measured output); an effect without parameters to fit is skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from flexsim.model.effects import EFFECTS, get_effect
from flexsim.model.form import Model


@dataclass(frozen=True)
class Candidate:
    """One effect with its options, as diagnose tries it."""

    effect: object
    options: dict
    key: str
    label: str

    @property
    def name(self) -> str:
        return self.effect.name

    def declarations(self, values: dict) -> list[dict]:
        """The ``[[effects]]`` tables of this candidate with parameter ``values``."""
        return [{"name": self.name, **self.options, **values}]


@dataclass
class CandidateFit:
    """A candidate's fit and judgement.

    Attributes
    ----------
    candidate
        What was fitted.
    parameters, uncertainty
        Fitted values and standard uncertainties, by parameter name [the parameter's unit].
    heldout
        Channel -> RMS(e)/σ on the held-out segment with the fit-segment parameters.
    full
        Channel -> (RMS(e)/RMS(y), RMS(e)/σ) over the whole record with the final parameters.
    score
        Held-out score (``flexsim.judge.diagnose`` module docstring, step 4).
    removed
        Share of the held-out excess error removed.
    refit
        True when the final parameters come from the whole record (else from the fit segment).
    at_bound
        Parameters that ended on a bound.
    evidence
        What feature of the residual it explains (text).
    failure
        Why the candidate could not be fitted (then it is ranked last).
    evaluations, seconds
        Replays and wall time of the fit (before the refit).
    nuisance
        Options refined for the winner: name -> (value, standard uncertainty) (``flexsim.judge.diagnose``, step 6).
    stopped
        True when the fit stopped after its scan (it could not win, ``flexsim.judge.fit.can_win``): the
        parameters are the best scan point, with no uncertainty.
    """

    candidate: Candidate
    parameters: dict[str, float] = field(default_factory=dict)
    uncertainty: dict[str, float] = field(default_factory=dict)
    heldout: dict[str, float] = field(default_factory=dict)
    full: dict[str, tuple[float, float]] = field(default_factory=dict)
    score: float = math.inf
    removed: float = 0.0
    refit: bool = False
    at_bound: list[str] = field(default_factory=list)
    evidence: str = ""
    failure: str = ""
    evaluations: int = 0
    seconds: float = 0.0
    nuisance: dict = field(default_factory=dict)
    stopped: bool = False

    @property
    def error_after(self) -> float:
        return float(np.mean([v[0] for v in self.full.values()])) if self.full else math.inf

    def declaration(self) -> dict:
        """The ``[[effects]]`` table of this fit."""
        return {"name": self.candidate.name, **self.candidate.options, **self.parameters}


def candidates(model: Model, outputs: Sequence[str], names: Sequence[str] | None = None) -> tuple[list[Candidate], list[str]]:
    """The candidate effects for ``model`` (all registered when ``names`` is None) and the reasons for those skipped."""
    present = {entry["key"] for entry in model.info.get("effects", [])}
    out, skipped = [], []
    for name in (list(EFFECTS) if names is None else list(names)):
        cls = get_effect(name)
        effect = cls()
        if model.arm not in effect.arms:
            skipped.append(f"{cls.name}: applies to {list(effect.arms)}")
            continue
        for options in effect.candidate_options(model, list(outputs)):
            options = effect.option_values(options)
            key = effect.key(options)
            if key in present:
                skipped.append(f"{effect.label(options)}: already in the model")
                continue
            if not effect.parameters:
                skipped.append(f"{cls.name}: no parameters to fit")
                continue
            out.append(Candidate(effect, options, key, effect.label(options)))
    return out, skipped
