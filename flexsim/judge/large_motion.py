"""Two-link measurements of large motion: which model replays them, the nonlinear model of a model file, its start.

A two-link model file (``models/damaren1998.toml``) can be judged by two models:

``linear``
    linearized about one configuration (``flexsim.model.arms.two_link``,
    ``flexsim.judge.configuration``): exact for small motion about it, and
    replayed exactly in milliseconds.
``nonlinear``
    the arm at large motion (:class:`flexsim.model.flexible.description.NonlinearTwoLink`,
    replayed by ``flexsim.simulate.two_link_nonlinear.simulate_model``): any
    motion, at seconds per replay.

**Choice** (:func:`choose_model`). The linear model keeps the first-order term
of the motion δq = q − q̄ and drops the rest. The first term dropped is of
second order in the joint excursion δθ_n = θ_n(t) − θ_n(0):

* end-effector position: the Hessian of the rigid forward kinematics
  x = ℓ1 cos θ1 + ℓ2 cos(θ1 + θ2), y = ℓ1 sin θ1 + ℓ2 sin(θ1 + θ2) gives
  |½ δθᵀ ∇²F δθ| <= ½ (ℓ1 δθ1² + ℓ2 (δθ1 + δθ2)²);
* joint angles: the inertia matrix M(θ2) and the centripetal and Coriolis
  forces change the motion by a relative amount of the order of the
  excursion (|∂M/∂θ2| / |M| is of order one for arms whose links are alike,
  Damaren 1998 eq. 4), so the neglected joint motion is about max_n δθ_n².

Each is taken as an RMS over the record (the norm of the converged replay's
check) and divided by its channel's noise_std; when the largest exceeds
:data:`MOTION_TOLERANCE` (0.1, the tolerance of the converged replay) the
linearization cannot follow the record at the noise level and the nonlinear
model is used. A user forces one or the other with ``kind`` (the command
line's ``--two-link-model linear|nonlinear``).

**Initial angles** (:func:`initial_angles`). ``initial_state = "rest"`` of a
two-link record means at rest, undeformed, at the joint angles of t = 0,
which the record's first samples give only up to the sensor noise; an offset
of one noise_std shows in every sample of the replay. Unless the
description states them exactly (``... both joint angles 0 ...`` or
``joint angles (a, b)``), (θ1(0), θ2(0)) are nuisance parameters, estimated by
Gauss-Newton on the replay over an initial window (the longest of 5, 10, 20
and 40 % of the record in which the model stays within
:data:`flexsim.judge.residuals.NOISE_MATCH` of the noise, so that a missing
effect, which grows with the motion, biases them little). In a horizontal
plane an offset of joint 1 is a rotation of the whole arm (the equations do
not depend on θ1): its column of the Jacobian is exact without a replay
(∂θ1 = 1, ∂tip_x = −tip_y, ∂tip_y = tip_x, the rest 0). Their standard
uncertainties come from the Gauss-Newton normal matrix. Diagnose estimates
them again with the chosen effects.

**Fits** (:class:`LargeMotionProblem`, :func:`screen`, :func:`polish`). A
replay costs seconds, a candidate fit tens of replays. The fit replays run on
:data:`FIT_ELEMENTS` elements with the additive correction
y_converged(p0) − y_coarse(p0) of the nominal model, so the fit is unbiased to
first order; every candidate is first screened by one linearized step (one
sensitivity replay per parameter) and only the :data:`SCREEN_KEEP` most
promising are fitted; replays are cached by the arm's physics, so sensor gains
cost none; and the best candidate is polished by one defect-correction step
(the correction evaluated again at its fitted values on the converged mesh).

**Sets** (:func:`additions`, :func:`polished_trial`, :func:`polish_set`). The
search for several effects (``flexsim.judge.combine.select``) takes its
candidates from a second linearized screening, with the winner; each of its
trials is polished at its own values and judged with the correction at them
(the converged model's judgement), and the chosen set is polished on the
whole record. The correction travels with every task to the worker
processes (``flexsim.judge.diagnose``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from flexsim.errors import FlexsimError, ModelFileError, PluginError
from flexsim.judge.fit import Problem
from flexsim.judge.residuals import NOISE_MATCH
from flexsim.model.effects import apply_effects
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.simulate.replay import input_matrix, simulate_outputs

#: largest neglected second-order motion [noise_std] for which the linear model is used
MOTION_TOLERANCE = 0.1
#: the model kinds a user may force
KINDS = ("auto", "linear", "nonlinear")
#: component modes per link kept for a mesh of N elements: 3 N / 8 (16 -> 6, 32 -> 12; the modes are what converges
#: slowest: on the example slew 16 elements with 6 and 12 modes differ by 5 noise_std, 16 and 24 elements at 6 modes
#: by 0.2), at most :data:`MAX_MODES`
MODES_PER_ELEMENT = 3 / 8
#: most component modes per link: on the example slew 32 elements with 12 and 16 modes differ by 0.08 noise_std,
#: 32 and 48 elements with 16 modes by 0.013; a replay with 24 modes costs about five times one with 16
MAX_MODES = 16
#: joint-angle step of the finite-difference column of θ2(0) [rad] (the response is linear in it at this size)
ANGLE_STEP = 1e-4
JOINTS = ("joint_angle_1", "joint_angle_2")
#: shares of the record over which the initial angles are estimated in turn (module docstring)
WINDOWS = (0.05, 0.1, 0.2, 0.4)


def modes_for(elements: int) -> int:
    """Component modes per link kept with ``elements`` Hermite elements (:data:`MODES_PER_ELEMENT`, at least 2)."""
    return max(2, min(MAX_MODES, int(round(MODES_PER_ELEMENT * int(elements)))))


# --------------------------------------------------------------------------- which model


@dataclass
class ModelChoice:
    """Which two-link model replays the record, and why.

    Attributes
    ----------
    kind
        ``"linear"`` or ``"nonlinear"``.
    forced
        True when the user chose it (``kind`` given), False when chosen from the data.
    excursion
        (max |δθ1|, max |δθ2|) over the record [rad].
    neglected
        Channel -> the second-order motion the linearization drops, in units of its noise_std.
    reason
        One sentence for the report.
    """

    kind: str
    forced: bool
    excursion: tuple[float, float]
    neglected: dict[str, float]
    reason: str

    def to_dict(self) -> dict:
        return {"kind": self.kind, "forced": self.forced, "excursion_rad": list(self.excursion),
                "neglected_second_order_noise": dict(self.neglected), "tolerance_noise": MOTION_TOLERANCE,
                "reason": self.reason}


def neglected_motion(measurement, params: dict[str, float]) -> tuple[tuple[float, float], dict[str, float]]:
    """The joint excursion and the second-order motion a linearization at t = 0 drops, per channel in noise_std.

    Module docstring, "Choice". Channels without a noise_std are not judged.
    """
    theta = []
    for name in JOINTS:
        ch = measurement.channels.get(name)
        if ch is None:
            raise FlexsimError(f"{measurement.source or 'measurement'}: no {name} channel; the two-link model "
                               "choice reads the joint excursion from it (give --two-link-model linear|nonlinear)")
        v = np.asarray(ch.values, dtype=float)
        head = v[: max(1, min(v.size, 10))]
        theta.append(v - float(np.mean(head)))
    d1, d2 = (float(np.max(np.abs(t))) for t in theta)
    l1, l2 = float(params["link1.length"]), float(params["link2.length"])
    # RMS over the record, the norm of the converged replay's tolerance
    tip = 0.5 * float(np.sqrt(np.mean((l1 * theta[0] ** 2 + l2 * (theta[0] + theta[1]) ** 2) ** 2)))
    joint = float(np.sqrt(np.mean(np.maximum(theta[0] ** 2, theta[1] ** 2) ** 2)))
    out = {}
    for name, ch in measurement.channels.items():
        if ch.role != "output" or not ch.noise_std:
            continue
        if name in JOINTS:
            out[name] = joint / float(ch.noise_std)
        elif name in ("tip_x", "tip_y"):
            out[name] = tip / float(ch.noise_std)
    return (d1, d2), out


def choose_model(spec, measurement, kind: str = "auto", tolerance: float = MOTION_TOLERANCE) -> ModelChoice:
    """The model a two-link record is judged by (module docstring): ``kind`` ``"auto"`` decides from the data."""
    if kind not in KINDS:
        raise FlexsimError(f"two-link model {kind!r}: use one of {', '.join(KINDS)}")
    excursion, neglected = neglected_motion(measurement, spec.params)
    worst = max(neglected, key=neglected.get) if neglected else None
    size = neglected.get(worst, 0.0) if worst else 0.0
    measured = (f"joint excursion {excursion[0]:.3g}, {excursion[1]:.3g} rad; the linearization drops a "
                f"second-order motion of {size:.3g} noise_std in {worst or 'no channel with a noise_std'}")
    if kind != "auto":
        return ModelChoice(kind, True, excursion, neglected, f"{kind} model as requested ({measured})")
    chosen = "nonlinear" if size > tolerance else "linear"
    why = "above" if chosen == "nonlinear" else "within"
    return ModelChoice(chosen, False, excursion, neglected,
                       f"{chosen} model: {measured}, {why} the tolerance of {tolerance:g} noise_std")


# --------------------------------------------------------------------------- the nonlinear model of a model file


def nonlinear_model(spec, elements: int | None = None, initial_angles=None, extra: Sequence[dict] = (),
                    modes: int | None = None, step: float | None = None) -> NonlinearTwoLink:
    """The nonlinear two-link arm of a model file with its effects (and ``extra`` declarations) applied.

    ``elements`` defaults to the file's mesh, ``modes`` to :func:`modes_for` of it, ``step`` to the sample
    interval.
    """
    if spec.arm != "two_link":
        raise FlexsimError(f"{spec.path or spec.name}: the nonlinear large-motion model is of the two_link arm; "
                           f"this file's arm is {spec.arm!r}")
    n = int(elements or spec.elements)
    angles = None if initial_angles is None else (float(initial_angles[0]), float(initial_angles[1]))
    model = NonlinearTwoLink(dict(spec.params), elements=n, modes=modes_for(n) if modes is None else modes,
                             step=step, initial_angles=angles)
    effects = list(spec.effects) + list(extra)
    return apply_effects(model, effects, where=spec.path or spec.name) if effects else model


# --------------------------------------------------------------------------- initial angles


@dataclass
class InitialAngles:
    """(θ1(0), θ2(0)) of the replay [rad], how they were obtained and their standard uncertainties [rad]."""

    values: tuple[float, float]
    uncertainty: tuple[float, float] = (0.0, 0.0)
    how: str = "estimated"
    window: float = 0.0
    note: str = ""

    def to_dict(self) -> dict:
        return {"theta1": self.values[0], "theta2": self.values[1], "uncertainty": list(self.uncertainty),
                "how": self.how, "window_s": self.window, "note": self.note}

    def text(self) -> str:
        if self.how == "stated":
            return (f"initial joint angles {self.values[0]:.6g}, {self.values[1]:.6g} rad as stated exactly in the "
                    "measurement's description")
        if self.how == "given":
            return f"initial joint angles {self.values[0]:.6g}, {self.values[1]:.6g} rad as given"
        return (f"initial joint angles estimated: theta1(0) = {self.values[0]:.6g} ± {self.uncertainty[0]:.2g} rad, "
                f"theta2(0) = {self.values[1]:.6g} ± {self.uncertainty[1]:.2g} rad ({self.note})")


_NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
_STATED = (
    re.compile(r"both joint angles (?:are |equal to |of |at )?(?:exactly )?" + _NUMBER + r"(?![\d.])", re.I),
    re.compile(r"joint angles (?:are |of |at t ?= ?0 (?:are )?)?(?:exactly )?\(\s*" + _NUMBER + r"\s*,\s*" + _NUMBER
               + r"\s*\)", re.I),
)


def stated_initial_angles(description: str) -> tuple[float, float] | None:
    """(θ1, θ2) at t = 0 when the description states them (``both joint angles 0``, ``joint angles (a, b)``)."""
    text = " ".join(str(description or "").split())
    for pattern in _STATED:
        m = pattern.search(text)
        if m:
            values = [float(g) for g in m.groups()]
            return (values[0], values[-1]) if len(values) == 1 else (values[0], values[1])
    return None


def _rotation_column(Yhat: np.ndarray, outputs: Sequence[str], sigma: np.ndarray) -> np.ndarray | None:
    """d(residual)/dθ1(0) of a horizontal arm (a rotation of the whole arm), shape (n, n_out); None if not exact."""
    col = np.zeros_like(Yhat)
    for j, name in enumerate(outputs):
        if name == "joint_angle_1":
            col[:, j] = 1.0
        elif name == "tip_x":
            if "tip_y" not in outputs:
                return None
            col[:, j] = -Yhat[:, list(outputs).index("tip_y")]
        elif name == "tip_y":
            if "tip_x" not in outputs:
                return None
            col[:, j] = Yhat[:, list(outputs).index("tip_x")]
    return -col / sigma[None, :]


def initial_angles(make: Callable[[tuple[float, float]], NonlinearTwoLink], measurement, outputs: Sequence[str],
                   sigma: dict[str, float], given=None, iterations: int = 2,
                   progress: Callable[[str], None] | None = None) -> InitialAngles:
    """(θ1(0), θ2(0)) for the replay of ``measurement`` by ``make(angles)`` (module docstring, "Initial angles").

    ``given`` (a pair) is used as it is; else angles stated in the description; else the estimate.
    """
    if given is not None:
        return InitialAngles((float(given[0]), float(given[1])), how="given")
    stated = stated_initial_angles(measurement.description)
    if stated is not None:
        return InitialAngles(stated, how="stated")
    outputs = list(outputs)
    guess = np.array([float(np.asarray(measurement.channels[n].values)[0]) if n in measurement.channels else 0.0
                      for n in JOINTS])
    S = np.array([sigma[n] for n in outputs])
    Y = np.column_stack([np.asarray(measurement.channels[n].values, dtype=float) for n in outputs])
    time = np.asarray(measurement.time, dtype=float)
    model0 = make(tuple(guess))
    U = input_matrix(model0, measurement)
    n_all = time.size
    result = None
    for share in WINDOWS:
        stop = max(min(n_all, 50), int(round(share * n_all)))
        theta = guess.copy() if result is None else np.array(result.values)
        # the response is linear in offsets this small: one step from the previous window's estimate suffices
        for _ in range(iterations if result is None else 1):
            model = make(tuple(theta))
            Yhat, _ = simulate_outputs(model, time[:stop], U[:stop], outputs, measurement.input_hold)
            r = ((Y[:stop] - Yhat) / S[None, :])
            J1 = _rotation_column(Yhat, outputs, S) if model.gravity == 0.0 else None
            if J1 is None:
                Yp, _ = simulate_outputs(make((theta[0] + ANGLE_STEP, theta[1])), time[:stop], U[:stop], outputs,
                                         measurement.input_hold)
                J1 = -(Yp - Yhat) / ANGLE_STEP / S[None, :]
            Yp, _ = simulate_outputs(make((theta[0], theta[1] + ANGLE_STEP)), time[:stop], U[:stop], outputs,
                                     measurement.input_hold)
            J2 = -(Yp - Yhat) / ANGLE_STEP / S[None, :]
            J = np.column_stack([J1.ravel(), J2.ravel()])
            delta, *_ = np.linalg.lstsq(J, -r.ravel(), rcond=None)
            theta = theta + delta
        Yhat, _ = simulate_outputs(make(tuple(theta)), time[:stop], U[:stop], outputs, measurement.input_hold)
        r = ((Y[:stop] - Yhat) / S[None, :])
        fit = float(np.max(np.sqrt(np.mean(r**2, axis=0))))
        s2 = float(np.sum(r**2)) / max(1, r.size - 2)
        try:
            std = np.sqrt(np.clip(np.diag(np.linalg.inv(J.T @ J)) * s2, 0.0, None))
        except np.linalg.LinAlgError:
            std = np.full(2, np.inf)
        if progress:
            progress(f"initial angles on the first {time[stop - 1]:.3g} s: {theta[0]:.7g}, {theta[1]:.7g} rad, "
                     f"residual {fit:.3g} x noise")
        if result is not None and fit > NOISE_MATCH:
            break  # the model leaves the noise here: keep the longer window that it still followed
        result = InitialAngles((float(theta[0]), float(theta[1])), (float(std[0]), float(std[1])),
                               window=float(time[stop - 1]),
                               note=f"Gauss-Newton on the replay of the first {time[stop - 1]:.3g} s, "
                                    f"where it is within {fit:.3g} noise_std")
        if fit > NOISE_MATCH:
            break
    return result


# --------------------------------------------------------------------------- what compare and diagnose use


@dataclass
class LargeMotion:
    """A two-link record's model choice and, for the nonlinear model, its initial angles and builder.

    Attributes
    ----------
    spec
        The model file.
    choice
        :class:`ModelChoice`.
    angles
        :class:`InitialAngles` (nonlinear model only).
    step
        The integrator step the nominal model converged at (diagnose sets it; later replays start there).
    """

    spec: object
    choice: ModelChoice
    angles: InitialAngles | None = None
    #: integrator step [s] once a converged replay has fixed it (None: the sample interval)
    step: float | None = None

    @property
    def nonlinear(self) -> bool:
        return self.choice.kind == "nonlinear"

    def build(self, elements: int, extra: Sequence[dict] = ()) -> NonlinearTwoLink:
        """The nonlinear model on ``elements`` elements (modes: :func:`modes_for`), with ``extra`` effects."""
        return nonlinear_model(self.spec, elements, self.angles.values if self.angles else None, extra,
                               step=self.step)

    def to_dict(self) -> dict:
        return {"model_choice": self.choice.to_dict(),
                "initial_angles": None if self.angles is None else self.angles.to_dict()}


    def refit_angles(self, extra: Sequence[dict], measurement, outputs: Sequence[str], sigma: dict[str, float],
                     progress: Callable[[str], None] | None = None) -> None:
        """Estimate the initial angles again with the effects ``extra`` added (when they were estimated)."""
        if self.angles is None or self.angles.how != "estimated":
            return

        def make(angles):
            return nonlinear_model(self.spec, self.spec.elements, angles, extra)

        self.angles = initial_angles(make, measurement, outputs, sigma, progress=progress)
        if progress:
            progress("with the effects: " + self.angles.text())

    def lines(self) -> list[str]:
        """The report's sentences: which model and why, and the initial angles."""
        return lines_of(self.to_dict())


