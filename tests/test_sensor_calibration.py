"""Sensor-to-segment calibration (`ckf-pin calibrate-sensors`, `run --mounts`) on simulated unstated mountings."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from ckf_pin.calibration import dimensions_from_inputs, urdf_string

from ckf_pin import SubjectModel
from ckf_pin.cli import main
from ckf_pin.conventions import SENSORS, quat_wxyz_to_matrix
from ckf_pin.evaluation import angle_metrics
from ckf_pin.movements import synthesize
from ckf_pin.sensor_calibration import (
    Mounts,
    apply_mounts,
    calibrate_mounts,
    read_mounts,
    rotation_angle_deg,
    write_mounts,
)
from ckf_pin.simulate import SimulationSettings, simulate_trial
from ckf_pin.trial import Trial, read_reference, read_trial, write_trial

MISALIGNMENT_DEG = 10.0


@pytest.fixture(scope="module")
def subject(tmp_path_factory) -> tuple[SubjectModel, Path]:
    dims = dimensions_from_inputs(height_m=1.72, sex="female", pelvis_width_m=0.19, left_thigh_m=0.43,
                                  right_thigh_m=0.41, left_shank_m=0.40, right_shank_m=0.42)
    path = tmp_path_factory.mktemp("subject") / "subject.urdf"
    path.write_text(urdf_string(dims))
    return SubjectModel.from_urdf(path), path


@pytest.fixture(scope="module")
def walk_reference(subject) -> Trial:
    """1.5 s of quiet standing, then walking (20 s)."""
    return synthesize("walk", subject[0], duration_s=20, seed=3, standing_start_s=1.5)


def simulated(walk_reference: Trial, model: SubjectModel, seed: int) -> Trial:
    """The walk's IMUs with a 10 deg random mounting error per sensor that the trial does not state."""
    return simulate_trial(walk_reference.time_s, 100.0, walk_reference.reference, model,
                          SimulationSettings(sigma_dist_m=0.1, misalignment_deg=MISALIGNMENT_DEG, seed=seed))


def true_mountings(trial: Trial) -> dict[str, np.ndarray]:
    """The simulator's mountings: its stated (true, error-free) orientations against the reference's segments.

    ``orientation="true"`` writes R_WI = R_segment @ mount_true exactly, so R_segment.T @ R_WI is the
    mounting on every sample (checked).
    """
    out = {}
    assert trial.reference is not None
    for sensor in SENSORS:
        rec = trial.sensors[sensor]
        assert rec.segment_from_sensor is None  # the trial states no mounting
        per_sample = np.einsum("nji,njk->nik", trial.reference.rotation(sensor), quat_wxyz_to_matrix(rec.quat_wxyz))
        assert max(rotation_angle_deg(per_sample[0], m) for m in per_sample[::50]) < 1e-3
        out[sensor] = per_sample[0]
    return out


def write_sim(directory: Path, trial: Trial, urdf: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "subject.urdf").write_text(urdf.read_text())
    write_trial(directory, trial, model_file="subject.urdf")
    return directory


def sliced(trial: Trial, n: int) -> Trial:
    """The first ``n`` samples of a trial (sensors only)."""
    sensors = {s: replace(r, acc=r.acc[:n], gyr=r.gyr[:n], mag=None if r.mag is None else r.mag[:n],
                          quat_wxyz=None if r.quat_wxyz is None else r.quat_wxyz[:n])
               for s, r in trial.sensors.items()}
    return replace(trial, time_s=trial.time_s[:n], sensors=sensors, distances_m=None, reference=None)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_mountings_are_recovered_within_2_deg(subject, walk_reference, seed):
    model = subject[0]
    trial = simulated(walk_reference, model, seed)
    truth = true_mountings(trial)
    prior_errors = [rotation_angle_deg(truth[s], model.sensor_placement(s)[0]) for s in SENSORS]
    assert max(prior_errors) > 10.0  # the unstated error is large enough to matter
    mounts = calibrate_mounts(trial, model, trial, pose="reference")
    errors = {s: rotation_angle_deg(truth[s], mounts.segment_from_sensor[s]) for s in SENSORS}
    # measured: 0.35-0.86 deg over seeds 0-5 (docs: README "Sensor calibration")
    assert max(errors.values()) < 2.0, errors
    assert mounts.methods["pelvis"]["yaw_method"].startswith("common heading")
    for shank in ("left_shank", "right_shank"):
        q = mounts.quality[shank]
        assert mounts.methods[shank]["yaw_method"] == "swing axis (sign: forward-walking skewness)"
        assert q["swing_eigenvalue_ratio"] > 20 and q["swing_skewness"] < -0.5
    start, end = mounts.calibration["static_window_s"]  # type: ignore[misc]
    assert start == 0.0 and 1.0 <= end <= 1.5
    # the upright pose is wrong by exactly the synthetic subject's standing tilt (pelvis 8 deg, shanks about 6 deg)
    upright = calibrate_mounts(trial, model, trial, pose="upright")
    for sensor in SENSORS:
        up = trial.reference.rotation(sensor)[:100, 2, :].mean(axis=0)
        pose_tilt = float(np.rad2deg(np.arccos(up[2] / np.linalg.norm(up))))
        err = rotation_angle_deg(truth[sensor], upright.segment_from_sensor[sensor])
        assert abs(err - pose_tilt) < 1.5, (sensor, err, pose_tilt)
    tilted = calibrate_mounts(trial, model, trial, pose="upright", pelvis_tilt_deg=8.0)
    assert rotation_angle_deg(truth["pelvis"], tilted.segment_from_sensor["pelvis"]) < 2.0


