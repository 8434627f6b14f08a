"""The Pinocchio model layer against the closed forms of spec 4.1, 5 and 6."""

from __future__ import annotations

import numpy as np
import pytest
from ckf_pin.urdf import template_path
from scipy.spatial.transform import Rotation

from ckf_pin import ModelError, SubjectModel
from ckf_pin.conventions import SEGMENTS, hip_angles, knee_angles

SIGN = {"left": 1.0, "right": -1.0}


def random_rotations(n: int, seed: int) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


def spec_tau(model, r_p, r_s, theta, side):
    """Spec 4.1 closed form."""
    d_p, d_t, d_s = model.pelvis_width_m, model.thigh_length_m(side), model.shank_length_m(side)
    psi = SIGN[side] * d_p / 2 * r_p[:, :, 1] - d_s * r_s[:, :, 2]
    theta = np.asarray(theta)[:, None]
    return psi - d_t * (np.cos(theta) * r_s[:, :, 2] - np.sin(theta) * r_s[:, :, 0])


def spec_thigh_vector(model, r_p, r_s, p_mp, p_a, side):
    """Spec 5: f = p_MP + (d_p/2) y_P - d_s z_S - p_A."""
    return p_mp + SIGN[side] * model.pelvis_width_m / 2 * r_p[:, :, 1] - model.shank_length_m(side) * r_s[:, :, 2] - p_a


def test_lengths_and_axis_come_from_urdf(asymmetric_model):
    m = asymmetric_model
    assert m.pelvis_width_m == pytest.approx(0.19, abs=1e-12)
    assert m.thigh_length_m("left") == pytest.approx(0.43, abs=1e-12)
    assert m.thigh_length_m("right") == pytest.approx(0.41, abs=1e-12)
    assert m.shank_length_m("left") == pytest.approx(0.40, abs=1e-12)
    assert m.shank_length_m("right") == pytest.approx(0.42, abs=1e-12)
    np.testing.assert_allclose(m.knee_axis_shank("left"), [0, 1, 0], atol=1e-12)
    assert m.knee_limits_rad("left") == pytest.approx((0.0, np.deg2rad(160)))


@pytest.mark.parametrize("side", ["left", "right"])
def test_tau_matches_spec_closed_form(asymmetric_model, side):
    m = asymmetric_model
    r_p, r_l, r_r = random_rotations(50, 1), random_rotations(50, 2), random_rotations(50, 3)
    r_s = r_l if side == "left" else r_r
    theta = np.random.default_rng(4).uniform(-0.2, 2.7, 50)
    geometry = m.leg_geometry(r_p, r_l, r_r)[side]
    want = spec_tau(m, r_p, r_s, theta, side)
    np.testing.assert_allclose(geometry.pelvis_to_ankle(theta), want, atol=1e-9)
    fk = m.leg_geometry(r_p, r_l, r_r, method="forward_kinematics")[side]
    np.testing.assert_allclose(fk.pelvis_to_ankle(theta), want, atol=1e-9)
    for k in range(0, 50, 7):  # full-chain forward kinematics gives the same vector
        np.testing.assert_allclose(m.pelvis_to_ankle_world(r_p[k], r_s[k], theta[k], side), want[k], atol=1e-9)


def test_leg_geometry_from_placements_equals_per_sample_forward_kinematics(asymmetric_model):
    r_p, r_l, r_r = random_rotations(200, 21), random_rotations(200, 22), random_rotations(200, 23)
    fast = asymmetric_model.leg_geometry(r_p, r_l, r_r)
    full = asymmetric_model.leg_geometry(r_p, r_l, r_r, method="forward_kinematics")
    for side in ("left", "right"):
        for name in ("hip_from_mid_pelvis", "knee_from_hip_straight", "ankle_from_knee", "knee_axis"):
            np.testing.assert_allclose(getattr(fast[side], name), getattr(full[side], name), atol=1e-12)


