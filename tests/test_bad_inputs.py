"""Every bad input is refused (exit 2, a message naming the file and the field) and nothing is lost.

Each case copies a tiny valid workspace (a 3 s synthetic trial with simulated sensors, its model, an
estimate), breaks one thing, snapshots the workspace (paths, sizes, mtimes, SHA-1), runs the command
in-process, and checks the exit code, the message and that no file was created, changed or deleted.
The property-based tests mutate valid CSV and TOML files and check that the readers either refuse
with InputError or return exactly what was written.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from ckf_pin.urdf import template_path
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from ckf_pin.cli import main
from ckf_pin.errors import InputError
from ckf_pin.trial import read_trial

TEMPLATE = template_path().read_text()
LEFT_THIGH = 'xyz="0.0 0.0 -0.42615558060879366"'
LEFT_SHANK = 'xyz="0.0 0.0 -0.42714205186020293"'
LEFT_KNEE_LIMIT = 'lower="0.0" upper="2.792526803190927"'


# --------------------------------------------------------------------------- the workspace
@pytest.fixture(scope="session")
def workspace(tmp_path_factory) -> Path:
    """A valid workspace, built once: models/subject.urdf, trial/ (3 s walk with sensors), est.csv."""
    base = tmp_path_factory.mktemp("bad-inputs") / "ws"
    (base / "models").mkdir(parents=True)
    shutil.copyfile(template_path(), base / "models" / "subject.urdf")
    model = str(base / "models" / "subject.urdf")
    assert main(["synth", "walk", "--model", model, "--duration", "3", "--seed", "0", "-o", str(base / "trial")]) == 0
    assert main(["simulate", str(base / "trial"), "--sigma-dist", "0.05", "--seed", "1"]) == 0
    assert main(["run", str(base / "trial"), "--algorithm", "ckf-3imu", "--causal", "--no-progress",
                 "-o", str(base / "est.csv")]) == 0
    (base / "subject.toml").write_text('height_m = 1.75\nsex = "male"\n')
    (base / "exp.toml").write_text(f'algorithms = ["ckf-3imu"]\nsigma_dist_m = [0.1]\nseeds = [0]\n\n'
                                   f'[[trials]]\ndir = "{base / "trial"}"\n')
    (base / "imu").mkdir()
    for i, name in enumerate(("a", "b", "c")):
        rows = "\n".join(f"{k / 100:.2f},0,0,9.81,0,0,{0.01 * i}" for k in range(50))
        (base / "imu" / f"{name}.csv").write_text("t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    (base / "imu" / "cols.toml").write_text(
        '[time]\ncolumn = "t"\n[acc]\ncolumns = ["ax", "ay", "az"]\nunit = "m/s^2"\n'
        '[gyr]\ncolumns = ["gx", "gy", "gz"]\nunit = "rad/s"\n')
    (base / "imu" / "map.toml").write_text('pelvis = "a"\nleft_shank = "b"\nright_shank = "c"\n')
    _write_c3d(base / "rec.c3d", 1206)
    data = (base / "rec.c3d").read_bytes()
    (base / "half.c3d").write_bytes(data[: len(data) // 2])
    (base / "notc3d.c3d").write_text("this is not a C3D file\n")
    return base


def _write_c3d(path: Path, frames: int) -> None:
    import ezc3d

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B"]
    c3d["data"]["points"] = np.random.default_rng(0).random((4, 2, frames))
    c3d.write(str(path))


def snapshot(root: Path) -> dict[str, tuple]:
    """Every file and directory under ``root``: size, mtime (ns) and SHA-1 of the contents."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root) + "/"] = ()
        for f in filenames:
            p = os.path.join(dirpath, f)
            st_ = os.stat(p)
            with open(p, "rb") as fh:
                digest = hashlib.sha1(fh.read()).hexdigest()
            out[os.path.relpath(p, root)] = (st_.st_size, st_.st_mtime_ns, digest)
    return out


# --------------------------------------------------------------------------- editing helpers
def edit_text(rel: str, old: str, new: str, count: int = 1) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        p = ws / rel
        text = p.read_text()
        assert old in text, (rel, old)
        p.write_text(text.replace(old, new, count))
    return setup


def append_text(rel: str, text: str) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        with (ws / rel).open("a") as fh:
            fh.write(text)
    return setup


def write_text(rel: str, text: str) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        (ws / rel).parent.mkdir(parents=True, exist_ok=True)
        (ws / rel).write_text(text)
    return setup


def write_bytes(rel: str, data: bytes) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        (ws / rel).write_bytes(data)
    return setup


def set_cell(rel: str, row: int, column: str, value: str) -> Callable[[Path], None]:
    """Row 2 is the first data row (row 1 is the header), as in the error messages."""
    def setup(ws: Path) -> None:
        lines = (ws / rel).read_text().splitlines()
        header = lines[0].split(",")
        cells = lines[row - 1].split(",")
        cells[header.index(column)] = value
        lines[row - 1] = ",".join(cells)
        (ws / rel).write_text("\n".join(lines) + "\n")
    return setup


def edit_rows(rel: str, fn: Callable[[list[str]], list[str]]) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        lines = (ws / rel).read_text().splitlines()
        (ws / rel).write_text("\n".join(fn(lines)) + "\n")
    return setup


