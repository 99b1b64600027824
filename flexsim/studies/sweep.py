"""Parameter sweeps: one scalar (or several tied together) over a range, points in parallel, one archive.

A sweep varies the keys ``keys`` together through the values x_i ·
``scale`` (``scale`` from :func:`scale_of` of a ``per`` expression, so that
x can be a ratio such as m_t/m_ℓ), and at each point evaluates either

* ``kind = "modes"`` (the target is a model file): natural frequencies [Hz]
  and, for the two-link arm, J_α (Damaren 1998, eq. 33) at the configuration
  θ̄; keys are model parameters (``tip1.mass``), ``mesh.elements`` or
  ``config.theta1`` / ``config.theta2`` [rad];
* ``kind = "run"`` (the target is a scenario file): the run's summary figures,
  final value, peak |.| and RMS of every channel, and whether it succeeded;
  keys are anything ``flexsim run --set`` takes (model parameters,
  ``solver.dt``, controller parameters).

Points run in worker processes on the local cores (:class:`concurrent.futures.ProcessPoolExecutor`,
``spawn``) or on an existing Dask cluster (``scheduler="tcp://HOST:PORT"``; needs the
optional ``dask[distributed]``). A point is a pure function of its task
(:func:`evaluate_point`), and both kinds of worker run one BLAS thread (Dask's
nannies set it by default, :data:`WORKER_ENVIRONMENT` does it locally), so both
give the same numbers to the bit.

Archive (HDF5, format ``flexsim.sweep`` version 1; one file for the sweep)::

    /                 attrs: format, format_version, kind, name, target, spec (JSON), spec_hash,
                             flexsim_version, git_commit, platform, created, points, points_done, completed
    /values           float64[n]: the swept x_i; attrs label, spacing (lin | log | list)
    /assignments/<k>  float64[n]: the value given to key k at each point (x_i · scale)
    /done             uint8[n]: 1 when the point is stored
    /results/<q>      float64[n] or [n, m]: quantity q of each point, NaN where not done
    /wall_time        float64[n]: seconds spent on each point (not part of the result)
    /errors           text[n]: why a point failed ("" when it did not)

Every finished point is stored as it completes (points finishing together
in one write): the whole archive is rewritten to a temporary file beside it,
fsync'ed and renamed over it (as :func:`flexsim.archive.write`), so the file
on disk is always a whole sweep state. A sweep started again with the same specification (same ``spec_hash``:
target text, keys, values, overrides, options) reuses the points already done.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import datetime
import hashlib
import json
import math
import multiprocessing
import os
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

from flexsim import __version__
from flexsim.errors import FlexsimError, located

__all__ = ["FORMAT", "FORMAT_VERSION", "Sweep", "SweepArchive", "SweepError", "parse_values", "scale_of", "plan",
           "evaluate_point", "run", "write", "load", "figure", "plot"]

#: root attribute ``format`` of a sweep archive
FORMAT = "flexsim.sweep"
#: the one format version written and read
FORMAT_VERSION = 1
#: configuration keys of a modal sweep of the two-link arm [rad]
CONFIG_KEYS = ("config.theta1", "config.theta2")
#: unit words of a ``per`` expression
UNIT_WORDS = {"deg": math.pi / 180, "rad": 1.0, "pi": math.pi}
#: how long to wait for a Dask scheduler to answer
CONNECT_TIMEOUT = "10s"
#: Sweep fields that do not change the numbers (left out of ``spec_hash``)
EXECUTION_FIELDS = ("name",)


class SweepError(FlexsimError, ValueError):
    """A sweep specification or archive is invalid."""


# --------------------------------------------------------------------------- specification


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
    """A validated sweep (module docstring).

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
        Two-link configuration θ̄ [rad] of a modal sweep (None: the default (0, π/2)).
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
        return _label(self.keys, self.per)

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
        """Everything :func:`evaluate_point` needs for point ``i`` (plain data, picklable)."""
        return {
            "kind": self.kind, "target": self.target, "target_text": self.target_text, "index": i,
            "assignments": self.assignments(i), "overrides": dict(self.overrides),
            "config": None if self.config is None else list(self.config), "basis": self.basis,
            "count": self.count, "mu": self.mu,
        }