def lines_of(data: dict) -> list[str]:
    """The report's sentences of a :meth:`LargeMotion.to_dict` (a comparison's ``large_motion``)."""
    out = [data["model_choice"]["reason"]]
    a = data.get("initial_angles")
    if a:
        out.append(InitialAngles((a["theta1"], a["theta2"]), tuple(a["uncertainty"]), a["how"], a["window_s"],
                                 a["note"]).text())
    return out


def prepare(spec, measurement, kind: str = "auto", given_angles=None, extra: Sequence[dict] = (),
            progress: Callable[[str], None] | None = None) -> LargeMotion | None:
    """The model choice of a two-link record and, when nonlinear, its initial angles (None for another arm)."""
    if spec.arm != "two_link":
        if kind not in ("auto", None):
            raise FlexsimError(f"--two-link-model {kind}: the model file's arm is {spec.arm!r}, not two_link")
        return None
    choice = choose_model(spec, measurement, kind or "auto")
    if progress:
        progress(choice.reason)
    large = LargeMotion(spec, choice)
    if not large.nonlinear:
        return large
    if measurement.initial_state != "rest":
        raise FlexsimError(f"{measurement.source or 'measurement'}: initial_state {measurement.initial_state!r}; the "
                           "nonlinear two-link replay starts at rest (initial_state = 'rest')")
    outputs = [n for n in measurement.outputs if n in NonlinearTwoLink(spec.params).channels]
    sigma = {n: float(measurement.channels[n].noise_std or 0.0) for n in outputs}
    missing = [n for n, s in sigma.items() if not s]
    if missing and given_angles is None and stated_initial_angles(measurement.description) is None:
        raise FlexsimError(f"{measurement.source or 'measurement'}: channel {missing[0]!r} has no noise_std; the "
                           "initial joint angles are estimated in noise units: give noise_std of every output")

    def make(angles):
        return nonlinear_model(spec, spec.elements, angles, extra)

    large.angles = initial_angles(make, measurement, outputs, sigma, given_angles, progress=progress)
    if progress:
        progress(large.angles.text())
    return large


