"""The estimator end to end on the bundled real-motion trial."""

from __future__ import annotations

import shutil
from copy import deepcopy
from dataclasses import replace

import numpy as np
import pytest
from ckf_pin.examples import example_path
from ckf_pin.urdf import template_path

from ckf_pin import InputError
from ckf_pin.cli import main
from ckf_pin.conventions import GRAVITY_WORLD, quat_wxyz_to_matrix
from ckf_pin.estimator import CKF_3IMU_GRID_LOWEST_POINT, Estimator, EstimatorSettings
from ckf_pin.evaluation import evaluate
from ckf_pin.simulate import SimulationSettings, simulate_trial


def flexion_br(result, trial):
    rows = evaluate(result.pose, trial.reference)["angles"]
    return {r["joint"]: r["rmse_bias_removed_deg"] for r in rows if r["side"] == "mean"}


@pytest.fixture(scope="module")
def results(example_trial, example_model):
    return {alg: Estimator(EstimatorSettings(algorithm=alg)).estimate(example_trial, example_model)
            for alg in ("ckf-3imu", "ckf-3imu+d")}


def test_outputs_are_finite_and_covariance_spd(results, example_model):
    for result in results.values():
        assert np.all(np.isfinite(result.state)) and np.all(np.isfinite(result.q))
        assert np.all(result.covariance_diagonal > 0)
        assert result.q.shape == (1206, example_model.nq)
        # q reproduces the pose through Pinocchio (up to the constraint solver's residual:
        # the estimate's thigh length is the model's within millimetres, q's exactly)
        pose = example_model.forward_kinematics(result.q[::100])
        np.testing.assert_allclose(pose.points_world, result.pose.points_world[::100], atol=5e-3)
        np.testing.assert_allclose(pose.rotations_world[:, 0], result.pose.rotations_world[::100, 0], atol=1e-9)


def test_constraints_hold_in_the_estimate(results, example_model):
    pose = results["ckf-3imu+d"].pose
    for side in ("left", "right"):
        thigh = np.linalg.norm(pose.point(f"{side}_hip") - pose.point(f"{side}_knee"), axis=1)
        assert np.max(np.abs(thigh - example_model.thigh_length_m(side))) < 0.01
        knee = results["ckf-3imu+d"].joint_angles_rad[f"{side}_knee_flexion"]
        assert knee.min() > -np.deg2rad(5) and knee.max() < np.deg2rad(165)


def test_both_algorithms_are_accurate_on_the_real_trial(results, example_trial, example_model):
    # measured on the bundled straight treadmill walk (knee / hip flexion bias-removed, deg): smoothed
    # CKF-3IMU 1.63 / 1.74 (its touch-down pass and nearly free pelvis height), CKF-3IMU+D 2.64 / 2.65; causal
    # 3.55 / 3.64 and 4.11 / 4.08. On this straight walk the distances do not help: the suite's turning,
    # standing and jumping trials are where they do (hard.txt)
    for mode in ("smoothed", "causal"):
        for alg in ("ckf-3imu", "ckf-3imu+d"):
            settings = EstimatorSettings(algorithm=alg, mode=mode)
            result = results[alg] if mode == "smoothed" else Estimator(settings).estimate(example_trial, example_model)
            br = flexion_br(result, example_trial)
            assert br["knee_flexion"] < 5.0 and br["hip_flexion"] < 5.0, (mode, alg, br)


def test_pelvis_height_prior_is_a_setting(example_trial, example_model, results):
    # causal: the paper's (spec 4); smoothed: the selection grid's lowest point (hard_selection.txt)
    assert EstimatorSettings(algorithm="ckf-3imu", mode="causal").filter_settings().r_pelvis_z == 0.1
    assert EstimatorSettings(algorithm="ckf-3imu").filter_settings().r_pelvis_z == 100.0
    for mode in ("smoothed", "causal"):
        assert EstimatorSettings(algorithm="ckf-3imu", mode=mode, paper=True).filter_settings().r_pelvis_z == 0.1
    assert EstimatorSettings(algorithm="ckf-3imu", pelvis_height_prior_m2=100.0).filter_settings().r_pelvis_z == 100.0
    assert EstimatorSettings(paper=True, pelvis_height_prior_m2=100.0).filter_settings().r_pelvis_z == 100.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="pelvis_height_prior_m2"):
            EstimatorSettings(pelvis_height_prior_m2=bad)
    # CKF-3IMU only: CKF-3IMU+D has no pelvis-height row
    other = Estimator(EstimatorSettings(pelvis_height_prior_m2=100.0)).estimate(example_trial, example_model)
    np.testing.assert_array_equal(other.state, results["ckf-3imu+d"].state)