@pytest.mark.parametrize("side", ["left", "right"])
def test_knee_frontal_offset_holds_the_thigh_out_of_the_shank_plane(offset_knee_model, side):
    """URDF knee origin roll: the thigh keeps its angle to the shank's sagittal plane at every flexion, and every
    route through Pinocchio (placements, per-sample FK, full-chain tau, configuration round trip) agrees."""
    m = offset_knee_model
    beta = np.deg2rad({"left": 9.0, "right": -18.0}[side])
    r_p, r_l, r_r = random_rotations(60, 31), random_rotations(60, 32), random_rotations(60, 33)
    r_s = r_l if side == "left" else r_r
    theta = np.random.default_rng(34).uniform(0.0, 2.5, 60)
    fast = m.leg_geometry(r_p, r_l, r_r)[side]
    full = m.leg_geometry(r_p, r_l, r_r, method="forward_kinematics")[side]
    for name in ("hip_from_mid_pelvis", "knee_from_hip_straight", "ankle_from_knee", "knee_axis"):
        np.testing.assert_allclose(getattr(fast, name), getattr(full, name), atol=1e-12)
    tau = fast.pelvis_to_ankle(theta)
    for k in range(0, 60, 7):
        np.testing.assert_allclose(m.pelvis_to_ankle_world(r_p[k], r_s[k], theta[k], side), tau[k], atol=1e-9)
    # the thigh (hip minus knee) in shank coordinates: its y component is sin(offset) at every flexion
    knee = -(tau - fast.hip_from_mid_pelvis - fast.ankle_from_knee)  # knee to hip, world
    in_shank = np.einsum("nji,nj->ni", r_s, knee) / m.thigh_length_m(side)
    np.testing.assert_allclose(in_shank[:, 1], np.sin(beta), atol=1e-9)
    np.testing.assert_allclose(m.knee_axis_shank(side), [0, 1, 0], atol=1e-12)
    rng = np.random.default_rng(35)
    for _ in range(10):
        hips = {s: np.deg2rad(rng.uniform([-20, -20, -30], [90, 30, 30])) for s in ("left", "right")}
        knees = {s: np.deg2rad(rng.uniform(0, 140)) for s in ("left", "right")}
        q = m.configuration(rng.normal(size=3), Rotation.random(random_state=int(rng.integers(1e6))).as_matrix(),
                            hips, knees)
        pose = m.forward_kinematics(q)
        q_back = m.configuration_from_pose(pose.point("mid_pelvis"), pose.rotations_world)
        np.testing.assert_allclose(q_back[7:], q[7:], atol=1e-9)


@pytest.mark.parametrize("side", ["left", "right"])
def test_tau_derivative_matches_finite_difference(asymmetric_model, side):
    m = asymmetric_model
    r_p, r_l, r_r = random_rotations(20, 5), random_rotations(20, 6), random_rotations(20, 7)
    geometry = m.leg_geometry(r_p, r_l, r_r)[side]
    theta = np.linspace(0.0, 2.5, 20)
    h = 1e-6
    fd = (geometry.pelvis_to_ankle(theta + h) - geometry.pelvis_to_ankle(theta - h)) / (2 * h)
    np.testing.assert_allclose(geometry.pelvis_to_ankle_derivative(theta), fd, atol=1e-8)


@pytest.mark.parametrize("side", ["left", "right"])
def test_knee_angle_roots_reproduce_distance(asymmetric_model, side):
    m = asymmetric_model
    r_p, r_l, r_r = random_rotations(40, 8), random_rotations(40, 9), random_rotations(40, 10)
    r_s = r_l if side == "left" else r_r
    geometry = m.leg_geometry(r_p, r_l, r_r)[side]
    theta = np.random.default_rng(11).uniform(0.05, 2.6, 40)
    distance = np.linalg.norm(spec_tau(m, r_p, r_s, theta, side), axis=1)
    plus, minus, clamped = geometry.knee_angle_roots(distance)
    assert not clamped.any()
    # the true angle is one of the two roots, and both roots give the distance
    err = np.minimum(np.abs(plus - theta), np.abs(minus - theta))
    assert err.max() < 1e-7
    for root in (plus, minus):
        np.testing.assert_allclose(np.linalg.norm(geometry.pelvis_to_ankle(root), axis=1), distance, atol=1e-9)


