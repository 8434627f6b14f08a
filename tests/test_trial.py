"""The trial format: round trip and every refusal names file, field and expectation."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from ckf_pin.examples import example_path

from ckf_pin import InputError
from ckf_pin.trial import read_trial, write_trial


@pytest.fixture
def trial_dir(tmp_path):
    dst = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), dst)
    return dst


def edit_csv(path, fn):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    header, rows = fn(header, rows)
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")


def test_round_trip(trial_dir, tmp_path):
    trial = read_trial(trial_dir)
    assert trial.n_samples == 1206 and trial.sampling_rate_hz == 100.0
    out = write_trial(tmp_path / "copy", trial, model_file=str(trial.model_path))
    again = read_trial(out)
    for s in trial.sensors:
        np.testing.assert_allclose(again.sensors[s].acc, trial.sensors[s].acc, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(again.sensors[s].quat_wxyz, trial.sensors[s].quat_wxyz, atol=1e-9)
    np.testing.assert_allclose(again.distances_m, trial.distances_m, rtol=1e-9)
    np.testing.assert_allclose(again.reference.points_world, trial.reference.points_world, atol=1e-9)
    np.testing.assert_allclose(again.reference.rotations_world, trial.reference.rotations_world, atol=1e-8)
    assert np.array_equal(again.reference.foot_stationary, trial.reference.foot_stationary)


def test_distance_dropouts_are_valid(trial_dir):
    def blank(header, rows):
        for r in rows[100:140]:
            r[1] = ""
        rows[200][2] = "nan"
        return header, rows
    edit_csv(trial_dir / "distances.csv", blank)
    trial = read_trial(trial_dir)
    assert np.isnan(trial.distances_m[100:140, 0]).all() and np.isnan(trial.distances_m[200, 1])


def test_short_imu_gap_is_interpolated_long_burst_refused(trial_dir):
    def gap(n):
        def fn(header, rows):
            for r in rows[300:300 + n]:
                r[header.index("acc_x")] = "nan"
            return header, rows
        return fn
    edit_csv(trial_dir / "pelvis.csv", gap(3))
    assert read_trial(trial_dir).sensors["pelvis"].interpolated_samples == 3
    edit_csv(trial_dir / "pelvis.csv", gap(40))
    with pytest.raises(InputError, match=r"pelvis.csv: acc \(rows 302-341\).*NaN"):
        read_trial(trial_dir)


@pytest.mark.parametrize("case, pattern", [
    ("missing_toml", r"trial.toml: file: not found"),
    ("bad_format", r"trial.toml: format: expected 'ckf-pin-trial/1'"),
    ("missing_sensor_file", r"left_shank.csv: file: not found"),
    ("missing_column", r"right_shank.csv: gyr_y: column missing"),
    ("non_increasing", r"pelvis.csv: time_s \(row 12\): time does not increase"),
    ("irregular", r"pelvis.csv: time_s \(row 52\): irregular step"),
    ("rate", r"pelvis.csv: time_s: median step .* sampling_rate_hz = 200"),
    ("lengths", r"left_shank.csv: rows: 1205 samples, but pelvis.csv has 1206"),
    ("quaternion", r"pelvis.csv: quat_w..quat_z \(row 11\): quaternion norm"),
    ("unknown_sensor", r"trial.toml: sensors.left_thigh: unknown sensor name"),
    ("deg_s", r"right_shank.csv: gyr_x, gyr_y, gyr_z: .* deg/s"),
    ("acc_in_g", r"pelvis.csv: acc_x, acc_y, acc_z: .* in g"),
    ("distance_length", r"distances.csv: rows: 1200 samples, but the IMUs have 1206"),
    ("negative_distance", r"distances.csv: pelvis_left_ankle_m \(row 6\): negative distance"),
])
def test_refusals(trial_dir, case, pattern):
    toml = trial_dir / "trial.toml"
    if case == "missing_toml":
        toml.unlink()
    elif case == "bad_format":
        toml.write_text(toml.read_text().replace("ckf-pin-trial/1", "ckf-pin-trial/2"))
    elif case == "missing_sensor_file":
        (trial_dir / "left_shank.csv").unlink()
    elif case == "missing_column":
        edit_csv(trial_dir / "right_shank.csv", lambda h, r: ([c if c != "gyr_y" else "gyro_y" for c in h], r))
    elif case == "non_increasing":
        edit_csv(trial_dir / "pelvis.csv", lambda h, r: (h, r[:10] + [r[9]] + r[11:]))
    elif case == "irregular":
        def fn(h, r):
            r[50][0] = str(float(r[50][0]) + 0.004)
            return h, r
        edit_csv(trial_dir / "pelvis.csv", fn)
    elif case == "rate":
        toml.write_text(toml.read_text().replace("sampling_rate_hz = 100.0", "sampling_rate_hz = 200.0"))
    elif case == "lengths":
        edit_csv(trial_dir / "left_shank.csv", lambda h, r: (h, r[:-1]))
    elif case == "quaternion":
        def fn(h, r):
            r[9][h.index("quat_w")] = "0.5"
            return h, r
        edit_csv(trial_dir / "pelvis.csv", fn)
    elif case == "unknown_sensor":
        toml.write_text(toml.read_text() + '\n[sensors.left_thigh]\nfile = "left_thigh.csv"\n')
    elif case == "deg_s":
        def fn(h, r):
            for row in r:
                for c in ("gyr_x", "gyr_y", "gyr_z"):
                    row[h.index(c)] = str(float(row[h.index(c)]) * 180 / np.pi)
            return h, r
        edit_csv(trial_dir / "right_shank.csv", fn)
    elif case == "acc_in_g":
        def fn(h, r):
            for row in r:
                for c in ("acc_x", "acc_y", "acc_z"):
                    row[h.index(c)] = str(float(row[h.index(c)]) / 9.81)
            return h, r
        edit_csv(trial_dir / "pelvis.csv", fn)
    elif case == "distance_length":
        edit_csv(trial_dir / "distances.csv", lambda h, r: (h, r[:1200]))
    elif case == "negative_distance":
        def fn(h, r):
            r[4][1] = "-0.2"
            return h, r
        edit_csv(trial_dir / "distances.csv", fn)
    with pytest.raises(InputError, match=pattern):
        read_trial(trial_dir)


@pytest.mark.parametrize(("value", "expected"), [("true", "finite number (m)"), ("nan", "finite number (m)"),
                                                 ("-0.1", ">= 0 (m)"), ('"0.1"', "finite number (m)")])
def test_distance_sigma_must_be_a_finite_number(trial_dir, value, expected):
    toml = trial_dir / "trial.toml"
    toml.write_text(toml.read_text().replace("sigma_m = 0.1", f"sigma_m = {value}"))
    with pytest.raises(InputError, match="distances.sigma_m") as err:
        read_trial(trial_dir)
    assert expected in str(err.value) and str(toml) in str(err.value)


def test_an_imu_only_trial_runs_with_its_own_subject_urdf_and_a_standing_start(tmp_path, capsys):
    """The README's own-IMU flow: a trial of IMUs alone (no reference, no distances, no [subject] model) and
    `calibrate -o TRIAL/subject.urdf`: `run --algorithm ckf-3imu` takes that model and starts from standing."""
    from ckf_pin.urdf import template_path

    from ckf_pin import SubjectModel
    from ckf_pin.cli import main
    from ckf_pin.movements import synthesize
    from ckf_pin.simulate import SimulationSettings, simulate_trial

    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("walk", model, duration_s=8.0, seed=1, standing_start_s=2.0)
    trial = simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(seed=1))
    trial.reference, trial.distances_m = None, None
    directory = write_trial(tmp_path / "walk01", trial)
    assert "subject" not in (directory / "trial.toml").read_text()
    out = tmp_path / "estimate.csv"
    assert main(["run", str(directory), "--algorithm", "ckf-3imu", "-o", str(out)]) == 2
    assert "no model given" in capsys.readouterr().err
    assert main(["calibrate", "--height", "1.75", "--sex", "male", "-o", str(directory / "subject.urdf")]) == 0
    assert read_trial(directory).model_path == (directory / "subject.urdf").resolve()
    for causal in ([], ["--causal"]):
        assert main(["run", str(directory), "--algorithm", "ckf-3imu", "-o", str(out), "--force", *causal]) == 0
        assert out.is_file()
