"""The specification of a parameter sweep: swept values, their unit, the keys, validated before anything runs.

A sweep varies the keys ``keys`` together through the values x_i ·
``scale`` (``scale`` from :func:`scale_of` of a ``per`` expression, so that
x can be a ratio such as m_t/m_ℓ). The target is a model file (``kind =
"modes"``; keys are model parameters, ``mesh.elements`` or ``config.theta1``
/ ``config.theta2`` [rad]) or a scenario file (``kind = "run"``; keys are
anything ``flexsim run --set`` takes). Every point is checked by
:func:`plan`, not in a worker.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from flexsim.errors import SweepError, located
from flexsim.files import modelfile, scenario as scenario_mod
from flexsim.files.sweep_archive import axis_label
from flexsim.studies.sweep_point import CONFIG_KEYS, prepare

__all__ = ["Sweep", "parse_values", "plan", "scale_of"]

#: unit words of a ``per`` expression
UNIT_WORDS = {"deg": math.pi / 180, "rad": 1.0, "pi": math.pi}
#: Sweep fields that do not change the numbers (left out of ``spec_hash``)
EXECUTION_FIELDS = ("name",)


def parse_values(text: str) -> tuple[np.ndarray, str]:
    """Swept values from ``"START:STOP:N"`` (linear), ``"START:STOP:N:log"`` (geometric) or ``"a,b,c"``.

    Returns
    -------
    (values, spacing)
        values shape (N,), spacing ``"lin"``, ``"log"`` or ``"list"``.
    """
    text = str(text).strip()
    usage = f"--values {text!r}: expected START:STOP:N, START:STOP:N:log or a list a,b,c"
    if ":" in text:
        parts = text.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("lin", "log")):
            raise SweepError(usage)
        try:
            start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepError(usage) from None
        spacing = parts[3] if len(parts) == 4 else "lin"
        if n < 1:
            raise SweepError(f"--values {text!r}: N must be >= 1")
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise SweepError(f"--values {text!r}: log spacing needs START and STOP > 0")
            return np.geomspace(start, stop, n), "log"
        return np.linspace(start, stop, n), "lin"
    try:
        values = np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise SweepError(usage) from None
    if values.size == 0:
        raise SweepError(f"--values {text!r}: no values")
    return values, "list"


def scale_of(per: str, params: dict[str, float]) -> float:
    """Value of a ``per`` expression: a product of factors ``name``, ``name^p``, numbers and ``deg``, ``rad``, ``pi``.

    ``"tip1.mass*link1.length^2"`` with the model's parameters is m_t1 ℓ1²; ``""`` is 1.
    """
    if not per:
        return 1.0
    value = 1.0
    for factor in per.replace(" ", "").split("*"):
        base, _, power = factor.partition("^")
        try:
            p = float(power) if power else 1.0
        except ValueError:
            raise SweepError(f"--per {per!r}: power {power!r} is not a number") from None
        if base in params:
            v = float(params[base])
        elif base in UNIT_WORDS:
            v = UNIT_WORDS[base]
        else:
            try:
                v = float(base)
            except ValueError:
                raise SweepError(f"--per {per!r}: {base!r} is neither a number, a unit ({', '.join(UNIT_WORDS)}) "
                                 f"nor a parameter of the model; parameters: {', '.join(sorted(params))}") from None
        value *= v**p
    return value


@dataclass(frozen=True)
class Sweep:
    """A validated sweep (module docstring of :mod:`flexsim.studies.sweep`).

    Attributes
    ----------
    kind
        ``"modes"`` or ``"run"``.
    target
        The model file (modes) or scenario file (run), as given.
    target_text
        Its text (modal points are evaluated from it, so workers need no file).
    keys
        The keys set to each point's value, all to the same value.
    values
        The swept x_i.
    spacing
        ``"lin"``, ``"log"`` or ``"list"`` (how the values were given; the plot axis follows).
    per
        Unit expression: key value = x · scale_of(per).
    scale
        Its value on the base parameters.
    overrides
        ``--set`` assignments applied at every point.
    config
        Two-link configuration θ̄ [rad] of a modal sweep, as run (None for other arms).
    basis
        Two-link link discretization of a modal sweep.
    count
        Modes per point.
    mu
        μ of the two-link modal vectors.
    name
        Name of the sweep.
    """

    kind: str
    target: str
    target_text: str
    keys: tuple[str, ...]
    values: tuple[float, ...]
    spacing: str = "list"
    per: str = ""
    scale: float = 1.0
    overrides: dict = field(default_factory=dict)
    config: tuple[float, float] | None = None
    basis: str | None = None
    count: int = 4
    mu: float = 1.0
    name: str = "sweep"

    @property
    def label(self) -> str:
        """Axis label: the keys, divided by the ``per`` expression."""
        return axis_label(self.keys, self.per)

    def spec(self) -> dict:
        """JSON-compatible description (stored in the archive)."""
        d = asdict(self)
        d["values"] = list(self.values)
        d["keys"] = list(self.keys)
        d["config"] = None if self.config is None else list(self.config)
        return d

    @property
    def spec_hash(self) -> str:
        """SHA-256 of the specification without its name: equal sweeps give equal points."""
        d = {k: v for k, v in self.spec().items() if k not in EXECUTION_FIELDS}
        text = json.dumps(d, sort_keys=True, default=str)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def assignments(self, i: int) -> dict[str, object]:
        """The key values of point ``i`` (``mesh.elements`` rounded to a whole number)."""
        value = self.values[i] * self.scale
        out: dict[str, object] = {}
        for key in self.keys:
            out[key] = int(round(value)) if key == "mesh.elements" else float(value)
        return out

    def task(self, i: int) -> dict:
        """Everything :func:`~flexsim.studies.sweep_point.evaluate_point` needs for point ``i`` (plain data, picklable)."""
        return {
            "kind": self.kind, "target": self.target, "target_text": self.target_text, "index": i,
            "assignments": self.assignments(i), "overrides": dict(self.overrides),
            "config": None if self.config is None else list(self.config), "basis": self.basis,
            "count": self.count, "mu": self.mu,
        }


def _kind_of(path: Path, data: dict) -> str:
    if "arm" in data:
        return "modes"
    if "model" in data:
        return "run"
    raise SweepError(located(path, None, "neither a model file (key 'arm') nor a scenario file (key 'model')"))


def plan(target: str | os.PathLike, keys, values, *, spacing: str = "list", per: str = "", overrides=None,
         config=None, basis: str | None = None, count: int = 4, mu: float = 1.0, name: str | None = None) -> Sweep:
    """Validate a sweep: read the target, check every key and every point before anything runs.

    Parameters
    ----------
    target
        Model file (modal sweep) or scenario file (run sweep).
    keys
        Key or keys varied together (``"tip1.mass"``, ``("tip1.mass", "tip2.mass")``).
    values
        The x_i; each key gets x_i · scale_of(per).
    spacing
        ``lin``, ``log`` or ``list`` (see :func:`parse_values`).
    per
        Unit expression of x (:func:`scale_of`), evaluated on the model's parameters with ``overrides``.
    overrides
        ``--set`` assignments at every point.
    config
        Two-link θ̄ [rad] of a modal sweep: all angles (a sequence) or some by key (a mapping, ``{"theta2": 0.5}``)
        over the model file's ``[configuration]`` and the arm's defaults; None: the file's, else the defaults.
    basis, count, mu
        Modal options: link discretization, modes per point, μ.
    name
        Sweep name (default ``<target stem>-<first key>``).

    Raises
    ------
    SweepError
        Unknown key, a point whose value the model rejects, options that do not fit the kind.
    """
    path = Path(target)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(located(path, None, f"cannot read the sweep target: {exc.strerror or exc}")) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(located(path, None, f"not valid TOML: {exc}")) from None
    kind = _kind_of(path, data)
    keys = (keys,) if isinstance(keys, str) else tuple(keys)
    if not keys or any(not k for k in keys):
        raise SweepError("--vary: give at least one key, e.g. --vary tip1.mass,tip2.mass")
    values = tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))
    if not values or not all(np.isfinite(values)):
        raise SweepError("--values: need finite values")
    overrides = dict(overrides or {})
    if kind == "modes":
        spec = modelfile.parse(data, str(path), text)
        spec = spec.with_overrides(overrides) if overrides else spec
        base_params = spec.params
        config_keys = [k for k in keys if k in CONFIG_KEYS]
        if config_keys and spec.arm != "two_link":
            raise SweepError(f"--vary {config_keys[0]}: arm {spec.arm!r} has no configuration; config.* applies to two_link")
        if spec.arm != "two_link" and (config is not None or basis is not None):
            raise SweepError(f"--config and --basis apply to two_link models; {path} is {spec.arm}")
        if spec.arm == "two_link":   # θ̄ as run and archived: the angles given over the file's [configuration]
            config = modelfile.configuration_angles(spec, config) if config is None or isinstance(config, Mapping) else config
    else:
        if config is not None or basis is not None:
            raise SweepError("--config and --basis apply to modal sweeps (a model file as target), not to scenarios")
        sc = scenario_mod.parse(data, str(path), text, overrides)
        base_params = sc.model.params
    scale = scale_of(per, base_params)
    sweep = Sweep(kind=kind, target=str(path), target_text=text, keys=keys, values=values, spacing=spacing, per=per,
                  scale=scale, overrides=overrides, config=None if config is None else tuple(map(float, config)),
                  basis=basis, count=int(count), mu=float(mu),
                  name=name or f"{path.stem}-{keys[0].replace('.', '_')}")
    for i in range(len(values)):  # every point is checked here, not in a worker
        prepare(sweep.task(i))
    return sweep
