"""Export to OpenSim (.mot, OpenSense .sto) and C3D, read back with the real opensim and ezc3d packages."""

from __future__ import annotations

import ezc3d
import numpy as np
import opensim
import pytest
from scipy.spatial.transform import Rotation

from ckf_pin.cli import main
from ckf_pin.conventions import POINTS, SEGMENTS, intrinsic_yxz
from ckf_pin.estimator import Estimator, EstimatorSettings, write_estimate
from ckf_pin.export import IMU_BODIES, MOT_COLUMNS, OPENSIM_FROM_WORLD
from ckf_pin.trial import read_reference

C = OPENSIM_FROM_WORLD


@pytest.fixture(scope="module")
def exported(example_trial, tmp_path_factory):
    """A CKF-3IMU+D estimate of the real trial, its CSV, and the three exports made by the CLI.

    With the example's subject as first imported (a hinge knee without frontal offset, as the generic
    OpenSim model's): the OpenSim pose then reproduces every segment of the estimate.
    """
    from pathlib import Path

    from ckf_pin import SubjectModel

    hinge = SubjectModel.from_urdf(Path(__file__).parent / "golden" / "treadmill_walk_hinge.urdf")
    tmp = tmp_path_factory.mktemp("export")
    result = Estimator(EstimatorSettings(algorithm="ckf-3imu+d"), progress=False).estimate(example_trial, hinge)
    csv = tmp / "estimate.csv"
    write_estimate(csv, result)
    # the CSV carries quaternions to 10 significant digits: compare against what the file holds
    time_s, pose = read_reference(csv)
    files = {"mot": tmp / "walk.mot", "sto": tmp / "walk.sto", "c3d": tmp / "walk.c3d",
             "mot_mid": tmp / "walk_mid.mot"}
    assert main(["export", str(csv), "-o", str(files["mot"])]) == 0
    assert main(["export", str(csv), "--format", "sto", "-o", str(files["sto"])]) == 0
    assert main(["export", str(csv), "-o", str(files["c3d"])]) == 0
    assert main(["export", str(csv), "-o", str(files["mot_mid"]), "--pelvis-origin", "mid-pelvis"]) == 0
    return {"result": result, "csv": csv, "time_s": time_s, "pose": pose, **files}


def _table(path) -> tuple[list[str], np.ndarray, np.ndarray]:
    table = opensim.TimeSeriesTable(str(path))
    labels = list(table.getColumnLabels())
    times = np.array(table.getIndependentColumn())
    data = np.array([[table.getDependentColumn(c)[i] for c in labels] for i in range(table.getNumRows())])
    return labels, times, data


def test_mot_reads_in_opensim_with_rajagopal_names_in_degrees(exported):
    storage = opensim.Storage(str(exported["mot"]))
    assert storage.isInDegrees()
    assert storage.getSize() == len(exported["time_s"])
    labels, times, data = _table(exported["mot"])
    assert labels == list(MOT_COLUMNS)
    np.testing.assert_allclose(times, exported["time_s"], atol=1e-9)
    table = opensim.TimeSeriesTable(str(exported["mot"]))
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    col = dict(zip(labels, data.T, strict=True))
    ang = {k: np.rad2deg(v) for k, v in exported["result"].joint_angles_rad.items()}
    for side, s in (("left", "l"), ("right", "r")):
        # Rajagopal 2016: hip flexion/adduction/rotation and knee_angle all positive as ours
        np.testing.assert_allclose(col[f"hip_flexion_{s}"], ang[f"{side}_hip_flexion"], atol=1e-5)
        np.testing.assert_allclose(col[f"hip_adduction_{s}"], ang[f"{side}_hip_adduction"], atol=1e-5)
        np.testing.assert_allclose(col[f"hip_rotation_{s}"], ang[f"{side}_hip_internal_rotation"], atol=1e-5)
        np.testing.assert_allclose(col[f"knee_angle_{s}"], ang[f"{side}_knee_flexion"], atol=1e-5)
    # the walk really moves: a swapped or zero column could not pass the checks above
    assert np.ptp(col["knee_angle_r"]) > 30 and np.ptp(col["hip_flexion_l"]) > 20
    # pelvis: our intrinsic Y-X-Z (thetaY, thetaX, thetaZ) of the pelvis rotation is OpenSim's
    # Z-X-Y with tilt = -thetaY (OpenSim z = our -y), list = thetaX, rotation = thetaZ
    yxz = np.rad2deg(intrinsic_yxz(exported["pose"].rotation("pelvis")))
    np.testing.assert_allclose(col["pelvis_tilt"], -yxz[:, 0], atol=1e-5)
    np.testing.assert_allclose(col["pelvis_list"], yxz[:, 1], atol=1e-5)
    np.testing.assert_allclose(col["pelvis_rotation"], yxz[:, 2], atol=1e-5)


