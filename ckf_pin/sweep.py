"""Experiment grids: algorithm x mode x trial x sigma_dist x seed, in parallel, resumable.

An experiment file (TOML) names trials (directories with a reference, or
movement-library recipes), algorithms, estimation ``modes`` (``["smoothed",
"causal"]``; default smoothed), estimator settings, sigma_dist values and seeds.
Every *cell* (one trial, seed, sigma_dist, mode and algorithm) is keyed by
a hash of the cell, its input files, the package's source files and the
template URDF (:func:`code_fingerprint`, computed once per sweep); its result
is stored as ``cells/<key>.json`` as soon as it finishes (written atomically),
so a rerun skips finished cells, a killed sweep resumes where it stopped and a
change to the code recomputes every cell. A corrupt result file is recomputed
with a warning. A failing cell is stored with its error and does not stop the
others (it is retried on the next run).

An output directory belongs to one experiment: ``experiment.json`` holds its
:func:`experiment_fingerprint`, and a different experiment is refused.
``sweep.lock`` (the PID of the running sweep) refuses a second sweep on the
same directory while the first runs; the lock of a dead process is taken over.

Cells run on all local cores through joblib's loky process pool (each worker
exits when the sweep's process dies), or on a Dask cluster given its scheduler
address. CKF-3IMU does not use distances, so its cells do not depend on
sigma_dist: one cell per trial and seed serves every sigma_dist of the grid.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import json
import os
import threading
import time
import traceback
import typing
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import __version__
from .errors import CkfPinError, InputError
from .safeio import write_text_atomic
from .settings_file import settings_table
from .tomlfile import as_integer, as_list, as_number, as_string, read_toml, refuse_repeats, refuse_unknown_keys

if typing.TYPE_CHECKING:
    from .ckf import Algorithm
    from .estimator import Mode

PAPER_SIGMAS = [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.15, 0.20]
GROUPS = {"walk": "F", "figure-of-eight": "F", "zig-zag": "F", "5-minute-walk": "F", "tug": "D",
          "speedskater": "D", "jog": "D", "jumping-jacks": "D", "high-knee-jog": "D"}
"""The paper's grouping: F = free walking, D = dynamic."""
EXPERIMENT_KEYS = {"name", "algorithms", "sigma_dist_m", "seeds", "settings", "trials", "imu_noise", "modes"}
MODES = ("smoothed", "causal")
"""Estimation modes of an experiment's ``modes`` (EstimatorSettings.mode)."""
TRIAL_KEYS = {"dir", "movement", "duration_s", "synth_seed", "model", "name", "group"}
RECIPE_KEYS = {"duration_s", "synth_seed", "model"}
"""Keys of a movement-library trial that a trial directory does not take."""
LOCK_FILE = "sweep.lock"
"""Held (with the owner's PID) in the output directory while a sweep runs."""


@dataclass(frozen=True)
class TrialSpec:
    """A trial of an experiment: a directory with a reference, or a movement-library recipe."""

    name: str
    movement: str
    group: str
    directory: str | None = None
    duration_s: float | None = None
    synth_seed: int = 0
    model: str | None = None


@dataclass(frozen=True)
class Cell:
    """One unit of work."""

    trial: TrialSpec
    seed: int
    sigma_dist_m: float | None  # None: CKF-3IMU, independent of sigma_dist
    algorithm: str
    settings: dict = field(default_factory=dict)
    imu_noise: str = "bmi160"
    mode: str = "smoothed"

    def key(self, inputs: str, code: str) -> str:
        """Name of the cell's result file: a hash of the cell, its input files and the code.

        Parameters
        ----------
        inputs : str
            :func:`fingerprint` of the cell's trial.
        code : str
            :func:`code_fingerprint` of the package source and template URDF.
        """
        payload = json.dumps({"cell": asdict(self), "inputs": inputs, "code": code, "version": __version__},
                             sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:20]


@dataclass
class Experiment:
    """A parsed experiment file."""

    name: str
    trials: list[TrialSpec]
    algorithms: list[str]
    sigmas: list[float]
    seeds: list[int]
    settings: dict
    imu_noise: str
    base: Path
    source: str = ""  # the experiment file
    modes: list[str] = field(default_factory=lambda: ["smoothed"])

    def cells(self) -> list[Cell]:
        cells = []
        for trial in self.trials:
            for seed in self.seeds:
                for mode in self.modes:
                    for algorithm in self.algorithms:
                        sigmas = [None] if algorithm == "ckf-3imu" else self.sigmas
                        for sigma in sigmas:
                            cells.append(Cell(trial, seed, sigma, algorithm, self.settings, self.imu_noise, mode))
        return cells