def test_knee_angle_from_distance_picks_in_range_root(asymmetric_model):
    m = asymmetric_model
    r = np.eye(3)
    geometry = m.leg_geometry(r, r, r)["left"]
    theta = np.deg2rad(40.0)
    d = np.linalg.norm(geometry.pelvis_to_ankle(theta))
    # the other root is hyperextension (-40 deg); a prediction near it must not win
    assert geometry.knee_angle_from_distance(d, predicted_knee_rad=np.deg2rad(-30)) == pytest.approx(theta)
    # beyond the straight leg: clamps to the straight leg
    assert geometry.knee_angle_from_distance(5.0, predicted_knee_rad=0.3) == pytest.approx(0.0, abs=1e-9)
    # the paper folds deep flexion into [0, 90] deg
    deep = np.deg2rad(120.0)
    d_deep = np.linalg.norm(geometry.pelvis_to_ankle(deep))
    assert geometry.knee_angle_from_distance(d_deep, deep) == pytest.approx(deep)
    assert geometry.knee_angle_from_distance(d_deep, deep, paper=True) <= np.pi / 2 + 1e-12


@pytest.mark.parametrize("side", ["left", "right"])
def test_constraints_match_spec_and_jacobians_match_fd(asymmetric_model, side):
    m = asymmetric_model
    rng = np.random.default_rng(12)
    r_p, r_l, r_r = random_rotations(30, 13), random_rotations(30, 14), random_rotations(30, 15)
    r_s = r_l if side == "left" else r_r
    geometry = m.leg_geometry(r_p, r_l, r_r)[side]
    p_mp = rng.normal(size=(30, 3))
    p_a = p_mp + rng.normal(scale=0.5, size=(30, 3))
    f_spec = spec_thigh_vector(m, r_p, r_s, p_mp, p_a, side)
    np.testing.assert_allclose(geometry.thigh_vector(p_mp, p_a), f_spec, atol=1e-9)
    # spec knee angle: atan2(-f.z_S, -f.x_S) + pi/2 (wrapped)
    spec_theta = np.arctan2(-np.sum(f_spec * r_s[:, :, 2], 1), -np.sum(f_spec * r_s[:, :, 0], 1)) + np.pi / 2
    spec_theta = np.arctan2(np.sin(spec_theta), np.cos(spec_theta))
    np.testing.assert_allclose(geometry.knee_angle(p_mp, p_a), spec_theta, atol=1e-9)
    # hinge: y_S . f = 0 for the URDF's thigh (perpendicular to the knee axis)
    np.testing.assert_allclose(geometry.hinge_residual(p_mp, p_a), np.sum(r_s[:, :, 1] * f_spec, 1), atol=1e-9)
    # Jacobian of the knee angle w.r.t. p_MP and p_A: finite differences
    grad = geometry.knee_angle_gradient(p_mp, p_a)
    h = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        fd_mp = (geometry.knee_angle(p_mp + e, p_a) - geometry.knee_angle(p_mp - e, p_a)) / (2 * h)
        fd_a = (geometry.knee_angle(p_mp, p_a + e) - geometry.knee_angle(p_mp, p_a - e)) / (2 * h)
        np.testing.assert_allclose(grad[:, axis], fd_mp, atol=1e-6)
        np.testing.assert_allclose(-grad[:, axis], fd_a, atol=1e-6)