def map_column(rel: str, columns: tuple[str, ...], fn: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    """Apply ``fn`` to the named columns (float array, rows x columns) and write them back."""
    def setup(ws: Path) -> None:
        lines = (ws / rel).read_text().splitlines()
        header = lines[0].split(",")
        rows = [ln.split(",") for ln in lines[1:]]
        idx = [header.index(c) for c in columns]
        values = np.array([[float(r[i]) if r[i] else np.nan for i in idx] for r in rows])
        new = fn(values)
        for r, vals in zip(rows, new, strict=True):
            for i, v in zip(idx, vals, strict=True):
                r[i] = "" if np.isnan(v) else repr(float(v))
        (ws / rel).write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    return setup


def keep_rows(n: int) -> Callable[[Path], None]:
    """Keep the first ``n`` samples of every CSV of the trial."""
    def setup(ws: Path) -> None:
        for f in ("pelvis.csv", "left_shank.csv", "right_shank.csv", "distances.csv", "reference.csv"):
            lines = (ws / "trial" / f).read_text().splitlines()
            (ws / "trial" / f).write_text("\n".join(lines[: n + 1]) + "\n")
    return setup


def model_variant(old: str, new: str, name: str = "bad.urdf") -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        assert old in TEMPLATE
        (ws / name).write_text(TEMPLATE.replace(old, new, 1))
    return setup


def both(*setups: Callable[[Path], None]) -> Callable[[Path], None]:
    def setup(ws: Path) -> None:
        for s in setups:
            s(ws)
    return setup


def nothing(ws: Path) -> None:
    return None


@dataclass
class Case:
    id: str
    argv: list[str]
    expect: tuple[str, ...]
    setup: Callable[[Path], None] = field(default=nothing)


T, E, M = "{ws}/trial", "{ws}/est.csv", "{ws}/models/subject.urdf"
RUN = ["run", T, "--no-progress", "-o", "{ws}/new.csv"]
SIM_OUT = ["simulate", T, "-o", "{ws}/sim"]
EVAL = ["evaluate", E, T, "-o", "{ws}/m"]


def run_with(setup, *expect, argv=None) -> tuple:
    return (argv or RUN, expect, setup)


CASES: list[Case] = []


def case(id_: str, argv: list[str], *expect: str, setup: Callable[[Path], None] = nothing) -> None:
    CASES.append(Case(id_, argv, expect, setup))


# ---- 1. nothing lost: outputs over inputs, existing outputs, unusable output places
case("calibrate-knee-fit-over-trial-toml", ["calibrate", "--height", "1.75", "--sex", "male", "--knee-alignment-from",
                                            T, "-o", f"{T}/trial.toml", "--force"], "trial.toml", "would overwrite")
case("sweep-into-a-foreign-directory", ["sweep", "{ws}/exp.toml", "-o", "{ws}/notes", "--no-progress"], "notes",
     "not a sweep directory", setup=write_text("notes/results.csv", "mine\n"))
case("batch-into-a-foreign-directory", ["batch", T, "-o", "{ws}/notes", "--no-progress"], "notes",
     "not a batch results directory", setup=write_text("notes/summary.csv", "mine\n"))
case("batch-into-a-trial-of-the-study", ["batch", "{ws}", "-o", f"{T}/results", "--no-progress"], "results",
     "inside the study's trial")
case("run-empty-output", ["run", T, "-o", ""], "--output", "empty")
case("synth-empty-output", ["synth", "walk", "--model", M, "-o", ""], "--output", "empty")
case("calibrate-empty-output", ["calibrate", "--height", "1.75", "--sex", "male", "-o", ""], "--output", "empty")
case("import-c3d-a-directory", ["import-c3d", "{ws}/models", "-o", "{ws}/c"], "models", "is a directory")
case("run-model-a-directory", ["run", T, "--model", "{ws}/models", "-o", "{ws}/new.csv"], "models", "is a directory")
case("sweep-empty-output", ["sweep", "{ws}/exp.toml", "-o", "", "--no-progress"], "--output", "empty")
case("sweep-bad-scheduler", ["sweep", "{ws}/exp.toml", "-o", "{ws}/res", "--scheduler", "notaurl"], "--scheduler",
     "tcp://127.0.0.1:8786")
case("batch-bad-scheduler", ["batch", T, "-o", "{ws}/res", "--scheduler", "tcp://127.0.0.1"], "--scheduler")
case("sweep-too-many-jobs", ["sweep", "{ws}/exp.toml", "-o", "{ws}/res", "-j", "1000"], "--jobs", "at most")
case("synth-rate-1", ["synth", "walk", "--model", M, "--rate", "1", "--duration", "60", "-o", "{ws}/s"], "--rate",
     "10 to 10000")
case("synth-knee-non-hinge-90", ["synth", "walk", "--model", M, "--knee-non-hinge-deg", "90", "-o", "{ws}/s"],
     "--knee-non-hinge-deg", "at most 20")
case("simulate-cutoff-above-nyquist", ["simulate", T, "--cutoff-hz", "60", "-o", "{ws}/s"], "--cutoff-hz", "Nyquist")
case("simulate-gyro-bias-1000", ["simulate", T, "--gyro-bias-dps", "1000", "-o", "{ws}/s"], "--gyro-bias-dps")
case("synth-negative-seed", ["synth", "walk", "--model", M, "--seed", "-1", "-o", "{ws}/s"], "--seed", "integer >= 0")
case("simulate-negative-seed", ["simulate", T, "--seed", "-1", "-o", "{ws}/s"], "--seed", "integer >= 0")
case("plot-without-image-suffix", ["plot", E, "-o", "{ws}/angles"], "angles", ".png")
case("calibrate-sensors-tilt-nan", ["calibrate-sensors", T, "-o", "{ws}/m.toml", "--pelvis-tilt-deg", "nan"],
     "--pelvis-tilt-deg")
case("calibrate-sensors-tilt-1000", ["calibrate-sensors", T, "-o", "{ws}/m.toml", "--pelvis-tilt-deg", "1000"],
     "--pelvis-tilt-deg")
case("calibrate-sensors-static-too-short", ["calibrate-sensors", T, "-o", "{ws}/m.toml", "--static-seconds", "0.5"],
     "--static-seconds", "at least 1")
case("report-no-finished-cell", ["report", "{ws}/sw", "-o", "{ws}/rep"], "cells", "finished cell", setup=both(
    write_text("sw/results.csv", "trial,movement\nx,y\n"), write_text("sw/experiment.json", '{"cells": []}'),
    write_text("sw/cells/.keep", "")))
case("run-over-sensor-file", ["run", T, "-o", f"{T}/pelvis.csv", "--force"], "pelvis.csv", "would overwrite the input")
case("run-over-trial-toml", ["run", T, "-o", f"{T}/trial.toml", "--force"], "trial.toml", "would overwrite the input")
case("run-over-distances", ["run", T, "-o", f"{T}/distances.csv", "--force"], "distances.csv", "would overwrite")
case("run-over-reference", ["run", T, "-o", f"{T}/reference.csv", "--force"], "reference.csv", "would overwrite")
case("run-over-model", ["run", T, "--model", M, "-o", M, "--force"], "subject.urdf", "would overwrite the input")
case("run-over-trial-model", ["run", T, "-o", f"{T}/subject.urdf", "--force"], "subject.urdf", "would overwrite")
case("run-existing-output", ["run", T, "-o", E], "est.csv", "already exists; pass --force")
case("run-output-dir-missing", ["run", T, "-o", "{ws}/nowhere/e.csv"], "--output", "does not exist")
case("run-output-is-directory", ["run", T, "-o", "{ws}/models", "--force"], "models", "is a directory")
case("run-output-parent-is-file", ["run", T, "-o", f"{E}/x.csv"], "est.csv", "not a directory")
case("evaluate-over-reference", ["evaluate", E, T, "-o", f"{T}/reference", "--force"], "reference.csv",
     "would overwrite the input")
case("evaluate-over-estimate", ["evaluate", E, T, "-o", "{ws}/est", "--force"], "est.csv", "would overwrite")
case("evaluate-existing-metrics", ["evaluate", E, T], "est.metrics.json", "already exists",
     setup=write_text("est.metrics.json", "{}"))
case("synth-into-existing-trial", ["synth", "walk", "--model", M, "--duration", "3", "-o", T], "trial",
     "not empty; pass --force")
case("synth-over-its-model", ["synth", "walk", "--model", f"{T}/subject.urdf", "--duration", "3", "-o", T, "--force"],
     "subject.urdf", "would overwrite the input")
case("import-c3d-into-existing-trial", ["import-c3d", "{ws}/rec.c3d", "-o", T], "trial", "not empty")
case("import-c3d-over-recording", ["import-c3d", "{ws}/d/reference.csv", "-o", "{ws}/d", "--force"],
     "reference.csv", "would overwrite the input", setup=both(write_text("d/x", ""), lambda ws: shutil.copyfile(
         ws / "rec.c3d", ws / "d" / "reference.csv")))
case("calibrate-existing-urdf", ["calibrate", "--height", "1.75", "--sex", "male", "-o", M], "subject.urdf",
     "already exists")
case("calibrate-over-subject-file", ["calibrate", "--subject", "{ws}/subject.toml", "-o", "{ws}/subject.toml",
                                     "--force"], "subject.toml", "would overwrite the input")
case("calibrate-over-c3d", ["calibrate", "--from-c3d", "{ws}/rec.c3d", "-o", "{ws}/rec.c3d", "--force"], "rec.c3d",
     "would overwrite the input")
case("simulate-again-in-place", ["simulate", T], "pelvis.csv", "already has simulated sensors")
case("simulate-into-non-empty", ["simulate", T, "-o", "{ws}/models"], "models", "not empty")
case("simulate-over-model-elsewhere", ["simulate", T, "--model", "{ws}/o/pelvis.csv", "-o", "{ws}/o", "--force"],
     "pelvis.csv", "would overwrite the input", setup=lambda ws: (ws / "o").mkdir() or shutil.copyfile(
         ws / "models" / "subject.urdf", ws / "o" / "pelvis.csv"))
case("export-over-estimate", ["export", E, "-o", E, "--force"], "est.csv", "would overwrite the input")
case("export-existing", ["export", E, "-o", "{ws}/w.mot"], "w.mot", "already exists", setup=write_text("w.mot", "x"))
case("plot-over-estimate", ["plot", E, "-o", E, "--force"], "est.csv", "would overwrite the input")
case("plot-existing", ["plot", E, "-o", "{ws}/a.png"], "a.png", "already exists", setup=write_text("a.png", "x"))
case("plot-over-reference", ["plot", E, "--reference", T, "-o", f"{T}/reference.csv", "--force"], "reference.csv",
     "would overwrite")
case("view-html-over-estimate", ["view", E, "--model", M, "--html", E, "--force"], "est.csv", "would overwrite")
case("view-html-existing", ["view", E, "--model", M, "--html", "{ws}/p.html"], "p.html", "already exists",
     setup=write_text("p.html", "x"))
case("report-non-empty", ["report", "{ws}/models", "-o", "{ws}/models"], "models", "not empty")
case("demo-non-empty", ["demo", "-o", "{ws}/models"], "models", "not empty")
case("import-imu-into-trial", ["import-imu", "{ws}/imu/a.csv", "{ws}/imu/b.csv", "{ws}/imu/c.csv", "--map",
                               "pelvis=a,left_shank=b,right_shank=c", "--columns", "{ws}/imu/cols.toml", "-o", T],
     "trial", "not empty")
case("import-imu-over-input", ["import-imu", "{ws}/imu/pelvis.csv", "{ws}/imu/b.csv", "{ws}/imu/c.csv", "--map",
                               "pelvis=pelvis,left_shank=b,right_shank=c", "--columns", "{ws}/imu/cols.toml",
                               "-o", "{ws}/imu", "--force"], "pelvis.csv", "would overwrite the input",
     setup=lambda ws: shutil.copyfile(ws / "imu" / "a.csv", ws / "imu" / "pelvis.csv"))
case("sweep-over-experiment", ["sweep", "{ws}/exp.toml", "-o", "{ws}/exp.toml", "--no-progress"], "exp.toml",
     "would overwrite the input")

# ---- 2. command-line values: NaN, inf, huge, zero, wrong kinds
for opt, val in (("--height", "nan"), ("--height", "inf"), ("--thigh", "nan"), ("--pelvis-imu", "nan,0,0")):
    case(f"calibrate{opt}={val}", ["calibrate", "--sex", "male", f"{opt}={val}", "-o", "{ws}/n.urdf"], opt)
case("calibrate-height-1e300", ["calibrate", "--height", "1e300", "--sex", "male", "-o", "{ws}/n.urdf"], "height",
     "not a plausible human value")
case("calibrate-shank-mm", ["calibrate", "--height", "1.75", "--sex", "male", "--shank", "430", "-o", "{ws}/n.urdf"],
     "shank", "metres")
for val in ("nan", "1e300", "inf"):
    case(f"run-sigma-dist-{val}", [*RUN, "--sigma-dist", val], "--sigma-dist")
for opt, val in (("--duration", "nan"), ("--duration", "0"), ("--duration", "0.05"), ("--duration", "1e300"),
                 ("--rate", "inf"), ("--rate", "1e300"), ("--standing-start", "nan"), ("--duration", "-3")):
    case(f"synth{opt}={val}", ["synth", "walk", "--model", M, f"{opt}={val}", "-o", "{ws}/s"], opt)
for opt, val in (("--sigma-dist", "nan"), ("--dropouts", "2"), ("--cutoff-hz", "inf"), ("--misalignment-deg", "nan")):
    case(f"simulate{opt}={val}", [*SIM_OUT, f"{opt}={val}"], opt)
for val in ("nan", "0", "1e300"):
    case(f"view-speed-{val}", ["view", E, "--model", M, "--html", "{ws}/p.html", "--speed", val], "--speed")
for val in ("nan", "-1"):
    case(f"import-c3d-cutoff-{val}", ["import-c3d", "{ws}/rec.c3d", f"--cutoff-hz={val}", "-o", "{ws}/c"],
         "--cutoff-hz")
for opt, val in (("--rate", "nan"), ("--max-gap-s", "inf")):
    case(f"import-imu{opt}={val}", ["import-imu", "{ws}/imu", "--map", "pelvis=a,left_shank=b,right_shank=c",
                                    f"{opt}={val}", "-o", "{ws}/ii"], opt)
case("sweep-jobs-0", ["sweep", "{ws}/exp.toml", "-o", "{ws}/res", "-j", "0"], "--jobs")
case("export-format", ["export", E, "-o", "{ws}/w.xyz", "--format", "xyz"], "--format")

# ---- 3. trial.toml: unknown keys at every level, wrong types, one file for two sensors
TT = "trial/trial.toml"
case("toml-unknown-top-key", RUN, "trial.toml", "sampling_rate", "unknown key",
     setup=edit_text(TT, "sampling_rate_hz = 100.0", "sampling_rate_hz = 100.0\nsampling_rate = 100.0"))
case("toml-unknown-sensor-key", RUN, "trial.toml", "sensors.pelvis.segment_from_sensr",
     setup=edit_text(TT, '[sensors.pelvis]\n', '[sensors.pelvis]\nsegment_from_sensr = [1.0, 0.0, 0.0, 0.0]\n'))
case("toml-unknown-sensor", RUN, "trial.toml", "sensors.pelvic", "unknown sensor name",
     setup=append_text(TT, '\n[sensors.pelvic]\nfile = "pelvis.csv"\n'))
case("toml-unknown-distances-key", RUN, "trial.toml", "distances.sigma", setup=edit_text(
    TT, '[distances]\n', '[distances]\nsigma = 0.1\n'))
case("toml-unknown-reference-key", RUN, "trial.toml", "reference.files", setup=edit_text(
    TT, '[reference]\n', '[reference]\nfiles = "x.csv"\n'))
case("toml-unknown-subject-key", RUN, "trial.toml", "subject.modle", setup=edit_text(
    TT, '[subject]\n', '[subject]\nmodle = "x.urdf"\n'))
for val in ("true", '"100"', "nan", "1e300", "-100.0", "inf", "[100.0]"):
    case(f"toml-rate-{val}", RUN, "trial.toml", "sampling_rate_hz",
         setup=edit_text(TT, "sampling_rate_hz = 100.0", f"sampling_rate_hz = {val}"))
case("toml-rate-missing", RUN, "trial.toml", "sampling_rate_hz", setup=edit_text(TT, "sampling_rate_hz = 100.0", ""))
case("toml-format", RUN, "trial.toml", "format", setup=edit_text(TT, 'ckf-pin-trial/1', 'ckf-pin-trial/2'))
case("toml-name-number", RUN, "trial.toml", "name", "expected a string", setup=edit_text(
    TT, 'name = "walk-seed0"', 'name = 5'))
case("toml-movement-bool", RUN, "trial.toml", "movement", setup=edit_text(TT, 'movement = "walk"', 'movement = true'))
case("toml-file-number", RUN, "trial.toml", "sensors.pelvis.file", setup=edit_text(
    TT, 'file = "pelvis.csv"', 'file = 3'))
case("toml-sensor-not-table", RUN, "trial.toml", "sensors", setup=edit_text(
    TT, '[sensors.pelvis]\nfile = "pelvis.csv"\nsegment_from_sensor = [1.0, 0.0, 0.0, 0.0]\n'
    'position_m = [-0.1, 0.0, 0.05]', '[sensors]\npelvis = "pelvis.csv"'))
case("toml-same-file-two-sensors", RUN, "trial.toml", "sensors.left_shank.file", "one file per sensor",
     setup=edit_text(TT, 'file = "left_shank.csv"', 'file = "pelvis.csv"'))
case("toml-same-file-dot-path", RUN, "trial.toml", "sensors.right_shank.file", "one file per sensor",
     setup=edit_text(TT, 'file = "right_shank.csv"', 'file = "./left_shank.csv"'))
case("toml-distances-is-sensor-file", RUN, "trial.toml", "distances.file", "one file per sensor",
     setup=edit_text(TT, 'file = "distances.csv"', 'file = "pelvis.csv"'))
case("toml-sigma-bool", RUN, "trial.toml", "distances.sigma_m", setup=edit_text(TT, "sigma_m = 0.05", "sigma_m = true"))
case("toml-sigma-nan", RUN, "trial.toml", "distances.sigma_m", setup=edit_text(TT, "sigma_m = 0.05", "sigma_m = nan"))
case("toml-sigma-huge", RUN, "trial.toml", "distances.sigma_m", setup=edit_text(TT, "sigma_m = 0.05", "sigma_m = 50.0"))
case("toml-model-number", RUN, "trial.toml", "subject.model", setup=edit_text(
    TT, 'model = "subject.urdf"', 'model = 7'))
case("toml-model-missing-file", RUN, "trial.toml", "subject.model", "not found", setup=edit_text(
    TT, 'model = "subject.urdf"', 'model = "../models/gone.urdf"'))
case("toml-mount-bool", RUN, "trial.toml", "sensors.pelvis.segment_from_sensor", setup=edit_text(
    TT, 'segment_from_sensor = [1.0, 0.0, 0.0, 0.0]', 'segment_from_sensor = [true, 0, 0, 0]'))
case("toml-mount-length", RUN, "trial.toml", "sensors.pelvis.segment_from_sensor", setup=edit_text(
    TT, 'segment_from_sensor = [1.0, 0.0, 0.0, 0.0]', 'segment_from_sensor = [1.0, 0.0, 0.0]'))
case("toml-mount-not-unit", RUN, "trial.toml", "sensors.pelvis.segment_from_sensor", "unit quaternion",
     setup=edit_text(TT, 'segment_from_sensor = [1.0, 0.0, 0.0, 0.0]', 'segment_from_sensor = [2.0, 0.0, 0.0, 0.0]'))
case("toml-position-text", RUN, "trial.toml", "sensors.pelvis.position_m", setup=edit_text(
    TT, 'position_m = [-0.1, 0.0, 0.05]', 'position_m = ["a", 0, 0]'))
case("toml-position-mm", RUN, "trial.toml", "sensors.pelvis.position_m", "not mm", setup=edit_text(
    TT, 'position_m = [-0.1, 0.0, 0.05]', 'position_m = [-100.0, 0.0, 50.0]'))
case("toml-not-utf8", RUN, "trial.toml", "not UTF-8", setup=lambda ws: (ws / TT).write_bytes(
    (ws / TT).read_bytes().replace(b'"walk"', b'"w\xe9lk"')))
case("toml-syntax", RUN, "trial.toml", "syntax", setup=append_text(TT, "\nthis is = = not toml\n"))
case("toml-reference-not-table", ["simulate", T, "--force"], "trial.toml", "reference", setup=edit_text(
    TT, '[reference]\nfile = "reference.csv"\n', ''))
case("toml-missing", RUN, "trial.toml", "not found", setup=lambda ws: (ws / TT).unlink())

# ---- 4. CSV contents: encodings, cells, shape, values, units, dead sensors, lengths
P = "trial/pelvis.csv"
D = "trial/distances.csv"
case("csv-not-utf8", RUN, "pelvis.csv", "(row 5)", "is not a number", setup=lambda ws: (ws / P).write_bytes(
    b"\n".join(ln if i != 4 else ln + b"\xff" for i, ln in enumerate((ws / P).read_bytes().split(b"\n")))))
for column, value in (("acc_x", "abc"), ("gyr_y", "inf"), ("acc_z", "1e300"), ("gyr_z", "1e300"), ("acc_y", "true"),
                      ("quat_w", "-inf"), ("time_s", "nan"), ("acc_x", "0x10"), ("gyr_x", "1.5.2")):
    case(f"csv-{column}-{value}", RUN, "pelvis.csv", f"{column} (row 5)", setup=set_cell(P, 5, column, value))
case("csv-time-huge", RUN, "pelvis.csv", "time_s", setup=set_cell(P, 20, "time_s", "1e300"))
case("csv-dropped-cell", RUN, "pelvis.csv", "row 7", "values", setup=edit_rows(
    P, lambda ls: ls[:6] + [ls[6].rsplit(",", 1)[0]] + ls[7:]))
case("csv-extra-cell", RUN, "pelvis.csv", "row 7", "values", setup=edit_rows(
    P, lambda ls: ls[:6] + [ls[6] + ",1"] + ls[7:]))
# a blank line inside a CSV is skipped by the reader (its rows are read as written): no refusal case
case("csv-comment", RUN, "pelvis.csv", "row 4", "not a rectangular numeric table",
     setup=edit_rows(P, lambda ls: ls[:3] + ["# note"] + ls[3:]))
case("csv-duplicate-column", RUN, "pelvis.csv", "header (column 3)", "appears twice", setup=edit_rows(
    P, lambda ls: [ls[0].replace("acc_y", "acc_x")] + ls[1:]))
case("csv-empty-file", RUN, "pelvis.csv", "header", setup=write_text(P, ""))
case("csv-header-only", RUN, "pelvis.csv", "no data rows", setup=edit_rows(P, lambda ls: ls[:1]))
case("csv-missing-column", RUN, "pelvis.csv", "gyr_z", "column missing", setup=edit_rows(
    P, lambda ls: [",".join(c for i, c in enumerate(r.split(",")) if i != ls[0].split(",").index("gyr_z"))
                   for r in ls]))
POINT_XYZ = tuple(f"{p}_{a}" for p in ("mid_pelvis", "left_hip", "left_knee", "left_ankle", "right_hip",
                                        "right_knee", "right_ankle") for a in "xyz")
case("estimate-shifted-in-time", EVAL, "est.csv", "time_s (row 2)", "same clock", setup=map_column(
    "est.csv", ("time_s",), lambda v: v + 5.0))
case("reference-in-mm", EVAL, "reference.csv", "left_hip_*, left_knee_*", "millimetres", setup=map_column(
    "trial/reference.csv", POINT_XYZ, lambda v: v * 1000.0))
case("csv-dead-sensor", RUN, "left_shank.csv", "gyr_x, gyr_y, gyr_z", "constant", setup=map_column(
    "trial/left_shank.csv", ("gyr_x", "gyr_y", "gyr_z"), lambda v: np.zeros_like(v) + 0.01))
case("csv-dead-acc", RUN, "right_shank.csv", "acc_x, acc_y, acc_z", "constant", setup=map_column(
    "trial/right_shank.csv", ("acc_x", "acc_y", "acc_z"), lambda v: np.zeros_like(v) + [0.0, 0.0, 9.81]))
case("csv-gyro-deg-s", RUN, "pelvis.csv", "gyr_x, gyr_y, gyr_z", "deg/s", setup=map_column(
    P, ("gyr_x", "gyr_y", "gyr_z"), lambda v: v * 57.3 + [40.0, 0, 0]))
case("csv-acc-in-g", RUN, "pelvis.csv", "acc_x, acc_y, acc_z", "in g", setup=map_column(
    P, ("acc_x", "acc_y", "acc_z"), lambda v: v / 9.81))
case("csv-quat-not-unit", RUN, "pelvis.csv", "quat_w..quat_z (row 9)", "norm", setup=set_cell(P, 9, "quat_w", "3"))
case("csv-nan-burst", RUN, "pelvis.csv", "acc (rows", "NaN", setup=map_column(
    P, ("acc_x",), lambda v: np.where((np.arange(len(v)) > 10)[:, None] & (np.arange(len(v)) < 20)[:, None],
                                      np.nan, v)))
case("csv-time-irregular", RUN, "pelvis.csv", "time_s (row 12)", setup=set_cell(P, 12, "time_s", "0.1075"))
case("csv-one-sample", RUN, "rows", "1 sample", "at least 10", setup=keep_rows(1))
case("csv-five-samples", RUN, "rows", "5 samples", "at least 10", setup=keep_rows(5))
case("csv-sensor-rows-differ", RUN, "left_shank.csv", "rows", setup=edit_rows(
    "trial/left_shank.csv", lambda ls: ls[:-3]))
case("dist-all-zero", RUN, "distances.csv", "pelvis_left_ankle_m", "every distance is 0", setup=map_column(
    D, ("pelvis_left_ankle_m", "pelvis_right_ankle_m"), np.zeros_like))
case("dist-constant", RUN, "distances.csv", "pelvis_left_ankle_m", "constant", setup=map_column(
    D, ("pelvis_left_ankle_m",), lambda v: np.zeros_like(v) + 0.9))
case("dist-millimetres", RUN, "distances.csv", "pelvis_left_ankle_m", "millimetres", setup=map_column(
    D, ("pelvis_left_ankle_m", "pelvis_right_ankle_m"), lambda v: v * 1000))
case("dist-centimetres", RUN, "distances.csv", "pelvis_left_ankle_m", "centimetres", setup=map_column(
    D, ("pelvis_left_ankle_m", "pelvis_right_ankle_m"), lambda v: v * 100))
case("dist-5m", RUN, "distances.csv", "pelvis_right_ankle_m", "reaches at most", setup=map_column(
    D, ("pelvis_right_ankle_m",), lambda v: v + 4.2))
case("dist-all-missing", RUN, "distances.csv", "no measured distance", setup=map_column(
    D, ("pelvis_left_ankle_m", "pelvis_right_ankle_m"), lambda v: v * np.nan))
case("dist-huge", RUN, "distances.csv", "pelvis_left_ankle_m (row 4)", setup=set_cell(D, 4, "pelvis_left_ankle_m",
                                                                                    "1e300"))
case("dist-negative", RUN, "distances.csv", "pelvis_right_ankle_m (row 6)", "negative", setup=set_cell(
    D, 6, "pelvis_right_ankle_m", "-0.5"))
case("dist-text", RUN, "distances.csv", "pelvis_left_ankle_m (row 3)", setup=set_cell(
    D, 3, "pelvis_left_ankle_m", "far"))
case("dist-evaluate-mm", EVAL, "distances.csv", "millimetres", setup=map_column(
    D, ("pelvis_left_ankle_m", "pelvis_right_ankle_m"), lambda v: v * 1000))
R = "trial/reference.csv"
case("ref-huge-point", SIM_OUT, "reference.csv", "left_knee_z (row 5)", setup=set_cell(R, 5, "left_knee_z", "1e300"))
case("ref-missing-point", SIM_OUT, "reference.csv", "row 5", "missing joint position", setup=set_cell(
    R, 5, "left_knee_z", ""))
case("ref-flag-half", SIM_OUT, "reference.csv", "left_foot_stationary", "0 or 1", setup=set_cell(
    R, 5, "left_foot_stationary", "0.5"))
case("ref-not-utf8", SIM_OUT, "reference.csv", "not a rectangular numeric table", setup=lambda ws: (ws / R).write_bytes(
    (ws / R).read_bytes() + b"\x80\n"))
case("ref-quat", SIM_OUT, "reference.csv", "pelvis_quat_w..z (row 7)", setup=set_cell(R, 7, "pelvis_quat_w", "5"))
case("estimate-text-cell", EVAL, "est.csv", "left_hip_x (row 4)", setup=set_cell("est.csv", 4, "left_hip_x", "x"))
case("estimate-short", EVAL, "est.csv", "rows", setup=edit_rows("est.csv", lambda ls: ls[:-2]))
case("estimate-time-backwards", ["export", E, "-o", "{ws}/w.mot"], "est.csv", "time_s (row 3)", setup=set_cell(
    "est.csv", 3, "time_s", "-1"))
case("estimate-nan-plot", ["plot", E, "-o", "{ws}/a.png"], "est.csv", "pelvis_quat_w..z (row 6)", "norm nan",
     setup=set_cell(
    "est.csv", 6, "pelvis_quat_x", "nan"))
case("estimate-not-utf8-view", ["view", E, "--model", M, "--html", "{ws}/p.html"], "est.csv", "not UTF-8",
     setup=lambda ws: (ws / "est.csv").write_bytes(b"\xfe\xff" + (ws / "est.csv").read_bytes()))

# ---- 5. URDF plausibility (a loaded model is held to calibration's limits)
BAD = [*RUN[:-2], "--model", "{ws}/bad.urdf", "-o", "{ws}/new.csv"]
for id_, old, new, expect in (
        ("thigh-10m", LEFT_THIGH, 'xyz="0.0 0.0 -10.0"', "left thigh length"),
        ("thigh-zero", LEFT_THIGH, 'xyz="0.0 0.0 0.0"', "left thigh length"),
        ("shank-negative", LEFT_SHANK, 'xyz="0.0 0.0 0.42714205186020293"', "left_ankle position"),
        ("shank-mm", LEFT_SHANK, 'xyz="0.0 0.0 -427.1"', "left shank length"),
        ("knee-limits-inverted", LEFT_KNEE_LIMIT, 'lower="2.792526803190927" upper="0.0"',
         "left_knee_flexion limit"),
        ("knee-limits-degrees", LEFT_KNEE_LIMIT, 'lower="0.0" upper="160.0"', "left_knee_flexion limit upper"),
        ("knee-lower-hyperextended", LEFT_KNEE_LIMIT, 'lower="-1.5" upper="2.79"', "left_knee_flexion limit lower"),
        ("thigh-asymmetric", LEFT_THIGH, 'xyz="0.0 0.0 -0.62"', "left/right thigh length"),
        ("sensor-offset-3m", 'xyz="-0.1 0.0 0.05"', 'xyz="-3.0 0.0 0.05"', "pelvis_imu position"),
        ("thigh-nan", LEFT_THIGH, 'xyz="0.0 0.0 nan"', "bad.urdf"),
        ("not-xml", "<robot", "robot", "bad.urdf"),
        ("missing-joint", 'name="left_knee_flexion"', 'name="left_knee_flex"', "left_knee_flexion")):
    case(f"urdf-{id_}", BAD, "bad.urdf", expect, setup=model_variant(old, new))
case("urdf-hips-swapped", BAD, "bad.urdf", "left_hip position", setup=write_text(
    "bad.urdf", TEMPLATE.replace("0.0 0.087325 0.0", "@").replace("0.0 -0.087325 0.0", "0.0 0.087325 0.0")
    .replace("@", "0.0 -0.087325 0.0")))
case("urdf-pelvis-2m", BAD, "bad.urdf", "pelvis width", setup=write_text(
    "bad.urdf", TEMPLATE.replace("0.087325", "1.0")))
case("urdf-not-utf8", BAD, "bad.urdf", setup=lambda ws: (ws / "bad.urdf").write_bytes(
    TEMPLATE.encode().replace(b"lower_body", b"lower_b\xffody", 1)))
case("urdf-missing", BAD, "bad.urdf", "not found")
case("urdf-synth", ["synth", "walk", "--model", "{ws}/bad.urdf", "--duration", "3", "-o", "{ws}/s"], "bad.urdf",
     "left thigh length", setup=model_variant(LEFT_THIGH, 'xyz="0.0 0.0 -10.0"'))
case("urdf-trial-model", RUN, "subject.urdf", "left_knee_flexion limit", setup=write_text(
    "trial/subject.urdf", TEMPLATE.replace(LEFT_KNEE_LIMIT, 'lower="1.0" upper="0.5"')))

# ---- 6. subject TOML (calibrate --subject)
CAL = ["calibrate", "--subject", "{ws}/s.toml", "-o", "{ws}/n.urdf"]
for id_, text, expect in (
        ("height-bool", 'height_m = true\nsex = "male"\n', "height_m"),
        ("height-string", 'height_m = "1.75"\nsex = "male"\n', "height_m"),
        ("height-nan", 'height_m = nan\nsex = "male"\n', "height_m"),
        ("unknown-key", 'heigth_m = 1.75\nsex = "male"\n', "heigth_m"),
        ("sex-number", 'height_m = 1.75\nsex = 1\n', "sex"),
        ("thigh-mm", 'height_m = 1.75\nsex = "male"\nthigh_m = 450\n', "thigh"),
        ("sensor-unknown", 'height_m = 1.75\nsex = "male"\n[sensor_position_m]\npelvic = [0, 0, 0]\n',
         "sensor_position_m.pelvic"),
        ("sensor-bool", 'height_m = 1.75\nsex = "male"\n[sensor_position_m]\npelvis = [true, 0, 0]\n',
         "sensor_position_m.pelvis"),
        ("sensor-not-table", 'height_m = 1.75\nsex = "male"\nsensor_position_m = 3\n', "sensor_position_m"),
        ("name-table", 'height_m = 1.75\nsex = "male"\n[name]\nx = 1\n', "name")):
    case(f"subject-{id_}", CAL, "s.toml", expect, setup=write_text("s.toml", text))
case("subject-not-utf8", CAL, "s.toml", "not UTF-8", setup=write_bytes("s.toml", b'name = "J\xf6rg"\n'))
for option in (["--height", "1.60"], ["--thigh", "0.3"], ["--name", "X"], ["--pelvis-imu=0,0,0.1"]):
    case(f"subject-with-{option[0].split('=')[0][2:]}", CAL + option, option[0].split("=")[0], "--subject",
         setup=write_text("s.toml", 'height_m = 1.75\nsex = "male"\n'))
case("subject-missing", CAL, "s.toml", "not found")

# ---- 7. experiment TOML (sweep)
SW = ["sweep", "{ws}/e.toml", "-o", "{ws}/res", "--no-progress"]
TRIAL_TABLE = '\n[[trials]]\nmovement = "walk"\nduration_s = 3.0\n'
for id_, text, expect in (
        ("unknown-key", 'algorithm = ["ckf-3imu"]' + TRIAL_TABLE, "algorithm"),
        ("sigma-bool", 'sigma_dist_m = [true]' + TRIAL_TABLE, "sigma_dist_m[0]"),
        ("sigma-nan", 'sigma_dist_m = [nan]' + TRIAL_TABLE, "sigma_dist_m[0]"),
        ("seed-float", 'seeds = [1.5]' + TRIAL_TABLE, "seeds[0]"),
        ("trial-unknown-key", TRIAL_TABLE + 'sed = 1\n', "trials[0].sed"),
        ("settings-unknown", '[settings]\nfoo = 1\n' + TRIAL_TABLE, "settings.foo"),
        ("no-trials", 'seeds = [0]\n', "trials"),
        ("duration-bool", TRIAL_TABLE.replace("3.0", "true"), "trials[0].duration_s"),
        ("duration-too-short", TRIAL_TABLE.replace("3.0", "0.05"), "trials[0].duration_s"),
        ("duration-too-long", TRIAL_TABLE.replace("3.0", "1e9"), "trials[0].duration_s"),
        ("sigma-mm", 'sigma_dist_m = [20.0]' + TRIAL_TABLE, "sigma_dist_m[0]"),
        ("movement-without-group", TRIAL_TABLE.replace('"walk"', '"turn-180"'), "trials[0].group")):
    case(f"experiment-{id_}", SW, "e.toml", expect, setup=write_text("e.toml", text))
case("experiment-not-utf8", SW, "e.toml", "not UTF-8", setup=write_bytes("e.toml", b'name = "\xc3("\n'))

# ---- 8. IMU import maps
IMP = ["import-imu", "{ws}/imu/a.csv", "{ws}/imu/b.csv", "{ws}/imu/c.csv", "--columns", "{ws}/imu/cm.toml",
       "--map", "pelvis=a,left_shank=b,right_shank=c", "-o", "{ws}/ii"]
COLS = ('[time]\ncolumn = "t"\n[acc]\ncolumns = ["ax", "ay", "az"]\nunit = "m/s^2"\n'
        '[gyr]\ncolumns = ["gx", "gy", "gz"]\nunit = "rad/s"\n')
for id_, text, expect in (
        ("unknown-key", COLS + 'delimeter = ","\n', "delimeter"),
        ("unknown-table-key", COLS.replace('[time]\n', '[time]\nunits = "s"\n'), "time.units"),
        ("header-line-bool", 'header_line = true\n' + COLS, "header_line"),
        ("rate-string", 'rate_hz = "100"\n' + COLS, "rate_hz"),
        ("unit-list", COLS.replace('unit = "m/s^2"', 'unit = ["g"]'), "acc.unit"),
        ("scale-bool", COLS.replace('column = "t"', 'column = "t"\nunit = "ticks"\nscale = true'), "time.scale"),
        ("column-number", COLS.replace('column = "t"', 'column = 1'), "time.column"),
        ("rate-not-the-files", 'rate_hz = 50.0\n' + COLS, "rate_hz")):
    case(f"column-map-{id_}", IMP, "cm.toml", expect, setup=write_text("imu/cm.toml", text))
case("column-map-time-unit-wrong", IMP, "a.csv", "time", "unit right", setup=write_text(
    "imu/cm.toml", COLS.replace('column = "t"', 'column = "t"\nunit = "ms"')))
MAPT = ["import-imu", "{ws}/imu/a.csv", "{ws}/imu/b.csv", "{ws}/imu/c.csv", "--columns", "{ws}/imu/cols.toml",
        "--map", "{ws}/imu/m.toml", "-o", "{ws}/ii"]
case("map-unknown-segment", MAPT, "m.toml", "pelvic", setup=write_text(
    "imu/m.toml", 'pelvic = "a"\nleft_shank = "b"\nright_shank = "c"\n'))
case("map-bool", MAPT, "m.toml", "pelvis", setup=write_text(
    "imu/m.toml", 'pelvis = true\nleft_shank = "b"\nright_shank = "c"\n'))
case("map-not-utf8", MAPT, "m.toml", "not UTF-8", setup=write_bytes("imu/m.toml", b'pelvis = "\xff"\n'))
case("map-key-beside-table", MAPT, "m.toml", "comment", setup=write_text(
    "imu/m.toml", 'comment = "x"\n[map]\npelvis = "a"\nleft_shank = "b"\nright_shank = "c"\n'))
case("map-empty-id", MAPT, "m.toml", "empty sensor ID", setup=write_text(
    "imu/m.toml", 'pelvis = ""\nleft_shank = "b"\nright_shank = "c"\n'))

# ---- 9. C3D recordings
case("c3d-truncated", ["import-c3d", "{ws}/half.c3d", "-o", "{ws}/c"], "half.c3d", "frames", "1206")
case("c3d-truncated-calibrate", ["calibrate", "--from-c3d", "{ws}/half.c3d", "-o", "{ws}/n.urdf"], "half.c3d",
     "frames", "header declares 1206")
case("c3d-not-c3d", ["import-c3d", "{ws}/notc3d.c3d", "-o", "{ws}/c"], "notc3d.c3d", "file")
case("c3d-missing", ["import-c3d", "{ws}/gone.c3d", "-o", "{ws}/c"], "gone.c3d", "not found")
case("c3d-no-markers", ["import-c3d", "{ws}/rec.c3d", "-o", "{ws}/c"], "rec.c3d", "POINT:LABELS")


# the chunked causal path (`run --causal`) reads trials its own way: every refusal of `run` holds there too
CASES += [Case(f"{c.id}-causal", RUN + ["--causal"], c.expect, c.setup) for c in list(CASES) if c.argv is RUN]


def test_enough_cases_over_every_command():
    assert len(CASES) >= 120
    assert len({c.id for c in CASES}) == len(CASES)
    commands = {c.argv[0] for c in CASES}
    assert commands >= {"run", "evaluate", "calibrate", "import-c3d", "import-imu", "synth", "simulate", "export",
                        "plot", "view", "demo", "report", "sweep"}


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_refused_and_nothing_changed(c: Case, workspace, tmp_path, capsys):
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    c.setup(ws)
    before = snapshot(tmp_path)
    argv = [a.replace("{ws}", str(ws)) for a in c.argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses bad option values itself, also with exit code 2
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    for text in c.expect:
        assert text in err, (text, err)
    assert snapshot(tmp_path) == before


# --------------------------------------------------------------------------- nothing lost: writes
def test_disk_full_keeps_the_previous_output(workspace, tmp_path):
    """A write that fails half-way (file size limit, as on a full disk) leaves the old file and no partial one."""
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws)
    run = (f"sys.exit(main(['run', {str(ws / 'trial')!r}, '--algorithm', 'ckf-3imu', '--causal', '--no-progress', "
           f"'-o', {str(ws / 'est.csv')!r}, '--force']))\n")
    # once without the limit, so numba's compiled cache exists and the limited run writes only the estimate
    warm = subprocess.run([sys.executable, "-P", "-c", "import sys\nfrom ckf_pin.cli import main\n" + run],
                          capture_output=True, text=True, timeout=600)
    assert warm.returncode == 0, warm.stderr
    before = snapshot(tmp_path)
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
            "from ckf_pin.cli import main\n" + run)
    proc = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "est.csv" in proc.stderr and "could not be written" in proc.stderr and "unchanged" in proc.stderr
    assert snapshot(tmp_path) == before
    assert signal.SIGXFSZ  # the limit above is POSIX's


