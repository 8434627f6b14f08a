"""C3D import on the real recording, and the simulator's integration consistency."""

from __future__ import annotations

import numpy as np
import pytest

from ckf_pin import SubjectModel
from ckf_pin.angles import joint_angles_rad
from ckf_pin.c3d import calibrate_from_c3d, read_c3d
from ckf_pin.cli import main
from ckf_pin.simulate import SimulationSettings, dead_reckoning_errors, simulate_trial
from ckf_pin.trial import read_trial


def angle_difference(rec):
    ours = joint_angles_rad(rec.reference.rotations_world)
    diffs = {}
    for side in ("left", "right"):
        hip = rec.pig_angles_deg[f"{side}_hip"]
        knee = rec.pig_angles_deg[f"{side}_knee"]
        for i, name in enumerate(("hip_flexion", "hip_adduction", "hip_internal_rotation")):
            diffs[f"{side}_{name}"] = np.rad2deg(ours[f"{side}_{name}"]) - hip[:, i]
        diffs[f"{side}_knee_flexion"] = np.rad2deg(ours[f"{side}_knee_flexion"]) - knee[:, 0]
    return diffs


def test_import_matches_plug_in_gait_angles(gaitalytics_c3d):
    raw = read_c3d(gaitalytics_c3d, cutoff_hz=0)
    assert len(raw.time_s) == 1206 and raw.sampling_rate_hz == 100
    for name, d in angle_difference(raw).items():
        assert np.max(np.abs(d)) < 0.01, name  # measured: <= 1e-4 deg
    filtered = read_c3d(gaitalytics_c3d, cutoff_hz=10)
    for name, d in angle_difference(filtered).items():
        assert np.sqrt(np.mean(d ** 2)) < 1.0, name


def test_marker_based_frames_agree_with_plug_in_gait(gaitalytics_c3d, tmp_path):
    bones = read_c3d(gaitalytics_c3d, source="plug-in-gait")
    markers = read_c3d(gaitalytics_c3d, source="markers")
    # measured: joint centres within 1.2-3.0 cm on average (Harrington vs Plug-in-Gait's hip regression)
    d = np.linalg.norm(bones.reference.points_world - markers.reference.points_world, axis=2)
    assert d.mean(axis=0).max() < 0.04
    a, b = joint_angles_rad(bones.reference.rotations_world), joint_angles_rad(markers.reference.rotations_world)
    for side in ("left", "right"):
        for name, limit in (("hip_flexion", 1.5), ("knee_flexion", 2.0), ("hip_adduction", 3.0),
                            ("hip_internal_rotation", 5.0)):
            err = np.rad2deg(a[f"{side}_{name}"] - b[f"{side}_{name}"])
            assert np.sqrt(np.mean(err ** 2)) < limit, (side, name)
    assert main(["import-c3d", str(gaitalytics_c3d), "--source", "markers", "-o", str(tmp_path / "t")]) == 0


def test_treadmill_is_turned_into_overground_walking(gaitalytics_c3d):
    rec = read_c3d(gaitalytics_c3d)
    assert 0.9 < np.linalg.norm(rec.belt_velocity_m_s) < 1.2
    pelvis = rec.reference.point("mid_pelvis")
    assert np.linalg.norm(pelvis[-1, :2] - pelvis[0, :2]) > 10.0  # about 12 s at 1.05 m/s
    flags = rec.reference.foot_stationary
    assert 0.2 < flags.mean() < 0.6
    for j, side in enumerate(("left", "right")):
        ankle = rec.reference.point(f"{side}_ankle")
        speed = np.linalg.norm(np.gradient(ankle, 0.01, axis=0), axis=1)
        assert np.median(speed[flags[:, j]]) < 0.15


def test_calibrate_from_c3d(gaitalytics_c3d, tmp_path, capsys):
    dims = calibrate_from_c3d(gaitalytics_c3d)
    assert 0.38 < dims.thigh_m["left"] < 0.45 and 0.38 < dims.shank_m["right"] < 0.46
    out = tmp_path / "s.urdf"
    assert main(["calibrate", "--from-c3d", str(gaitalytics_c3d), "-o", str(out)]) == 0
    model = SubjectModel.from_urdf(out)
    assert model.thigh_length_m("left") == pytest.approx(dims.thigh_m["left"], abs=1e-9)
    trial_dir = tmp_path / "trial"
    assert main(["import-c3d", str(gaitalytics_c3d), "-o", str(trial_dir)]) == 0
    said = capsys.readouterr().out  # Plug-in-Gait's joint centres: the import says how far from rigid they are
    assert "not rigid" in said and "hip-knee length range 26 / 26 mm" in said
    assert main(["simulate", str(trial_dir), "--sigma-dist", "0.05", "--seed", "3"]) == 0
    trial = read_trial(trial_dir)
    assert trial.n_samples == 1206 and trial.distance_sigma_m == 0.05


