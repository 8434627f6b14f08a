"""Calibration: requested lengths reach the model; the table path; every refusal."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from ckf_pin.calibration import (
    dimensions_from_inputs,
    lengths_from_stature,
    urdf_string,
    write_subject_urdf,
)
from ckf_pin.urdf import template_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.cli import main


def run_cli(*args: str) -> int:
    return main(list(args))


def test_measured_lengths_reach_the_model(tmp_path):
    out = tmp_path / "s.urdf"
    code = run_cli("calibrate", "--pelvis-width", "0.18", "--thigh", "0.45", "--shank", "0.43",
                   "--left-shank", "0.425", "--pelvis-imu=-0.09,0.01,0.04", "--output", str(out))
    assert code == 0
    m = SubjectModel.from_urdf(out)
    assert abs(m.pelvis_width_m - 0.18) < 1e-9
    assert abs(m.thigh_length_m("left") - 0.45) < 1e-9 and abs(m.thigh_length_m("right") - 0.45) < 1e-9
    assert abs(m.shank_length_m("left") - 0.425) < 1e-9 and abs(m.shank_length_m("right") - 0.43) < 1e-9
    _, p = m.sensor_placement("pelvis")
    assert list(p) == pytest.approx([-0.09, 0.01, 0.04], abs=1e-9)


def test_anthropometric_path_gives_dumas_table_numbers(tmp_path):
    # Dumas 2007 Table 2 at the reference statures: 432/433 mm (male 1774 mm), 379/388 mm (female 1610 mm)
    male = lengths_from_stature(1.774, "male")
    assert male.thigh_m == pytest.approx(0.432) and male.shank_m == pytest.approx(0.433)
    female = lengths_from_stature(1.610, "female")
    assert female.thigh_m == pytest.approx(0.379) and female.shank_m == pytest.approx(0.388)
    out = tmp_path / "m.urdf"
    assert run_cli("calibrate", "--height", "1.80", "--sex", "male", "-o", str(out)) == 0
    m = SubjectModel.from_urdf(out)
    assert m.thigh_length_m("left") == pytest.approx(0.432 * 1.80 / 1.774, abs=1e-9)
    assert m.shank_length_m("right") == pytest.approx(0.433 * 1.80 / 1.774, abs=1e-9)


def test_subject_toml(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('name = "S01"\nheight_m = 1.65\nsex = "female"\nleft_thigh_m = 0.40\n'
                    '[sensor_position_m]\nleft_shank = [0.05, 0.0, -0.30]\n')
    out = tmp_path / "s.urdf"
    assert run_cli("calibrate", "--subject", str(toml), "-o", str(out)) == 0
    m = SubjectModel.from_urdf(out)
    assert m.thigh_length_m("left") == pytest.approx(0.40, abs=1e-9)
    assert m.thigh_length_m("right") == pytest.approx(0.379 * 1.65 / 1.61, abs=1e-9)
    assert m.sensor_placement("left_shank")[1][0] == pytest.approx(0.05)


@pytest.mark.parametrize("args, field", [
    (["--thigh", "0", "--shank", "0.4", "--pelvis-width", "0.2"], "thigh"),
    (["--thigh", "-0.4", "--shank", "0.4", "--pelvis-width", "0.2"], "thigh"),
    (["--thigh", "3", "--shank", "0.4", "--pelvis-width", "0.2"], "thigh"),
    (["--thigh", "450", "--shank", "430", "--pelvis-width", "180"], "mm"),
    (["--thigh", "0.45", "--shank", "0.43"], "pelvis_width"),
    (["--height", "1.75", "--sex", "male", "--thigh", "0.65"], "of the height"),
    (["--height", "1.75"], "sex"),
    (["--height", "17.5", "--sex", "male"], "height"),
    (["--height", "1.75", "--sex", "male", "--left-thigh", "0.30", "--right-thigh", "0.45"], "differ"),
    (["--height", "1.75", "--sex", "male", "--pelvis-imu", "2,0,0"], "pelvis_imu"),
])
def test_implausible_values_are_refused_and_nothing_written(tmp_path, capsys, args, field):
    out = tmp_path / "bad.urdf"
    code = run_cli("calibrate", *args, "--output", str(out))
    err = capsys.readouterr().err
    assert code == 2
    assert field in err
    assert not out.exists()


def test_unknown_toml_key_is_refused(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text("height_m = 1.7\nsex = 'male'\nthigh_length = 0.4\n")
    with pytest.raises(InputError, match="thigh_length"):
        from ckf_pin.calibration import dimensions_from_toml
        dimensions_from_toml(toml)


def test_writer_refuses_without_writing(tmp_path):
    dims = dimensions_from_inputs(height_m=1.7, sex="male")
    bad = type(dims)(pelvis_width_m=-1.0, thigh_m=dims.thigh_m, shank_m=dims.shank_m)
    with pytest.raises(InputError):
        write_subject_urdf(bad, tmp_path / "x.urdf")
    assert not (tmp_path / "x.urdf").exists()


def test_bundled_template_is_the_writer_output():
    dims = dimensions_from_inputs(height_m=1.75, sex="male", name="lower_body_template")
    assert template_path().read_text() == urdf_string(dims)


def test_console_script_help_and_exit_codes():
    exe = str(Path(sys.executable).with_name("ckf-pin"))
    ok = subprocess.run([exe, "calibrate", "--help"],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "--height" in ok.stdout
    bad = subprocess.run([exe, "calibrate", "--height", "x", "-o", "y"],
                         capture_output=True, text=True)
    assert bad.returncode == 2


# --------------------------------------------------------------------------- knee frontal offset
def test_knee_frontal_offset_is_measured_from_a_reference_and_reaches_the_urdf(tmp_path, capsys):
    """The Vicon treadmill walk's Plug-in-Gait thigh sits 8.7 deg (left) and -18.3 deg (right) out of the
    shank's sagittal plane; both halves of the recording give the same within 0.5 deg, and
    ``calibrate --knee-alignment-from`` writes it into a URDF that Pinocchio loads with it."""
    import numpy as np
    from ckf_pin.calibration import knee_frontal_offsets_deg
    from ckf_pin.examples import example_path

    from ckf_pin.trial import read_trial

    trial = read_trial(example_path("treadmill_walk"))
    ref, n = trial.reference, len(trial.time_s)
    whole = knee_frontal_offsets_deg(ref.points_world, ref.rotations_world)
    assert whole["left"] == pytest.approx(8.7, abs=0.3) and whole["right"] == pytest.approx(-18.3, abs=0.3)
    for part in (slice(0, n // 2), slice(n // 2, n)):
        half = knee_frontal_offsets_deg(ref.points_world[part], ref.rotations_world[part])
        assert all(abs(half[s] - whole[s]) < 0.5 for s in whole), half
    out = tmp_path / "aligned.urdf"
    subject = tmp_path / "s.toml"
    subject.write_text('height_m = 1.75\nsex = "male"\n[knee_frontal_offset_deg]\n'
                       + "".join(f"{s} = {whole[s]!r}\n" for s in whole))
    assert run_cli("calibrate", "--subject", str(subject), "-o", str(out)) == 0
    assert ("knee hinge L thigh z/x +0.0/+8.7, shank z/x +0.0/+0.0 deg, R thigh z/x +0.0/-18.3, shank z/x "
            "+0.0/+0.0 deg") in (
        capsys.readouterr().out)
    model = SubjectModel.from_urdf(out)
    eye = np.repeat(np.eye(3)[None], 1, axis=0)
    for side in ("left", "right"):
        g = model.leg_geometry(eye, eye, eye)[side]
        thigh_up = -g.knee_from_hip_straight[0] / model.thigh_length_m(side)  # shank frame = world here
        assert np.degrees(np.arcsin(thigh_up[1])) == pytest.approx(whole[side], abs=1e-6)


def _hinge_motion(hinge_deg, n=400, seed=0):
    """Random thigh orientations and a knee ``before Ry(theta) after`` flexing 0-70 deg."""
    import numpy as np
    from ckf_pin.calibration.knee_alignment import hinge_rotations
    from scipy.spatial.transform import Rotation

    from ckf_pin.conventions import rot_y

    before, after = hinge_rotations(hinge_deg)
    theta = np.radians(35.0 - 35.0 * np.cos(np.linspace(0.0, 6 * np.pi, n)))
    r_thigh = Rotation.random(n, random_state=seed).as_matrix()
    r_shank = r_thigh @ before @ rot_y(theta) @ after
    rotations = np.repeat(np.eye(3)[None, None], n, axis=0).repeat(5, axis=1)
    for side in ("left", "right"):
        rotations[:, 1 if side == "left" else 3] = r_thigh
        rotations[:, 2 if side == "left" else 4] = r_shank
    points = np.zeros((n, 7, 3))
    for hip, knee in ((1, 2), (4, 5)):
        points[:, knee] = points[:, hip] - 0.4 * r_thigh[:, :, 2]
    return points, rotations, theta


@pytest.mark.parametrize("hinge", [(0.0, 0.0, 0.0, 0.0), (0.0, 8.0, 0.0, 0.0), (5.0, -12.0, 20.0, 15.0),
                                   (11.0, 17.0, -36.0, -27.0)])
def test_knee_hinge_fit_recovers_the_hinge_and_the_urdf_reproduces_it(hinge, tmp_path):
    """A knee built as ``Rz Rx Ry(theta) Rz Rx`` is fitted back within 0.3 deg (the ridge's pull), the URDF
    written with it poses the shank by that rotation at every angle, and its knee angle is theta."""
    import numpy as np
    from ckf_pin.calibration import dimensions_from_inputs, fit_knee_hinges, write_subject_urdf
    from ckf_pin.calibration.knee_alignment import hinge_rotations

    from ckf_pin.conventions import rot_y

    points, rotations, theta = _hinge_motion(hinge)
    fits = fit_knee_hinges(points, rotations)
    for side in ("left", "right"):
        assert np.allclose(fits[side].hinge_deg, hinge, atol=0.3), fits[side]
        assert fits[side].misfit_deg < 0.05
    dims = dimensions_from_inputs(height_m=1.75, sex="male", knee_hinge_deg={"left": hinge, "right": hinge})
    model = SubjectModel.from_urdf(write_subject_urdf(dims, tmp_path / "h.urdf"))
    before, after = hinge_rotations(hinge)
    for angle in (0.0, 0.4, 1.2):
        q = model.configuration(np.zeros(3), np.eye(3), {s: np.zeros(3) for s in ("left", "right")},
                                {"left": angle, "right": angle})
        for side in ("left", "right"):
            r_t, _ = model.frame_placement(q, f"{side}_thigh")
            r_s, _ = model.frame_placement(q, f"{side}_shank")
            assert np.allclose(r_t.T @ r_s, before @ rot_y(angle) @ after, atol=1e-12)
            assert model.knee_flexion_from_rotations(r_t, r_s, side) == pytest.approx(angle, abs=1e-12)
            assert np.allclose(model.knee_axis_thigh(side), before @ np.array([0.0, 1.0, 0.0]), atol=1e-12)
    plain = model.with_hinge_knees()
    assert plain.knees_are_plain_hinges and model.knees_are_plain_hinges == (not any(hinge))
    assert all(np.allclose(plain.knee_axis_shank(s), (0, 1, 0)) for s in ("left", "right"))
    assert plain.thigh_length_m("left") == pytest.approx(model.thigh_length_m("left"), abs=1e-12)


def test_knee_hinge_fit_of_the_treadmill_walk(tmp_path, capsys):
    """On the Vicon walk the fitted hinge leaves 2-4 deg of misfit against 13-17 deg for the frontal offset
    alone, both halves of the recording agree within 2 deg, and ``--knee-alignment-from`` writes it."""
    import numpy as np
    from ckf_pin.calibration import fit_knee_hinges, hinge_text
    from ckf_pin.examples import example_path

    from ckf_pin.trial import read_trial

    ref = read_trial(example_path("treadmill_walk")).reference
    n = len(ref.points_world)
    whole = fit_knee_hinges(ref.points_world, ref.rotations_world)
    for side, fit in whole.items():
        assert 2.0 < fit.misfit_deg < 4.0 and 13.0 < fit.frontal_offset_misfit_deg < 18.0, fit
        for part in (slice(0, n // 2), slice(n // 2, n)):
            half = fit_knee_hinges(ref.points_world[part], ref.rotations_world[part])[side]
            assert np.allclose(half.hinge_deg, fit.hinge_deg, atol=2.0), (half, fit)
    out = tmp_path / "aligned.urdf"
    assert run_cli("calibrate", "--height", "1.75", "--sex", "male", "--knee-alignment-from",
                   str(example_path("treadmill_walk")), "-o", str(out)) == 0
    printed = capsys.readouterr().out
    left, right = (hinge_text(whole[s].hinge_deg) for s in ("left", "right"))
    assert f"knee hinge L {left}, R {right}" in printed
    model = SubjectModel.from_urdf(out)
    for side in ("left", "right"):
        assert np.degrees(np.arccos(model.knee_axis_shank(side)[1])) > 15.0  # the fitted axis, not the shank's y


def test_knee_hinge_refusals(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    for body, field in (("[knee_hinge_deg]\nleft = [0, 0, 50, 0]\n", "knee_hinge_deg.left"),
                        ("[knee_hinge_deg]\nleft = [0, 0, 0]\n", "knee_hinge_deg.left"),
                        ("[knee_hinge_deg]\nleft = [0, true, 0, 0]\n", "knee_hinge_deg.left"),
                        ("[knee_hinge_deg]\nmiddle = [0, 0, 0, 0]\n", "knee_hinge_deg.middle"),
                        ("[knee_hinge_deg]\nleft = [0, 1, 0, 0]\n[knee_frontal_offset_deg]\nleft = 2.0\n",
                         "knee_frontal_offset_deg.left, knee_hinge_deg.left")):
        bad.write_text('height_m = 1.75\nsex = "male"\n' + body)
        assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "a.urdf")) == 2, body
        assert field in capsys.readouterr().err, body
    assert not (tmp_path / "a.urdf").exists()


def test_knee_frontal_offset_refusals(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text('height_m = 1.75\nsex = "male"\n[knee_frontal_offset_deg]\nleft = 40.0\n')
    assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "a.urdf")) == 2
    assert "knee_frontal_offset_deg.left" in capsys.readouterr().err
    bad.write_text('height_m = 1.75\nsex = "male"\n[knee_frontal_offset_deg]\nmiddle = 1.0\n')
    assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "a.urdf")) == 2
    assert "knee_frontal_offset_deg.middle" in capsys.readouterr().err
    bad.write_text('height_m = 1.75\nsex = "male"\n[knee_frontal_offset_deg]\nleft = true\n')
    assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "a.urdf")) == 2
    assert "knee_frontal_offset_deg.left" in capsys.readouterr().err
    assert not (tmp_path / "a.urdf").exists()


def test_knee_alignment_needs_a_reference(tmp_path, capsys):
    import shutil

    from ckf_pin.examples import example_path

    trial = tmp_path / "t"
    shutil.copytree(example_path("treadmill_walk"), trial)
    toml = (trial / "trial.toml").read_text()
    start = toml.index("[reference]")
    end = toml.find("\n[", start + 1)
    (trial / "trial.toml").write_text(toml[:start] + (toml[end + 1:] if end >= 0 else ""))
    (trial / "reference.csv").unlink()
    out = tmp_path / "a.urdf"
    assert run_cli("calibrate", "--height", "1.75", "--sex", "male", "--knee-alignment-from", str(trial),
                   "-o", str(out)) == 2
    err = capsys.readouterr().err
    assert "reference" in err and "--knee-alignment-from" in err, err
    assert not out.exists()


def test_knee_hinges_no_model_accepts_are_refused_naming_the_subject_file(tmp_path, capsys):
    """Angles within ±45 deg whose straightest leg a loaded URDF would refuse (thigh and shank lines 80 deg
    apart) are refused on the subject file's field, before any URDF is written (not on the URDF that would
    have been written); the largest accepted angles load."""
    bad = tmp_path / "s.toml"
    bad.write_text('height_m = 1.75\nsex = "male"\n[knee_hinge_deg]\nleft = [45, 0, 45, 45]\n')
    assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "ok.urdf")) == 0
    capsys.readouterr()
    for hinge, words in (("[0, 40, 0, 40]", "straightest leg bent by 80 deg"),
                         ("[0, 0, 0, 46]", "within ±45 deg")):
        bad.write_text(f'height_m = 1.75\nsex = "male"\n[knee_hinge_deg]\nleft = {hinge}\n')
        assert run_cli("calibrate", "--subject", str(bad), "-o", str(tmp_path / "a.urdf")) == 2, hinge
        err = capsys.readouterr().err
        assert "s.toml" in err and "knee_hinge_deg.left" in err and words in err, err
    assert not (tmp_path / "a.urdf").exists()
