"""Sets of candidate effects fitted jointly: forward selection on held-out error, with backward checks.

When the best single candidate leaves held-out error above the noise, the
search adds effects one at a time (``flexsim.judge.diagnose``, step 7):

1. **Forward step.** Each candidate not yet in the set (a different effect
   kind from every member) is added, and all parameters of the set are
   fitted jointly on the fit segment (least squares from the members' fitted
   values and the candidate's single fit, or from a scan of the candidate's
   parameters with the members refitted along it by a linearized step, when
   that is better: :func:`screen_set`). A
   screening fit of :data:`SCREEN_NFEV` evaluations ranks the trials by their
   cost on the fit segment; the :data:`TRY` best are fitted on (up to
   :data:`JOINT_NFEV` evaluations, the others are stopped there) and judged on
   the held-out segment with the parameter penalty (×1.05 per parameter
   beyond the first, ``flexsim.judge.fit.PARAMETER_PENALTY``). The trial with
   the lowest score joins the set when it lowers the set's score. When none
   of them does and the set leaves a channel of the held-out segment above
   ``flexsim.judge.verdict.LEFT`` noise, the next :data:`TRY` by screening
   cost are fitted, and so on, while they screen below the set itself by the
   penalty of their parameters (squared: the cost goes as the score squared). When
   still none does and two more effects fit in the set, pairs of the
   :data:`PAIR_FROM` best screened candidates are added at once (screened,
   the :data:`TRY` best fitted): a lag and an inertia error can each make the
   fit worse alone and explain the data together.
2. **Identifiability.** A trial whose parameters correlate with a member's at
   |ρ| >= :data:`CORRELATED` in the joint fit, and that leaves more than
   :data:`SEPARATED` (half) of the set's held-out excess error, is not chosen:
   the data do not separate the two (a correlated pair that removes most of
   what is left is separated by the held-out data, and is noted). The report
   names the pair and the octave band where their sensitivities differ most
   in shape (:func:`separating_band`: the input should excite it). A trial
   whose held-out score is no better than the set's is never chosen.
3. **Backward check.** After a step, each earlier member is dropped in turn
   and the rest refitted; a member whose removal gives a score no worse is
   dropped (it no longer earns its parameters' penalty).
4. **Swap step** (sequential replacement; Miller, *Subset Selection in
   Regression*, 2nd ed., 2002, sec. 3.3). A greedy path can take a wrong
   first member that mimics a true one (a tip inertia for a hub inertia error)
   and then refuse the true one as correlated with it. So when no forward
   trial lowers the score, or when the set is full (:data:`MAX_EFFECTS`), and
   the set leaves held-out excess error, every member is replaced in turn by
   every candidate not in the set (of a kind distinct from the other members;
   a candidate refused as correlated with a member may replace that member),
   each such set is screened like the forward trials, the :data:`TRY` best that screen below the set itself on the fit
   segment are fitted jointly, and the best one replaces the set when its
   held-out score is lower and it passes the identifiability rule of step 2
   (the new member joins the end of the set; the backward check follows).
   Repeated while a swap is taken (at most :data:`MAX_SWAPS` swaps in a row);
   a swap taken opens another forward step.
5. **Stop** when the held-out excess error Σ_c sqrt((r_c² − 1 − δ)+) of the
   set is zero (the noise explains what is left), when neither a forward trial
   nor a swap lowers the score, or at :data:`MAX_EFFECTS` effects.
6. **Restarts.** The best single candidate can be one that no true effect
   follows (a Kelvin-Voigt damping at 11 times any plausible value, taking up
   a Coulomb friction, a lag and a mass error together), and every set grown
   from it stays off. When the set grown from it leaves a held-out channel
   above ``flexsim.judge.verdict.LEFT`` noise, steps 1-5 run again from the
   next best single candidate of another kind (:data:`RESTARTS` more: each
   start multiplies the cost of a search that ends ``unexplained``), and the
   set with the lowest held-out score is kept (a note lists the starts). A
   start that reaches a set an earlier one reached stops there.

The screening fits, the trials and the backward and swap fits of a step are
independent: ``select`` hands them to a :data:`Mapper` (diagnose's worker
pool), which runs them side by side.

The set is then fitted again on the whole record (parameters, standard
uncertainties, their correlation matrix).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from flexsim.errors import FlexsimError, PluginError
from flexsim.judge.candidates import Candidate, CandidateFit
from flexsim.judge.fit import PARAMETER_PENALTY, FitFailure, Job, Problem, Objective, excess, fit_parameters, judge
from flexsim.judge.verdict import LEFT

#: most effects in a set
MAX_EFFECTS = 3
#: trials of a forward step fitted fully after the screening (the others are stopped early)
TRY = 3
#: least-squares evaluations of a screening fit
SCREEN_NFEV = 4
#: |correlation| of two members' parameters above which the data do not separate them
CORRELATED = 0.99
#: a correlated trial is separated by the data when it leaves at most this share of the set's held-out excess error
SEPARATED = 0.5
#: least-squares evaluations of a joint fit (warm-started)
JOINT_NFEV = 10
#: the profiled scan of a screening fit takes every SCAN_STRIDE-th point of the log grid first (4 per decade),
#: then walks to the neighbouring minimum (:meth:`flexsim.judge.fit.Objective.scan`)
SCAN_STRIDE = 4
#: searches started again from the next best single fits at most, when the first leaves a channel off: with 1, 2 of
#: 10 seeded three-effect draws of benchmarks/bench_diagnose.py --small ended unexplained, both found from the third
#: start (the tip rotary inertia, third alone; link stiffness -15 % + hub viscous friction + tip rotary inertia,
#: and -10 % + contact compliance + tip rotary inertia, whose first start, the compliance, mimics the softer link)
RESTARTS = 2
#: the best screened candidates whose pairs are tried when no single one lowers the score: with 4, the full-size
#: hub Coulomb friction 0.032 N m + actuator lag + hub inertia -9 % (benchmarks/bench_diagnose.py --sets 3) ended
#: unexplained after 164 s (the lag screened fifth or lower beside the friction); with 6 (15 pairs) it is found from
#: the first start, {Coulomb, hub inertia + lag}, in 84 s
PAIR_FROM = 6
#: swaps taken in a row at most
MAX_SWAPS = 2

Progress = Callable[[str], None]


@dataclass(frozen=True)
class JointParameter:
    """A member's parameter in a joint fit, named ``"<member index>:<parameter>"``."""

    name: str
    unit: str