def _knee_rmse(estimate_csv: Path, trial: Trial) -> float:
    _, estimate = read_reference(estimate_csv)
    assert trial.reference is not None
    rows = angle_metrics(estimate, trial.reference)
    return next(r["rmse_bias_removed_deg"] for r in rows if r["joint"] == "knee_flexion" and r["side"] == "mean")


def test_run_with_calibrated_mountings_matches_the_true_ones(subject, walk_reference, tmp_path, capsys):
    model, urdf = subject
    trial = simulated(walk_reference, model, seed=1)
    trial_dir = write_sim(tmp_path / "walk", trial, urdf)
    mounts_toml = tmp_path / "mounts.toml"
    assert main(["calibrate-sensors", str(trial_dir), "--functional", str(trial_dir), "--pose", "reference",
                 "-o", str(mounts_toml)]) == 0
    out = capsys.readouterr().out
    assert "swing eigenvalue ratio" in out and f"wrote {mounts_toml}" in out
    true_toml = write_mounts(tmp_path / "true.toml", Mounts(true_mountings(read_trial(trial_dir))))
    rmse = {}
    for name, mounts in (("calibrated", mounts_toml), ("true", true_toml)):
        est = tmp_path / f"{name}.csv"
        assert main(["run", str(trial_dir), "--mounts", str(mounts), "-o", str(est), "--no-progress"]) == 0
        assert f"from {mounts} override the trial's segment_from_sensor" in capsys.readouterr().out
        rmse[name] = _knee_rmse(est, trial)
    assert main(["run", str(trial_dir), "-o", str(tmp_path / "stated.csv"), "--no-progress"]) == 0
    rmse["model frames"] = _knee_rmse(tmp_path / "stated.csv", trial)
    # measured: calibrated 2.38 deg, true 2.28 deg, the model's frames (10 deg off) 5.56 deg
    assert abs(rmse["calibrated"] - rmse["true"]) < 0.3, rmse
    assert rmse["model frames"] > rmse["true"] + 1.0, rmse  # the mounting matters here


def test_mounts_toml_round_trips_and_apply_mounts(subject, walk_reference, tmp_path):
    model = subject[0]
    trial = simulated(walk_reference, model, seed=2)
    mounts = calibrate_mounts(trial, model, trial, pose="reference")
    path = write_mounts(tmp_path / "mounts.toml", mounts)
    back = read_mounts(path)
    assert back.source == path
    assert set(back.segment_from_sensor) == set(SENSORS)
    for sensor in SENSORS:
        assert np.allclose(back.segment_from_sensor[sensor], mounts.segment_from_sensor[sensor], atol=1e-12)
        assert back.methods[sensor] == mounts.methods[sensor]
        assert back.quality[sensor] == pytest.approx(mounts.quality[sensor], rel=1e-12)
    assert back.calibration == mounts.calibration
    applied = apply_mounts(trial, back)
    assert trial.sensors["pelvis"].segment_from_sensor is None  # the input is unchanged
    for sensor in SENSORS:
        assert np.allclose(applied.sensors[sensor].segment_from_sensor, back.segment_from_sensor[sensor])
        assert applied.sensors[sensor].acc is trial.sensors[sensor].acc
    # a hand-written file naming one sensor overrides that one only
    (tmp_path / "one.toml").write_text('format = "ckf-pin-mounts/1"\n[sensors.left_shank]\n'
                                       'segment_from_sensor = [0.0, 0.0, 0.0, 1.0]\n')
    one = apply_mounts(trial, read_mounts(tmp_path / "one.toml"))
    assert np.allclose(one.sensors["left_shank"].segment_from_sensor, np.diag([-1.0, -1.0, 1.0]))
    assert one.sensors["pelvis"].segment_from_sensor is None