PREVIOUS_SMOOTHED_CKF_3IMU = {"sigma2_acc": 300.0, "pelvis_height_prior_m2": 0.1, "touchdown_floor": False}
"""Smoothed CKF-3IMU's settings before the selection grid's lowest point and the touch-down pass (the causal ones)."""


def test_smoothed_ckf_3imu_defaults_on_the_real_trial(results, example_trial, example_model):
    # the selection grid's lowest CKF-3IMU point (CKF_3IMU_GRID_LOWEST_POINT) is the smoothed default; measured on
    # the bundled walk: knee br 1.64 deg (1.67 without the touch-down pass, which finds no touch-down to add on a
    # walk whose every stance is flagged) against 5.81 with the previous settings
    previous = Estimator(EstimatorSettings(algorithm="ckf-3imu", **PREVIOUS_SMOOTHED_CKF_3IMU)).estimate(
        example_trial, example_model)
    default = evaluate(results["ckf-3imu"].pose, example_trial.reference)["angles"]
    before = evaluate(previous.pose, example_trial.reference)["angles"]

    def knee(rows, key):
        return next(r[key] for r in rows if r["side"] == "mean" and r["joint"] == "knee_flexion")

    assert knee(default, "rmse_bias_removed_deg") < 0.5 * knee(before, "rmse_bias_removed_deg")
    assert knee(default, "rmse_deg") < 0.5 * knee(before, "rmse_deg")
    # the accelerations still carry it (no gait prior): with every sensor's free acceleration zeroed
    # (it reads gravity only) the knee error is much larger (measured 12.44 deg against 1.67 without the pass)
    blind = deepcopy(example_trial)
    for rec in blind.sensors.values():
        rec.acc = np.einsum("nji,j->ni", quat_wxyz_to_matrix(rec.quat_wxyz), -GRAVITY_WORLD)
    no_acc = Estimator(EstimatorSettings(algorithm="ckf-3imu", **CKF_3IMU_GRID_LOWEST_POINT)).estimate(
        blind, example_model)
    blind_rows = evaluate(no_acc.pose, example_trial.reference)["angles"]
    assert knee(blind_rows, "rmse_bias_removed_deg") > 3.0 * knee(default, "rmse_bias_removed_deg")


def test_dropouts_and_outliers(example_trial, example_model, results):
    settings = SimulationSettings(sigma_dist_m=0.1, dropout_fraction=0.2, outlier_fraction=0.01, seed=0)
    noisy = simulate_trial(example_trial.time_s, 100.0, example_trial.reference, example_model, settings)
    result = Estimator(EstimatorSettings(mode="causal")).estimate(noisy, example_model)
    assert np.all(np.isfinite(result.state))
    n_outliers = int(np.sum(noisy.distances_m > 2.0))
    assert n_outliers > 0
    rejected = result.counters["distances_rejected_reach"] + result.counters["distances_rejected_gate"]
    assert rejected >= n_outliers
    assert result.counters["distances_missing"] == int(np.isnan(noisy.distances_m).sum())
    clean = flexion_br(Estimator(EstimatorSettings(mode="causal")).estimate(example_trial, example_model),
                       example_trial)
    dirty = flexion_br(result, example_trial)
    # smoothed: the outliers are dropped before the low-pass (they become missing samples)
    smoothed = Estimator(EstimatorSettings()).estimate(noisy, example_model)
    assert smoothed.counters["distances_missing"] >= int(np.isnan(noisy.distances_m).sum()) + n_outliers
    smoothed_dirty = flexion_br(smoothed, example_trial)
    smoothed_clean = flexion_br(results["ckf-3imu+d"], example_trial)
    for joint in ("knee_flexion", "hip_flexion"):
        assert abs(dirty[joint] - clean[joint]) < 1.0, joint
        assert abs(smoothed_dirty[joint] - smoothed_clean[joint]) < 1.0, joint