def test_mot_mid_pelvis_translation_is_our_position_in_y_up_axes(exported):
    labels, _, data = _table(exported["mot_mid"])
    col = dict(zip(labels, data.T, strict=True))
    mp = exported["pose"].point("mid_pelvis")
    np.testing.assert_allclose(col["pelvis_tx"], mp[:, 0], atol=1e-8)
    np.testing.assert_allclose(col["pelvis_ty"], mp[:, 2], atol=1e-8)   # height: our z
    np.testing.assert_allclose(col["pelvis_tz"], -mp[:, 1], atol=1e-8)  # right: our -y
    assert col["pelvis_ty"].mean() > 0.7  # hips about 0.9 m above the floor


def _joint_xml(name, parent, child, loc, coords, rots, trans):
    def axis(label, coord, ax, coef=1):
        if coord is None:
            return (f'<TransformAxis name="{label}"><coordinates></coordinates><axis>{ax}</axis>'
                    '<Constant name="function"><value>0</value></Constant></TransformAxis>')
        return (f'<TransformAxis name="{label}"><coordinates>{coord}</coordinates><axis>{ax}</axis>'
                f'<LinearFunction name="function"><coefficients>{coef} 0</coefficients></LinearFunction>'
                '</TransformAxis>')
    cs = "".join(f'<Coordinate name="{c}"><range>-10 10</range><clamped>false</clamped></Coordinate>'
                 for c in coords)
    axes = "".join(axis(f"rotation{i + 1}", *r) for i, r in enumerate(rots))
    axes += "".join(axis(f"translation{i + 1}", *t) for i, t in enumerate(trans))
    parent_path = "/ground" if parent == "ground" else f"/bodyset/{parent}"
    return (f'<CustomJoint name="{name}"><socket_parent_frame>{parent}_offset</socket_parent_frame>'
            f'<socket_child_frame>{child}_offset</socket_child_frame><coordinates>{cs}</coordinates><frames>'
            f'<PhysicalOffsetFrame name="{parent}_offset"><socket_parent>{parent_path}</socket_parent>'
            f'<translation>{loc}</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>'
            f'<PhysicalOffsetFrame name="{child}_offset"><socket_parent>/bodyset/{child}</socket_parent>'
            '<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>'
            f'</frames><SpatialTransform>{axes}</SpatialTransform></CustomJoint>')