class JointEffect:
    """The parameters, bounds and defaults of several effects side by side (the interface :func:`fit_parameters` uses)."""

    options = ()

    def __init__(self, members: Sequence[Candidate]):
        self.members = tuple(members)
        self.parameters = [JointParameter(f"{i}:{p.name}", p.unit)
                           for i, m in enumerate(self.members) for p in m.effect.parameters]

    def _joined(self, tables: list[dict]) -> dict:
        return {f"{i}:{p.name}": t[p.name] for i, (m, t) in enumerate(zip(self.members, tables))
                for p in m.effect.parameters}

    def bounds(self, model) -> dict:
        return self._joined([m.effect.bounds(model) for m in self.members])

    def defaults(self, model) -> dict:
        return self._joined([m.effect.defaults(model) for m in self.members])


@dataclass(frozen=True)
class Combination:
    """Several candidates applied together; quacks like :class:`Candidate` for :class:`Problem` and the fits."""

    members: tuple[Candidate, ...]
    effect: JointEffect = field(compare=False, default=None)

    def __post_init__(self):
        object.__setattr__(self, "effect", JointEffect(self.members))

    @property
    def name(self) -> str:
        return "+".join(m.name for m in self.members)

    @property
    def label(self) -> str:
        return " + ".join(m.label for m in self.members)

    @property
    def key(self) -> str:
        return "+".join(m.key for m in self.members)

    @property
    def options(self) -> dict:
        return {}

    def split(self, values: dict) -> list[dict]:
        """Joint values -> one table of parameter values per member."""
        return [{p.name: values[f"{i}:{p.name}"] for p in m.effect.parameters} for i, m in enumerate(self.members)]

    def join(self, tables: Sequence[dict]) -> dict:
        return {f"{i}:{n}": v for i, t in enumerate(tables) for n, v in t.items()}

    def declarations(self, values: dict) -> list[dict]:
        return [d for m, t in zip(self.members, self.split(values)) for d in m.declarations(t)]