# --------------------------------------------------------------------------- the fits of diagnose


#: elements per link of the replays inside the candidate fits (modes: :func:`modes_for`); the fit replays
#: carry the additive correction y_converged(p0) − y_fit(p0) of the nominal model, so that the fitted
#: parameters are those of the converged model up to the change of the discretization error with them
FIT_ELEMENTS = 8
#: candidates fitted in full after the linearized screening (:func:`screen`)
SCREEN_KEEP = 3
#: candidates the search for a set tries at each step after its linearized screening with the set (:func:`additions`)
SEARCH_KEEP = 6
#: replays kept in the cache of one fit problem
CACHE = 256
#: residual [noise_std] of a fit replay that failed (Newton did not converge at those parameters)
FAILED_RESIDUAL = 1e6


@dataclass
class FitSettings:
    """What a worker needs to replay candidates of the nonlinear arm (sent with every task, pickled).

    ``correction`` is the additive correction of the fit replays, y_fine(p) − y_fit(p) at the parameters p it
    was last evaluated at (:func:`correction_at`): the nominal ones first, then those of the polished winner
    and of the sets the search tries. It travels with every task, so a worker's trials use the parent's
    current one.
    """

    spec: object
    angles: tuple[float, float] | None
    elements: int
    correction: np.ndarray = field(repr=False, default=None)
    #: elements of the converged mesh (the fine replay of :func:`correction_at`); 0: ``spec.elements``
    fine_elements: int = 0
    #: integrator step of the converged replay [s] (None: the sample interval)
    step: float | None = None

    def problem(self, job):
        return LargeMotionProblem(self, job)

    def fine(self, extra: Sequence[dict] = ()) -> NonlinearTwoLink:
        """The nonlinear model on the converged mesh with the effects ``extra``."""
        return nonlinear_model(self.spec, self.fine_elements or self.spec.elements, self.angles, list(extra),
                               step=self.step)