@pytest.fixture(scope="module")
def rajagopal_lower_limb(tmp_path_factory):
    """OpenSim model with Rajagopal2016.osim's ground_pelvis and hip_r/hip_l joints, as in that file.

    Axes, coefficients and the hip joint frame locations are Rajagopal2016.osim's (opensim-models,
    Models/Rajagopal). Its walker knee turns about its joint-frame x axis, which lies within 4 deg of
    the femur's -z (our +y) on both sides; here the knee is that ideal hinge (no coupled motion).
    """
    none3 = [(None, "1 0 0"), (None, "0 1 0"), (None, "0 0 1")]
    joints = [_joint_xml("ground_pelvis", "ground", "pelvis", "0 0 0",
                         ["pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz"],
                         [("pelvis_tilt", "0 0 1"), ("pelvis_list", "1 0 0"), ("pelvis_rotation", "0 1 0")],
                         [("pelvis_tx", "1 0 0"), ("pelvis_ty", "0 1 0"), ("pelvis_tz", "0 0 1")])]
    for s, z, coef in (("r", "0.07726", 1), ("l", "-0.07726", -1)):
        joints.append(_joint_xml(f"hip_{s}", "pelvis", f"femur_{s}", f"-0.056276 -0.07849 {z}",
                                 [f"hip_flexion_{s}", f"hip_adduction_{s}", f"hip_rotation_{s}"],
                                 [(f"hip_flexion_{s}", "0 0 1"), (f"hip_adduction_{s}", "1 0 0", coef),
                                  (f"hip_rotation_{s}", "0 1 0", coef)], none3))
        joints.append(_joint_xml(f"knee_{s}", f"femur_{s}", f"tibia_{s}", "0 -0.4 0", [f"knee_angle_{s}"],
                                 [(f"knee_angle_{s}", "0 0 -1"), (None, "1 0 0"), (None, "0 1 0")], none3))
    bodies = "".join(f'<Body name="{b}"><mass>1</mass><mass_center>0 0 0</mass_center>'
                     '<inertia>0.1 0.1 0.1 0 0 0</inertia></Body>'
                     for b in ("pelvis", "femur_r", "tibia_r", "femur_l", "tibia_l"))
    xml = ('<?xml version="1.0" encoding="UTF-8" ?><OpenSimDocument Version="40000"><Model name="lower_limb">'
           f'<gravity>0 -9.80665 0</gravity><BodySet name="bodyset"><objects>{bodies}</objects></BodySet>'
           f'<JointSet name="jointset"><objects>{"".join(joints)}</objects></JointSet></Model></OpenSimDocument>')
    path = tmp_path_factory.mktemp("osim") / "lower_limb.osim"
    path.write_text(xml)
    return opensim.Model(str(path))


def _coordinate_value(name: str, value: float) -> float:
    """A .mot value in OpenSim's internal units: translations in m, rotations deg -> rad."""
    return value if name in ("pelvis_tx", "pelvis_ty", "pelvis_tz") else float(np.deg2rad(value))


def _rotation(transform) -> np.ndarray:
    r = transform.R()
    return np.array([[r.get(i, j) for j in range(3)] for i in range(3)])


def _position(transform) -> np.ndarray:
    p = transform.p()
    return np.array([p.get(i) for i in range(3)])


def test_mot_coordinates_pose_rajagopal_joints_like_the_estimate(exported, rajagopal_lower_limb):
    """OpenSim's own kinematics, driven by the .mot, put every body where the estimate has its segment."""
    model = rajagopal_lower_limb
    state = model.initSystem()
    labels, _, data = _table(exported["mot"])
    pose = exported["pose"]
    bodies = {"pelvis": "pelvis", "femur_r": "right_thigh", "femur_l": "left_thigh",
              "tibia_r": "right_shank", "tibia_l": "left_shank"}
    worst_shank = 0.0
    for k in range(0, len(data), 40):
        for name, value in zip(labels, data[k], strict=True):
            model.getCoordinateSet().get(name).setValue(state, _coordinate_value(name, value), False)
        model.realizePosition(state)
        for body, segment in bodies.items():
            r_os = _rotation(model.getBodySet().get(body).getTransformInGround(state))
            expected = C @ pose.rotation(segment)[k] @ C.T
            err = np.rad2deg(Rotation.from_matrix(r_os.T @ expected).magnitude())
            if body.startswith("tibia"):
                worst_shank = max(worst_shank, err)  # ideal hinge vs the estimate's near-hinge knee
            else:
                assert err < 1e-4, (body, k, err)
        # default pelvis origin: the generic model's hip-centre midpoint lands on our mid-pelvis
        hips = [_position(model.getJointSet().get(f"hip_{s}").getParentFrame().getTransformInGround(state))
                for s in "rl"]
        np.testing.assert_allclose((hips[0] + hips[1]) / 2, C @ pose.point("mid_pelvis")[k], atol=1e-7)
    assert worst_shank < 0.05, worst_shank  # measured 0.004 deg