@dataclass
class Step:
    """One step of the search: the set after it, its held-out judgement and what changed."""

    action: str
    effects: list[str]
    parameters: list[dict]
    score: float
    removed: float
    heldout: dict
    full: dict

    @classmethod
    def of(cls, action: str, current: dict) -> "Step":
        """The step ``action`` that left the set ``current`` (members, tables and judgement of a trial)."""
        return cls(action, [m.label for m in current["members"]], [dict(x) for x in current["tables"]],
                   current["score"], current["removed"], dict(current["heldout"]), dict(current["full"]))

    def to_json(self) -> dict:
        return {"action": self.action, "effects": list(self.effects), "parameters": self.parameters,
                "heldout_score": self.score, "removed": self.removed, "heldout_noise": dict(self.heldout),
                "error_noise": {c: v[1] for c, v in self.full.items()}}


@dataclass
class Selection:
    """The chosen set, its joint fit on the whole record, the steps and the identifiability notes."""

    fits: list[CandidateFit]
    steps: list[Step]
    notes: list[str]
    correlation: dict[str, dict[str, float]]
    score: float
    removed: float
    heldout: dict
    full: dict
    #: other sets the search judged that the held-out data cannot tell from the chosen one (:func:`alternatives`):
    #: {"effects": [labels], "parameters": [tables], "score": held-out score}
    alternatives: list = field(default_factory=list)


def excess_left(job: Job, heldout: dict) -> float:
    """The held-out excess error Σ_c sqrt((r_c² − 1 − δ)+) of a judgement ``heldout`` (channel -> RMS/σ)."""
    n_b = job.measurement.time.size - job.split
    return float(np.sum(excess(np.array([heldout[c] for c in job.outputs]), n_b)))


def _fit_set(job: Job, problem: Problem, model0, members: Sequence[Candidate], tables: Sequence[dict],
             stops, info: dict | None = None, nfev: int = JOINT_NFEV):
    comb = Combination(tuple(members))
    values, unc, at_bound, _ = fit_parameters(problem, comb, model0, stops, start=comb.join(tables), scan=False,
                                              info=info, max_nfev=nfev)
    return comb, values, unc, at_bound


def screen_set(job, problem, model0, members, tables) -> tuple[float, list[dict]]:
    """A short joint fit on the fit segment: its cost sum(r²)/2 and the values reached (inf when it fails).

    The last member (the one being added) is first scanned on the first window, the others refitted at
    each scan point by a linearized step (:meth:`flexsim.judge.fit.Objective.scan`, ``profiled``): its
    single fit, made while the other effects were missing, can sit far from its value in the set (a
    contact stiffness fitted at 7 times its value alone, or at its bound), and along a valley with a
    member that shifts the same frequencies (a link stiffness). The short fit starts from the scan's
    best point, or from the warm start when that is better.
    """
    comb = Combination(tuple(members))
    stops = job.stops[:2]
    try:
        obj = Objective(problem, comb, model0, start=comb.join(tables))
        new = range(len(obj.names) - len(members[-1].effect.parameters), len(obj.names))
        start = obj.scan(stops[0], indices=new, profiled=range(new.start), stride=SCAN_STRIDE)[0]
        if np.sum(obj.fun(obj.theta0, stops[0]) ** 2) <= np.sum(obj.fun(start, stops[0]) ** 2):
            start = obj.theta0
        values, _, _, r = fit_parameters(problem, comb, model0, stops, starts=[start], max_nfev=SCREEN_NFEV)
    except (FitFailure, PluginError, FlexsimError, np.linalg.LinAlgError):
        return math.inf, list(tables)
    return 0.5 * float(np.sum(r**2)), comb.split(values)


def trial_set(job, problem, model0, members, tables) -> dict:
    """Fit ``members`` jointly on the fit segment and judge them on the held-out one; plain data (it crosses
    processes): ``tables``, ``info`` and the judgement, or ``failure``."""
    info: dict = {}
    try:
        comb, values, unc, _ = _fit_set(job, problem, model0, members, tables, job.stops, info)
        judged = judge(job, problem, comb, values)
    except (FitFailure, PluginError, FlexsimError, np.linalg.LinAlgError) as exc:
        return {"failure": str(exc)}
    return {"tables": comb.split(values), "info": info, **judged}