def fit_settings(large: LargeMotion, measurement, outputs: Sequence[str], converged: dict[str, np.ndarray],
                 elements: int = FIT_ELEMENTS, fine_elements: int = 0) -> FitSettings:
    """The fit discretization and its correction: the converged nominal replay (on ``fine_elements``) minus the
    fit-mesh one."""
    settings = FitSettings(large.spec, large.angles.values if large.angles else None, int(elements),
                           fine_elements=int(fine_elements), step=large.step)
    model = nonlinear_model(large.spec, settings.elements, settings.angles)
    U = input_matrix(model, measurement)
    Y, _ = simulate_outputs(model, measurement.time, U, list(outputs), measurement.input_hold)
    settings.correction = np.column_stack([converged[n] for n in outputs]) - Y
    return settings


class LargeMotionProblem(Problem):
    """:class:`flexsim.judge.fit.Problem` of the nonlinear arm: fit-mesh replays with the additive correction.

    Replays are cached by the arm's physics (the model without its sensor gains): a sensor gain multiplies the
    replay of the same arm, so its scan and fit cost no replay.
    """

    def __init__(self, settings: FitSettings, job):
        self.settings = settings
        super().__init__(self._build, job.measurement, job.outputs, job.sigma, job.split)
        self._cache: dict = {}

    def _build(self, extra: list) -> NonlinearTwoLink:
        s = self.settings
        return nonlinear_model(s.spec, s.elements, s.angles, list(extra))

    def simulate(self, model, stop: int | None = None) -> np.ndarray:
        if self.U is None:
            self.U = input_matrix(model, self.m)
        n = self.time.size if stop is None else int(stop)
        arm = replace(model, sensor_gain={}, info={})
        key = (repr(arm), n)
        if key not in self._cache:
            if len(self._cache) >= CACHE:
                self._cache.pop(next(iter(self._cache)))
            try:
                Y, _ = simulate_outputs(arm, self.time[:n], self.U[:n], self.outputs, self.m.input_hold)
            except FlexsimError as exc:
                if "replay failed" not in str(exc):
                    raise
                # Newton failed at these parameters (e.g. the stiff end of a friction scan): a point the fit
                # must avoid, not the end of the candidate; FAILED_RESIDUAL noise_std in every sample
                Y = np.full((n, len(self.outputs)), FAILED_RESIDUAL) * self.sigma[None, :]
            self._cache[key] = Y
            self.evaluations += 1
        gain = np.array([float(model.sensor_gain.get(name, 1.0)) for name in self.outputs])
        return self._cache[key] * gain[None, :] + self.settings.correction[:n]


