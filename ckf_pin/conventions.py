"""Conventions fixed once for the whole package (spec sections 1 and 6).

* World frame: z up, gravity ``[0, 0, -9.81]`` m/s².
* Segment frames: x anterior, y to the subject's left, z up along the segment.
* Quaternions in files and in this package's public API are ``w, x, y, z``;
  Pinocchio stores ``x, y, z, w``; :func:`quat_wxyz_to_pinocchio` is the only
  place where the order is converted.
* Joint angles: intrinsic Y-X-Z decomposition of ``R_proximal.T @ R_distal``
  with signs such that hip flexion, hip adduction, hip internal rotation and
  knee flexion are positive on both legs.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import kernel

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
"""Gravity vector in the world frame, m/s²."""

STANDARD_GRAVITY = 9.81
"""Magnitude of gravity used throughout, m/s²."""

SIDES = ("left", "right")
POINTS = (
    "mid_pelvis",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_hip",
    "right_knee",
    "right_ankle",
)
"""Body points of the reference layout, in column order."""

SEGMENTS = ("pelvis", "left_thigh", "left_shank", "right_thigh", "right_shank")
"""Segments of the reference layout, in column order."""

SENSORS = ("pelvis", "left_shank", "right_shank")
"""The three IMUs: one on the pelvis, one on each shank."""

# Signs applied to the intrinsic Y-X-Z angles (thetaY, thetaX, thetaZ) to get
# the clinical angles (spec 6): left hip [X,Y,Z] = [-tX, -tY, -tZ],
# right hip [tX, -tY, tZ]; knee flexion = +tY on both legs.
_HIP_SIGNS = {"left": (-1.0, -1.0, -1.0), "right": (-1.0, 1.0, 1.0)}
_KNEE_SIGNS = {"left": (1.0, -1.0, -1.0), "right": (1.0, 1.0, 1.0)}


def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices from ``w, x, y, z`` quaternions.

    Parameters
    ----------
    quat_wxyz : ndarray, shape (..., 4)
        Unit quaternions, scalar first. They are normalised here.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrices (columns are the rotated frame's axes).
    """
    q = np.asarray(quat_wxyz, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        w, x, y, z = np.moveaxis(q / norm, -1, 0)
    mats = np.empty(q.shape[:-1] + (3, 3))
    mats[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    mats[..., 0, 1] = 2.0 * (x * y - z * w)
    mats[..., 0, 2] = 2.0 * (x * z + y * w)
    mats[..., 1, 0] = 2.0 * (x * y + z * w)
    mats[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    mats[..., 1, 2] = 2.0 * (y * z - x * w)
    mats[..., 2, 0] = 2.0 * (x * z - y * w)
    mats[..., 2, 1] = 2.0 * (y * z + x * w)
    mats[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return mats


def matrix_to_quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """``w, x, y, z`` unit quaternions (w >= 0) from rotation matrices.

    Parameters
    ----------
    rotation : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 4)
        With a NaN component where a matrix has a non-finite element.
    """
    r = np.asarray(rotation, dtype=float)
    flat = np.ascontiguousarray(r.reshape(-1, 3, 3))
    if not flat.flags.writeable:  # the compiled kernel's argument type (a read-only array is another type)
        flat = flat.copy()
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # non-finite input (uncompiled runs)
        return _matrix_to_quat_wxyz(flat).reshape(r.shape[:-2] + (4,))


@kernel
def _matrix_to_quat_wxyz(flat: np.ndarray) -> np.ndarray:
    """Shepperd's method, matrix by matrix: the quaternion from its largest component (numerically safe)."""
    out = np.empty((flat.shape[0], 4))
    q = np.empty(4)  # x, y, z, w
    for k in range(flat.shape[0]):
        m = flat[k]
        trace = m[0, 0] + m[1, 1] + m[2, 2]
        # the first largest of the diagonal and the trace (a NaN counts as largest, as in np.argmax)
        choice, best = 0, m[0, 0]
        for c, v in ((1, m[1, 1]), (2, m[2, 2]), (3, trace)):
            if not best >= best:  # best is NaN
                break
            if v > best or not v >= v:
                choice, best = c, v
        if choice == 3:
            q[0], q[1], q[2], q[3] = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1.0 + trace
        else:
            i = choice
            j, kk = (i + 1) % 3, (i + 2) % 3
            q[i] = 1.0 - trace + 2.0 * m[i, i]
            q[j] = m[j, i] + m[i, j]
            q[kk] = m[kk, i] + m[i, kk]
            q[3] = m[kk, j] - m[j, kk]
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sign = -1.0 if q[3] / norm < 0 else 1.0
        out[k, 0] = q[3] / norm * sign
        out[k, 1] = q[0] / norm * sign
        out[k, 2] = q[1] / norm * sign
        out[k, 3] = q[2] / norm * sign
    return out


def quat_wxyz_to_pinocchio(quat_wxyz: np.ndarray) -> np.ndarray:
    """Reorder ``w, x, y, z`` into Pinocchio's ``x, y, z, w`` (last axis)."""
    q = np.asarray(quat_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def intrinsic_yxz(relative_rotation: np.ndarray) -> np.ndarray:
    """Intrinsic Y-X-Z angles of relative rotations, radians.

    Parameters
    ----------
    relative_rotation : ndarray, shape (..., 3, 3)
        ``R = Ry(a) @ Rx(b) @ Rz(c)``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``(a, b, c)`` = (thetaY, thetaX, thetaZ), with b in [-pi/2, pi/2].
    """
    r = np.asarray(relative_rotation, dtype=float)
    # R[1,2] = -sin(b); R[0,2] = sin(a)cos(b); R[2,2] = cos(a)cos(b);
    # R[1,0] = cos(b)sin(c); R[1,1] = cos(b)cos(c).
    b = np.arcsin(np.clip(-r[..., 1, 2], -1.0, 1.0))
    a = np.arctan2(r[..., 0, 2], r[..., 2, 2])
    c = np.arctan2(r[..., 1, 0], r[..., 1, 1])
    return np.stack([a, b, c], axis=-1)


def rot_x(angle: float | np.ndarray) -> np.ndarray:
    """Rotation matrices about x by ``angle`` radians, shape (..., 3, 3)."""
    return _axis_rotation(np.asarray(angle, dtype=float), 0)


def rot_y(angle: float | np.ndarray) -> np.ndarray:
    """Rotation matrices about y by ``angle`` radians, shape (..., 3, 3)."""
    return _axis_rotation(np.asarray(angle, dtype=float), 1)


def rot_z(angle: float | np.ndarray) -> np.ndarray:
    """Rotation matrices about z by ``angle`` radians, shape (..., 3, 3)."""
    return _axis_rotation(np.asarray(angle, dtype=float), 2)


def _axis_rotation(angle: np.ndarray, axis: int) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def hip_angles(
    pelvis_rotation: np.ndarray, thigh_rotation: np.ndarray, side: str
) -> np.ndarray:
    """Clinical hip angles (flexion, adduction, internal rotation), radians.

    Parameters
    ----------
    pelvis_rotation, thigh_rotation : ndarray, shape (..., 3, 3)
        Segment-to-world rotations.
    side : {"left", "right"}

    Returns
    -------
    ndarray, shape (..., 3)
    """
    rel = np.swapaxes(pelvis_rotation, -1, -2) @ thigh_rotation
    return intrinsic_yxz(rel) * np.array(_HIP_SIGNS[_check_side(side)])


def knee_angles(
    thigh_rotation: np.ndarray, shank_rotation: np.ndarray, side: str
) -> np.ndarray:
    """Clinical knee angles (flexion, adduction, internal rotation), radians.

    Only flexion is meaningful for a hinge knee; the other two are reported
    for estimates and references that are not exactly hinged.
    """
    rel = np.swapaxes(thigh_rotation, -1, -2) @ shank_rotation
    return intrinsic_yxz(rel) * np.array(_KNEE_SIGNS[_check_side(side)])


def _check_side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return side


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
