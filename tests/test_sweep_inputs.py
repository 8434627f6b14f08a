"""Sweeps refuse bad input with exit 2 (file, field, expectation) and survive broken or shared directories."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ckf_pin.examples import example_path

from ckf_pin.cli import main
from ckf_pin.errors import InputError
from ckf_pin.sweep import LOCK_FILE, load_results, read_experiment, run_sweep

TINY = """
name = "tiny"
algorithms = ["ckf-3imu"]
seeds = [0, 1]
[[trials]]
movement = "jog"
duration_s = 3
"""
CKF_PIN = str(Path(sys.executable).with_name("ckf-pin"))


def _write(tmp_path: Path, text: str, name: str = "e.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def _refused(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, (needle, err)
    assert "Traceback" not in err
    return err


# --------------------------------------------------------------------------- the command line
@pytest.mark.parametrize("jobs", ["0", "-2", "-8"])
def test_sweep_refuses_zero_and_negative_jobs(tmp_path, capsys, jobs):
    exp = _write(tmp_path, TINY)
    out = tmp_path / "res"
    _refused(capsys, ["sweep", str(exp), "-o", str(out), "-j", jobs], "command line: --jobs:",
             "-1 (all cores)", f"got {jobs}")
    assert not out.exists()
    with pytest.raises(InputError, match="n_jobs"):
        run_sweep(read_experiment(exp), out, n_jobs=int(jobs), progress=False)
    assert not out.exists()


def test_report_refuses_an_empty_directory(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    _refused(capsys, ["report", str(empty), "-o", str(tmp_path / "rep")], f"{empty / 'results.csv'}: file:",
             "run `ckf-pin sweep` first")
    assert not (tmp_path / "rep").exists()


def test_report_refuses_a_sweep_whose_cells_all_failed(tmp_path, capsys):
    trial = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), trial)
    (trial / "subject.urdf").write_text("<robot name='x'><link name='pelvis'/></robot>")
    exp = _write(tmp_path, f'algorithms = ["ckf-3imu"]\nseeds = [0]\n[[trials]]\ndir = "{trial}"\n')
    out = tmp_path / "res"
    assert run_sweep(read_experiment(exp), out, n_jobs=1, progress=False)["failed"] == 1
    _refused(capsys, ["report", str(out), "-o", str(tmp_path / "rep")], f"{out / 'cells'}: ok:",
             "1 failed", "lacks required", "expected at least one finished cell")
    assert not (tmp_path / "rep").exists()


# --------------------------------------------------------------------------- broken and shared directories
def test_a_corrupt_cell_is_recomputed_with_a_warning(tmp_path, capsys):
    exp = read_experiment(_write(tmp_path, TINY))
    out = tmp_path / "res"
    assert run_sweep(exp, out, n_jobs=1, progress=False)["ran"] == 2
    results, _ = load_results(out)
    good = results[0]
    path = out / "cells" / f"{good['key']}.json"
    text = path.read_text()
    path.write_text(text[: len(text) // 2])  # a truncated write
    # the report names the broken file rather than crashing or leaving the cell out
    _refused(capsys, ["report", str(out), "-o", str(tmp_path / "rep")], f"{path}: json:", "corrupt cell result")
    assert not (tmp_path / "rep").exists()
    with pytest.warns(UserWarning, match=f"{path.name}: corrupt cell result"):
        stats = run_sweep(exp, out, n_jobs=1, progress=False)
    assert stats["ran"] == 1 and stats["skipped"] == 1 and stats["failed"] == 0
    again = json.loads(path.read_text())
    assert again["ok"] and again["metrics"] == good["metrics"]  # the same numbers, recomputed
    for junk in ("[]", '{"ok": true}', "\xff\xfe"):  # valid JSON of the wrong shape, and not UTF-8
        path.write_bytes(junk.encode("latin-1"))
        with pytest.warns(UserWarning, match="corrupt cell result"):
            assert run_sweep(exp, out, n_jobs=1, progress=False)["ran"] == 1


def test_another_experiment_is_refused_and_the_same_one_resumes(tmp_path, capsys):
    first = _write(tmp_path, TINY, "first.toml")
    second = _write(tmp_path, TINY.replace('name = "tiny"', 'name = "other"').replace("[0, 1]", "[0, 2]"),
                    "second.toml")
    out = tmp_path / "res"
    assert main(["sweep", str(first), "-o", str(out), "--no-progress", "-j", "1"]) == 0
    capsys.readouterr()
    before = _snapshot(out)
    err = _refused(capsys, ["sweep", str(second), "-o", str(out), "--no-progress", "-j", "1"],
                   f"{out / 'experiment.json'}: fingerprint:", "'tiny'", str(first), "'other'", str(second),
                   "another --output directory")
    assert err.count("fingerprint") >= 3  # both fingerprints are named
    assert _snapshot(out) == before
    assert main(["sweep", str(first), "-o", str(out), "--no-progress", "-j", "1"]) == 0
    assert "2 already done, 0 run" in capsys.readouterr().out
    # a directory whose owner is unknown (experiment.json unreadable) is refused too, and left alone
    (out / "experiment.json").write_text('{"name": "tin')
    before = _snapshot(out)
    _refused(capsys, ["sweep", str(first), "-o", str(out), "--no-progress"],
             f"{out / 'experiment.json'}: fingerprint:", "missing or unreadable")
    assert _snapshot(out) == before


def test_a_running_sweep_holds_the_lock_and_a_stale_lock_is_taken_over(tmp_path, capsys):
    exp = _write(tmp_path, TINY.replace("duration_s = 3", "duration_s = 120").replace("[0, 1]", "[0, 1, 2, 3]"))
    out = tmp_path / "res"
    lock = out / LOCK_FILE
    proc = subprocess.Popen([CKF_PIN, "sweep", str(exp), "-o", str(out), "-j", "1", "--no-progress"])
    try:
        deadline = time.time() + 30
        while time.time() < deadline and not lock.is_file():
            time.sleep(0.05)
        assert lock.read_text().strip() == str(proc.pid)
        _refused(capsys, ["sweep", str(exp), "-o", str(out), "--no-progress"], f"{lock}: pid:",
                 f"PID {proc.pid}", "expected no running sweep")
        assert lock.read_text().strip() == str(proc.pid)  # still the running sweep's
        assert proc.poll() is None
    finally:
        proc.kill()
        proc.wait()
    assert lock.read_text().strip() == str(proc.pid)  # left behind by the killed sweep
    with pytest.warns(UserWarning, match=f"stale lock of PID {proc.pid}"):
        stats = run_sweep(read_experiment(exp), out, n_jobs=1, progress=False)
    assert stats["failed"] == 0 and stats["skipped"] + stats["ran"] == 4
    assert not lock.exists()  # released


def _descendants(root: int) -> set[int]:
    """PIDs of the live processes below ``root`` (read from /proc)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, parent in parents.items() if parent in frontier}
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_workers_end_with_a_killed_sweep(tmp_path):
    exp = _write(tmp_path, TINY.replace("duration_s = 3", "duration_s = 300").replace("[0, 1]", "[0, 1, 2, 3]"))
    proc = subprocess.Popen([CKF_PIN, "sweep", str(exp), "-o", str(tmp_path / "res"), "-j", "2", "--no-progress"])
    try:
        deadline = time.time() + 30
        workers: set[int] = set()
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.1)
            children = _descendants(proc.pid)
            workers = {p for p in children if "LokyProcess" in Path(f"/proc/{p}/cmdline").read_text()}
        assert len(workers) == 2, "the sweep did not start two loky workers"
        assert proc.poll() is None
        children = _descendants(proc.pid)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    left = [p for p in children if _alive(p)]
    for pid in left:  # do not leave orphans behind when the test fails
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes of the killed sweep still alive: {left}"