def _sensitivities(problem, declare: Callable[[dict], list], start: dict, bounds: dict, Y0: np.ndarray, stop: int):
    """Linearized columns of an effect's parameters about ``start``, on samples [0, stop).

    ``declare(values)`` gives the declarations of the whole model with the effect at ``values``; ``Y0`` is the
    replay the columns are taken from. Each parameter is probed at ``start``: when that changes the replay
    (the effect is not in ``Y0``), p = α p_probe with α >= 0 (absent at α = 0); else at 1.05 times it, and
    p = p_0 (1 + 0.05 α). Returns the columns, the bounds of α and, per parameter, (a, b) of p = a α + b.
    """
    cols, lo, hi, maps = [], [], [], []
    for name in start:
        values = dict(start)
        Yp = problem.simulate(problem.base_build(declare(values)), stop)
        added = bool(np.any(Yp != Y0))
        if not added:
            values[name] = 1.05 * start[name]
            Yp = problem.simulate(problem.base_build(declare(values)), stop)
        cols.append(((Yp - Y0) / problem.sigma[None, :]).ravel())
        if added:
            lo.append(0.0)
            hi.append(bounds[name][1] / values[name])
            maps.append((values[name], 0.0))
        else:
            lo.append((bounds[name][0] / start[name] - 1.0) / 0.05)
            hi.append((bounds[name][1] / start[name] - 1.0) / 0.05)
            maps.append((0.05 * start[name], start[name]))
    return cols, lo, hi, maps


