"""``--settings FILE`` of ``ckf-pin run`` and ``ckf-pin batch``: further estimator settings from TOML."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from ckf_pin.examples import example_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.batch import BatchSettings, trial_key
from ckf_pin.cli import main
from ckf_pin.estimator import Estimator, EstimatorSettings
from ckf_pin.settings_file import read_settings_file
from ckf_pin.trial import read_reference, read_trial

OTHER = {"sigma2_acc": 1000.0, "pelvis_height_prior_m2": 1.0, "touchdown_floor": False}
"""CKF-3IMU settings that are neither the causal nor the smoothed defaults."""
OTHER_FILE = "[settings]\nsigma2_acc = 1000.0\npelvis_height_prior_m2 = 1.0\ntouchdown_floor = false\n"
"""They as a settings file."""


@pytest.fixture
def trial_dir(tmp_path):
    return shutil.copytree(example_path("treadmill_walk"), tmp_path / "walk")


def _knee(path):
    _, est = read_reference(path)
    return est.point("left_knee")


def test_run_applies_the_settings_file(trial_dir, tmp_path):
    settings = tmp_path / "s.toml"
    settings.write_text(OTHER_FILE)
    base = ["run", str(trial_dir), "--algorithm", "ckf-3imu", "--no-progress", "-o"]
    assert main([*base, str(tmp_path / "default.csv")]) == 0
    assert main([*base, str(tmp_path / "grid.csv"), "--settings", str(settings)]) == 0
    trial = read_trial(trial_dir)
    api = Estimator(EstimatorSettings(algorithm="ckf-3imu", init="reference", **OTHER)).estimate(
        trial, SubjectModel.from_urdf(trial.model_path))
    grid = _knee(tmp_path / "grid.csv")
    np.testing.assert_allclose(grid, api.pose.point("left_knee"), atol=1e-6)  # the CSV's precision
    assert np.max(np.abs(grid - _knee(tmp_path / "default.csv"))) > 0.01  # the file changed the estimate


def test_causal_run_applies_the_settings_file(trial_dir, tmp_path):
    settings = tmp_path / "s.toml"
    settings.write_text(OTHER_FILE)
    base = ["run", str(trial_dir), "--algorithm", "ckf-3imu", "--causal", "--no-progress", "-o"]
    assert main([*base, str(tmp_path / "default.csv")]) == 0
    assert main([*base, str(tmp_path / "grid.csv"), "--settings", str(settings)]) == 0
    assert np.max(np.abs(_knee(tmp_path / "grid.csv") - _knee(tmp_path / "default.csv"))) > 0.01


@pytest.mark.parametrize(("text", "field", "expected"), [
    ("[settings]\nsigma2_acc = -1\n", "settings.sigma2_acc", "finite number"),
    ("[settings]\nstep_windw_s = 0.1\n", "settings.step_windw_s", "unknown estimator setting"),
    ("[settings]\nalgorithm = 'ckf-3imu'\n", "settings.algorithm", "unknown estimator setting"),
    ("[settings]\ninit = 'standing'\n", "settings.init", "unknown estimator setting"),
    ("sigma2_acc = 1e4\n", "sigma2_acc", "unknown key"),
    ("settings = 3\n", "settings", "expected a table [settings]"),
    ("", "settings", "missing; expected a [settings] table"),
    ("[settings\n", "syntax", "not valid TOML"),
])
def test_bad_settings_files_are_refused(trial_dir, tmp_path, capsys, text, field, expected):
    settings = tmp_path / "s.toml"
    settings.write_text(text)
    with pytest.raises(InputError) as err:
        read_settings_file(settings)
    assert err.value.field == field and expected in err.value.problem
    out = tmp_path / "est.csv"
    assert main(["run", str(trial_dir), "--settings", str(settings), "--no-progress", "-o", str(out)]) == 2
    assert f"{settings}: {field}: " in capsys.readouterr().err
    assert not out.exists()
    assert main(["batch", str(trial_dir), "--settings", str(settings), "--no-progress", "-o",
                 str(tmp_path / "r")]) == 2
    assert f"{settings}: {field}: " in capsys.readouterr().err


def test_a_missing_settings_file_and_one_named_as_the_output(trial_dir, tmp_path, capsys):
    out = tmp_path / "est.csv"
    assert main(["run", str(trial_dir), "--settings", str(tmp_path / "none.toml"), "-o", str(out)]) == 2
    assert "settings file not found" in capsys.readouterr().err
    settings = tmp_path / "s.toml"
    settings.write_text(OTHER_FILE)
    assert main(["run", str(trial_dir), "--settings", str(settings), "-o", str(settings), "--force"]) == 2
    assert settings.read_text() == OTHER_FILE  # an input is never overwritten


def test_batch_applies_the_settings_file_and_keys_on_it(trial_dir, tmp_path, capsys):
    settings = tmp_path / "s.toml"
    settings.write_text(OTHER_FILE)
    further = tuple(sorted(read_settings_file(settings).items()))
    assert trial_key(trial_dir, BatchSettings(further=further), "code") != trial_key(trial_dir, BatchSettings(), "code")
    results = tmp_path / "r"
    args = ["batch", str(trial_dir), "-o", str(results), "-j", "1", "--algorithm", "ckf-3imu", "--no-progress"]
    assert main(args) == 0
    default = _knee(results / "trials" / "walk" / "estimate.csv")
    assert main([*args, "--settings", str(settings)]) == 0
    assert "1 trials: 0 already done, 1 run (0 failed)" in capsys.readouterr().out  # other settings: run again
    assert np.max(np.abs(_knee(results / "trials" / "walk" / "estimate.csv") - default)) > 0.01


def test_batch_refuses_a_settings_file_it_would_write_over(trial_dir, tmp_path, capsys):
    results = tmp_path / "r"
    for inside in (results / "summary.csv", results / "trials" / "walk" / "s.toml"):
        inside.parent.mkdir(parents=True, exist_ok=True)
        inside.write_text(OTHER_FILE)
        assert main(["batch", str(trial_dir), "-o", str(results), "--settings", str(inside), "--no-progress"]) == 2
        assert f"{inside}: --settings: is a file that batch writes" in capsys.readouterr().err
        assert inside.read_text() == OTHER_FILE
    kept = results / "settings.toml"  # beside the results: read, never written
    kept.write_text(OTHER_FILE)
    assert main(["batch", str(trial_dir), "-o", str(results), "-j", "1", "--settings", str(kept), "--no-progress"]) == 0
    assert kept.read_text() == OTHER_FILE