def _label(keys, per: str) -> str:
    keys = " = ".join(keys)
    return f"{keys} / ({per})" if per else keys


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
        Two-link θ̄ [rad] (modal sweeps).
    basis, count, mu
        Modal options: link discretization, modes per point, μ.
    name
        Sweep name (default ``<target stem>-<first key>``).

    Raises
    ------
    SweepError
        Unknown key, a point whose value the model rejects, options that do not fit the kind.
    """
    from flexsim.files import modelfile, scenario as scenario_mod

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
        _prepare(sweep.task(i))
    return sweep


# --------------------------------------------------------------------------- one point


def _prepare(task: dict):
    """The model spec (modes) or scenario (run) of a task, with its assignments applied."""
    from flexsim.files import modelfile, scenario as scenario_mod

    where = f"{task['target']}: sweep point {task['index']}"
    assignments = dict(task["assignments"])
    config = list(task["config"]) if task["config"] is not None else None
    data = tomllib.loads(task["target_text"])
    if task["kind"] == "modes":
        for key in CONFIG_KEYS:
            if key in assignments:
                from flexsim.model.arms.two_link import DEFAULT_CONFIGURATION

                config = config or list(DEFAULT_CONFIGURATION)
                config[CONFIG_KEYS.index(key)] = float(assignments.pop(key))
        spec = modelfile.parse(data, task["target"], task["target_text"])
        try:
            spec = spec.with_overrides({**task["overrides"], **assignments}, where=where)
        except FlexsimError as exc:
            raise SweepError(str(exc)) from None
        return spec, config
    try:
        return scenario_mod.parse(data, task["target"], task["target_text"], {**task["overrides"], **assignments}), None
    except FlexsimError as exc:
        raise SweepError(f"{where}: {exc}") from None


def _modes_point(spec, config, task) -> dict[str, np.ndarray]:
    count = task["count"]
    if spec.arm == "two_link":
        from flexsim.model.arms import two_link

        basis = task["basis"] or "hermite"
        theta = two_link.DEFAULT_CONFIGURATION if config is None else tuple(config)
        mq = two_link.modal_quantities(spec.params, 1 if basis == "linear" else spec.elements, theta,
                                       mu=task["mu"], basis=basis)
        f = np.full(count, np.nan)
        J = np.full(count, np.nan)
        k = min(count, mq.omega.size)
        f[:k] = mq.frequencies_hz[:k]
        J[:k] = mq.J_alpha[:k]
        return {"frequencies_hz": f, "J_alpha": J}
    from flexsim.linear import modal
    from flexsim.files import modelfile

    omega, _ = modal.natural_frequencies(modelfile.build(spec), count)
    f = np.full(count, np.nan)
    f[: omega.size] = omega / (2 * np.pi)
    return {"frequencies_hz": f}


def _run_point(sc) -> dict[str, np.ndarray]:
    from flexsim.simulate import runner

    result = runner.run(sc)
    out: dict[str, np.ndarray] = {"success": np.array(float(result.success))}
    for name, values in result.channels.items():
        values = np.asarray(values, dtype=float)
        out[f"{name}.final"] = np.array(values[-1] if values.size else np.nan)
        out[f"{name}.peak"] = np.array(np.abs(values).max() if values.size else np.nan)
        out[f"{name}.rms"] = np.array(np.sqrt(np.mean(values**2)) if values.size else np.nan)
    return out


def evaluate_point(task: dict) -> dict:
    """Evaluate one sweep point (runs in a worker process or on a Dask worker).

    Returns
    -------
    dict
        ``index``, ``results`` (quantity -> array), ``error`` ("" or why it failed)
        and ``wall_time`` [s].
    """
    t0 = time.perf_counter()
    try:
        prepared, config = _prepare(task)
        results = _modes_point(prepared, config, task) if task["kind"] == "modes" else _run_point(prepared)
        error = ""
    except Exception as exc:  # a failed point is recorded, the sweep goes on
        results, error = {}, f"{type(exc).__name__}: {exc}"
    return {"index": task["index"], "results": {k: np.asarray(v, dtype=float) for k, v in results.items()},
            "error": error, "wall_time": time.perf_counter() - t0}


# --------------------------------------------------------------------------- archive


@dataclass
class SweepArchive:
    """State of a sweep, as stored in its archive.

    Attributes
    ----------
    path
        The archive file.
    spec
        :meth:`Sweep.spec` of the sweep.
    spec_hash
        :attr:`Sweep.spec_hash`.
    values
        The swept x_i, shape (n,).
    assignments
        Key -> value given at each point, shape (n,).
    done
        Which points are stored, shape (n,).
    results
        Quantity -> values shape (n,) or (n, m); NaN where not done.
    errors
        Why each point failed ("" if it did not), length n.
    wall_time
        Seconds per point [s], shape (n,).
    metadata
        Root attributes (versions, platform, created, ...).
    """

    path: Path
    spec: dict
    spec_hash: str
    values: np.ndarray
    assignments: dict[str, np.ndarray]
    done: np.ndarray
    results: dict[str, np.ndarray] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    wall_time: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        """True when every point is stored."""
        return bool(np.all(self.done))

    @property
    def failed(self) -> list[int]:
        """Indices of the points that failed."""
        return [i for i, e in enumerate(self.errors) if e]

    def store(self, point: dict) -> None:
        """Record the output of :func:`evaluate_point`."""
        i = int(point["index"])
        n = self.values.size
        for name, value in point["results"].items():
            value = np.asarray(value, dtype=float)
            if name not in self.results:
                self.results[name] = np.full((n,) + value.shape, np.nan)
            self.results[name][i] = value
        self.errors[i] = point["error"]
        self.wall_time[i] = point["wall_time"]
        self.done[i] = True


def _new_archive(sweep: Sweep, path: Path) -> SweepArchive:
    n = len(sweep.values)
    assignments = {key: np.array([sweep.assignments(i)[key] for i in range(n)], dtype=float) for key in sweep.keys}
    return SweepArchive(path=path, spec=sweep.spec(), spec_hash=sweep.spec_hash, values=np.array(sweep.values),
                        assignments=assignments, done=np.zeros(n, bool), errors=[""] * n, wall_time=np.zeros(n))


def write(state: SweepArchive) -> Path:
    """Write the sweep archive atomically (temporary file beside it, fsync, rename)."""
    from flexsim.files.archive import git_commit, platform_string, temporary_path

    path = state.path
    meta = state.metadata
    meta.setdefault("git_commit", git_commit())
    meta.setdefault("platform", platform_string())
    tmp = temporary_path(path)
    try:
        tmp.unlink(missing_ok=True)
        with h5py.File(tmp, "w", track_order=True) as f:
            spec = state.spec
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["kind"] = spec["kind"]
            f.attrs["name"] = spec["name"]
            f.attrs["target"] = spec["target"]
            f.attrs["spec"] = json.dumps(spec, default=str)
            f.attrs["spec_hash"] = state.spec_hash
            f.attrs["flexsim_version"] = __version__
            f.attrs["git_commit"] = meta["git_commit"]
            f.attrs["platform"] = meta["platform"]
            f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
            f.attrs["points"] = np.int64(state.values.size)
            f.attrs["points_done"] = np.int64(state.done.sum())
            f.attrs["completed"] = np.bool_(state.completed)
            d = f.create_dataset("values", data=state.values, dtype=np.float64, track_times=False)
            d.attrs["label"] = _label(spec["keys"], spec["per"])
            d.attrs["spacing"] = spec["spacing"]
            g = f.create_group("assignments", track_order=True)
            for key, values in state.assignments.items():
                g.create_dataset(key, data=values, dtype=np.float64, track_times=False)
            f.create_dataset("done", data=state.done.astype(np.uint8), track_times=False)
            g = f.create_group("results", track_order=True)
            for name, values in state.results.items():
                g.create_dataset(name, data=values, dtype=np.float64, track_times=False)
            f.create_dataset("wall_time", data=state.wall_time, dtype=np.float64, track_times=False)
            f.create_dataset("errors", data=np.array(state.errors, dtype=object), dtype=h5py.string_dtype(),
                             track_times=False)
            f.flush()
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def load(path: str | os.PathLike) -> SweepArchive:
    """Read a sweep archive.

    Raises
    ------
    SweepError
        The file is missing, not HDF5, not a sweep archive or of an unknown version.
    """
    path = Path(path)
    if not path.is_file():
        raise SweepError(located(path, None, "sweep archive not found"))
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise SweepError(located(path, None, f"not a sweep archive (format = {f.attrs.get('format')!r}, expected {FORMAT!r})"))
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                raise SweepError(located(path, None, f"unknown format_version {f.attrs.get('format_version')!r}; this flexsim reads {FORMAT_VERSION}"))
            meta = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
            spec = json.loads(meta.pop("spec"))
            errors = [e.decode() if isinstance(e, bytes) else str(e) for e in f["errors"][()]]
            return SweepArchive(
                path=path, spec=spec, spec_hash=str(meta.pop("spec_hash")), values=f["values"][()],
                assignments={k: d[()] for k, d in f["assignments"].items()}, done=f["done"][()].astype(bool),
                results={k: d[()] for k, d in f["results"].items()}, errors=errors, wall_time=f["wall_time"][()],
                metadata=meta,
            )
    except OSError as exc:
        raise SweepError(located(path, None, f"HDF5 file cannot be read ({' '.join(str(exc).split())})")) from None


# --------------------------------------------------------------------------- running


#: progress(done, total, reused) callback
Progress = Callable[[int, int, int], None]


#: environment of the local worker processes: one BLAS thread each, as Dask's nannies set by default
#: (``distributed.nanny.pre-spawn-environ``), so that the cores are not oversubscribed and both run alike
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """Set environment variables for the processes started inside the block, then restore them."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _in_process_batches(tasks: list[dict]):
    """Yield the points one by one, computed in this process."""
    for task in tasks:
        yield [evaluate_point(task)]