def test_rajagopal_walker_knee_axis_is_our_knee_axis():
    """knee_angle = our knee flexion: the walker knee's rotation axis is within 4 deg of our +y on both sides.

    Rajagopal2016.osim: femur_r_offset orientation (-1.64157, 1.44618, 1.5708), rotation1 axis (1 0 0);
    femur_l_offset (1.64157, -1.44618, 1.5708), rotation1 axis (-1 0 0); body-fixed x-y-z sequence.
    """
    for orientation, axis in (((-1.64157, 1.44618, 1.5708), (1, 0, 0)), ((1.64157, -1.44618, 1.5708), (-1, 0, 0))):
        axis_in_femur_os = Rotation.from_euler("XYZ", orientation).as_matrix() @ np.array(axis, float)
        axis_ours = C.T @ axis_in_femur_os
        assert np.rad2deg(np.arccos(axis_ours @ [0.0, 1.0, 0.0])) < 4.5


def test_sto_is_an_opensense_quaternion_table_in_opensim_frame(exported, rajagopal_lower_limb):
    table = opensim.TimeSeriesTableQuaternion(str(exported["sto"]))
    assert list(table.getColumnLabels()) == list(IMU_BODIES)
    assert float(table.getTableMetaDataAsString("DataRate")) == pytest.approx(100.0)
    # OpenSim consumes DataType while parsing (it picks the quaternion reader); check the header text
    head = exported["sto"].read_text().splitlines()[:6]
    assert head[1:5] == ["DataType=Quaternion", "version=3", "OpenSimVersion=4.6", "endheader"]
    assert head[0].startswith("DataRate=") and head[5].split("\t")[0] == "time"
    assert table.getNumRows() == len(exported["time_s"])
    np.testing.assert_allclose(np.array(table.getIndependentColumn()), exported["time_s"], atol=1e-6)
    pose = exported["pose"]
    rows = [table.getRowAtIndex(i) for i in range(table.getNumRows())]
    for j, segment in enumerate(IMU_BODIES.values()):
        quats = np.array([[row.getElt(0, j).get(c) for c in range(4)] for row in rows])
        np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-9)
        r_os = Rotation.from_quat(quats[:, [1, 2, 3, 0]]).as_matrix()
        r = pose.rotation(segment)
        # the body's up axis (OpenSim y) is our segment z; its height component is OpenSim y = our z
        np.testing.assert_allclose(r_os[:, :, 1], r[:, :, 2] @ C.T, atol=1e-8)
        np.testing.assert_allclose(r_os[:, 1, 1], r[:, 2, 2], atol=1e-8)
        # anterior stays anterior, and OpenSim z (right) is our -y
        np.testing.assert_allclose(r_os[:, :, 0], r[:, :, 0] @ C.T, atol=1e-8)
        np.testing.assert_allclose(r_os[:, :, 2], -r[:, :, 1] @ C.T, atol=1e-8)
    # the two exports agree: the .mot coordinates drive the pelvis and femurs to the .sto orientations
    model = rajagopal_lower_limb
    state = model.initSystem()
    labels, _, data = _table(exported["mot"])
    k = 600
    for name, value in zip(labels, data[k], strict=True):
        model.getCoordinateSet().get(name).setValue(state, _coordinate_value(name, value), False)
    model.realizePosition(state)
    row = table.getRowAtIndex(k)
    for j, label in enumerate(IMU_BODIES):
        body = label.removesuffix("_imu")
        if body.startswith("tibia"):
            continue
        q = row.getElt(0, j)
        r_sto = Rotation.from_quat([q.get(1), q.get(2), q.get(3), q.get(0)]).as_matrix()
        r_mot = _rotation(model.getBodySet().get(body).getTransformInGround(state))
        assert np.rad2deg(Rotation.from_matrix(r_sto.T @ r_mot).magnitude()) < 1e-4