def test_c3d_without_plug_in_gait_is_refused(tmp_path):
    bad = tmp_path / "x.c3d"
    bad.write_bytes(b"not a c3d")
    assert main(["import-c3d", str(bad), "-o", str(tmp_path / "t")]) == 2


@pytest.mark.parametrize("sensor", ["pelvis", "left_shank", "right_shank"])
def test_integrating_simulated_imus_reproduces_reference(example_trial, example_model, sensor):
    sim = simulate_trial(example_trial.time_s, 100.0, example_trial.reference, example_model,
                         SimulationSettings(imu_noise="none"))
    pos_err, rot_err = dead_reckoning_errors(example_trial.time_s, example_trial.reference, example_model, sim,
                                             sensor)
    assert len(pos_err) > 30
    # measured (no low-pass, against the stored reference itself): median <= 0.12 cm, max <= 1.2 cm, 0.1 deg
    assert np.median(pos_err) < 0.003 and pos_err.max() < 0.015 and rot_err.max() < 1.0
    # and the check can fail: a gyro scale error of 30 % drifts beyond it
    sim.sensors[sensor].gyr *= 1.3
    _, bad = dead_reckoning_errors(example_trial.time_s, example_trial.reference, example_model, sim, sensor)
    assert bad.max() > 1.0


def test_simulator_noise_dropouts_and_outliers(example_trial, example_model):
    settings = SimulationSettings(sigma_dist_m=0.1, dropout_fraction=0.2, outlier_fraction=0.01, seed=1)
    sim = simulate_trial(example_trial.time_s, 100.0, example_trial.reference, example_model, settings)
    d = sim.distances_m
    assert 0.17 < np.isnan(d).mean() < 0.23
    ideal = simulate_trial(example_trial.time_s, 100.0, example_trial.reference, example_model,
                           SimulationSettings(imu_noise="none"))
    ratio = d / ideal.distances_m
    assert np.nanmax(ratio) > 2.0  # the outliers at 3x
    noise = (d - ideal.distances_m)[np.isfinite(d) & (ratio < 2)]
    assert 0.08 < np.std(noise) < 0.12
    acc_noise = sim.sensors["pelvis"].acc - ideal.sensors["pelvis"].acc
    assert 0.01 < np.std(acc_noise) < 0.1  # BMI160 white noise ~0.0125 m/s² plus bias


DEAD_RECKONING_MOVEMENTS = ("walk", "5-minute-walk", "jog", "walk-and-stand", "turn-180", "turn-360", "side-steps",
                            "backward-steps", "stop-and-go", "shuffle", "sit-to-stand")


@pytest.fixture(scope="module")
def template_model():
    from ckf_pin.urdf import template_path

    return SubjectModel.from_urdf(template_path())


@pytest.mark.parametrize("movement", DEAD_RECKONING_MOVEMENTS)
def test_ideal_imus_integrate_back_to_the_written_reference(template_model, movement, tmp_path):
    """C² references and no low-pass: 1-s dead reckoning lands on reference.csv itself (median <= 1 cm).

    Measured before (12 Hz low-pass, references with kinks at support switches): walk 0.38 / 0.27 /
    0.29 cm median (pelvis / shanks), up to 14 cm in a window; after: <= 0.3 cm for every movement.
    """
    from ckf_pin.movements import synthesize
    from ckf_pin.trial import write_trial

    trial = synthesize(movement, template_model, duration_s=30.0 if movement == "5-minute-walk" else 12.0, seed=0)
    write_trial(tmp_path, trial)  # the reference as written, rounded as in the file
    ref = read_trial(tmp_path, require_sensors=False).reference
    sim = simulate_trial(trial.time_s, 100.0, ref, template_model, SimulationSettings(imu_noise="none"))
    for sensor in ("pelvis", "left_shank", "right_shank"):
        pos_err, rot_err = dead_reckoning_errors(trial.time_s, ref, template_model, sim, sensor)
        assert np.median(pos_err) < 0.01 and np.median(rot_err) < 0.2, (sensor, np.median(pos_err))