def columns_task(job, problem, model0, members: list, payload) -> dict:
    """The linearized columns of one candidate (``members[0]``) added to the declarations ``payload[0]``, on
    samples [0, ``payload[1]``) (:func:`_sensitivities`), about the replay of those declarations alone: a task of
    the worker processes (``flexsim.judge.diagnose``) or of this one. Plain data: {"columns": (columns, lo, hi,
    maps)}, or {"failure": message}. The replay about which the columns are taken is made where they are (the
    worker's cache keeps it), so that "the effect changes the replay" compares replays of one process.
    """
    fixed, stop = list(payload[0]), int(payload[1])
    cand = members[0]
    effect = cand.effect
    try:
        Y0 = problem.simulate(problem.base_build(fixed), stop)
        return {"columns": _sensitivities(problem, lambda values: fixed + cand.declarations(values),
                                          dict(effect.defaults(model0)), effect.bounds(model0), Y0, stop)}
    except (FlexsimError, PluginError, ModelFileError, np.linalg.LinAlgError, ValueError) as exc:
        return {"failure": str(exc)}


def _linearized(problem, cands, model0, stop: int, members: Sequence = (), progress=None, what: str = "",
                run=None):
    """The linearized step of each candidate added to ``members`` ((candidate, values) pairs, re-adjusted with it).

    Returns ((cost, candidate, values) sorted by cost, the cost before): the residual energy on [0, stop) after
    the bounded linear least squares min ||r_0 − S α|| over the members' and the candidate's columns
    (:func:`_sensitivities`), and the candidate's parameter values at its α. The candidates' columns are
    tasks of :func:`columns_task`, run by ``run(kind, [(members, payload), ...])`` (the worker processes of
    ``flexsim.judge.diagnose``), here in turn when None.
    """
    from scipy.optimize import lsq_linear

    members = [(m, dict(v)) for m, v in members]

    def declared(tables: Sequence[dict]) -> list:
        return [d for (m, _), t in zip(members, tables) for d in m.declarations(t)]

    fixed = declared([v for _, v in members])
    Y0 = problem.simulate(problem.base_build(fixed), stop)
    r0 = (problem.Y[:stop] - Y0) / problem.sigma[None, :]
    cost0 = float(np.sum(r0**2))
    cols, lo, hi = [], [], []
    for k, (m, v) in enumerate(members):  # the members' own columns: once, shared by every candidate

        def declare_member(values, k=k):
            return declared([values if j == k else t for j, (_, t) in enumerate(members)])

        c, a, b, _ = _sensitivities(problem, declare_member, v, m.effect.bounds(model0), Y0, stop)
        cols, lo, hi = cols + c, lo + a, hi + b
    tasks = [([cand], (fixed, stop)) for cand in cands]
    if run is None:
        outs = [columns_task(None, problem, model0, *task) for task in tasks]
    else:
        outs = run("columns", tasks)
    scored = []
    for cand, out in zip(cands, outs):
        effect = cand.effect
        values = None
        try:
            if "failure" in out:
                raise FlexsimError(out["failure"])
            c, a, b, maps = out["columns"]
            S = np.column_stack(cols + c)
            sol = lsq_linear(S, r0.ravel(), bounds=(np.array(lo + a), np.array(hi + b)))
            cost = float(np.sum((r0.ravel() - S @ sol.x) ** 2))
            bounds = effect.bounds(model0)
            alpha = sol.x[len(cols):]
            values = {name: float(min(max(scale * x + offset, bounds[name][0]), bounds[name][1]))
                      for name, x, (scale, offset) in zip(effect.defaults(model0), alpha, maps)}
        except (FlexsimError, PluginError, ModelFileError, np.linalg.LinAlgError, ValueError) as exc:
            cost = math.inf
            if progress:
                progress(f"screening {cand.label}{what}: {exc}")
        scored.append((cost, cand, values))
        if progress and math.isfinite(cost):
            progress(f"screening {cand.label}{what}: a linearized step leaves {cost / max(cost0, 1e-300):.3g} of the "
                     "fit-segment residual energy")
    scored.sort(key=lambda item: item[0])
    return scored, cost0