def _resolve_dir(base: Path, text: str) -> Path:
    if text.startswith("example:"):
        from .examples import example_path
        return example_path(text.split(":", 1)[1])
    path = Path(text)
    return path if path.is_absolute() else (base / path).resolve()


def read_experiment(path: str | Path) -> Experiment:
    """Parse and validate an experiment TOML file.

    Raises
    ------
    InputError
        Naming the file and key of anything unknown, of the wrong type (booleans are not numbers,
        1.5 is not a seed), not finite, out of range or repeated.
    """
    from .ckf import ALGORITHMS
    from .simulate import NOISE_MODELS

    path = Path(path)
    src = str(path)
    meta = read_toml(path, "experiment file not found")
    refuse_unknown_keys(path, meta, EXPERIMENT_KEYS)
    algorithms = [as_string(src, f"algorithms[{i}]", a, ALGORITHMS)
                  for i, a in enumerate(as_list(src, "algorithms", meta.get("algorithms", list(ALGORITHMS))))]
    refuse_repeats(src, "algorithms", algorithms)
    sigmas = [as_number(src, f"sigma_dist_m[{i}]", s, minimum=0.0, unit="m")
              for i, s in enumerate(as_list(src, "sigma_dist_m", meta.get("sigma_dist_m", PAPER_SIGMAS)))]
    refuse_repeats(src, "sigma_dist_m", sigmas)
    from .trial import MAX_SIGMA_M

    for i, sigma in enumerate(sigmas):
        if sigma > MAX_SIGMA_M:
            raise InputError(src, f"sigma_dist_m[{i}]", f"{sigma:g} m; expected at most {MAX_SIGMA_M:g} m "
                             "(metres, not mm)")
    seeds = [as_integer(src, f"seeds[{i}]", s, minimum=0)
             for i, s in enumerate(as_list(src, "seeds", meta.get("seeds", [0])))]
    refuse_repeats(src, "seeds", seeds)
    modes = [as_string(src, f"modes[{i}]", m, MODES)
             for i, m in enumerate(as_list(src, "modes", meta.get("modes", ["smoothed"])))]
    refuse_repeats(src, "modes", modes)
    settings = settings_table(src, meta.get("settings", {}), refused=("algorithm", "sigma_dist_m", "mode"))
    raw_trials = meta.get("trials", [])
    if not isinstance(raw_trials, list) or not raw_trials:
        raise InputError(src, "trials", "no trials given; expected one or more [[trials]] tables")
    trials = [_read_trial_spec(path, i, t) for i, t in enumerate(raw_trials)]
    refuse_repeats(src, "trials.name", [t.name for t in trials])
    name = as_string(src, "name", meta.get("name", path.stem))
    imu_noise = as_string(src, "imu_noise", meta.get("imu_noise", "bmi160"), NOISE_MODELS)
    return Experiment(name, trials, algorithms, sigmas, seeds, settings, imu_noise, path.parent,
                      source=str(path.resolve()), modes=modes)