# --------------------------------------------------------------------------- experiment files
BASE = 'seeds = [0]\nalgorithms = ["ckf-3imu"]\n[[trials]]\nmovement = "jog"\nduration_s = 3\n'


@pytest.mark.parametrize(("text", "field", "expected"), [
    (BASE.replace("seeds = [0]", "seeds = [1.5]"), "seeds[0]", "expected an integer"),
    (BASE.replace("seeds = [0]", "seeds = [1.0]"), "seeds[0]", "expected an integer"),
    (BASE.replace("seeds = [0]", "seeds = [0, 3, 0]"), "seeds", "0 is repeated"),
    (BASE.replace("seeds = [0]", "seeds = [true]"), "seeds[0]", "expected an integer"),
    (BASE.replace("seeds = [0]", "seeds = [-1]"), "seeds[0]", "expected an integer >= 0"),
    (BASE.replace("seeds = [0]", "seeds = []"), "seeds", "non-empty array"),
    (BASE.replace("seeds = [0]", "seeds = 3"), "seeds", "non-empty array"),
    ("sigma_dist_m = [true]\n" + BASE, "sigma_dist_m[0]", "finite number (m)"),
    ("sigma_dist_m = [nan]\n" + BASE, "sigma_dist_m[0]", "finite number (m)"),
    ("sigma_dist_m = [0.1, inf]\n" + BASE, "sigma_dist_m[1]", "finite number (m)"),
    ("sigma_dist_m = [-0.1]\n" + BASE, "sigma_dist_m[0]", ">= 0 (m)"),
    ("sigma_dist_m = [0, 0.0]\n" + BASE, "sigma_dist_m", "0.0 is repeated"),
    ('sigma_dist_m = ["0.1"]\n' + BASE, "sigma_dist_m[0]", "finite number (m)"),
    (BASE.replace('["ckf-3imu"]', '"ckf-3imu"'), "algorithms", "non-empty array"),
    (BASE.replace('["ckf-3imu"]', '["ckf-3imu", "ckf-3imu"]'), "algorithms", "is repeated"),
    ('imu_noise = "mpu9250"\n' + BASE, "imu_noise", "expected one of ['none', 'bmi160']"),
    ("name = 3\n" + BASE, "name", "expected a string"),
    ("sigmas = [0.1]\n" + BASE, "sigmas", "unknown key"),
    (BASE + "durration_s = 3\n", "trials[0].durration_s", "unknown key"),
    (BASE.replace("duration_s = 3", "duration_s = nan"), "trials[0].duration_s", "finite number (s)"),
    (BASE.replace("duration_s = 3", "duration_s = true"), "trials[0].duration_s", "finite number (s)"),
    (BASE.replace("duration_s = 3", "duration_s = 0"), "trials[0].duration_s", "number > 0 (s)"),
    (BASE + "synth_seed = 1.5\n", "trials[0].synth_seed", "expected an integer"),
    (BASE + 'group = "X"\n', "trials[0].group", "expected one of ['D', 'F']"),
    (BASE + '[[trials]]\nmovement = "walk"\nname = "jog"\n', "trials.name", "'jog' is repeated"),
    (BASE.replace('movement = "jog"', 'dir = "example:treadmill_walk"'), "trials[0].duration_s",
     "only for movement recipes"),
    (BASE + "[settings]\npaper = 1\n", "settings.paper", "expected true or false"),
    (BASE + "[settings]\nsigma2_acc = true\n", "settings.sigma2_acc", "finite number"),
    (BASE + "[settings]\nsigma2_acc = inf\n", "settings.sigma2_acc", "finite number"),
    (BASE + "[settings]\npelvis_height_prior_m2 = 0\n", "settings.pelvis_height_prior_m2", "(0, 1e+08]"),
    (BASE + '[settings]\nsolver = 2\n', "settings.solver", "expected one of 'sckf', 'projection'"),
    (BASE + "[settings]\nsmoothing = true\n", "settings.smoothing", "unknown estimator setting"),
    (BASE + "[settings]\nalgorithm = 'ckf-3imu'\n", "settings.algorithm", "unknown estimator setting"),
    ("trials = 3\n", "trials", "expected one or more [[trials]]"),
])
def test_bad_experiment_values_are_refused(tmp_path, capsys, text, field, expected):
    exp = _write(tmp_path, text)
    out = tmp_path / "res"
    _refused(capsys, ["sweep", str(exp), "-o", str(out)], f"{exp}: {field}: ", expected)
    assert not out.exists()


def test_the_refusals_spare_a_valid_file(tmp_path):
    exp = read_experiment(_write(tmp_path, "sigma_dist_m = [0, 0.05]\n" + BASE + "synth_seed = 2\n"
                                 "[settings]\npaper = true\nsigma2_acc = 50\n"))
    assert exp.seeds == [0] and exp.sigmas == [0.0, 0.05]
    assert exp.trials[0].duration_s == 3.0 and exp.trials[0].synth_seed == 2
    assert exp.settings == {"paper": True, "sigma2_acc": 50.0}
    assert isinstance(exp.settings["sigma2_acc"], float)


def test_a_missing_reference_file_is_named(tmp_path, capsys):
    trial = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), trial)
    (trial / "reference.csv").unlink()
    exp = _write(tmp_path, f'algorithms = ["ckf-3imu"]\nseeds = [0]\n[[trials]]\ndir = "{trial}"\n')
    out = tmp_path / "res"
    _refused(capsys, ["sweep", str(exp), "-o", str(out)], f"{trial / 'trial.toml'}: reference.file:",
             "reference.csv not found")
    assert not out.exists()