def test_sigterm_during_a_write_leaves_the_previous_output_and_no_partial_file(workspace, tmp_path):
    """SIGTERM (a job scheduler, `kill`) unwinds like Ctrl-C: exit 143, the old estimate intact, no temporary file.
    The signal is sent from inside the writer, after its first rows, so it lands mid-write every time."""
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws)
    before = snapshot(tmp_path)
    code = ("import os, signal, sys\n"
            "from ckf_pin import tableio\n"
            "original = tableio.TableWriter.write\n"
            "def write(self, columns):\n"
            "    original(self, columns)\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n"
            "tableio.TableWriter.write = write\n"
            "from ckf_pin.cli import main\n"
            f"sys.exit(main(['run', {str(ws / 'trial')!r}, '--algorithm', 'ckf-3imu', '--causal', '--no-progress', "
            f"'-o', {str(ws / 'est.csv')!r}, '--force']))\n")
    proc = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 143, proc.stderr
    assert "terminated" in proc.stderr and "Traceback" not in proc.stderr
    assert snapshot(tmp_path) == before


def test_simulate_in_place_keeps_a_relative_model_valid(workspace, tmp_path, capsys):
    """`[subject] model = "../models/subject.urdf"` stays as written, the reference is not rewritten."""
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws)
    trial = ws / "trial"
    for f in ("pelvis.csv", "left_shank.csv", "right_shank.csv", "distances.csv", "subject.urdf"):
        (trial / f).unlink()
    toml = (trial / "trial.toml").read_text()
    toml = toml[:toml.index("[sensors.pelvis]")] + toml[toml.index("[reference]"):]
    (trial / "trial.toml").write_text(toml.replace('model = "subject.urdf"', 'model = "../models/subject.urdf"'))
    reference = snapshot(trial)["reference.csv"]
    assert main(["simulate", str(trial), "--seed", "2"]) == 0
    assert "kept [subject] model = '../models/subject.urdf'" in capsys.readouterr().out
    assert 'model = "../models/subject.urdf"' in (trial / "trial.toml").read_text()
    assert snapshot(trial)["reference.csv"] == reference
    assert read_trial(trial).model_path == (ws / "models" / "subject.urdf").resolve()
    assert main(["run", str(trial), "--algorithm", "ckf-3imu", "--causal", "--no-progress",
                 "-o", str(ws / "e2.csv")]) == 0
    # elsewhere: the model is copied beside the new trial
    assert main(["simulate", str(trial), "--seed", "3", "-o", str(ws / "copy")]) == 0
    assert "copied the model" in capsys.readouterr().out
    assert (ws / "copy" / "subject.urdf").read_bytes() == (ws / "models" / "subject.urdf").read_bytes()
    assert read_trial(ws / "copy").model_path == (ws / "copy" / "subject.urdf").resolve()


