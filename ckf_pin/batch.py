"""Estimate every recorded trial of a study folder, in parallel, resumably (``ckf-pin batch``).

A *study* is a folder with trial directories anywhere below it (every directory
holding a ``trial.toml``; hidden directories and the results folder are
skipped). Each trial is estimated as ``ckf-pin run`` would (its recorded IMUs
and distances; nothing is simulated), on joblib's loky process pool (each
worker exits with the batch's process) or on a Dask cluster. A finished
trial's record ``trials/<trial>/result.json`` holds the trial's *key*: a hash
of its input files (trial.toml and every file it names: sensors, distances,
reference, events, subject model), the estimator settings, the package's code
fingerprint (:func:`ckf_pin.sweep.code_fingerprint`) and version. A rerun skips
trials whose record has the same key and whose outputs are there; failed trials
are retried. Every file is written atomically (:mod:`ckf_pin.safeio`), and a
trial's record last, so a killed batch resumes cleanly.

Results (``RESULTS/``): per trial ``trials/<trial>/estimate.csv``, where the
trial has a reference ``estimate.metrics.{json,csv}`` (with the gait-event
alignment when the trial has events), where it has events but no reference
``estimate.events.json``, and ``result.json``; and ``summary.csv``: one row per
trial (:data:`SUMMARY_COLUMNS`, then one ``counter_*`` column per filter
counter). With Dask the workers read the trials and write the results
themselves, so the study and results folders must be on a file system the
workers share.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
import traceback
import typing
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from . import __version__
from .errors import InputError
from .safeio import write_text_atomic

if typing.TYPE_CHECKING:
    from .ckf import Algorithm
    from .estimator import InitMode, Mode

RESULT_FILE = "result.json"
ESTIMATE_FILE = "estimate.csv"
SUMMARY_FILE = "summary.csv"
TRIALS_DIR = "trials"
SUMMARY_COLUMNS = ("trial", "status", "frames", "seconds", "mode", "algorithm",
                   "knee_flexion_rmse_deg", "knee_flexion_rmse_bias_removed_deg", "knee_flexion_cc",
                   "hip_flexion_rmse_deg", "hip_flexion_rmse_bias_removed_deg", "hip_flexion_cc", "error")
"""The first columns of ``summary.csv``. ``status``: ``done`` (estimated by this run), ``skipped`` (finished
before, with the same key) or ``failed``; ``seconds`` is the estimation's wall time (s; of the run that did it);
angle metrics are the mean of both sides, degrees, empty without a reference."""


@dataclass(frozen=True)
class BatchSettings:
    """What ``ckf-pin batch`` estimates with (the ``ckf-pin run`` options).

    Attributes
    ----------
    algorithm : str
        ``"ckf-3imu"`` or ``"ckf-3imu+d"``.
    mode : str
        ``"smoothed"`` (default) or ``"causal"``.
    init : str
        ``"auto"`` (``"reference"`` for a trial with a reference, else ``"standing"``), ``"reference"`` or
        ``"standing"``.
    paper : bool
        The paper's behaviour for every "ours" choice.
    sigma_dist_m : float or None
        Distance noise for the measurement model, m (None: the trial's ``sigma_m``).
    model : str or None
        Subject URDF for trials without a ``[subject] model``.
    further : tuple of (str, object)
        Further :class:`~ckf_pin.estimator.EstimatorSettings` fields as sorted ``(name, value)`` pairs
        (``--settings FILE``; part of every trial's key, so other settings never reuse a result).
    """

    algorithm: str = "ckf-3imu+d"
    mode: str = "smoothed"
    init: str = "auto"
    paper: bool = False
    sigma_dist_m: float | None = None
    model: str | None = None
    further: tuple[tuple[str, typing.Any], ...] = ()

    def estimator_settings(self, has_reference: bool = True):
        """The validated :class:`~ckf_pin.estimator.EstimatorSettings` (raises InputError on a bad value).

        ``has_reference``: whether the trial has a reference (what ``init="auto"`` resolves by).
        """
        from .estimator import EstimatorSettings, resolve_init

        return EstimatorSettings(algorithm=typing.cast("Algorithm", self.algorithm),
                                 mode=typing.cast("Mode", self.mode),
                                 init=typing.cast("InitMode", resolve_init(self.init, has_reference)),
                                 paper=self.paper, sigma_dist_m=self.sigma_dist_m, **dict(self.further))


def refuse_written_input(output: str | Path, path: str | Path, option: str) -> None:
    """Refuse an input file (``option``, e.g. ``--settings``) that a batch into ``output`` would write over:
    its summary or a file under its trials directory."""
    out, target = Path(output).resolve(), Path(path).resolve()
    if target == out / SUMMARY_FILE or (out / TRIALS_DIR) in target.parents:
        raise InputError(str(path), option, f"is a file that batch writes in {output}; expected a file outside "
                         f"its {SUMMARY_FILE} and {TRIALS_DIR}/")


@dataclass(frozen=True)
class BatchTrial:
    """One trial of a study: its name (path relative to the study, POSIX), directory and key."""

    name: str
    directory: str
    key: str


# --------------------------------------------------------------------------- finding and keying trials
def find_trials(study: str | Path, exclude: str | Path | None = None) -> list[tuple[str, Path]]:
    """Every trial directory under ``study`` (the folder itself included), sorted by name.

    Parameters
    ----------
    study : path
        The study folder.
    exclude : path, optional
        A folder to leave out with everything below it (the results folder).

    Returns
    -------
    list of (name, directory)
        ``name`` is the path relative to ``study`` (``study``'s own name for the folder itself).

    Raises
    ------
    InputError
        When ``study`` is not a directory or holds no trial.
    """
    root = Path(study)
    if not root.is_dir():
        raise InputError(str(root), "STUDY_DIR", "not a directory; expected a folder of trial directories")
    skip = Path(exclude).resolve() if exclude is not None else None
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")
                             and (skip is None or (here / d).resolve() != skip))
        if "trial.toml" in filenames:
            rel = here.relative_to(root).as_posix()
            found.append((root.resolve().name if rel == "." else rel, here))
    if not found:
        raise InputError(str(root), "trial.toml", "no trial directory found below this folder; expected "
                         "directories with a trial.toml")
    return sorted(found)


def trial_input_files(directory: Path, model: str | None = None) -> list[Path]:
    """trial.toml and the files it names (:func:`ckf_pin.trial.trial_files`), and ``model`` when it names none.

    An unreadable trial.toml gives just itself (the trial then fails when estimated, with the parser's message).
    """
    from .tomlfile import read_toml
    from .trial import trial_files

    files = trial_files(directory)
    if model is not None:
        try:
            subject = read_toml(directory / "trial.toml", "not found").get("subject")
        except InputError:
            return files
        if not (isinstance(subject, dict) and "model" in subject):
            files.append(Path(model))
    return files


def trial_key(directory: Path, settings: BatchSettings, code: str) -> str:
    """Hash (20 hex digits) of a trial's input files (names and contents), the settings, the code and version."""
    h = hashlib.sha256()
    for f in trial_input_files(directory, settings.model):
        h.update(f.name.encode() + b"\0")
        try:
            h.update(f.read_bytes())
        except OSError:
            h.update(b"<missing>")
        h.update(b"\0")
    payload = json.dumps({"settings": asdict(settings), "code": code, "version": __version__}, sort_keys=True)
    h.update(payload.encode())
    return h.hexdigest()[:20]


# --------------------------------------------------------------------------- one trial
def _mean_metric(metrics: dict, joint: str, key: str) -> float:
    for row in metrics["angles"]:
        if row["joint"] == joint and row["side"] == "mean":
            return float(row[key])
    return float("nan")


def run_trial(directory: str, settings: BatchSettings, out_dir: str) -> dict:
    """Estimate one trial and write its estimate and metrics into ``out_dir``; never raises (errors are returned).

    Returns
    -------
    dict
        ``ok``; then ``frames``, ``seconds`` (s), ``mode``, ``algorithm``, ``counters``, ``summary`` (knee/hip
        flexion metrics, deg) and ``outputs`` (file names in ``out_dir``); or ``error`` and ``traceback``.
    """
    t0 = time.perf_counter()
    try:
        from .estimator import Estimator, write_estimate
        from .evaluation import evaluate, event_alignment, write_metrics
        from .model import SubjectModel
        from .trial import read_trial

        trial = read_trial(directory)
        model_path = trial.model_path or settings.model
        if model_path is None:
            raise InputError(str(Path(directory) / "trial.toml"), "[subject] model",
                             "no model given; add [subject] model to the trial or pass --model subject.urdf")
        model = SubjectModel.from_urdf(model_path)
        result = Estimator(settings.estimator_settings(trial.reference is not None)).estimate(trial, model)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_estimate(out / ESTIMATE_FILE, result)  # atomic itself
        outputs = [ESTIMATE_FILE]
        summary: dict[str, float] = {}
        alignment = (event_alignment(trial.time_s, result.pose.foot_stationary, trial.events)
                     if trial.events is not None and result.pose.foot_stationary is not None else None)
        if trial.reference is not None:
            metrics = evaluate(result.pose, trial.reference)
            metrics["mode"] = result.mode
            if alignment is not None:
                metrics["event_alignment"] = alignment
            json_path, csv_path = write_metrics(metrics, out / "estimate.metrics")
            outputs += [json_path.name, csv_path.name]
            for joint in ("knee_flexion", "hip_flexion"):
                for key in ("rmse_deg", "rmse_bias_removed_deg", "cc"):
                    summary[f"{joint}_{key}"] = _mean_metric(metrics, joint, key)
        elif alignment is not None:
            write_text_atomic(out / "estimate.events.json", json.dumps(alignment, indent=2))
            outputs.append("estimate.events.json")
        return {"ok": True, "frames": int(trial.n_samples), "seconds": time.perf_counter() - t0,
                "mode": result.mode, "algorithm": settings.algorithm, "counters": result.counters,
                "summary": summary, "outputs": outputs, "notes": list(result.notes)}
    except Exception as exc:  # a failing trial is recorded, the others go on
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "seconds": time.perf_counter() - t0, "mode": settings.mode, "algorithm": settings.algorithm}


def _keyed_run(trial: BatchTrial, settings: BatchSettings, out_dir: str) -> tuple[BatchTrial, dict]:
    return trial, run_trial(trial.directory, settings, out_dir)


# --------------------------------------------------------------------------- the batch
def _read_record(path: Path) -> dict | None:
    try:
        record = json.loads(path.read_bytes())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return record if isinstance(record, dict) else None


def _finished(out_dir: Path, key: str) -> dict | None:
    """The stored record of a trial finished with this key whose outputs are all there, else None."""
    record = _read_record(out_dir / RESULT_FILE)
    if record is None or record.get("key") != key or not record.get("ok"):
        return None
    outputs = record.get("outputs")
    if not isinstance(outputs, list) or not all((out_dir / str(f)).is_file() for f in outputs):
        return None
    return record


def _execute(todo: list[BatchTrial], settings: BatchSettings, output: Path, n_jobs: int,
             scheduler: str | None) -> Iterator[tuple[BatchTrial, dict]]:
    """Run the trials on Dask, on loky workers, or in this process (``n_jobs == 1``), yielding as they finish."""
    if not todo:
        return
    dirs = {t.name: str(output / TRIALS_DIR / t.name) for t in todo}
    if scheduler:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = {client.submit(run_trial, t.directory, settings, dirs[t.name], pure=False): t for t in todo}
            for future in as_completed(futures):
                yield futures[future], future.result()
        return
    if n_jobs == 1 or len(todo) == 1:
        for t in todo:
            yield t, run_trial(t.directory, settings, dirs[t.name])
        return
    from joblib import Parallel, delayed, parallel_config

    from .sweep import exit_with_parent

    # loky's workers outlive a SIGKILLed parent; each watches the batch's process and exits with it
    with parallel_config(backend="loky", initializer=exit_with_parent, initargs=(os.getpid(),)):
        yield from Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(_keyed_run)(t, settings, dirs[t.name]) for t in todo)


def run_batch(study: str | Path, output: str | Path, settings: BatchSettings = BatchSettings(), n_jobs: int = -1,
              scheduler: str | None = None, progress: bool = True, code: str | None = None) -> dict:
    """Estimate every unfinished trial of a study into a results folder and write ``summary.csv``.

    Parameters
    ----------
    study : path
        Folder of trial directories (searched recursively, see :func:`find_trials`).
    output : path
        Results folder (created); it may lie inside the study (it is not searched for trials).
    settings : BatchSettings
    n_jobs : int
        Local worker processes (-1: all cores); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a dask.distributed scheduler (``tcp://host:8786``).
    progress : bool
        Show a progress bar.
    code : str, optional
        Code fingerprint in the keys (default: :func:`ckf_pin.sweep.code_fingerprint` of the installed package).

    Returns
    -------
    dict
        ``total``, ``skipped``, ``ran``, ``failed`` trial counts, ``failures`` (``{trial: message}``),
        ``wall_seconds`` (s) and ``summary`` (path of ``summary.csv``).

    Raises
    ------
    InputError
        For a bad ``n_jobs`` or setting, a study without trials, or an output that is a file.
    """
    from .sweep import check_jobs, check_scheduler, code_fingerprint

    if scheduler is None:
        check_jobs(n_jobs, "batch", "--jobs")
    else:
        check_scheduler(scheduler, "batch", "--scheduler")
    settings.estimator_settings()  # refuse bad settings before any work
    if settings.model is not None and not Path(settings.model).is_file():
        raise InputError(settings.model, "--model", "not found; expected a subject URDF")
    if str(output) == "":
        raise InputError("command line", "--output", "empty; expected a results directory")
    output = Path(output)
    if output.exists() and not output.is_dir():
        raise InputError(str(output), "--output", "exists and is not a directory")
    if output.is_dir() and any(output.iterdir()) and not (output / TRIALS_DIR).is_dir():
        raise InputError(str(output), "--output", f"not empty and not a batch results directory (no {TRIALS_DIR}/); "
                         "expected a new or empty directory, or one an earlier batch wrote")
    found = find_trials(study, exclude=output)
    inside = [name for name, d in found if output.resolve().is_relative_to(d.resolve())]
    if inside:
        raise InputError(str(output), "--output", f"inside the study's trial {inside[0]!r}; expected a results "
                         "directory outside every trial")
    code = code_fingerprint() if code is None else code
    trials = [BatchTrial(name, str(d.resolve()), trial_key(d, settings, code)) for name, d in found]
    try:
        (output / TRIALS_DIR).mkdir(parents=True, exist_ok=True)  # marks a batch results directory
    except OSError as exc:
        raise InputError(str(output), "--output", f"cannot write: {exc.strerror}") from None
    records: dict[str, dict] = {}
    todo = []
    for t in trials:
        record = _finished(output / TRIALS_DIR / t.name, t.key)
        if record is None:
            todo.append(t)
        else:
            records[t.name] = {**record, "status": "skipped"}
    t0 = time.perf_counter()
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc="trials", unit="trial")
    for t, result in _execute(todo, settings, output, n_jobs, scheduler):
        record = {"trial": t.name, "directory": t.directory, "key": t.key, "settings": asdict(settings), **result}
        out_dir = output / TRIALS_DIR / t.name
        out_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out_dir / RESULT_FILE, json.dumps(record, indent=1))  # last: marks the trial finished
        records[t.name] = {**record, "status": "done" if result["ok"] else "failed"}
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    ordered = [records[t.name] for t in trials]
    summary = write_summary(output / SUMMARY_FILE, ordered)
    failures = {r["trial"]: r["error"] for r in ordered if r["status"] == "failed"}
    return {"total": len(trials), "skipped": len(trials) - len(todo), "ran": len(todo), "failed": len(failures),
            "failures": failures, "wall_seconds": time.perf_counter() - t0, "summary": str(summary)}


def write_summary(path: Path, records: list[dict]) -> Path:
    """Write ``summary.csv``: :data:`SUMMARY_COLUMNS` then ``counter_<name>`` for every counter any trial has."""
    counters = sorted({k for r in records for k in (r.get("counters") or {})})
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*SUMMARY_COLUMNS, *(f"counter_{c}" for c in counters)])
    for r in records:
        summary = r.get("summary") or {}
        row: dict[str, object] = {"trial": r["trial"], "status": r["status"], "frames": r.get("frames", ""),
                                  "seconds": f"{float(r.get('seconds', float('nan'))):.3f}",
                                  "mode": r.get("mode", ""), "algorithm": r.get("algorithm", ""),
                                  "error": "" if r.get("ok") else str(r.get("error", "")).replace("\n", " ")}
        for key, value in summary.items():
            row[key] = f"{float(value):.6g}"
        got = r.get("counters") or {}
        writer.writerow([*(row.get(c, "") for c in SUMMARY_COLUMNS), *(got.get(c, "") for c in counters)])
    return write_text_atomic(path, buf.getvalue())