def test_paper_settings_are_reachable(example_trial, example_model):
    settings = EstimatorSettings(paper=True)
    fs = settings.filter_settings(example_trial.distance_sigma_m)
    assert fs.knee_fold_paper and fs.cap_knee_at_update and not fs.gate_distances
    assert fs.distance_noise == "paper" and not settings.use_lever_arm
    result = Estimator(settings).estimate(example_trial, example_model)
    assert np.all(np.isfinite(result.state))


def test_standing_start_that_is_not_standing_is_refused(example_trial, example_model):
    with pytest.raises(InputError, match="not a standing start"):
        Estimator(EstimatorSettings(init="standing")).estimate(example_trial, example_model)


def test_reference_init_without_reference_is_refused(example_trial, example_model):
    with pytest.raises(InputError, match="--init reference needs reference.csv"):
        Estimator().estimate(replace(example_trial, reference=None), example_model)


def test_cli_run_evaluate_and_bad_inputs(tmp_path, capsys):
    trial = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), trial)
    est = tmp_path / "est.csv"
    assert main(["run", str(trial), "--algorithm", "ckf-3imu", "-o", str(est), "--no-progress"]) == 0
    assert main(["evaluate", str(est), str(trial)]) == 0
    out = capsys.readouterr().out
    assert "knee Y" in out and (tmp_path / "est.metrics.json").exists() and (tmp_path / "est.metrics.csv").exists()
    # -o with a suffix names the stem
    assert main(["evaluate", str(est), str(trial), "-o", str(tmp_path / "m.json")]) == 0
    assert (tmp_path / "m.json").is_file() and (tmp_path / "m.csv").is_file()
    assert not (tmp_path / "m.json.json").exists()
    # a model without the required frames
    broken = tmp_path / "broken.urdf"
    broken.write_text(template_path().read_text().replace('name="pelvis_imu"', 'name="sacrum_imu"')
                      .replace('child link="pelvis_imu"', 'child link="sacrum_imu"'))
    assert main(["run", str(trial), "--model", str(broken), "-o", str(est), "--force"]) == 2
    assert "pelvis_imu" in capsys.readouterr().err
    # a trial missing a sensor
    (trial / "right_shank.csv").unlink()
    assert main(["run", str(trial), "-o", str(est), "--force"]) == 2
    assert "right_shank.csv" in capsys.readouterr().err


def test_demo_prints_both_tables(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "CKF-3IMU+D" in out and "CKF-3IMU " in out and "knee Y" in out
    assert (tmp_path / "demo" / "ckf-3imu+d.csv").exists()


def test_standing_start_without_reference_or_mounting(tmp_path):
    """The user's path: VQF orientation (no magnetometer heading), unknown mounting, no reference."""
    from ckf_pin.urdf import template_path

    trial_dir = tmp_path / "walk"
    assert main(["synth", "walk", "--model", str(template_path()), "--duration", "12", "--standing-start",
                 "1.5", "-o", str(trial_dir)]) == 0
    assert main(["simulate", str(trial_dir), "--orientation", "vqf", "--misalignment-deg", "5",
                 "--sigma-dist", "0.1", "--seed", "2"]) == 0
    assert "segment_from_sensor" not in (trial_dir / "trial.toml").read_text()
    from ckf_pin.trial import read_trial as read
    trial = read(trial_dir)
    model = __import__("ckf_pin").SubjectModel.from_urdf(trial.model_path)
    standing = Estimator(EstimatorSettings(init="standing")).estimate(replace(trial, reference=None), model)
    assert np.all(np.isfinite(standing.state))
    # start: ankles below the hips on the floor, zero velocity
    assert np.allclose(standing.state[0, 9:], 0.0, atol=0.2)
    score = flexion_br(standing, trial)
    reference_init = flexion_br(Estimator(EstimatorSettings()).estimate(trial, model), trial)
    # measured (docs/results/estimator_standing.txt): within about 3 deg of the reference initialisation
    for joint in ("knee_flexion", "hip_flexion"):
        assert score[joint] < 12.0 and score[joint] - reference_init[joint] < 4.0, joint


@pytest.mark.parametrize("yaw_deg", [15.0, 90.0, -150.0])
def test_shank_mounting_heading_is_found_from_the_walking_at_any_yaw(asymmetric_model, yaw_deg):
    """A shank IMU turned about the shank axis by any angle is found from the swing of a walk."""
    from ckf_pin.conventions import rot_z
    from ckf_pin.mounting import SEGMENT_UP, heading_from_swing
    from ckf_pin.movements import synthesize

    walk = synthesize("walk", asymmetric_model, duration_s=15, seed=3)
    sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model, SimulationSettings(sigma_dist_m=0.0))
    delta = np.deg2rad(yaw_deg)
    gyr_segment = sim.sensors["left_shank"].gyr  # identity mounting in the template model
    gyr_turned = gyr_segment @ rot_z(delta)  # readings of a sensor mounted with segment_from_sensor = Rz(delta)
    mount, yaw, quality, rule = heading_from_swing(gyr_turned, np.eye(3), np.eye(3), SEGMENT_UP, "left_shank", "t")
    assert rule == "forward-walking skewness"  # the sign came from the data, not from the (wrong) prior
    assert abs(np.rad2deg(np.arccos((np.trace(mount.T @ rot_z(delta)) - 1) / 2))) < 3.0, (yaw_deg, np.rad2deg(yaw))
    same, yaw0, _, _ = heading_from_swing(gyr_segment, np.eye(3), np.eye(3), SEGMENT_UP, "left_shank", "t")
    assert abs(yaw0) < np.deg2rad(3.0)