def test_force_replaces_and_leaves_no_temporary_files(workspace, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws)
    old = (ws / "est.csv").read_bytes()
    assert main(["run", str(ws / "trial"), "--algorithm", "ckf-3imu", "--no-progress", "-o", str(ws / "est.csv"),
                 "--force"]) == 0
    assert (ws / "est.csv").read_bytes() != old  # smoothed now, not causal
    assert main(["simulate", str(ws / "trial"), "--seed", "5", "--force"]) == 0
    assert main(["synth", "jog", "--model", str(ws / "models" / "subject.urdf"), "--duration", "3", "-o",
                 str(ws / "trial"), "--force"]) == 0
    assert read_trial(ws / "trial", require_sensors=False).movement == "jog"
    leftovers = [p for p in ws.rglob("*") if p.name.startswith(".") and (".tmp" in p.name or "staging" in p.name)]
    assert leftovers == []


# --------------------------------------------------------------------------- property-based: CSV
def _read_trial_or_refuse(directory: Path):
    try:
        return read_trial(directory)
    except InputError as exc:
        assert exc.source and exc.field and exc.problem
        return None


@pytest.fixture(scope="session")
def small_trial(workspace) -> tuple[Path, object]:
    return workspace / "trial", read_trial(workspace / "trial")


CELL_VALUES = st.sampled_from(["", "nan", "NaN", "abc", "inf", "-inf", "1e300", "-1e300", "1e30", "true", "0x1f",
                               "1,2", "--1", "1e", "\"3\"", "1.0.0", " ", "#"])