#: the tasks of the search a :data:`Mapper` runs
TASKS = {"screen": screen_set, "trial": trial_set}

#: runs ``TASKS[kind](job, problem, model0, members, tables)`` for each (members, tables), results in order
#: (diagnose runs them in its worker processes)
Mapper = Callable[[str, list], list]


def in_process(job, problem, model0) -> Mapper:
    """A :data:`Mapper` that runs the tasks one after the other in this process."""
    return lambda kind, items: [TASKS[kind](job, problem, model0, members, tables) for members, tables in items]


def _recorded(run: Mapper, log: list) -> Mapper:
    """``run``, keeping each trial it fits and judges in ``log`` as (members, result)."""
    def mapper(kind: str, items: list) -> list:
        results = run(kind, items)
        if kind == "trial":
            log.extend((list(members), r) for (members, _), r in zip(items, results) if "failure" not in r)
        return results

    return mapper


def alternatives(job: Job, chosen: Sequence[Candidate], score: float, judged: Sequence[tuple[list, dict]]) -> list:
    """The sets among ``judged`` ((members, trial result) of the search) that the held-out data cannot tell from
    ``chosen``: other members, every held-out channel within ``LEFT`` noise, and a score within three standard
    errors of a noise RMS over the held-out segment (3 / sqrt(2 n_b) relative) of the chosen set's ``score``;
    the best judgement of each, lowest score first."""
    n_b = max(1, job.measurement.time.size - job.split)
    limit = score * (1.0 + 3.0 / math.sqrt(2.0 * n_b * len(job.outputs)))
    key = frozenset(m.key for m in chosen)
    best: dict = {}
    for members, r in judged:
        k = frozenset(m.key for m in members)
        if k == key or max(r["heldout"].values()) > LEFT or r["score"] > limit:
            continue
        if k not in best or r["score"] < best[k]["score"]:
            best[k] = {"effects": [m.label for m in members], "parameters": [dict(t) for t in r["tables"]],
                       "score": float(r["score"])}
    return sorted(best.values(), key=lambda a: a["score"])


def _trials(run: Mapper, items: list, say) -> list[dict | None]:
    """Trials of several sets (``run``), with the members attached; None (and a line) for a failed fit."""
    out = []
    for (members, _), result in zip(items, run("trial", items)):
        if "failure" in result:
            say(f"  {' + '.join(m.label for m in members)}: could not be fitted ({result['failure']})")
            out.append(None)
        else:
            out.append({"members": list(members), **result})
    return out


def _max_correlation(info: dict, new: int) -> tuple[float, int]:
    """Largest |ρ| between a parameter of member ``new`` and one of another member, and that member."""
    names, corr = info.get("names", []), info.get("correlation")
    best, other = 0.0, -1
    if corr is None:
        return best, other
    owner = [int(n.split(":", 1)[0]) for n in names]
    for a, oa in enumerate(owner):
        for b, ob in enumerate(owner):
            if oa == new and ob != new and abs(corr[a, b]) > best:
                best, other = float(abs(corr[a, b])), ob
    return best, other