def test_c3d_reopens_with_the_joint_centres_in_mm_and_the_angles(exported):
    c3d = ezc3d.c3d(str(exported["c3d"]))
    params = c3d["parameters"]["POINT"]
    labels = params["LABELS"]["value"]
    assert labels[:len(POINTS)] == list(POINTS)
    assert params["UNITS"]["value"] == ["mm"]
    assert params["RATE"]["value"][0] == pytest.approx(100.0)
    assert c3d["header"]["points"]["frame_rate"] == pytest.approx(100.0)
    assert params["ANGLE_UNITS"]["value"] == ["deg"]
    assert params["ANGLES"]["value"] == ["LHipAngles", "LKneeAngles", "RHipAngles", "RKneeAngles"]
    pts = c3d["data"]["points"]
    assert pts.shape == (4, len(POINTS) + 4, len(exported["time_s"]))
    np.testing.assert_allclose(np.transpose(pts[:3, :len(POINTS)], (2, 1, 0)),
                               exported["pose"].points_world * 1000.0, atol=1e-3)
    ang = {k: np.rad2deg(v) for k, v in exported["result"].joint_angles_rad.items()}
    for label, side in (("LHipAngles", "left"), ("RHipAngles", "right")):
        a = pts[:3, labels.index(label)]
        np.testing.assert_allclose(a[0], ang[f"{side}_hip_flexion"], atol=1e-3)
        np.testing.assert_allclose(a[1], ang[f"{side}_hip_adduction"], atol=1e-3)
        np.testing.assert_allclose(a[2], ang[f"{side}_hip_internal_rotation"], atol=1e-3)
    for label, side in (("LKneeAngles", "left"), ("RKneeAngles", "right")):
        np.testing.assert_allclose(pts[0, labels.index(label)], ang[f"{side}_knee_flexion"], atol=1e-3)


def test_existing_output_needs_force_and_no_temporary_file_is_left(exported, capsys):
    target = exported["mot"]
    before = target.read_bytes()
    mtime = target.stat().st_mtime_ns
    assert main(["export", str(exported["csv"]), "-o", str(target)]) == 2
    err = capsys.readouterr().err
    assert str(target) in err and "--force" in err
    assert target.read_bytes() == before and target.stat().st_mtime_ns == mtime
    assert main(["export", str(exported["csv"]), "-o", str(target), "--force",
                 "--pelvis-origin", "mid-pelvis"]) == 0
    assert target.read_bytes() != before  # replaced (mid-pelvis origin changes pelvis_t*)
    assert not [p for p in target.parent.iterdir() if p.name.startswith(".") or ".tmp" in p.name]


def test_bad_input_exits_2_naming_file_field_and_expectation(exported, tmp_path, capsys):
    lines = exported["csv"].read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index("left_knee_z")
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join(",".join(c for j, c in enumerate(line.split(",")) if j != drop)
                                for line in lines[:50]) + "\n")
    assert main(["export", str(broken), "-o", str(tmp_path / "x.mot")]) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and "left_knee_z" in err and "expected" in err
    assert main(["export", str(exported["csv"]), "-o", str(tmp_path / "x.trc")]) == 2
    err = capsys.readouterr().err
    assert "x.trc" in err and "--format" in err and "mot, sto, c3d" in err
    assert main(["export", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "y.mot")]) == 2
    assert "missing.csv" in capsys.readouterr().err
    assert not (tmp_path / "x.mot").exists() and not (tmp_path / "x.trc").exists()


def test_segments_constant_matches_the_export_bodies():
    assert set(IMU_BODIES.values()) == set(SEGMENTS)


def test_a_c3d_output_with_an_upper_case_suffix_is_written_whole(tmp_path):
    """ezc3d appends .c3d to a name that does not end in it: the temporary name must end in .c3d exactly."""
    import shutil

    from ckf_pin.examples import example_path

    trial = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), trial)
    est = tmp_path / "est.csv"
    assert main(["run", str(trial), "--algorithm", "ckf-3imu", "--causal", "-o", str(est), "--no-progress"]) == 0
    for name in ("walk.C3D", "walk.c3d"):
        out = tmp_path / name
        assert main(["export", str(est), "-o", str(out)]) == 0
        assert out.stat().st_size > 1000
        assert ezc3d.c3d(str(out))["data"]["points"].shape[2] == 1206  # every frame of the walk
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