def _local_batches(tasks: list[dict], jobs: int):
    """Yield lists of finished points, computed by ``jobs`` local worker processes."""
    # spawn: fresh workers, no inherited threads or locks (fork of a threaded parent is unsafe);
    # the workers read the environment when they start, all of them on the first submissions
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context) as pool:
        with _environment(WORKER_ENVIRONMENT):
            pending = {pool.submit(evaluate_point, task) for task in tasks}
        try:
            while pending:
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                yield [f.result() for f in done]
        finally:
            for f in pending:
                f.cancel()


def _dask_batches(tasks: list[dict], scheduler: str):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs dask.distributed, which is not installed; "
                         "install it with: pip install 'flexsim[dask]'") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
    try:
        futures = client.map(evaluate_point, tasks, pure=False)
        try:
            for batch in as_completed(futures, loop=client.loop).batches():
                yield [f.result() for f in batch]
        finally:
            client.cancel(futures)
    finally:
        client.close()


def run(sweep: Sweep, path: str | os.PathLike, *, jobs: int | None = None, scheduler: str | None = None,
        overwrite: bool = False, progress: Progress | None = None, in_process: bool = False) -> SweepArchive:
    """Evaluate the points of ``sweep`` not yet in the archive at ``path``, storing each as it completes.

    Parameters
    ----------
    sweep
        From :func:`plan`.
    path
        The sweep archive (its directory must exist). If it holds this sweep
        (equal ``spec_hash``), its finished points are reused.
    jobs
        Local worker processes (default: the number of cores), each with one BLAS thread
        (:data:`WORKER_ENVIRONMENT`), as Dask's workers have by default.
    scheduler
        Address of a running Dask scheduler, ``tcp://HOST:PORT``; the points then run there
        (the workers must have flexsim installed; run sweeps read their scenario and model
        files at the paths given, so the workers must see the same files).
    overwrite
        Discard an archive at ``path`` that holds another sweep (otherwise an error).
    progress
        Called as progress(done, total, reused) after each stored batch.
    in_process
        Evaluate the points one after the other in this process (no workers; for debugging
        and tests). This process's BLAS may run several threads, whose different order of
        summation can change the last bits of large models (48 elements per link) against
        the workers'.

    Returns
    -------
    SweepArchive
        The final state (also on disk).

    Raises
    ------
    SweepError
        The archive holds another sweep and ``overwrite`` is false, or the scheduler is unreachable.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise SweepError(located(path, None, f"directory {str(path.parent)!r} does not exist; create it first"))
    state = None
    if path.exists():
        try:
            old = load(path)
        except SweepError:
            if not overwrite:
                raise
            old = None
        if old is not None and old.spec_hash == sweep.spec_hash:
            state = old
        elif old is not None and not overwrite:
            raise SweepError(located(path, None, "holds another sweep (different target, keys, values or options); "
                                     "give another -o or pass --overwrite to discard it"))
    if state is None:
        state = _new_archive(sweep, path)
        write(state)
    state.path = path
    todo = [sweep.task(i) for i in range(len(sweep.values)) if not state.done[i]]
    reused = int(state.done.sum())
    total = len(sweep.values)
    if progress:
        progress(reused, total, reused)
    if todo:
        if scheduler:
            batches = _dask_batches(todo, scheduler)
        elif in_process:
            batches = _in_process_batches(todo)
        else:
            batches = _local_batches(todo, max(1, int(jobs or os.cpu_count() or 1)))
        for batch in batches:
            for point in batch:
                state.store(point)
            write(state)
            if progress:
                progress(int(state.done.sum()), total, reused)
    return state


# --------------------------------------------------------------------------- figures


def _columns(values: np.ndarray) -> np.ndarray:
    return values[:, None] if values.ndim == 1 else values


def default_quantities(state: SweepArchive) -> list[str]:
    """Modal sweeps: J_alpha and frequencies_hz; run sweeps: the peak of every channel (at most 6)."""
    if state.spec["kind"] == "modes":
        return [q for q in ("J_alpha", "frequencies_hz") if q in state.results]
    return [q for q in state.results if q.endswith(".peak")][:6]


def figure(state: SweepArchive, quantities: list[str] | None = None):
    """Figure of a sweep: one panel per quantity against x (J_α on a log axis, one line per mode)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    quantities = quantities or default_quantities(state)
    unknown = [q for q in quantities if q not in state.results]
    if unknown:
        raise SweepError(f"--plot {unknown[0]!r}: not a quantity of this sweep; known: {', '.join(state.results)}")
    fig = Figure(figsize=(6.5, 1.2 + 2.6 * max(len(quantities), 1)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(len(quantities), 1), 1, sharex=True, squeeze=False)[:, 0]
    x = state.values
    spec = state.spec
    for ax, q in zip(axes, quantities):
        y = _columns(state.results[q])
        for k in range(y.shape[1]):
            label = rf"$\alpha$ = {k + 1}" if q in ("J_alpha", "frequencies_hz") else None
            ax.plot(x, y[:, k], marker=".", linewidth=1.2, label=label)
        positive = y[np.isfinite(y)]
        if q == "J_alpha" and positive.size and np.all(positive > 0):
            ax.set_yscale("log")
        ax.set_ylabel({"J_alpha": r"$J_\alpha$", "frequencies_hz": "frequency [Hz]"}.get(q, q))
        ax.grid(True, which="both", alpha=0.3)
        if y.shape[1] > 1:
            ax.legend(fontsize="small")
    if spec.get("spacing") == "log":
        axes[-1].set_xscale("log")
    axes[-1].set_xlabel(_label(spec["keys"], spec["per"]))
    fig.suptitle(f"{spec['name']}: {Path(spec['target']).name}")
    return fig


def plot(state: SweepArchive, path: str | os.PathLike, quantities: list[str] | None = None) -> Path:
    """Write :func:`figure` of a sweep as a PNG file."""
    path = Path(path)
    figure(state, quantities).savefig(path, format="png", dpi=120)
    return path