def _remount(trial, sensor, turn):
    """The trial as recorded by ``sensor`` mounted turned by ``turn`` (sensor' to sensor), mounting unstated."""
    from ckf_pin.conventions import matrix_to_quat_wxyz, quat_wxyz_to_matrix

    rec = trial.sensors[sensor]
    quat = matrix_to_quat_wxyz(quat_wxyz_to_matrix(rec.quat_wxyz) @ turn)
    moved = replace(rec, acc=rec.acc @ turn, gyr=rec.gyr @ turn, mag=None if rec.mag is None else rec.mag @ turn,
                    quat_wxyz=quat, segment_from_sensor=None)
    return replace(trial, sensors={**trial.sensors, sensor: moved})


def test_standing_start_finds_shank_sensors_mounted_along_the_shank(asymmetric_model):
    """Shank IMUs with x along the shank (the prior has z there) and turned about it: the standing start finds
    the same mounting as for sensors mounted as the prior (within 1 deg; both carry the standing pose's tilt),
    and knee and hip flexion within 0.3 deg of the run on sensors mounted as the prior."""
    from ckf_pin.conventions import quat_wxyz_to_matrix, rot_y, rot_z
    from ckf_pin.initialisation import STANDING_SECONDS, standing_mountings
    from ckf_pin.movements import synthesize

    walk = synthesize("walk", asymmetric_model, duration_s=20, seed=6, standing_start_s=1.5)
    sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model, SimulationSettings(sigma_dist_m=0.05))
    turns = {"left_shank": rot_z(np.deg2rad(40.0)) @ rot_y(-np.pi / 2),
             "right_shank": rot_z(np.deg2rad(-110.0)) @ rot_y(-np.pi / 2)}
    moved = sim
    for sensor, turn in turns.items():
        assert np.allclose(turn @ [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])  # the new sensor's x along the shank
        moved = _remount(moved, sensor, turn)
    n0 = int(STANDING_SECONDS * 100)
    found = {}
    for name, trial in (("prior", sim), ("turned", moved)):
        r_wi = {s: quat_wxyz_to_matrix(rec.quat_wxyz) for s, rec in trial.sensors.items()}
        notes: list[str] = []
        found[name] = standing_mountings({s: r_wi[s][:n0] for s in r_wi}, asymmetric_model, {s: None for s in r_wi},
                                         {s: trial.sensors[s].gyr for s in turns}, notes, shared_heading=True)
        assert not notes
    for sensor, turn in turns.items():
        expected = found["prior"][sensor] @ turn
        angle = np.rad2deg(np.arccos(np.clip((np.trace(found["turned"][sensor].T @ expected) - 1) / 2, -1, 1)))
        assert angle < 1.0, (sensor, angle)
    settings = EstimatorSettings(init="standing")
    as_prior = replace(sim, sensors={s: replace(rec, segment_from_sensor=None) for s, rec in sim.sensors.items()})
    turned = flexion_br(Estimator(settings).estimate(moved, asymmetric_model), sim)
    prior = flexion_br(Estimator(settings).estimate(as_prior, asymmetric_model), sim)
    for joint in ("knee_flexion", "hip_flexion"):
        assert abs(turned[joint] - prior[joint]) < 0.3, (joint, turned[joint], prior[joint])