def _read_trial_spec(path: Path, i: int, t: object) -> TrialSpec:
    """One ``[[trials]]`` table: a trial directory (``dir``) or a movement-library recipe (``movement``)."""
    from .movements import MOVEMENTS

    src, where = str(path), f"trials[{i}]"
    if not isinstance(t, dict):
        raise InputError(src, where, f"expected a table [[trials]], got {t!r}")
    refuse_unknown_keys(path, t, TRIAL_KEYS, prefix=f"{where}.")
    group = None if "group" not in t else as_string(src, f"{where}.group", t["group"], sorted(set(GROUPS.values())))
    if "dir" in t:
        extra = sorted(set(t) & RECIPE_KEYS)
        if extra:
            raise InputError(src, f"{where}.{extra[0]}", "only for movement recipes; expected no "
                             f"{', '.join(RECIPE_KEYS)} with dir = TRIAL_DIR")
        directory = _resolve_dir(path.parent, as_string(src, f"{where}.dir", t["dir"]))
        if not (directory / "trial.toml").is_file():
            raise InputError(src, f"{where}.dir", f"{directory} is not a trial directory (no trial.toml)")
        movement = as_string(src, f"{where}.movement", t.get("movement", "walk"))
        return TrialSpec(name=as_string(src, f"{where}.name", t.get("name", directory.name)), movement=movement,
                         group=group or GROUPS.get(movement, "F"), directory=str(directory))
    if "movement" not in t:
        raise InputError(src, where, "needs dir = TRIAL_DIR or movement = NAME")
    movement = as_string(src, f"{where}.movement", t["movement"], MOVEMENTS)
    if group is None and movement not in GROUPS:
        raise InputError(src, f"{where}.group", f"missing: {movement!r} is not in the paper's Table I, so its group "
                         "is not known; expected group = \"F\" (free walking) or \"D\" (dynamic)")
    duration = t.get("duration_s")
    if duration is not None:
        from .checks import check_synth_duration
        from .movements import SYNTH_RATE_HZ

        check_synth_duration(src, f"{where}.duration_s",
                             as_number(src, f"{where}.duration_s", duration, positive=True, unit="s"), SYNTH_RATE_HZ)
    model = t.get("model")
    return TrialSpec(
        name=as_string(src, f"{where}.name", t.get("name", movement)), movement=movement,
        group=group or GROUPS[movement],
        duration_s=None if duration is None else as_number(src, f"{where}.duration_s", duration, positive=True,
                                                           unit="s"),
        synth_seed=as_integer(src, f"{where}.synth_seed", t.get("synth_seed", 0), minimum=0),
        model=None if model is None else str(_resolve_dir(path.parent, as_string(src, f"{where}.model", model))))


def fingerprint(spec: TrialSpec) -> str:
    """Hash of a trial's input files (trial.toml, reference and model for directories; the model of recipes).

    Raises
    ------
    InputError
        When a file the trial names does not exist.
    """
    h = hashlib.sha256()
    files: list[tuple[str, str, Path]] = []
    if spec.directory:
        d = Path(spec.directory)
        toml = d / "trial.toml"
        meta = read_toml(toml, "not found; every trial needs trial.toml")
        reference = meta.get("reference", {})
        subject = meta.get("subject", {})
        ref_file = reference.get("file", "reference.csv") if isinstance(reference, dict) else "reference.csv"
        files = [(str(toml), "file", toml), (str(toml), "reference.file", d / str(ref_file))]
        model = subject.get("model") if isinstance(subject, dict) else None
        if model:
            files.append((str(toml), "subject.model", d / str(model)))
    elif spec.model:
        files = [(spec.model, "model", Path(spec.model))]
    for source, field_name, f in files:
        try:
            h.update(f.read_bytes())
        except FileNotFoundError:
            raise InputError(source, field_name, f"{f} not found; expected an existing file") from None
    return h.hexdigest()[:20]


SOURCE_PACKAGES = ("ckf_pin", "ckf_pin.calibration", "ckf_pin.viz", "ckf_pin.urdf", "ckf_pin.examples")
"""The installed packages whose ``.py`` files make up the code fingerprint."""


def package_roots(packages: Sequence[str] = SOURCE_PACKAGES) -> list[Path]:
    """Directories of the installed packages, found through the import system (not the repository layout)."""
    roots: list[Path] = []
    for name in packages:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise CkfPinError(f"package {name} is not installed; reinstall ckf-pin")
        roots.extend(Path(p) for p in spec.submodule_search_locations)
    return roots


def code_fingerprint(roots: Sequence[Path] | None = None, files: Sequence[Path] | None = None) -> str:
    """Hash of the code a cell's result depends on.

    Parameters
    ----------
    roots : sequence of Path, optional
        Directories whose ``.py`` files (recursively) are hashed, with their paths relative to the root.
        Default: the installed packages of :data:`SOURCE_PACKAGES` (:func:`package_roots`).
    files : sequence of Path, optional
        Further files hashed by name and content. Default: the template URDF
        (``ckf_pin.urdf/lower_body.urdf``), the model of recipes without one.

    Returns
    -------
    str
        20 hex digits. A file found under two roots (an installed subpackage inside ``ckf_pin/``) counts once.
    """
    from .urdf import template_path

    roots = package_roots() if roots is None else roots
    files = [template_path()] if files is None else files
    h = hashlib.sha256()
    seen: set[Path] = set()
    for root in map(Path, roots):
        for path in sorted(root.rglob("*.py")):
            if path.resolve() in seen:
                continue
            seen.add(path.resolve())
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes() + b"\0")
    for path in map(Path, files):
        h.update(f"{path.name}\0".encode())
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:20]