BAD_BYTES = st.sampled_from([b"x", b"\xff", b"\x00", b";", b'"', b"#", b"\xc3", b"e", b"\n", b","])


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["cell", "byte", "drop", "insert", "truncate", "blank"]),
       file=st.sampled_from(["pelvis.csv", "left_shank.csv", "distances.csv", "reference.csv"]),
       row=st.integers(0, 299), col=st.integers(0, 40), value=CELL_VALUES, byte=BAD_BYTES,
       pos=st.floats(0.0, 1.0))
@example(kind="byte", file="pelvis.csv", row=0, col=0, value="", byte=b"e", pos=0.9140625)  # "0.0388" -> "0e0388"
@example(kind="truncate", file="pelvis.csv", row=0, col=0, value="", byte=b"x", pos=0.99999)  # the last cell cut short
def test_mutated_csv_refused_or_read_exactly(small_trial, kind, file, row, col, value, byte, pos):
    source, original = small_trial
    with tempfile.TemporaryDirectory() as tmp:
        trial = Path(tmp) / "trial"
        shutil.copytree(source, trial)
        path = trial / file
        lines = path.read_text().split("\n")
        header = lines[0].split(",")
        r = 1 + row % (len(lines) - 2)
        c = col % len(header)
        missing = None  # (row index, column name) of a cell made missing
        if kind == "cell":
            cells = lines[r].split(",")
            cells[c] = value
            lines[r] = ",".join(cells)
            if value.strip().lower() in ("", "nan"):
                missing = (r - 1, header[c])
            data = "\n".join(lines).encode()
        elif kind == "drop":
            cells = lines[r].split(",")
            del cells[c]
            lines[r] = ",".join(cells)
            data = "\n".join(lines).encode()
        elif kind == "insert":
            cells = lines[r].split(",")
            cells.insert(c, value or "1")
            lines[r] = ",".join(cells)
            data = "\n".join(lines).encode()
        elif kind == "blank":
            data = "\n".join(lines[:r] + [""] + lines[r:]).encode()
        else:
            raw = path.read_bytes()
            k = int(pos * (len(raw) - 1))
            if kind == "truncate":
                k = max(k, 1)
                data = raw[:k]
                if raw[k - 1:k] in (b"\n", b""):
                    k -= 1  # cut at a row boundary: the result is a valid, shorter file
                    data = raw[:k + 1]
            else:
                data = raw[:k] + byte + raw[k + 1:]
        path.write_bytes(data)
        got = _read_trial_or_refuse(trial)
        control = None
        if got is not None and kind in ("byte", "truncate"):  # the cell at the byte or the cut
            control = _number_written(data, k if kind == "byte" else len(data) - 1)
        if control is not None:  # another number ("0.0388" -> "0e0388", cut to "0.03"): read as written
            path.write_bytes(control)
            original = _read_trial_or_refuse(trial)
            assert original is not None, "the mutated file was read but the same number written plainly is refused"
    if got is None:
        return
    if kind == "truncate":  # a shorter but well-formed table: must be refused unless it lost nothing
        assert got.n_samples == original.n_samples
    _assert_same_trial(got, original, missing)