@pytest.mark.parametrize("movement", ["walk", "backward-steps"])
def test_standing_start_signs_the_swing_axis_without_the_walking_direction(asymmetric_model, movement):
    """Backward steps reverse the swing's skewness; the standing start's shank mountings stay right both with
    shared headings (the sign that faces the pelvis) and without (the sign nearest the prior), for a sensor
    turned 40 deg about the shank; a speedskater's lateral swing (no clear knee axis) keeps the prior's heading."""
    from ckf_pin.conventions import quat_wxyz_to_matrix, rot_z
    from ckf_pin.initialisation import STANDING_SECONDS, standing_mountings
    from ckf_pin.movements import synthesize

    walk = synthesize(movement, asymmetric_model, duration_s=20, seed=2, standing_start_s=2.0)
    sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model, SimulationSettings(sigma_dist_m=0.0))
    turn = rot_z(np.deg2rad(40.0))
    moved = _remount(_remount(sim, "left_shank", turn), "right_shank", turn)
    n0 = int(STANDING_SECONDS * 100)
    for trial, expected in ((sim, {s: np.eye(3) for s in ("left_shank", "right_shank")}),
                            (moved, {s: turn for s in ("left_shank", "right_shank")})):
        r_wi = {s: quat_wxyz_to_matrix(rec.quat_wxyz) for s, rec in trial.sensors.items()}
        for shared in (True, False):
            found = standing_mountings({s: r_wi[s][:n0] for s in r_wi}, asymmetric_model, {s: None for s in r_wi},
                                       {s: trial.sensors[s].gyr for s in expected}, [], shared_heading=shared)
            for sensor, extra in expected.items():
                truth = asymmetric_model.sensor_placement(sensor)[0] @ extra
                angle = np.rad2deg(np.arccos(np.clip((np.trace(found[sensor].T @ truth) - 1) / 2, -1, 1)))
                assert angle < 8.0, (movement, shared, sensor, angle)  # the standing pose's tilt (6.3 deg) remains


def test_standing_start_keeps_the_prior_heading_without_a_clear_swing_axis(asymmetric_model):
    from ckf_pin.conventions import quat_wxyz_to_matrix
    from ckf_pin.initialisation import STANDING_SECONDS, standing_mountings
    from ckf_pin.mounting import SEGMENT_UP, tilt_mounting
    from ckf_pin.movements import synthesize

    skate = synthesize("speedskater", asymmetric_model, duration_s=20, seed=2, standing_start_s=2.0)
    sim = simulate_trial(skate.time_s, 100.0, skate.reference, asymmetric_model, SimulationSettings(sigma_dist_m=0.0))
    r_wi = {s: quat_wxyz_to_matrix(rec.quat_wxyz) for s, rec in sim.sensors.items()}
    n0 = int(STANDING_SECONDS * 100)
    notes: list[str] = []
    found = standing_mountings({s: r_wi[s][:n0] for s in r_wi}, asymmetric_model, {s: None for s in r_wi},
                               {s: sim.sensors[s].gyr for s in ("left_shank", "right_shank")}, notes,
                               shared_heading=True)
    assert len(notes) == 2 and all("heading kept from the model" in n for n in notes), notes
    for sensor in ("left_shank", "right_shank"):
        prior = asymmetric_model.sensor_placement(sensor)[0]
        up = (r_wi[sensor][:n0].mean(axis=0)).T @ SEGMENT_UP
        np.testing.assert_allclose(found[sensor], tilt_mounting(prior, up), atol=1e-3)