def test_configuration_round_trip_and_clinical_signs(asymmetric_model):
    m = asymmetric_model
    rng = np.random.default_rng(16)
    for _ in range(20):
        hips = {s: np.deg2rad(rng.uniform([-20, -20, -30], [90, 30, 30])) for s in ("left", "right")}
        knees = {s: np.deg2rad(rng.uniform(0, 140)) for s in ("left", "right")}
        r_p = Rotation.random(random_state=int(rng.integers(1e6))).as_matrix()
        q = m.configuration(rng.normal(size=3), r_p, hips, knees)
        pose = m.forward_kinematics(q)
        q_back = m.configuration_from_pose(pose.point("mid_pelvis"), pose.rotations_world)
        np.testing.assert_allclose(q_back[:3], q[:3], atol=1e-12)
        # quaternion sign is free: compare rotations through the joint values and pose
        np.testing.assert_allclose(q_back[7:], q[7:], atol=1e-9)
        np.testing.assert_allclose(m.forward_kinematics(q_back).points_world, pose.points_world, atol=1e-9)
        for side in ("left", "right"):
            r_t = pose.rotation(f"{side}_thigh")
            r_s = pose.rotation(f"{side}_shank")
            # spec 6 angles of the posed model equal the joint values: positive on both legs
            np.testing.assert_allclose(hip_angles(pose.rotation("pelvis"), r_t, side), hips[side], atol=1e-9)
            assert knee_angles(r_t, r_s, side)[0] == pytest.approx(knees[side], abs=1e-9)
            # geometry: hip-knee and knee-ankle distances are the model's
            d_t = np.linalg.norm(pose.point(f"{side}_hip") - pose.point(f"{side}_knee"))
            assert d_t == pytest.approx(m.thigh_length_m(side), abs=1e-12)


def test_positive_hip_flexion_moves_knee_forward_on_both_legs(asymmetric_model):
    m = asymmetric_model
    zero = {s: np.zeros(3) for s in ("left", "right")}
    for side in ("left", "right"):
        hips = dict(zero)
        hips[side] = np.array([np.deg2rad(30), 0.0, 0.0])
        pose = m.forward_kinematics(m.configuration(np.zeros(3), np.eye(3), hips, {"left": 0, "right": 0}))
        assert pose.point(f"{side}_knee")[0] > 0.1  # anterior
        hips[side] = np.array([0.0, np.deg2rad(20), 0.0])  # adduction: knee moves medially
        pose = m.forward_kinematics(m.configuration(np.zeros(3), np.eye(3), hips, {"left": 0, "right": 0}))
        medial = -1.0 if side == "left" else 1.0
        assert medial * (pose.point(f"{side}_knee")[1] - pose.point(f"{side}_hip")[1]) > 0.1
        hips[side] = np.array([0.0, 0.0, np.deg2rad(30)])  # internal rotation: thigh x turns medially
        pose = m.forward_kinematics(m.configuration(np.zeros(3), np.eye(3), hips, {"left": 0, "right": 0}))
        assert medial * pose.rotation(f"{side}_thigh")[1, 0] > 0.4
        knees = {"left": 0.0, "right": 0.0}
        knees[side] = np.deg2rad(60)  # knee flexion: ankle moves posterior
        pose = m.forward_kinematics(m.configuration(np.zeros(3), np.eye(3), zero, knees))
        assert pose.point(f"{side}_ankle")[0] < -0.2


def test_segments_order_and_sensor_frames(asymmetric_model):
    assert SEGMENTS[0] == "pelvis"
    r, p = asymmetric_model.sensor_placement("left_shank")
    np.testing.assert_allclose(r, np.eye(3), atol=1e-12)
    assert p[2] == pytest.approx(-0.8 * 0.40)


def test_model_lacking_frames_is_refused_with_names(tmp_path):
    text = template_path().read_text()
    broken = text.replace('name="left_ankle"', 'name="left_foot_centre"').replace(
        'child link="left_ankle"', 'child link="left_foot_centre"')
    broken = broken.replace('<joint name="right_knee_flexion"', '<joint name="right_knee_hinge"')
    path = tmp_path / "broken.urdf"
    path.write_text(broken)
    with pytest.raises(ModelError) as info:
        SubjectModel.from_urdf(path)
    assert "left_ankle" in str(info.value) and "right_knee_flexion" in str(info.value)


def test_model_with_wrong_hip_axis_is_refused(tmp_path):
    text = template_path().read_text()
    start = text.index('<joint name="left_hip_adduction"')
    end = text.index("</joint>", start)
    block = text[start:end].replace('<axis xyz="-1.0 0.0 0.0"/>', '<axis xyz="1.0 0.0 0.0"/>')
    assert block != text[start:end]
    path = tmp_path / "axis.urdf"
    path.write_text(text[:start] + block + text[end:])
    with pytest.raises(ModelError, match="left_hip_adduction"):
        SubjectModel.from_urdf(path)