@pytest.fixture(scope="module")
def walk_trial(template_model):
    from ckf_pin.movements import synthesize

    return synthesize("walk", template_model, duration_s=30.0, seed=2)


def _angle_deg(r_a, r_b):
    from scipy.spatial.transform import Rotation

    return np.rad2deg(np.linalg.norm(Rotation.from_matrix(np.swapaxes(r_a, -1, -2) @ r_b).as_rotvec(), axis=-1))


def test_options_off_keep_the_signals_and_new_options_use_their_own_draws(walk_trial, template_model):
    t, ref = walk_trial.time_s, walk_trial.reference
    base = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(sigma_dist_m=0.1, seed=4))
    off = simulate_trial(t, 100.0, ref, template_model,
                         SimulationSettings(sigma_dist_m=0.1, seed=4, orientation_error_deg=0.0, gyro_bias_dps=None,
                                            sensor_offsets=False))
    err = simulate_trial(t, 100.0, ref, template_model,
                         SimulationSettings(sigma_dist_m=0.1, seed=4, orientation_error_deg=1.0))
    for sensor in base.sensors:
        a, b, c = base.sensors[sensor], off.sensors[sensor], err.sensors[sensor]
        np.testing.assert_array_equal(a.acc, b.acc)
        np.testing.assert_array_equal(a.quat_wxyz, b.quat_wxyz)
        np.testing.assert_array_equal(a.acc, c.acc)  # the orientation error draws from its own generator
        np.testing.assert_array_equal(a.gyr, c.gyr)
        assert not np.allclose(a.quat_wxyz, c.quat_wxyz)
    np.testing.assert_array_equal(base.distances_m, err.distances_m)


def test_orientation_error_is_slow_and_of_the_rms_asked_for(walk_trial, template_model):
    from ckf_pin.conventions import quat_wxyz_to_matrix

    t, ref = walk_trial.time_s, walk_trial.reference
    true = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(imu_noise="none"))
    for rms in (0.5, 1.0, 2.0):
        sim = simulate_trial(t, 100.0, ref, template_model,
                             SimulationSettings(imu_noise="none", orientation_error_deg=rms, seed=3))
        for sensor in sim.sensors:
            r_true = quat_wxyz_to_matrix(true.sensors[sensor].quat_wxyz)
            r_stated = quat_wxyz_to_matrix(sim.sensors[sensor].quat_wxyz)
            angle = _angle_deg(r_true, r_stated)
            assert abs(np.sqrt(np.mean(angle ** 2)) / rms - 1) < 0.3
            assert np.max(np.abs(np.diff(angle))) < 0.1 * rms  # slowly varying: < 10 % of the RMS per sample
            # mostly heading: the world-frame error rotation is mostly about the vertical
            from scipy.spatial.transform import Rotation
            rv = Rotation.from_matrix(r_stated @ np.swapaxes(r_true, -1, -2)).as_rotvec()
            assert np.corrcoef(rv[:-50, 2], rv[50:, 2])[0, 1] > 0.5  # correlated over seconds (tau 20 s)
            assert np.mean(rv[:, 2] ** 2) > np.mean(rv[:, 0] ** 2 + rv[:, 1] ** 2)
            np.testing.assert_allclose(sim.sensors[sensor].acc, true.sensors[sensor].acc)
    with pytest.raises(ValueError, match="orientation_error_deg"):
        SimulationSettings(orientation_error_deg=-1.0)
    with pytest.raises(ValueError, match="orientation='true'"):
        SimulationSettings(orientation_error_deg=1.0, orientation="vqf")


