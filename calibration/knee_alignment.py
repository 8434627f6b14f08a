"""The knee's frontal offset of a subject, measured from an optical reference.

The model's knee is a hinge about the shank's y axis, so the thigh (hip minus knee) stays in a
plane of the shank frame at every flexion. With the shank's x-z plane as that plane the thigh
lies *in* the shank's sagittal plane; a real knee with varus or valgus alignment, or an optical
model whose thigh and shank frames come from different markers (Plug-in-Gait), holds the thigh
out of it by an angle that barely changes with flexion (the bundled Vicon treadmill walk: 8.7 deg
left, -18.4 deg right, 3-5 deg spread). A hinge forced through the sagittal plane then moves the
knee and ankle to satisfy it, which costs the filter several degrees of knee flexion and leaves a
constant knee offset. The offset measured here goes into the subject URDF as the roll of the knee
joint's origin (:attr:`ckf_pin.calibration.SubjectDimensions.knee_frontal_offset_deg`): the
plane of the hinge then holds the thigh, and Pinocchio's forward kinematics carry it into every
leg geometry the filter uses.

The least-squares offset of a hinge about y: ``asin`` of the mean of the thigh direction's y
component in the shank frame (for a hinge about y that component is ``sin(offset)`` at every
flexion).
"""

from __future__ import annotations

import numpy as np

from ckf_pin.conventions import POINTS, SEGMENTS, SIDES
from ckf_pin.errors import InputError

MIN_FRAMES = 10
"""Fewest frames with finite hip, knee and shank data accepted per side."""


def knee_frontal_offsets_deg(points_world: np.ndarray, rotations_world: np.ndarray,
                             source: str = "reference") -> dict[str, float]:
    """Per side, the thigh's angle out of the shank's sagittal plane, deg (positive: towards +y).

    Parameters
    ----------
    points_world : ndarray, shape (N, 7, 3)
        Reference points (:data:`ckf_pin.conventions.POINTS`), m.
    rotations_world : ndarray, shape (N, 5, 3, 3)
        Reference segment rotations (:data:`ckf_pin.conventions.SEGMENTS`).
    source : str
        Named in errors.

    Returns
    -------
    dict
        ``{"left": deg, "right": deg}``.

    Raises
    ------
    InputError
        Fewer than :data:`MIN_FRAMES` usable frames on a side.
    """
    out = {}
    for side in SIDES:
        r_shank = rotations_world[:, SEGMENTS.index(f"{side}_shank")]
        thigh = points_world[:, POINTS.index(f"{side}_hip")] - points_world[:, POINTS.index(f"{side}_knee")]
        in_shank = np.einsum("nji,nj->ni", r_shank, thigh)
        ok = np.all(np.isfinite(in_shank), axis=1) & (np.linalg.norm(in_shank, axis=1) > 1e-6)
        if ok.sum() < MIN_FRAMES:
            raise InputError(source, f"{side}_hip, {side}_knee, {side}_shank",
                             f"{int(ok.sum())} usable frames; expected at least {MIN_FRAMES} to measure the knee's "
                             "frontal offset")
        direction = in_shank[ok] / np.linalg.norm(in_shank[ok], axis=1, keepdims=True)
        out[side] = float(np.degrees(np.arcsin(np.clip(np.mean(direction[:, 1]), -1.0, 1.0))))
    return out
