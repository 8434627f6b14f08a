"""How far a reference is from a rigid chain: a rigid model's synthetic walk, the same walk made
non-rigid by a known amount, and the real Plug-in-Gait treadmill walk."""

from __future__ import annotations

import numpy as np
import pytest

from ckf_pin.conventions import POINTS
from ckf_pin.movements import synthesize
from ckf_pin.rigidity import reference_rigidity, rigid_chain

SIDES = ("left", "right")


@pytest.fixture(scope="module")
def walk(asymmetric_model):
    return synthesize("walk", asymmetric_model, duration_s=8.0, seed=2).reference


def test_a_rigid_models_walk_is_rigid(walk, asymmetric_model):
    rig = reference_rigidity(walk.points_world)
    for side in SIDES:
        assert rig[side]["frames"] == len(walk.points_world)
        assert rig[side]["thigh_m"]["mean"] == pytest.approx(asymmetric_model.thigh_length_m(side), abs=1e-9)
        assert rig[side]["shank_m"]["mean"] == pytest.approx(asymmetric_model.shank_length_m(side), abs=1e-9)
        assert rig[side]["thigh_m"]["range"] < 1e-9 and rig[side]["shank_m"]["std"] < 1e-9
        assert rig[side]["implied_knee_rmse_deg"] < 0.01


def test_a_knee_moving_along_the_thigh_shows_as_length_and_angle_error(walk):
    points = walk.points_world.copy()
    t = np.arange(len(points)) / 100.0
    hip, knee = POINTS.index("left_hip"), POINTS.index("left_knee")
    direction = (points[:, knee] - points[:, hip]) / np.linalg.norm(points[:, knee] - points[:, hip], axis=1)[:, None]
    points[:, knee] += 0.01 * np.sin(2 * np.pi * 0.7 * t)[:, None] * direction  # +-1 cm along the thigh
    rig = reference_rigidity(points)
    assert rig["left"]["thigh_m"]["range"] == pytest.approx(0.02, abs=1e-3)
    assert rig["left"]["thigh_m"]["std"] == pytest.approx(0.01 / np.sqrt(2), rel=0.05)
    # a centimetre makes a visible angle error (0.62 deg here; a rigid chain gives < 0.01)
    assert rig["left"]["implied_knee_rmse_deg"] > 0.3
    assert all(v is not None and v > 0.1 for v in rig["left"]["implied_knee_rmse_by_band_deg"].values())
    assert rig["right"]["implied_knee_rmse_deg"] < 0.01  # the other leg untouched


def test_missing_frames_are_skipped(walk):
    points = walk.points_world.copy()
    points[:10, POINTS.index("right_ankle")] = np.nan
    rig = reference_rigidity(points)
    assert rig["right"]["frames"] == len(points) - 10 and rig["left"]["frames"] == len(points)
    assert np.isfinite(rig["right"]["implied_knee_rmse_deg"])


def test_rigid_chain_of_the_real_treadmill_walk(example_trial, example_model):
    ref = example_trial.reference
    rig = reference_rigidity(ref.points_world)
    for side in SIDES:  # Plug-in-Gait's joint centres: centimetres of length change, degrees of implied angle
        assert rig[side]["thigh_m"]["range"] > 0.015 and rig[side]["implied_knee_rmse_deg"] > 3.0
    lengths = ({s: example_model.thigh_length_m(s) for s in SIDES}, {s: example_model.shank_length_m(s) for s in SIDES})
    made = rigid_chain(ref.points_world, ref.rotations_world, *lengths)
    again = reference_rigidity(made)
    for side in SIDES:
        assert again[side]["thigh_m"]["std"] < 1e-9 and again[side]["shank_m"]["std"] < 1e-9
        assert again[side]["thigh_m"]["mean"] == pytest.approx(lengths[0][side], abs=1e-9)
        assert again[side]["implied_knee_rmse_deg"] < 0.01
        # orientations kept: the hip stays, the knee moves along the thigh's axis by the length change only
        hip, knee = POINTS.index(f"{side}_hip"), POINTS.index(f"{side}_knee")
        np.testing.assert_array_equal(made[:, hip], ref.points_world[:, hip])
        moved = np.linalg.norm(made[:, knee] - ref.points_world[:, knee], axis=1)
        assert np.nanmax(moved) < rig[side]["thigh_m"]["range"] + abs(rig[side]["thigh_m"]["mean"] - lengths[0][side])