def screen(problem, cands, model0, stop: int, keep: int = SCREEN_KEEP, progress: Callable[[str], None] | None = None,
           run=None):
    """The candidates worth a full fit: those whose linearized step removes most of the fit-segment residual.

    For each candidate one replay per parameter gives the sensitivity column s_p = (ŷ(p_probe) − ŷ(p_0))/σ on
    [0, stop) (p_probe its default; for a parameter whose default is the nominal arm, e.g. a recalibration or a
    gain, 1.05 times it), and the bounded linear least squares min ||r_0 − S α|| (α >= 0 where the effect is
    absent at p = 0) predicts the cost after a fit. The ``keep`` lowest are fitted; the others are reported as
    screened out. Returns (kept, notes). ``run``: as :func:`_linearized`.
    """
    scored, cost0 = _linearized(problem, cands, model0, stop, progress=progress, run=run)
    kept = [c for cost, c, _ in scored[:keep] if math.isfinite(cost)]
    notes = [f"{c.label}: screened out (a linearized step leaves {cost / max(cost0, 1e-300):.3g} of the fit-segment "
             f"residual energy; the {keep} best were fitted)" for cost, c, _ in scored[keep:]]
    return kept, notes


def additions(problem, members: Sequence, cands, model0, stop: int, keep: int = SEARCH_KEEP,
              progress: Callable[[str], None] | None = None, run=None) -> list:
    """The candidates the search for a set tries with ``members`` (fits, the set so far): a linearized step each.

    The single fits are screened against the nominal model (:func:`screen`): an effect that is second in size
    need not be among the :data:`SCREEN_KEEP` fitted then (variants of the first one's kind crowd it out).
    Here every candidate of another kind is screened again on the residual the set leaves, by a linearized
    step of the candidate together with the members (their columns about their fitted values, so that a
    member that took up part of the candidate's signature gives it back). The ``keep`` best are returned as
    :class:`flexsim.judge.candidates.CandidateFit` with the values of that step: the warm starts of the
    search's joint fits (``flexsim.judge.combine.select``).
    """
    from flexsim.judge.candidates import CandidateFit

    kinds = {f.candidate.name for f in members}
    others = [c for c in cands if c.name not in kinds]
    what = " with " + " + ".join(f.candidate.label for f in members)
    scored, _ = _linearized(problem, others, model0, stop, [(f.candidate, f.parameters) for f in members],
                            progress, what, run=run)
    return [CandidateFit(c, parameters=values) for cost, c, values in scored[:keep] if math.isfinite(cost)]


def correction_at(problem: LargeMotionProblem, declarations: Sequence[dict],
                  fine: Callable[[Sequence[dict]], NonlinearTwoLink] | None = None) -> np.ndarray:
    """The fit replays' correction y_fine(p) − y_fit(p) at the effects ``declarations``, over the whole record.

    One replay on the converged mesh (``fine``, the converged model with the effects given: by default
    :meth:`FitSettings.fine`); the fit-mesh one comes from the problem's cache when it was made. Raises
    :class:`flexsim.errors.FlexsimError` when a replay fails.
    """
    coarse = problem.base_build(list(declarations))
    Y_fit = problem.simulate(coarse) - problem.settings.correction
    if np.any(np.abs(Y_fit) >= 0.5 * FAILED_RESIDUAL * problem.sigma[None, :]):
        raise FlexsimError("the fit-mesh replay failed at these parameters")
    Y_fine, _ = simulate_outputs((fine or problem.settings.fine)(declarations), problem.time, problem.U,
                                 problem.outputs, problem.m.input_hold)
    return Y_fine - Y_fit