def _number_written(data: bytes, k: int) -> bytes | None:
    """If byte k of a CSV now lies in a cell that still reads as a (different) number, the file with that
    number written plainly (``repr(float)``); else None."""
    a = k
    while a > 0 and data[a - 1:a] not in (b",", b"\n", b"\r"):
        a -= 1
    b = k
    while b < len(data) and data[b:b + 1] not in (b",", b"\n", b"\r"):
        b += 1
    try:
        value = float(data[a:b].decode())
    except (UnicodeDecodeError, ValueError):
        return None
    return data[:a] + repr(value).encode() + data[b:]


def _assert_same_trial(got, original, missing) -> None:
    """Equal to what was written, except an interpolated missing IMU cell (documented gap filling)."""
    assert got.n_samples == original.n_samples
    np.testing.assert_array_equal(got.time_s, original.time_s)
    for name, rec in original.sensors.items():
        g = got.sensors[name]
        for attr in ("acc", "gyr", "mag", "quat_wxyz"):
            a, b = getattr(g, attr), getattr(rec, attr)
            if missing is not None:  # the one cell made missing: interpolated (acc, gyr, quat) or NaN (mag)
                a, b = np.delete(a, missing[0], axis=0), np.delete(b, missing[0], axis=0)
            np.testing.assert_array_equal(a, b)
    if missing is not None and original.distances_m is not None:
        same = np.isnan(got.distances_m) == np.isnan(original.distances_m)
        np.testing.assert_array_equal(np.nan_to_num(got.distances_m, nan=-1)[same],
                                      np.nan_to_num(original.distances_m, nan=-1)[same])
    else:
        np.testing.assert_array_equal(np.nan_to_num(got.distances_m, nan=-1), np.nan_to_num(original.distances_m,
                                                                                             nan=-1))
    np.testing.assert_array_equal(got.reference.points_world, original.reference.points_world)
    np.testing.assert_array_equal(got.reference.rotations_world, original.reference.rotations_world)