def experiment_fingerprint(experiment: Experiment) -> str:
    """Hash of what an experiment asks for: its cells and sigma_dist grid (not its name, file or the code)."""
    payload = json.dumps({"cells": [asdict(c) for c in experiment.cells()], "sigma_dist_m": experiment.sigmas},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


# --------------------------------------------------------------------------- running one cell
@functools.lru_cache(maxsize=4)
def prepare_trial(spec: TrialSpec):
    """The reference-only trial and the model of a spec (what `ckf-pin synth` or the directory gives).

    Cached per process: the cells of one trial (seeds x sigmas x algorithms) share it; it is not modified.
    """
    from .model import SubjectModel
    from .movements import synthesize
    from .trial import read_trial
    from .urdf import template_path

    if spec.directory:
        trial = read_trial(spec.directory, require_sensors=False)
        model = SubjectModel.from_urdf(trial.model_path if trial.model_path else template_path())
        return trial, model
    model = SubjectModel.from_urdf(spec.model or template_path())
    return synthesize(spec.movement, model, duration_s=spec.duration_s, seed=spec.synth_seed), model


def simulate_cell(cell: Cell, trial, model):
    """The simulated trial of a cell (what `ckf-pin simulate --sigma-dist S --seed N` writes)."""
    from .simulate import SimulationSettings, simulate_trial

    sigma = 0.1 if cell.sigma_dist_m is None else cell.sigma_dist_m
    settings = SimulationSettings(sigma_dist_m=sigma, imu_noise=cell.imu_noise, seed=cell.seed)
    return simulate_trial(trial.time_s, trial.sampling_rate_hz, trial.reference, model, settings,
                          name=trial.name, movement=trial.movement)


def run_cell(cell: Cell) -> dict:
    """Simulate, estimate and evaluate one cell; never raises (errors are returned)."""
    t0 = time.perf_counter()
    try:
        from .estimator import Estimator, EstimatorSettings
        from .evaluation import evaluate

        trial, model = prepare_trial(cell.trial)
        sim = simulate_cell(cell, trial, model)
        result = Estimator(EstimatorSettings(
            algorithm=typing.cast("Algorithm", cell.algorithm), mode=typing.cast("Mode", cell.mode),
            **cell.settings)).estimate(sim, model)
        metrics = evaluate(result.pose, sim.reference)
        return {"ok": True, "metrics": metrics, "counters": result.counters, "flag_scores": result.flag_scores,
                "frames": int(sim.n_samples), "seconds": time.perf_counter() - t0}
    except Exception as exc:  # a failing cell is recorded, the others go on
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "seconds": time.perf_counter() - t0}


def _write_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data))


def _read_json(path: Path) -> object | None:
    """Parsed JSON of a file, or None when it is truncated or otherwise not valid JSON."""
    try:
        return json.loads(path.read_bytes())
    except (ValueError, UnicodeDecodeError):  # JSONDecodeError is a ValueError
        return None


# --------------------------------------------------------------------------- the sweep
def check_jobs(n_jobs: object, source: str = "run_sweep", field_name: str = "n_jobs") -> int:
    """The number of local worker processes: a positive integer, or -1 for all cores.

    Raises
    ------
    InputError
        For 0, other negative numbers and non-integers.
    """
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or (n_jobs < 1 and n_jobs != -1):
        raise InputError(source, field_name,
                         f"expected a positive number of worker processes or -1 (all cores), got {n_jobs!r}")
    most = max(MAX_JOBS_PER_CORE * (os.cpu_count() or 1), MAX_JOBS_PER_CORE)
    if n_jobs > most:
        raise InputError(source, field_name, f"{n_jobs} worker processes on {os.cpu_count()} cores; expected at "
                         f"most {most} (each process needs about 0.5 GB; -1 uses every core)")
    return n_jobs


MAX_JOBS_PER_CORE = 4
"""More local worker processes than this per core is refused (each holds numba, Pinocchio and a trial)."""