def test_a_causal_standing_start_says_when_it_cannot_find_the_shank_headings(asymmetric_model):
    """Without stated shank mountings a causal run keeps the model's heading (it cannot see the swing ahead)
    and says so; a smoothed run finds the heading, and stated mountings need none."""
    from ckf_pin.movements import synthesize

    walk = synthesize("walk", asymmetric_model, duration_s=8, seed=0, standing_start_s=2.0)
    sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model, SimulationSettings(sigma_dist_m=0.0))
    stated = {s: rec.segment_from_sensor for s, rec in sim.sensors.items()}
    for rec in sim.sensors.values():
        rec.segment_from_sensor = None
    for mode in ("causal", "smoothed"):
        notes = Estimator(EstimatorSettings(init="standing", mode=mode)).estimate(sim, asymmetric_model).notes
        said = [n for n in notes if "mounting heading not stated" in n]
        assert (said == ["left_shank, right_shank: mounting heading not stated, and a causal run cannot find it from "
                         "the swing that follows: the model's heading is assumed (state the mountings: "
                         "calibrate-sensors, then --mounts; or run smoothed)"]) == (mode == "causal"), (mode, notes)
    for s, rec in sim.sensors.items():
        rec.segment_from_sensor = stated[s]
    notes = Estimator(EstimatorSettings(init="standing", mode="causal")).estimate(sim, asymmetric_model).notes
    assert not [n for n in notes if "mounting heading not stated" in n]


def test_long_trials_show_a_progress_bar(asymmetric_model, capsys, tmp_path):
    """`ckf-pin run` on a 7.5-minute trial: bars over reading, orientation, smoothing and writing; none on 20 s."""
    from ckf_pin.urdf import template_path

    from ckf_pin.movements import synthesize
    from ckf_pin.trial import write_trial

    for seconds, name in ((450, "long"), (20, "short")):
        walk = synthesize("5-minute-walk", asymmetric_model, duration_s=seconds, seed=4)
        sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model,
                             SimulationSettings(sigma_dist_m=0.1))
        sim.reference = walk.reference
        write_trial(tmp_path / name, sim, model_file=str(template_path()))
    capsys.readouterr()
    assert main(["run", str(tmp_path / "long"), "-o", str(tmp_path / "long.csv")]) == 0
    err = capsys.readouterr().err
    for bar in ("read", "orientation", "smoother", "write"):
        assert f"{bar}:" in err, (bar, err[-2000:])
    assert "frame" in err
    assert main(["run", str(tmp_path / "short"), "-o", str(tmp_path / "short.csv")]) == 0
    err = capsys.readouterr().err
    assert not any(f"{bar}:" in err for bar in ("read", "orientation", "smoother", "write")), err


def test_trial_without_quaternions_uses_vqf(asymmetric_model):
    """acc/gyr/mag only: the estimator computes orientations with VQF (9D) and still tracks the knee."""
    from ckf_pin.movements import synthesize

    walk = synthesize("walk", asymmetric_model, duration_s=15, seed=5, standing_start_s=1.5)
    sim = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model,
                         SimulationSettings(sigma_dist_m=0.05, orientation="none", seed=5))
    assert all(rec.quat_wxyz is None for rec in sim.sensors.values())
    with_true = simulate_trial(walk.time_s, 100.0, walk.reference, asymmetric_model,
                               SimulationSettings(sigma_dist_m=0.05, orientation="true", seed=5))
    vqf = flexion_br(Estimator(EstimatorSettings()).estimate(sim, asymmetric_model), sim)
    true = flexion_br(Estimator(EstimatorSettings()).estimate(with_true, asymmetric_model), with_true)
    for joint in ("knee_flexion", "hip_flexion"):
        assert vqf[joint] < true[joint] + 4.0, (joint, vqf[joint], true[joint])


def _with_knee(model, tmp_path, name, **knee):
    """The bundled walk's subject (lengths and sensor frames kept) with other knees, as a URDF loaded back."""
    from ckf_pin.calibration import SubjectDimensions, write_subject_urdf

    from ckf_pin import SubjectModel

    sides = ("left", "right")
    dims = SubjectDimensions(pelvis_width_m=model.pelvis_width_m, thigh_m={s: model.thigh_length_m(s) for s in sides},
                             shank_m={s: model.shank_length_m(s) for s in sides},
                             sensor_position_m={s: model.sensor_placement(s)[1] for s in ("pelvis", *[
                                 f"{x}_shank" for x in sides])}, **knee)
    return SubjectModel.from_urdf(write_subject_urdf(dims, tmp_path / f"{name}.urdf"))