def test_gyro_bias_option(walk_trial, template_model):
    t, ref = walk_trial.time_s, walk_trial.reference
    ideal = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(imu_noise="none"))
    biased = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(imu_noise="none", gyro_bias_dps=0.5))
    biases = []
    for sensor in ideal.sensors:
        diff = np.rad2deg(biased.sensors[sensor].gyr - ideal.sensors[sensor].gyr)
        assert np.ptp(diff, axis=0).max() < 1e-9  # constant
        biases.append(diff[0])
        np.testing.assert_array_equal(biased.sensors[sensor].acc, ideal.sensors[sensor].acc)
    assert 0.15 < np.sqrt(np.mean(np.square(biases))) < 1.2  # 9 draws of sigma 0.5 deg/s
    # bmi160 with the default bias against a zero constant bias: only the constant part differs
    a = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(seed=1))
    b = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(seed=1, gyro_bias_dps=0.0))
    d = np.rad2deg(a.sensors["pelvis"].gyr - b.sensors["pelvis"].gyr)
    assert np.ptp(d, axis=0).max() < 1e-9 and 0 < np.abs(d[0]).max() < 0.5


def test_sensor_offsets_are_stated_and_simulated(walk_trial, template_model, tmp_path):
    from ckf_pin.trial import write_trial

    t, ref = walk_trial.time_s, walk_trial.reference
    settings = SimulationSettings(imu_noise="none", sensor_offsets=True, distance_between="sensors", seed=5)
    sim = simulate_trial(t, 100.0, ref, template_model, settings)
    write_trial(tmp_path, sim)
    back = read_trial(tmp_path)
    plain = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(imu_noise="none", seed=5))
    for sensor, rec in back.sensors.items():
        p = rec.position_m
        np.testing.assert_allclose(p, sim.sensors[sensor].position_m, atol=1e-9)
        assert _angle_deg(np.eye(3), rec.segment_from_sensor) > 1.0  # a real, non-identity mounting
        if sensor == "pelvis":
            assert -0.12 <= p[0] <= -0.08 and 0.0 <= p[2] <= 0.08
        else:
            side = sensor.split("_")[0]
            assert 0.05 <= np.hypot(p[0], p[1]) <= 0.10
            assert -0.7 <= p[2] / template_model.shank_length_m(side) <= -0.4
        # the signals come from that position and mounting: dead reckoning with the stated placement
        # lands on the sensor path; with the model's placement it does not
        pos_err, rot_err = dead_reckoning_errors(t, back.reference, template_model, back, sensor)
        assert np.median(pos_err) < 0.005 and np.median(rot_err) < 0.1
        wrong = read_trial(tmp_path)
        model_mount, model_pos = template_model.sensor_placement(sensor)
        wrong.sensors[sensor].position_m = model_pos
        wrong_err, _ = dead_reckoning_errors(t, wrong.reference, template_model, wrong, sensor)
        assert np.median(wrong_err) > 2 * np.median(pos_err) + 0.002
        wrong.sensors[sensor].position_m = p
        wrong.sensors[sensor].segment_from_sensor = model_mount
        _, wrong_rot = dead_reckoning_errors(t, wrong.reference, template_model, wrong, sensor)
        assert np.median(wrong_rot) > 1.0
        assert not np.allclose(rec.acc, plain.sensors[sensor].acc, atol=0.1)
    # distances between the sensors: the stated positions carried by the reference segment poses
    from ckf_pin.conventions import POINTS, SEGMENTS
    from ckf_pin.simulate import SEGMENT_ORIGIN

    def sensor_path(sensor):
        r = ref.rotations_world[:, SEGMENTS.index(sensor)]
        return ref.points_world[:, POINTS.index(SEGMENT_ORIGIN[sensor])] + r @ back.sensors[sensor].position_m

    for j, shank in enumerate(("left_shank", "right_shank")):
        expected = np.linalg.norm(sensor_path(shank) - sensor_path("pelvis"), axis=1)
        np.testing.assert_allclose(sim.distances_m[:, j], expected, atol=1e-9)