# --------------------------------------------------------------------------- property-based: TOML
TOML_VALUES = st.sampled_from(["true", "false", "nan", "inf", "-inf", "1e300", "-1", "0", '"text"', "[]", "[1, 2]",
                               "{ a = 1 }", "1979-05-27", '""', "[true, 0, 0, 0]", "100"])


@settings(max_examples=50, deadline=None)
@given(line=st.integers(0, 60), value=TOML_VALUES, kind=st.sampled_from(["value", "unknown", "drop", "byte"]),
       pos=st.floats(0.0, 1.0), byte=st.sampled_from([b"\xff", b"\x80", b"=", b"[", b"\x00", b"\"", b"x"]))
@example(line=52, value="0", kind="value", pos=0.0, byte=b"\xff")  # distances.sigma_m = 0 (CI, session 3)
def test_mutated_trial_toml_refused_or_read_exactly(small_trial, line, value, kind, pos, byte):
    source, original = small_trial
    with tempfile.TemporaryDirectory() as tmp:
        trial = Path(tmp) / "trial"
        shutil.copytree(source, trial)
        path = trial / "trial.toml"
        lines = path.read_text().split("\n")
        k = line % len(lines)
        if kind == "value" and " = " in lines[k]:
            lines[k] = lines[k].split(" = ")[0] + " = " + value
        elif kind == "unknown":
            lines.insert(k + 1, f"extra_{k} = {value}")
        elif kind == "drop":
            del lines[k]
        data = "\n".join(lines).encode()
        if kind == "byte":
            i = int(pos * (len(data) - 1))
            data = data[:i] + byte + data[i + 1:]
        path.write_bytes(data)
        got = _read_trial_or_refuse(trial)
        model_there = trial.resolve() / original.model_path.relative_to(source.resolve())
    if got is None:
        return
    assert got.sampling_rate_hz == original.sampling_rate_hz
    if kind == "drop":  # an optional key dropped: its default
        assert got.name in (original.name, "trial") and got.movement in (original.movement, "")
    else:  # what the mutated file says (a byte may land inside the name's string: "walk=seed0" is a name)
        written = tomllib.loads(data.decode())
        assert (got.name, got.movement) == (written.get("name", "trial"), written.get("movement", ""))
    assert got.model_path == model_there or got.model_path is None
    # the noise sigma is what the mutated file says (0 is an ideal, noise-free sensor, e.g. a simulation's)
    said_sigma = tomllib.loads(data.decode()).get("distances", {}).get("sigma_m")
    assert got.distance_sigma_m == (None if said_sigma is None else float(said_sigma))
    for name, rec in original.sensors.items():
        g = got.sensors[name]
        for attr in ("segment_from_sensor", "position_m"):
            a, b = getattr(g, attr), getattr(rec, attr)
            assert (a is None) or (b is not None and np.allclose(a, b, atol=1e-12))
    _assert_same_trial(got, original, None) if got.distances_m is not None else None