def test_knee_models_on_the_real_walk(tmp_path):
    """The bundled Vicon walk, simulated sensors, smoothed, with three knees of the same subject: a plain
    hinge (the golden test's copy), the frontal offset measured from the reference, and the fitted hinge
    (the bundled subject.urdf). Ideal sensors and exact distances: both calibrated knees remove the plain
    hinge's constant knee error (measured knee plain RMSE 9.4 -> 4.1 / 5.5 deg). Realistic sensors, 0.02 m
    ranging: the fitted hinge is the better model (measured knee / hip bias-removed, seeds 0-1: frontal
    offset 2.0 / 2.6, fitted hinge 1.2 / 1.3 deg)."""
    from pathlib import Path

    from ckf_pin.calibration import knee_frontal_offsets_deg

    from ckf_pin import SubjectModel
    from ckf_pin.trial import read_trial

    realistic = {"imu_noise": "bmi160", "orientation_error_deg": 1.0, "sensor_offsets": True,
                 "gyro_bias_dps": 0.5}  # the hard suite's realistic sensors (benchmarks/hard_validation.py)

    base = read_trial(example_path("treadmill_walk"))
    fitted = SubjectModel.from_urdf(base.model_path)
    offsets = knee_frontal_offsets_deg(base.reference.points_world, base.reference.rotations_world)
    models = {"hinge": SubjectModel.from_urdf(Path(__file__).parent / "golden" / "treadmill_walk_hinge.urdf"),
              "offset": _with_knee(fitted, tmp_path, "offset", knee_frontal_offset_deg=offsets),
              "fitted": fitted}
    ideal, good = {}, {}
    for name, model in models.items():
        sim = simulate_trial(base.time_s, base.sampling_rate_hz, base.reference, model,
                             SimulationSettings(sigma_dist_m=0.0, imu_noise="none"))
        ideal[name] = flexion_rmse(Estimator(EstimatorSettings()).estimate(sim, model), base)
        runs = []
        for seed in (0, 1):
            sim = simulate_trial(base.time_s, base.sampling_rate_hz, base.reference, model,
                                 SimulationSettings(sigma_dist_m=0.02, seed=seed, **realistic))
            runs.append(flexion_br(Estimator(EstimatorSettings()).estimate(sim, model), sim))
        good[name] = {j: float(np.mean([r[j] for r in runs])) for j in ("knee_flexion", "hip_flexion")}
    assert ideal["offset"] < ideal["hinge"] - 3.0 and ideal["fitted"] < ideal["hinge"] - 3.0, ideal
    for joint in ("knee_flexion", "hip_flexion"):
        assert good["fitted"][joint] < good["offset"][joint] - 0.3, good


def flexion_rmse(result, trial):
    rows = evaluate(result.pose, trial.reference)["angles"]
    return next(r["rmse_deg"] for r in rows if r["joint"] == "knee_flexion" and r["side"] == "mean")


def test_a_walk_with_exactly_the_fitted_knee_hinge_is_estimated_within_a_quarter_degree(exact_hinge_walk,
                                                                                        example_model):
    """The bundled walk with rigid legs and each knee made exactly the URDF's fitted hinge (conftest): with
    ideal sensors and exact distances the smoothed knee and hip flexion of each leg are within 0.25 deg
    (measured 0.09; 0.27 before the hinge's zero was put at the straightest leg),
    through Pinocchio's general knee axis, the constraint solver and the thigh rebuilt from that axis. The
    recorded knees, which depart from any hinge, give about 5 deg (docs/results/hard.txt)."""
    assert not example_model.knees_are_plain_hinges
    base = exact_hinge_walk
    trial = simulate_trial(base.time_s, base.sampling_rate_hz, base.reference, example_model,
                           SimulationSettings(sigma_dist_m=0.0, imu_noise="none", seed=0), name="exact-hinge")
    result = Estimator(EstimatorSettings()).estimate(trial, example_model)
    rows = [r for r in evaluate(result.pose, trial.reference)["angles"]
            if r["joint"] in ("knee_flexion", "hip_flexion") and r["side"] in ("left", "right")]
    assert len(rows) == 4 and all(r["rmse_deg"] < 0.25 for r in rows), rows