def polish(problem: LargeMotionProblem, fit, model0, fine: Callable[[Sequence[dict]], NonlinearTwoLink] | None = None,
           iterations: int = 1, progress: Callable[[str], None] | None = None, job=None) -> None:
    """Remove the fit mesh's bias from a fitted effect: the correction re-evaluated at the fitted parameters.

    The fit replays carry y_fine(p0) − y_fit(p0), exact at the nominal p0 only; the discretization error's
    change with p biases the fit (on a slew, a damping constant by a few tenths of a percent, several
    noise_std in the joint angles). One defect-correction step re-evaluates the correction at p̂,
    y_fine(p̂) − y_fit(p̂), and fits again from p̂ (no scan): at its fixed point the corrected fit replay equals
    the fine one at the fitted parameters. ``fit`` (a :class:`flexsim.judge.candidates.CandidateFit`) is
    updated in place (parameters, uncertainty, full-record errors; with ``job``, the held-out judgement too,
    made with the correction evaluated once more at the new values: the converged model's judgement at them,
    as the search judges its polished trials, :func:`polished_trial`). The problem keeps the last correction:
    later fits (the search for a set) start from it. ``fine`` (the converged model with the effects given)
    defaults to :meth:`FitSettings.fine`.
    """
    from flexsim.judge.fit import FitFailure, fit_parameters, judge
    from flexsim.judge.residuals import rms

    for _ in range(iterations):
        problem.settings.correction = correction_at(problem, [fit.declaration()], fine)
        try:
            values, unc, at_bound, R = fit_parameters(problem, fit.candidate, model0, [None], start=fit.parameters,
                                                      scan=False)
        except (FitFailure, PluginError, FlexsimError) as exc:
            if progress:
                progress(f"  not polished ({exc})")
            return
        if progress:
            shown = ", ".join(f"{n} = {fit.parameters[n]:.5g} -> {v:.5g}" for n, v in values.items())
            progress(f"polished {fit.candidate.label} with the correction at the fitted values: {shown}")
        fit.parameters, fit.uncertainty, fit.at_bound = values, unc, at_bound
        S, Y = problem.sigma, problem.Y
        fit.full = {c: (rms(R[:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(R[:, j])))
                    for j, c in enumerate(problem.outputs)}
    if job is not None:
        try:
            problem.settings.correction = correction_at(problem, [fit.declaration()])
        except FlexsimError as exc:
            if progress:
                progress(f"  judged with the correction before the polish ({exc})")
        judged = judge(job, problem, fit.candidate, fit.parameters)
        fit.removed, fit.heldout, fit.score = judged["removed"], judged["heldout"], judged["score"]


def polished_trial(trial: Callable, job, problem: LargeMotionProblem, model0, members: Sequence, tables: Sequence[dict]
                   ) -> dict:
    """A trial of the search (``flexsim.judge.combine.trial_set``) polished at its own values: plain data.

    The set is fitted with the problem's correction (that of the set it grows from), the correction is
    evaluated again at the fitted values of the whole set (:func:`correction_at`) and the set fitted again
    from there (one defect-correction step, as :func:`polish`; on the last fit window only: it starts at the
    optimum of the previous correction, inside the basin the growing windows found). It is judged with the
    correction evaluated once more at those values, where the corrected fit replay is the converged one
    (:func:`correction_at`): every trial's held-out score, and the polished winner's (:func:`polish`), are
    those of the converged model at its fitted values, whatever set the correction was first made for. The
    problem's correction is left as it was. A trial whose correction cannot be evaluated is returned as first
    fitted.
    """
    from flexsim.judge.combine import Combination
    from flexsim.judge.fit import FitFailure, judge

    out = trial(job, problem, model0, members, tables)
    if "failure" in out:
        return out
    saved = problem.settings.correction
    comb = Combination(tuple(members))

    def declared(result):
        return comb.declarations(comb.join(result["tables"]))

    try:
        problem.settings.correction = correction_at(problem, declared(out))
        again = trial(replace(job, stops=list(job.stops[-1:])), problem, model0, members, out["tables"])
        if "failure" in again:
            return out
        problem.settings.correction = correction_at(problem, declared(again))
        again.update(judge(job, problem, comb, comb.join(again["tables"])))
    except (FlexsimError, FitFailure):
        return out
    finally:
        problem.settings.correction = saved
    return again


def polish_set(job, problem: LargeMotionProblem, model0, selection, iterations: int = 1,
               progress: Callable[[str], None] | None = None) -> None:
    """The chosen set's joint fit on the whole record with the correction at its own values (as :func:`polish`).

    ``selection`` (``flexsim.judge.combine.Selection`` of two or more effects) is updated in place: the
    members' parameters, uncertainties and bounds reached, the correlations and the whole-record errors (with the
    correction evaluated once more at the values reached). The problem keeps that correction.
    """
    from flexsim.judge.combine import JOINT_NFEV, Combination
    from flexsim.judge.fit import FitFailure, fit_parameters, judge

    fits = selection.fits
    comb = Combination(tuple(f.candidate for f in fits))
    values = comb.join([f.parameters for f in fits])
    for _ in range(iterations):
        try:
            problem.settings.correction = correction_at(problem, comb.declarations(values))
            info: dict = {}
            new, unc, at_bound, _ = fit_parameters(problem, comb, model0, [None], start=values, scan=False,
                                                   info=info, max_nfev=JOINT_NFEV)
        except (FitFailure, PluginError, FlexsimError) as exc:
            if progress:
                progress(f"  the set not polished ({exc})")
            return
        if progress:
            shown = ", ".join(f"{f.candidate.label}: {n} = {f.parameters[n]:.5g} -> {t[n]:.5g}"
                              for f, t in zip(fits, comb.split(new)) for n in t)
            progress(f"polished {comb.label} with the correction at the set's values: {shown}")
        values = new
        for i, (f, t, u) in enumerate(zip(fits, comb.split(values), comb.split(unc))):
            f.parameters, f.uncertainty = dict(t), dict(u)
            f.at_bound = [n.split(":", 1)[1] for n in at_bound if n.startswith(f"{i}:")]
    try:  # the whole-record errors of the converged model at the values reached (as polish judges)
        problem.settings.correction = correction_at(problem, comb.declarations(values))
    except FlexsimError:
        pass
    whole = judge(job, problem, comb, values)["full"]
    for f in fits:
        f.full = dict(whole)
    selection.full = whole
    names = info.get("names", [])
    labels = [f"{fits[int(n.split(':', 1)[0])].candidate.label}.{n.split(':', 1)[1]}" for n in names]
    selection.correlation = {a: {b: float(info["correlation"][i, j]) for j, b in enumerate(labels)}
                             for i, a in enumerate(labels)}