def test_missing_model_file_is_refused(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        SubjectModel.from_urdf(tmp_path / "nope.urdf")


def test_constraint_rows_are_the_jacobians_of_the_constraints(asymmetric_model):
    """Rows of spec 5 (thigh length, hinge, knee ROM) on the 18-state agree with finite differences."""
    from ckf_pin import ckf
    from ckf_pin.estimator import pack_geometry

    m = asymmetric_model
    rng = np.random.default_rng(30)
    r_p, r_l, r_r = random_rotations(1, 31)[0], random_rotations(1, 32)[0], random_rotations(1, 33)[0]
    geometry = m.leg_geometry(r_p, r_l, r_r)
    geo_k = pack_geometry(geometry)[0]
    x = np.zeros(18)
    x[:3] = rng.normal(size=3)
    x[3:6] = x[:3] + geometry["left"].pelvis_to_ankle(0.8) + rng.normal(scale=0.05, size=3)
    x[6:9] = x[:3] + geometry["right"].pelvis_to_ankle(0.5) + rng.normal(scale=0.05, size=3)
    ws = ckf.new_workspace()
    ws.knee_upper[:] = 0.1  # both knees beyond: the ROM rows are active
    limits = np.array([m.knee_limits_rad("left"), m.knee_limits_rad("right")])

    def values(state):
        out = []
        for side, sl in (("left", slice(3, 6)), ("right", slice(6, 9))):
            g = geometry[side]
            out += [np.linalg.norm(g.thigh_vector(state[:3], state[sl])), g.hinge_residual(state[:3], state[sl]),
                    g.knee_angle(state[:3], state[sl])]
        return np.array(out)

    n_rows = ckf.constraint_rows(ws, x, geo_k, limits, ckf.new_counters())
    D = np.zeros((n_rows, 18))
    for j in range(n_rows):
        leg = ws.con_leg[j]
        D[j, 0:3] = ws.con_a[j]
        D[j, 3 + 3 * leg:6 + 3 * leg] = -ws.con_a[j]
    r = ws.con_r[:n_rows].copy()
    assert D.shape == (6, 18)
    h = 1e-6
    fd = np.zeros((6, 18))
    for i in range(18):
        e = np.zeros(18)
        e[i] = h
        fd[:, i] = (values(x + e) - values(x - e)) / (2 * h)
    np.testing.assert_allclose(D, fd, atol=1e-6)
    # residuals are target minus value
    v = values(x)
    np.testing.assert_allclose(r[[0, 3]], [m.thigh_length_m("left") - v[0], m.thigh_length_m("right") - v[3]],
                               atol=1e-12)
    np.testing.assert_allclose(r[[2, 5]], [0.1 - v[2], 0.1 - v[5]], atol=1e-12)


def test_thigh_rotations_rebuild_a_thigh_with_a_tilted_knee_axis():
    """The thigh frame from its line and a knee axis that is not the thigh's y (a fitted hinge): exact."""
    from scipy.spatial.transform import Rotation

    from ckf_pin.estimator import thigh_rotations

    r_thigh = Rotation.random(50, random_state=3).as_matrix()
    axis_thigh = Rotation.from_euler("zx", [12.0, -17.0], degrees=True).as_matrix() @ np.array([0.0, 1.0, 0.0])
    knee_to_hip = 0.41 * r_thigh[:, :, 2]
    axis_world = r_thigh @ axis_thigh
    np.testing.assert_allclose(thigh_rotations(knee_to_hip, axis_world, axis_thigh), r_thigh, atol=1e-12)
    # with the axis taken as the thigh's y (the plain hinge's rule) the same data give another frame
    assert np.max(np.abs(thigh_rotations(knee_to_hip, axis_world, np.array([0.0, 1.0, 0.0])) - r_thigh)) > 0.1