def test_shank_wobble_is_band_limited_on_the_shanks_only_and_raises_the_stance_level(walk_trial, template_model):
    from scipy.signal import welch

    from ckf_pin.estimator import EstimatorSettings, prepare_trial
    from ckf_pin.preprocessing import window_mean_acc_norm

    t, ref = walk_trial.time_s, walk_trial.reference
    realistic = {"sigma_dist_m": 0.1, "seed": 5, "orientation_error_deg": 1.0, "sensor_offsets": True,
                 "gyro_bias_dps": 0.5}  # every other option on: the wobble must draw from a generator of its own
    base = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(**realistic))
    wob = simulate_trial(t, 100.0, ref, template_model, SimulationSettings(**realistic, shank_wobble_m_s2=0.45))
    for sensor in base.sensors:
        np.testing.assert_array_equal(base.sensors[sensor].gyr, wob.sensors[sensor].gyr)
        np.testing.assert_array_equal(base.sensors[sensor].quat_wxyz, wob.sensors[sensor].quat_wxyz)
        np.testing.assert_array_equal(base.sensors[sensor].position_m, wob.sensors[sensor].position_m)
    np.testing.assert_array_equal(base.sensors["pelvis"].acc, wob.sensors["pelvis"].acc)
    np.testing.assert_array_equal(base.distances_m, wob.distances_m)
    for shank in ("left_shank", "right_shank"):
        added = wob.sensors[shank].acc - base.sensors[shank].acc
        np.testing.assert_allclose(added.std(axis=0), 0.45, rtol=1e-9)
        for axis in range(3):  # 2-20 Hz, 2nd order: ~3000x more power inside than below 0.8 or above 35 Hz
            f, power = welch(added[:, axis], fs=100.0, nperseg=256)
            assert power[(f > 3) & (f < 15)].mean() > 1000 * power[(f < 0.8) | (f > 35)].mean()
    # the stationary windows' mean |u_ankle| rises from the suite's ~0.1-0.2 towards the real shanks' ~0.7 m/s²
    u = [prepare_trial(trial, template_model, EstimatorSettings()).pre.free_acceleration for trial in (base, wob)]
    for leg in (0, 1):
        levels = [np.median(window_mean_acc_norm(x[:, 3 + 3 * leg:6 + 3 * leg], 100.0)[ref.foot_stationary[:, leg]])
                  for x in u]
        assert levels[0] < 0.35 and 0.6 < levels[1] < 1.1, (leg, levels)
    with pytest.raises(ValueError, match="shank_wobble_m_s2"):
        SimulationSettings(shank_wobble_m_s2=-0.1)


def test_simulate_cli_options(tmp_path, capsys, template_model):
    from ckf_pin.urdf import template_path

    from ckf_pin.conventions import quat_wxyz_to_matrix

    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in ("--orientation-error-deg", "--orientation-error-tau", "--gyro-bias-dps", "--sensor-offsets",
                   "--cutoff-hz", "--misalignment-deg", "--shank-wobble"):
        assert option in text
    out = tmp_path / "walk"
    assert main(["synth", "walk", "--model", str(template_path()), "--duration", "10", "-o", str(out)]) == 0
    for bad, option in ((["--orientation-error-deg", "-1"], "--orientation-error-deg"),
                        (["--gyro-bias-dps", "-0.1"], "--gyro-bias-dps"), (["--dropouts", "1.5"], "--dropouts"),
                        (["--cutoff-hz", "nan"], "--cutoff-hz"), (["--sigma-dist", "-1"], "--sigma-dist"),
                        (["--shank-wobble", "-0.2"], "--shank-wobble")):
        with pytest.raises(SystemExit) as exc:
            main(["simulate", str(out), *bad])
        assert exc.value.code == 2 and option in capsys.readouterr().err
    assert main(["simulate", str(out), "--shank-wobble", "21"]) == 2
    assert "--shank-wobble" in capsys.readouterr().err
    short = tmp_path / "short"  # 10 samples: too short for the wobble's band-pass, refused rather than a traceback
    assert main(["synth", "walk", "--model", str(template_path()), "--duration", "0.1", "-o", str(short)]) == 0
    assert main(["simulate", str(short), "--shank-wobble", "0.45"]) == 2
    assert "16 samples" in capsys.readouterr().err
    assert main(["simulate", str(out), "--orientation", "vqf", "--orientation-error-deg", "1"]) == 2
    assert "--orientation-error-deg" in capsys.readouterr().err
    assert main(["simulate", str(out), "--imu-noise", "none", "--orientation-error-deg", "1.5", "--sensor-offsets",
                 "--gyro-bias-dps", "0.2", "--seed", "2"]) == 0
    trial = read_trial(out)
    rec = trial.sensors["left_shank"]
    assert rec.position_m[2] < -0.1 and _angle_deg(np.eye(3), rec.segment_from_sensor) > 1.0
    r_true = trial.reference.rotation("left_shank") @ rec.segment_from_sensor
    angle = _angle_deg(r_true, quat_wxyz_to_matrix(rec.quat_wxyz))
    assert 1.0 < np.sqrt(np.mean(angle ** 2)) < 2.0