@settings(max_examples=50, deadline=None)
@given(key=st.sampled_from(["height_m", "sex", "thigh_m", "name", "left_shank_m", "sensor_position_m", "extra"]),
       value=TOML_VALUES)
def test_mutated_subject_toml_refused_or_read_exactly(key, value):
    from ckf_pin.calibration import dimensions_from_toml

    base = {"height_m": "1.75", "sex": '"male"', "name": '"S01"'}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.toml"
        path.write_text('height_m = 1.75\nsex = "male"\nname = "S01"\n')
        original = dimensions_from_toml(path)
        fields = dict(base)
        fields[key] = value
        path.write_text("".join(f"{k} = {v}\n" for k, v in fields.items()))
        try:
            got = dimensions_from_toml(path)
        except InputError as exc:
            assert str(path) in str(exc) and exc.field
            return
    # accepted: the value must have been a plausible one of the right type, and it is used as written
    if key in ("thigh_m", "left_shank_m"):
        written = float(value)
        assert isinstance(eval(value), int | float) and not isinstance(eval(value), bool)  # noqa: S307
        assert written in got.thigh_m.values() or written in got.shank_m.values()
    else:
        def key_fields(d):
            return d.pelvis_width_m, d.thigh_m, d.shank_m, d.stature_m, d.sex
        assert key_fields(got) == key_fields(original)
        assert {k: list(v) for k, v in got.sensor_position_m.items()} == {
            k: list(v) for k, v in original.sensor_position_m.items()}
        assert got.name == (value.strip('"') if key == "name" else original.name)
    assert math.isfinite(got.pelvis_width_m)