def check_scheduler(address: object, source: str = "run_sweep", field_name: str = "scheduler") -> str:
    """A Dask scheduler address, ``SCHEME://HOST:PORT`` (e.g. ``tcp://127.0.0.1:8786``).

    Raises
    ------
    InputError
        For anything else (checked before connecting).
    """
    import re

    network = r"(tcp|tls|ws|wss|ucx)://[^\s/:]+:[0-9]{1,5}"  # a port is needed: none means no connection
    if not isinstance(address, str) or not re.fullmatch(rf"{network}|inproc://\S+", address):
        raise InputError(source, field_name, f"expected a Dask scheduler address such as tcp://127.0.0.1:8786, "
                         f"got {address!r}")
    return address


def run_sweep(experiment: Experiment, output: str | Path, n_jobs: int = -1, scheduler: str | None = None,
              progress: bool = True, code: str | None = None) -> dict:
    """Run every unfinished cell of an experiment into a sweep directory.

    Parameters
    ----------
    experiment : Experiment
        From :func:`read_experiment`.
    output : str or Path
        Sweep directory: ``experiment.json`` (the experiment's fingerprint and cells), ``cells/<key>.json``,
        ``results.csv`` and ``sweep.json``. It belongs to one experiment; ``sweep.lock`` is held while running.
    n_jobs : int
        Local worker processes (-1: all cores); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a dask.distributed scheduler.
    progress : bool
        Show a progress bar.
    code : str, optional
        Code fingerprint in the cell keys (default: :func:`code_fingerprint` of the installed package).

    Returns
    -------
    dict
        ``total``, ``skipped``, ``ran``, ``failed`` cell counts, ``wall_seconds`` (s) and ``table`` (path).

    Raises
    ------
    InputError
        For a bad ``n_jobs``, a directory of another experiment, or one another live sweep holds.
    """
    if scheduler is None:
        check_jobs(n_jobs)
    else:
        check_scheduler(scheduler, "sweep", "--scheduler")
    output = Path(output)
    fp = experiment_fingerprint(experiment)
    code = code_fingerprint() if code is None else code
    prints = {spec: fingerprint(spec) for spec in experiment.trials}
    keyed = [(cell.key(prints[cell.trial], code), cell) for cell in experiment.cells()]
    _refuse_other_experiment(output, experiment, fp)  # before writing anything
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(output), "--output", f"cannot write: {exc.strerror}") from None
    with _sweep_lock(output / LOCK_FILE):
        _refuse_other_experiment(output, experiment, fp)  # again, now that no other sweep can write
        return _run_locked(experiment, output, fp, code, keyed, n_jobs, scheduler, progress)


def _run_locked(experiment: Experiment, output: Path, fp: str, code: str, keyed: list[tuple[str, Cell]],
                n_jobs: int, scheduler: str | None, progress: bool) -> dict:
    cells_dir = output / "cells"
    cells_dir.mkdir(exist_ok=True)
    todo = [(key, cell) for key, cell in keyed if not _finished(cells_dir / f"{key}.json", key)]
    write_text_atomic(output / "experiment.json", json.dumps({
        "name": experiment.name, "source": experiment.source, "fingerprint": fp, "code": code,
        "cells": [{"key": k, **asdict(c)} for k, c in keyed]}, indent=1))
    t0 = time.perf_counter()
    failed = 0
    frames = 0
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc="cells", unit="cell")
    for key, cell, result in _execute(todo, n_jobs, scheduler):
        result["key"] = key
        result["cell"] = asdict(cell)
        _write_atomic(cells_dir / f"{key}.json", result)
        failed += 0 if result["ok"] else 1
        frames += int(result.get("frames", 0))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    table = write_table(output)
    workers = scheduler or (os.cpu_count() if n_jobs < 0 else n_jobs)
    stats = {"total": len(keyed), "skipped": len(keyed) - len(todo), "ran": len(todo), "failed": failed,
             "wall_seconds": wall, "table": str(table)}
    if todo:  # keep the numbers of the run that did the work
        write_text_atomic(output / "sweep.json", json.dumps({
            "cells": len(todo), "frames": frames, "wall_seconds": wall, "workers": workers,
            "frames_per_second": frames / wall if wall > 0 else float("nan")}, indent=1))
    return stats


def _valid_result(result: object, key: str) -> bool:
    """A stored cell result has this key, its cell, and metrics when it succeeded."""
    return (isinstance(result, dict) and result.get("key") == key and isinstance(result.get("cell"), dict)
            and (not result.get("ok") or isinstance(result.get("metrics"), dict)))