def separating_band(info: dict, a: int, b: int, fs: float, n_outputs: int) -> tuple[float, float] | None:
    """The octave band [Hz] where the sensitivities of members ``a`` and ``b`` differ most in shape.

    Each member's sensitivity is the Jacobian column of its first parameter (the change of the weighted
    residual per unit log-parameter), summed in power over the output channels; both spectra are
    normalized to unit total power, and the band with the largest |log ratio| among bands holding at least
    1 % of either's power is the one an input should excite to tell them apart.
    """
    J, names = info.get("jacobian"), info.get("names", [])
    if J is None:
        return None
    cols = {}
    for k, n in enumerate(names):
        cols.setdefault(int(n.split(":", 1)[0]), k)
    if a not in cols or b not in cols:
        return None
    spectra = []
    for m in (a, b):
        x = J[:, cols[m]].reshape(-1, n_outputs)
        spectra.append(np.sum(np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0)) ** 2, axis=1))
    f = np.fft.rfftfreq(J.shape[0] // n_outputs, 1.0 / fs)
    edges = [f[1]]
    while edges[-1] * 2 < f[-1]:
        edges.append(edges[-1] * 2)
    best, band = 0.0, None
    pa, pb = (s / (np.sum(s) or 1.0) for s in spectra)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        qa, qb = float(np.sum(pa[sel])), float(np.sum(pb[sel]))
        if max(qa, qb) < 0.01:
            continue
        ratio = abs(math.log((qa + 1e-12) / (qb + 1e-12)))
        if ratio > best:
            best, band = ratio, (float(lo), float(hi))
    return band


def _segment_cost(job: Job, problem: Problem, current: dict) -> float:
    """The cost sum(r²)/2 of the set ``current`` on the screening fits' last window (as :func:`screen_set`)."""
    comb = Combination(tuple(current["members"]))
    try:
        r = problem.residual(comb, comb.join(current["tables"]), job.stops[:2][-1])
    except (FitFailure, PluginError, FlexsimError, np.linalg.LinAlgError):
        return math.inf
    return 0.5 * float(np.sum(r**2))


def _forward_choice(job: Job, run: Mapper, current: dict, chunk: list, fs: float, say: Progress, notes: list,
                    refused: set) -> dict | None:
    """Fit the trials ``chunk`` ((screen cost, single fit, start tables) each) side by side and return the one
    that joins the set (module docstring, steps 1 and 2), or None."""
    trials = []
    for (_, f, _), t in zip(chunk, _trials(run, [(current["members"] + [f.candidate], tables)
                                                 for _, f, tables in chunk], say)):
        if t is not None:
            say(f"  + {f.candidate.label}: held-out {t['score']:.3g} x noise")
            trials.append(t)
    trials.sort(key=lambda t: t["score"])
    for t in trials:
        if t["score"] >= current["score"]:
            return None
        new = len(t["members"]) - 1
        note = _not_separated(job, t, new, current, fs)
        if note is not None:
            notes.append(note)
            say("  " + note)
            refused.add(t["members"][new].key)
            continue
        rho, other = _max_correlation(t["info"], new)
        a, b = t["members"][new].label, t["members"][other].label if other >= 0 else ""
        if rho >= CORRELATED:
            notes.append(f"{a} and {b} are correlated in the joint fit ({rho:.3f}), but the held-out error "
                         f"separates them ({current['score']:.3g} -> {t['score']:.3g} x noise with both)")
        return t
    return None


def _pair_choice(job: Job, run: Mapper, current: dict, ranked: list, fs: float, say: Progress,
                 notes: list) -> dict | None:
    """Two effects added at once (module docstring, step 1): pairs of the :data:`PAIR_FROM` best screened
    candidates (distinct kinds), screened, the :data:`TRY` best fitted; the best that lowers the score and
    passes the identifiability rule for both new members, or None."""
    top = ranked[:PAIR_FROM]
    items = []
    for a in range(len(top)):
        for b in range(a + 1, len(top)):
            (_, fa, ta), (_, fb, tb) = top[a], top[b]
            if fa.candidate.name != fb.candidate.name:
                items.append((current["members"] + [fa.candidate, fb.candidate],
                              [dict(x) for x in current["tables"]] + [dict(ta[-1]), dict(tb[-1])]))
    if not items:
        return None
    say(f"  no single effect lowers the held-out score: screening {len(items)} pairs of the best screened")
    screened = run("screen", items)
    order = sorted((k for k in range(len(items)) if math.isfinite(screened[k][0])), key=lambda k: screened[k][0])
    trials = [t for t in _trials(run, [(items[k][0], screened[k][1]) for k in order[:TRY]], say) if t is not None]
    for t in sorted(trials, key=lambda t: t["score"]):
        say(f"  + {' + '.join(m.label for m in t['members'][-2:])}: held-out {t['score']:.3g} x noise")
    for t in sorted(trials, key=lambda t: t["score"]):
        if t["score"] >= current["score"]:
            return None
        n = len(t["members"])
        note = _not_separated(job, t, n - 1, current, fs) or _not_separated(job, t, n - 2, current, fs)
        if note is not None:
            notes.append(note)
            say("  " + note)
            continue
        return t
    return None


def _backward(job: Job, run: Mapper, current: dict, say: Progress, steps: list) -> dict:
    """The backward check (module docstring, step 3): drop an earlier member that no longer earns its parameters.

    The trials without each earlier member (all but the last) are fitted side by side and taken in turn, last
    member first; after a drop, the next ones are fitted again from the new set."""
    def without(i: int) -> tuple[list, list]:
        return ([m for k, m in enumerate(current["members"]) if k != i],
                [x for k, x in enumerate(current["tables"]) if k != i])

    order = list(range(len(current["members"]) - 2, -1, -1))
    backs = dict(zip(order, _trials(run, [without(i) for i in order], say)))
    changed = False
    for i in order:
        if len(current["members"]) < 2:
            break
        t = _trials(run, [without(i)], say)[0] if changed else backs[i]
        if t is not None and t["score"] <= current["score"]:
            changed = True
            dropped = current["members"][i].label
            say(f"  dropping {dropped}: held-out {t['score']:.3g} without it vs {current['score']:.3g}")
            current = t
            steps.append(Step.of(f"drop {dropped}", current))
    return current


def _swaps(job: Job, run: Mapper, current: dict, singles: Sequence[CandidateFit], fs: float, say: Progress,
           steps: list, notes: list) -> dict:
    """The swap step (module docstring, step 4): replace one member of ``current`` by an unchosen candidate
    (it joins the end of the set), then the backward check."""
    for _ in range(MAX_SWAPS):
        if excess_left(job, current["heldout"]) <= 0:
            return current
        members, tables = current["members"], current["tables"]
        keys = {m.key for m in members}
        items, swaps = [(members, tables)], [None]  # the set itself first: its cost after the same short fit
        for i in range(len(members)):
            kinds = {m.name for k, m in enumerate(members) if k != i}
            for f in singles:
                if f.candidate.name in kinds or f.candidate.key in keys:
                    continue
                items.append((members[:i] + members[i + 1:] + [f.candidate],
                              tables[:i] + tables[i + 1:] + [dict(f.parameters)]))
                swaps.append(i)
        if len(items) == 1:
            return current
        say(f"  swaps: screening {len(items) - 1} sets with one member of "
            f"{' + '.join(m.label for m in members)} replaced")
        screened = run("screen", items)
        own = screened[0][0]
        ranked = sorted((cost, k) for k, (cost, _) in enumerate(screened) if k and math.isfinite(cost) and cost < own)
        best = [k for _, k in ranked[:TRY]]
        if not best:
            return current
        trials = _trials(run, [(items[k][0], screened[k][1]) for k in best], say)
        taken = None
        for k, t in sorted(((k, t) for k, t in zip(best, trials) if t is not None), key=lambda kt: kt[1]["score"]):
            old, new = members[swaps[k]].label, t["members"][-1].label
            say(f"  {old} -> {new}: held-out {t['score']:.3g} x noise")
            if t["score"] >= current["score"]:
                break
            note = _not_separated(job, t, len(members) - 1, current, fs)
            if note is not None:
                notes.append(note)
                say("  " + note)
                continue
            taken = (t, old, new)
            break
        if taken is None:
            return current
        current, old, new = taken
        say(f"  swapped {old} for {new}: held-out {current['score']:.3g} x noise")
        steps.append(Step.of(f"swap {old} for {new}", current))
        current = _backward(job, run, current, say, steps)
        if len(current["members"]) < 2:
            return current
    return current


def _not_separated(job: Job, t: dict, new: int, current: dict, fs: float) -> str | None:
    """The identifiability rule (module docstring, step 2) for member ``new`` of trial ``t`` against the set
    ``current``: a note saying why it is not chosen, or None when it may be."""
    rho, other = _max_correlation(t["info"], new)
    if rho < CORRELATED or excess_left(job, t["heldout"]) <= SEPARATED * excess_left(job, current["heldout"]):
        return None
    a, b = t["members"][new].label, t["members"][other].label
    note = (f"{a} and {b} are not separated by these data (correlation {rho:.3f} of their joint fit, "
            f"held-out error {t['score']:.3g} with both vs {current['score']:.3g}); {a} is not chosen")
    band = separating_band(t["info"], new, other, fs, len(job.outputs))
    if band is not None:
        note += f"; an input exciting {band[0]:.3g}-{band[1]:.3g} Hz would separate them"
    return note


def _grow_from(job: Job, problem: Problem, run: Mapper, first: CandidateFit, singles: Sequence[CandidateFit],
               fs: float, say: Progress, grow, seen: set) -> tuple[dict, list, list]:
    """The set grown from the single fit ``first`` (module docstring, steps 1-5): (set, steps, notes).

    ``seen`` holds the sets (frozensets of candidate keys) an earlier start reached: a path that reaches one
    stops there (it would go on as that one did). The sets this path reaches are added to it."""
    reached: set = set()
    current = {"members": [first.candidate], "tables": [dict(first.parameters)], "score": first.score,
               "removed": first.removed, "heldout": dict(first.heldout), "full": dict(first.full), "info": {}}
    steps = [Step.of(f"add {first.candidate.label}", current)]
    notes: list[str] = []
    refused: set[str] = set()
    while len(current["members"]) < MAX_EFFECTS and excess_left(job, current["heldout"]) > 0:
        here = frozenset(m.key for m in current["members"])
        # a set an earlier start reached (or began from: a backward check can drop back to its single effect)
        if here in seen and here != frozenset({first.candidate.key}):
            say(f"  {' + '.join(m.label for m in current['members'])} was reached from an earlier start: "
                "this search goes no further")
            break
        reached.add(here)
        kinds = {m.name for m in current["members"]}
        keys = {m.key for m in current["members"]}
        trying = [f for f in singles if f.candidate.name not in kinds and f.candidate.key not in keys
                  and f.candidate.key not in refused]
        if not trying:
            break
        say(f"step {len(current['members']) + 1}: screening {len(trying)} candidates with "
            f"{' + '.join(m.label for m in current['members'])} (held-out {current['score']:.3g} x noise)")
        if grow is not None:
            grow(list(current["members"]), [dict(x) for x in current["tables"]])
        items = [(current["members"] + [f.candidate], current["tables"] + [dict(f.parameters)]) for f in trying]
        screened = [(cost, f.candidate.label, f, tables)
                    for f, (cost, tables) in zip(trying, run("screen", items))]
        screened.sort(key=lambda x: x[:2])
        ranked = [(cost, f, tables) for cost, _, f, tables in screened if math.isfinite(cost)]
        chosen, own = None, None
        for at in range(0, len(ranked), TRY):
            chunk = ranked[at:at + TRY]
            if at:  # none of the best screened lowers the score: the next ones that screen below the set itself
                if max(current["heldout"].values()) <= LEFT:
                    break  # the set already matches the held-out data on every channel
                if own is None:
                    own = _segment_cost(job, problem, current)
                # a trial must lower the cost by the penalty of its parameters (squared: cost ~ score²) to win
                chunk = [c for c in chunk if c[0] < own / PARAMETER_PENALTY ** (2 * len(c[1].candidate.effect.parameters))]
                if not chunk:
                    break
                say(f"  none lowers the held-out score: trying the next {len(chunk)} screened")
            chosen = _forward_choice(job, run, current, chunk, fs, say, notes, refused)
            if chosen is not None:
                break
        if chosen is None and len(current["members"]) + 2 <= MAX_EFFECTS and max(current["heldout"].values()) > LEFT:
            chosen = _pair_choice(job, run, current, ranked, fs, say, notes)
            if chosen is not None:
                added = " + ".join(m.label for m in chosen["members"][-2:])
                steps.append(Step.of(f"add {added}", chosen))
                current = _backward(job, run, chosen, say, steps)
                continue
        if chosen is None:
            # no effect to add: a swap may still lower the score and open a forward step again
            swapped = (_swaps(job, run, current, singles, fs, say, steps, notes) if len(current["members"]) >= 2
                       else current)
            if swapped is current:
                break
            current = swapped
            refused.clear()  # a refusal was against a member that may be gone
            continue
        current = chosen
        steps.append(Step.of(f"add {current['members'][-1].label}", current))
        current = _backward(job, run, current, say, steps)
        if len(current["members"]) >= MAX_EFFECTS and excess_left(job, current["heldout"]) > 0:
            swapped = _swaps(job, run, current, singles, fs, say, steps, notes)
            if swapped is not current:
                refused.clear()
            current = swapped
    seen |= reached
    return current, steps, notes


def select(job: Job, problem: Problem, model0, fits: Sequence[CandidateFit], say: Progress,
           run: Mapper | None = None, grow: Callable[[list, list], None] | None = None) -> Selection:
    """Forward selection with backward checks (module docstring), starting from the best single fit ``fits[0]``.

    ``run`` runs the screening fits and the trials of a step side by side (default: one after the other,
    in this process); the result does not depend on it. ``grow(members, tables)``, when given, is called
    before each forward step with the set it grows (diagnose: a two-link record's fit correction is
    evaluated there). When the set grown from the best single fit leaves a held-out channel above
    ``flexsim.judge.verdict.LEFT`` noise, the search starts again from the next best single fit (of another
    kind, :data:`RESTARTS` more) and keeps the set with the lowest held-out score.
    """
    judged: list = []
    run = _recorded(run or in_process(job, problem, model0), judged)
    singles = [f for f in fits if not f.failure]
    fs = 1.0 / float(np.median(np.diff(job.measurement.time)))
    paths, seen = [], set()
    for start in [singles[0]] + [f for f in singles[1:] if f.candidate.name != singles[0].candidate.name]:
        if paths:
            if len(paths) > RESTARTS or max(paths[-1][0]["heldout"].values()) <= LEFT:
                break
            if start.candidate.name in {p[3].candidate.name for p in paths}:
                continue
            say(f"the set grown from {paths[-1][3].candidate.label} leaves {paths[-1][0]['score']:.3g} x noise "
                f"held out: starting again from {start.candidate.label} ({start.score:.3g} x noise alone)")
        paths.append((*_grow_from(job, problem, run, start, singles, fs, say, grow, seen), start))
    current, steps, notes, first = min(paths, key=lambda p: p[0]["score"])
    if len(paths) > 1:
        notes.append("the search started from " + "; from ".join(
            f"{p[3].candidate.label} (ending at {' + '.join(m.label for m in p[0]['members'])}, "
            f"{p[0]['score']:.3g} x noise held out)" for p in paths)
            + f"; the set from {first.candidate.label} is kept")
    others = alternatives(job, current["members"], current["score"], judged)
    if others:
        notes.append("the held-out data do not tell the chosen set from " + "; from ".join(
            f"{' + '.join(a['effects'])} ({a['score']:.3g} x noise held out, the chosen set {current['score']:.3g})"
            for a in others[:3]) + ": an input that excites where their responses differ would tell them apart")
    if len(current["members"]) == 1 and current["members"][0].key == first.candidate.key:
        return Selection([first], steps, notes, {}, first.score, first.removed, dict(first.heldout), dict(first.full),
                         others)
    # the set on the whole record: parameters, uncertainties, correlations
    say(f"refitting {' + '.join(m.label for m in current['members'])} jointly on the whole record")
    info: dict = {}
    members = current["members"]
    try:
        comb, values, unc, at_bound = _fit_set(job, problem, model0, members, current["tables"], [None], info)
        tables, uncs = comb.split(values), comb.split(unc)
        whole = judge(job, problem, comb, values)["full"]
    except (FitFailure, PluginError, FlexsimError) as exc:
        say(f"  refit failed ({exc}); keeping the fit-segment values")
        comb = Combination(tuple(members))
        tables, uncs, at_bound, whole = current["tables"], [{} for _ in members], [], current["full"]
    out = []
    for i, (m, t, u) in enumerate(zip(members, tables, uncs)):
        fit = next((f for f in singles if f.candidate.key == m.key), None)
        member = CandidateFit(m, parameters=dict(t), uncertainty=dict(u), heldout=dict(current["heldout"]),
                              full=dict(whole), score=current["score"], removed=current["removed"], refit=True,
                              at_bound=[n.split(":", 1)[1] for n in at_bound if n.startswith(f"{i}:")],
                              evaluations=fit.evaluations if fit else 0)
        out.append(member)
    correlation = {}
    names = info.get("names", [])
    if names:
        labels = [f"{members[int(n.split(':', 1)[0])].label}.{n.split(':', 1)[1]}" for n in names]
        correlation = {a: {b: float(info["correlation"][i, j]) for j, b in enumerate(labels)}
                       for i, a in enumerate(labels)}
    return Selection(out, steps, notes, correlation, current["score"], current["removed"], dict(current["heldout"]),
                     whole, others)