def test_refusals_exit_2_naming_the_field(subject, walk_reference, tmp_path, capsys):
    model, urdf = subject
    trial = simulated(walk_reference, model, seed=0)
    walk_dir = write_sim(tmp_path / "walk", trial, urdf)
    # a static trial that is not standing: the walk without its standing start
    moving = synthesize("walk", model, duration_s=12, seed=3)
    moving_dir = write_sim(tmp_path / "moving", simulate_trial(moving.time_s, 100.0, moving.reference, model,
                                                               SimulationSettings(seed=0)), urdf)
    assert main(["calibrate-sensors", str(moving_dir), "-o", str(tmp_path / "m.toml")]) == 2
    err = capsys.readouterr().err
    assert "(static window)" in err and "not a standing trial" in err
    # a functional trial with too little swing: the standing start alone
    standing_dir = write_sim(tmp_path / "standing", sliced(trial, 140), urdf)
    assert main(["calibrate-sensors", str(walk_dir), "--functional", str(standing_dir),
                 "-o", str(tmp_path / "m.toml")]) == 2
    err = capsys.readouterr().err
    assert "sensors.left_shank.gyr" in err and "too little swing" in err
    assert not (tmp_path / "m.toml").exists()
    # --pose reference without a reference
    assert main(["calibrate-sensors", str(standing_dir), "--pose", "reference", "-o", str(tmp_path / "m.toml")]) == 2
    assert "reference" in capsys.readouterr().err
    # the output exists (no --force), or is an input
    good = tmp_path / "good.toml"
    assert main(["calibrate-sensors", str(walk_dir), "--functional", str(walk_dir), "-o", str(good)]) == 0
    assert main(["calibrate-sensors", str(walk_dir), "-o", str(good)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["calibrate-sensors", str(walk_dir), "-o", str(good), "--force"]) == 0
    # unknown keys, sensors and bad quaternions in mounts.toml when read by run
    text = good.read_text()
    bad_files = {
        "sensors.pelvis.colour": text.replace("[sensors.pelvis]\n", '[sensors.pelvis]\ncolour = "red"\n'),
        "calibration.operator": text.replace("[calibration]\n", '[calibration]\noperator = "me"\n'),
        "sensors.left_thigh": text + '\n[sensors.left_thigh]\nsegment_from_sensor = [1.0, 0.0, 0.0, 0.0]\n',
        "sensors.right_shank.quality.noise": text.replace("[sensors.right_shank.quality]\n",
                                                          "[sensors.right_shank.quality]\nnoise = 1.0\n"),
        "format": text.replace('"ckf-pin-mounts/1"', '"ckf-pin-mounts/2"'),
        "sensors.pelvis.segment_from_sensor": 'format = "ckf-pin-mounts/1"\n[sensors.pelvis]\n'
                                              'segment_from_sensor = [1.0, 0.5, 0.0, 0.0]\n',
    }
    for field, content in bad_files.items():
        path = tmp_path / "bad.toml"
        path.write_text(content)
        with pytest.raises(Exception) as info:
            read_mounts(path)
        assert getattr(info.value, "field", None) == field, (field, info.value)
        assert main(["run", str(walk_dir), "--mounts", str(path), "-o", str(tmp_path / "e.csv"),
                     "--no-progress"]) == 2
        assert field in capsys.readouterr().err
    assert not (tmp_path / "e.csv").exists()


def test_shank_heading_from_the_swing_uses_the_models_knee_axis(exact_hinge_walk, example_model):
    """On a real walk whose knees are exactly the model's fitted hinge (its axis 27 / 44 deg from the shank's
    y), the walking swing axis is turned onto the model's knee axis: a shank mounting whose heading is 25 deg
    off comes back within 6 deg (measured 3.1 / 5.3 deg; the rest is the thigh's own swing in the shank's
    rate). Turning it onto the shank's y, as for a plain hinge, leaves 19 / 34 deg."""
    from ckf_pin.conventions import quat_wxyz_to_matrix
    from ckf_pin.mounting import KNEE_AXIS, heading_from_swing, rotation_about

    base = exact_hinge_walk
    trial = simulate_trial(base.time_s, base.sampling_rate_hz, base.reference, example_model,
                           SimulationSettings(sigma_dist_m=0.1, misalignment_deg=MISALIGNMENT_DEG, seed=4))
    up = np.array([0.0, 0.0, 1.0])
    for shank in ("left_shank", "right_shank"):
        rec = trial.sensors[shank]
        truth = base.reference.rotation(shank)[0].T @ quat_wxyz_to_matrix(rec.quat_wxyz)[0]
        start = rotation_about(up, np.radians(25.0)) @ truth
        errors = {}
        for name, axis in (("model", example_model.knee_axis_shank(shank.removesuffix("_shank"))),
                           ("plain", KNEE_AXIS)):
            mounting, _, _, rule = heading_from_swing(rec.gyr, start, truth, up, shank, "walk", axis)
            assert rule == "forward-walking skewness"
            errors[name] = rotation_angle_deg(truth, mounting)
        assert errors["model"] < 6.0 and errors["plain"] > 15.0, (shank, errors)