def _finished(path: Path, key: str) -> bool:
    """Whether a cell's stored result can be reused; a corrupt one is recomputed, with a warning."""
    if not path.is_file():
        return False
    result = _read_json(path)
    if not _valid_result(result, key):
        warnings.warn(f"{path}: corrupt cell result (truncated or not a cell of key {key}); recomputing the cell",
                      stacklevel=3)
        return False
    return bool(typing.cast(dict, result).get("ok"))


def _refuse_other_experiment(output: Path, experiment: Experiment, fp: str) -> None:
    """Raise unless ``output`` is new or holds this experiment (same :func:`experiment_fingerprint`)."""
    path = output / "experiment.json"
    if str(output) == "":
        raise InputError("command line", "--output", "empty; expected a sweep directory")
    if not path.is_file():
        if output.is_dir() and any(p.name != LOCK_FILE for p in output.iterdir()):
            raise InputError(str(output), "--output", "not empty and not a sweep directory (no experiment.json); "
                             "expected a new or empty directory, or one an earlier sweep of this experiment wrote")
        if output.exists() and not output.is_dir():
            raise InputError(str(output), "--output", "exists and is not a directory")
        return
    stored = _read_json(path)
    this = f"experiment {experiment.name!r} ({experiment.source or 'no file'}, fingerprint {fp})"
    if not isinstance(stored, dict) or "fingerprint" not in stored:
        raise InputError(str(path), "fingerprint", f"missing or unreadable, so the directory's experiment is "
                         f"unknown; expected {this}. Delete {path.name} to adopt the directory (finished cells "
                         "are reused), or use another --output directory")
    if stored["fingerprint"] != fp:
        raise InputError(str(path), "fingerprint", f"the directory holds experiment {stored.get('name')!r} "
                         f"({stored.get('source') or 'no file'}, fingerprint {stored['fingerprint']}); expected "
                         f"{this}. Use another --output directory for a different experiment")


# --------------------------------------------------------------------------- the lock
@contextlib.contextmanager
def _sweep_lock(path: Path) -> Iterator[None]:
    """Hold the lock file ``path`` (it holds our PID) while the block runs."""
    _acquire_lock(path)
    try:
        yield
    finally:
        if _lock_owner(path) == os.getpid():
            path.unlink(missing_ok=True)


def _acquire_lock(path: Path) -> None:
    """Create the lock file atomically; take it over when its owner is dead; refuse when it is alive.

    Raises
    ------
    InputError
        Naming the lock file and the PID of the live sweep that holds it.
    """
    mine = path.with_name(f".{path.name}.{os.getpid()}")
    mine.write_text(f"{os.getpid()}\n")
    try:
        for _ in range(3):
            try:
                os.link(mine, path)  # atomic, and the lock never exists without its PID
                return
            except FileExistsError:
                owner = _lock_owner(path)
                if owner is not None and _pid_alive(owner):
                    raise InputError(str(path), "pid", f"another sweep (PID {owner}) is running on this "
                                     "directory; expected no running sweep: wait for it, or use another "
                                     "--output directory") from None
                warnings.warn(f"{path}: taking over the stale lock of PID {owner} (no such process)", stacklevel=2)
                path.unlink(missing_ok=True)
        raise InputError(str(path), "pid", "other sweeps keep taking the lock; expected one sweep at a time")
    finally:
        mine.unlink(missing_ok=True)


def _lock_owner(path: Path) -> int | None:
    """PID written in a lock file; None when the file is missing or holds no PID."""
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _pid_alive(pid: int) -> bool:
    """Whether a process exists and has not exited (a zombie counts as exited)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    except (OSError, IndexError):
        return True  # no /proc: trust os.kill
    return state not in ("Z", "X")


# --------------------------------------------------------------------------- the workers
def _execute(todo, n_jobs: int, scheduler: str | None):
    if not todo:
        return
    if scheduler:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = {client.submit(run_cell, cell, pure=False): (key, cell) for key, cell in todo}
            for future in as_completed(futures):
                key, cell = futures[future]
                yield key, cell, future.result()
        return
    if n_jobs == 1:
        for key, cell in todo:
            yield key, cell, run_cell(cell)
        return
    from joblib import Parallel, delayed, parallel_config

    # loky's workers outlive a SIGKILLed parent; each watches the sweep's process and exits with it
    with parallel_config(backend="loky", initializer=exit_with_parent, initargs=(os.getpid(),)):
        jobs = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(_keyed_run)(key, cell) for key, cell in todo)
        yield from jobs


def _keyed_run(key: str, cell: Cell):
    return key, cell, run_cell(cell)


def exit_with_parent(parent_pid: int, period_s: float = 0.5) -> None:
    """Worker initializer: end this process within ``period_s`` (s) of the process ``parent_pid`` ending.

    A direct child notices that it was re-parented (robust to PID reuse); otherwise the PID is polled.
    """
    direct = os.getppid() == parent_pid

    def watch() -> None:
        while True:
            time.sleep(period_s)
            gone = os.getppid() != parent_pid if direct else not _pid_alive(parent_pid)
            if gone:
                os._exit(1)

    threading.Thread(target=watch, name="ckf-pin-exit-with-parent", daemon=True).start()


# --------------------------------------------------------------------------- the table
TABLE_COLUMNS = ("trial", "movement", "group", "seed", "sigma_dist_m", "algorithm", "mode", "metric", "joint",
                 "side", "value", "key")


def cell_rows(result: dict, sigmas: list[float]) -> list[dict]:
    """Tidy rows of one finished cell (CKF-3IMU cells are repeated for every sigma_dist)."""
    cell = result["cell"]
    base = {"trial": cell["trial"]["name"], "movement": cell["trial"]["movement"], "group": cell["trial"]["group"],
            "seed": cell["seed"], "algorithm": cell["algorithm"], "mode": cell.get("mode", "causal"),
            "key": result["key"]}
    metric_rows = []
    if result.get("ok"):
        m = result["metrics"]
        for row in m["angles"]:
            for metric in ("rmse_deg", "rmse_bias_removed_deg", "cc"):
                metric_rows.append({"metric": metric, "joint": row["joint"], "side": row["side"], "value": row[metric]})
        metric_rows.append({"metric": "position_error_m", "joint": "all", "side": "mean",
                            "value": m["pelvis_relative_position_error_m"]})
        for point, v in m["ttd_deviation"].items():
            metric_rows.append({"metric": "ttd_deviation", "joint": point, "side": "mean", "value": v})
    else:
        metric_rows.append({"metric": "error", "joint": "", "side": "", "value": float("nan")})
    sig = [cell["sigma_dist_m"]] if cell["sigma_dist_m"] is not None else sigmas
    return [{**base, "sigma_dist_m": s, **r} for s in sig for r in metric_rows]


def load_results(output: str | Path) -> tuple[list[dict], list[dict]]:
    """Cell results of a sweep directory, in the experiment's order, and the experiment's cells.

    Cells without a result file (not run yet) are left out.

    Raises
    ------
    InputError
        When ``experiment.json`` or a cell's result file is missing its content or corrupt.
    """
    output = Path(output)
    exp_path = output / "experiment.json"
    if not exp_path.is_file():
        raise InputError(str(exp_path), "file", "not found; expected a sweep directory (run `ckf-pin sweep` first)")
    exp = _read_json(exp_path)
    if not isinstance(exp, dict) or not isinstance(exp.get("cells"), list):
        raise InputError(str(exp_path), "cells", "corrupt; expected the JSON that `ckf-pin sweep` writes "
                         "(rerun the sweep)")
    results = []
    for c in exp["cells"]:
        path = output / "cells" / f"{c['key']}.json"
        if path.is_file():
            result = _read_json(path)
            if not _valid_result(result, c["key"]):
                raise InputError(str(path), "json", f"corrupt cell result; expected the cell of key {c['key']} "
                                 "(rerun `ckf-pin sweep` to recompute it)")
            results.append(typing.cast(dict, result))
    return results, exp["cells"]


def write_table(output: str | Path) -> Path:
    """One tidy CSV: one row per cell, metric, joint and side."""
    output = Path(output)
    results, cells = load_results(output)
    sigmas = sorted({c["sigma_dist_m"] for c in cells if c["sigma_dist_m"] is not None}) or [0.1]
    path = output / "results.csv"
    lines = [",".join(TABLE_COLUMNS)]
    lines += [",".join(_fmt(row[c]) for c in TABLE_COLUMNS) for result in results for row in cell_rows(result, sigmas)]
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
