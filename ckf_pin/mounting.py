"""Sensor mountings from data: tilt from gravity while standing, a shank's heading from its swing.

One implementation serves the estimator's standing start
(:func:`ckf_pin.initialisation.standing_mountings`) and the calibration step of its own
(:func:`ckf_pin.sensor_calibration.calibrate_mounts`).

* **Tilt**: the smallest rotation of the prior mounting (the trial's stated one, else the
  model's sensor frame) that maps the measured up direction (sensor coordinates) onto the
  standing pose's up direction (segment coordinates). It is defined for any prior, also one
  whose axes are far from the sensor's (a sensor with x along the shank where the prior has z).
* **Heading of a shank** (the rotation about up that the tilt leaves free): in walking the shank
  swings about its knee (y) axis, so the principal axis of the angular velocity in the plane
  across the segment is y, whatever the yaw. Its sign: in forward walking the fastest rotation
  is the mid-swing forward swing, about -y, so the rate along +y has a negative skewness; when
  the skewness is weak (|skew| < 0.3, e.g. a seated knee swing) the sign closest to the prior's
  y is kept.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

SWING_RATE_MIN = 1.5
"""rad/s: angular rates above this are swing samples."""
SWING_SAMPLES_MIN = 200
"""Fewest swing samples accepted per shank."""
SWING_RATIO_MIN = 5.0
"""Smallest accepted ratio of the swing-plane eigenvalues (a clear swing axis)."""
SKEWNESS_SIGN_MIN = 0.3
"""|skewness| above which the swing axis's sign comes from forward walking, else from the prior."""
SEGMENT_UP = np.array([0.0, 0.0, 1.0])
"""Up in segment coordinates of an upright segment (spec: z along the segment, proximal)."""
KNEE_AXIS = np.array([0.0, 1.0, 0.0])
"""The knee's flexion axis in shank coordinates of a plain hinge (spec: y, to the left); a subject
model with a fitted hinge gives its own (:meth:`ckf_pin.SubjectModel.knee_axis_shank`)."""


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b`` (3, 3)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k * ((1.0 - c) / (s * s))


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` (rad) about a unit ``axis`` (Rodrigues), (3, 3)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1.0 - math.cos(angle_rad)) * k @ k


def tilt_mounting(prior: np.ndarray, up_sensor: np.ndarray, up_segment: np.ndarray = SEGMENT_UP) -> np.ndarray:
    """The prior mounting, tilted by the least rotation that makes it agree with gravity.

    Parameters
    ----------
    prior : ndarray, shape (3, 3)
        Prior ``segment_from_sensor`` (sensor to segment coordinates).
    up_sensor : ndarray, shape (3,)
        World up in sensor coordinates while standing (the mean accelerometer direction).
    up_segment : ndarray, shape (3,)
        World up in segment coordinates in the standing pose (z for an upright segment).

    Returns
    -------
    ndarray, shape (3, 3)
        Mounting with ``mounting @ up_sensor = up_segment``; its heading about ``up_segment``
        is the prior's.
    """
    up_sensor = np.asarray(up_sensor, dtype=float) / np.linalg.norm(up_sensor)
    up_segment = np.asarray(up_segment, dtype=float) / np.linalg.norm(up_segment)
    return rotation_between(prior @ up_sensor, up_segment) @ prior


def swing_axis(gyr_sensor: np.ndarray, tilt_mount: np.ndarray, up_segment: np.ndarray, prior_y: np.ndarray,
               sensor: str, source: str) -> tuple[np.ndarray, dict[str, float], str]:
    """The shank's swing (knee) axis in the tilt-aligned frame and its quality.

    Parameters
    ----------
    gyr_sensor : ndarray, shape (N, 3)
        Gyroscope of walking (or a swing about the knee), sensor frame, rad/s.
    tilt_mount : ndarray, shape (3, 3)
        Mounting with the tilt found (heading still free about ``up_segment``).
    up_segment : ndarray, shape (3,)
        World up in segment coordinates while standing (the free axis).
    prior_y : ndarray, shape (3,)
        The prior mounting's y axis in the tilt-aligned frame (sign fallback).
    sensor, source : str
        Named in errors.

    Returns
    -------
    axis : ndarray, shape (3,)
        Unit swing axis, perpendicular to ``up_segment``, signed as the knee's +y.
    quality : dict
        ``swing_samples``, ``swing_eigenvalue_ratio``, ``swing_skewness``.
    sign_rule : str
        "forward-walking skewness" or "prior".

    Raises
    ------
    InputError
        Too few swing samples or no clear axis (too little swing).
    """
    w = np.asarray(gyr_sensor, dtype=float) @ tilt_mount.T
    w = w[np.all(np.isfinite(w), axis=1)]
    w_plane = w - np.outer(w @ up_segment, up_segment)
    moving = np.linalg.norm(w, axis=1) > SWING_RATE_MIN
    n_swing = int(moving.sum())
    basis_u = np.cross(up_segment, [1.0, 0.0, 0.0] if abs(up_segment[0]) < 0.9 else [0.0, 1.0, 0.0])
    basis_u /= np.linalg.norm(basis_u)
    basis_v = np.cross(up_segment, basis_u)
    xy = np.column_stack([w_plane[moving] @ basis_u, w_plane[moving] @ basis_v])
    if n_swing < SWING_SAMPLES_MIN:
        raise InputError(source, f"sensors.{sensor}.gyr",
                         f"too little swing: {n_swing} samples above {SWING_RATE_MIN} rad/s; expected at least "
                         f"{SWING_SAMPLES_MIN} (walk for 10 s or more, or swing the leg about the knee)")
    vals, vecs = np.linalg.eigh(xy.T @ xy)
    ratio = float(vals[1] / max(vals[0], 1e-12))
    if ratio < SWING_RATIO_MIN:
        raise InputError(source, f"sensors.{sensor}.gyr",
                         f"too little swing about one axis: eigenvalue ratio {ratio:.2f} of the rotation across the "
                         f"shank; expected at least {SWING_RATIO_MIN:g} (walking, or a swing about the knee)")
    axis = vecs[0, 1] * basis_u + vecs[1, 1] * basis_v
    rate = w_plane @ axis
    skew = float(np.mean(rate ** 3) / np.mean(rate ** 2) ** 1.5)
    if abs(skew) >= SKEWNESS_SIGN_MIN:
        rule = "forward-walking skewness"
        if skew > 0:
            axis, skew = -axis, -skew
    else:
        rule = "prior"
        if axis @ prior_y < 0:
            axis, skew = -axis, -skew
    return axis, {"swing_samples": float(n_swing), "swing_eigenvalue_ratio": ratio, "swing_skewness": skew}, rule


def swing_yaw(axis: np.ndarray, up_segment: np.ndarray, knee_axis: np.ndarray = KNEE_AXIS) -> float:
    """Rotation about ``up_segment`` (rad) that turns the swing ``axis`` onto the knee axis (projected).

    ``knee_axis`` is the model's knee axis in shank coordinates
    (:meth:`ckf_pin.SubjectModel.knee_axis_shank`; y for a plain hinge).
    """
    knee_axis = np.asarray(knee_axis, dtype=float)
    y_target = knee_axis - (knee_axis @ up_segment) * up_segment
    y_target = y_target / np.linalg.norm(y_target)
    return float(np.arctan2(np.cross(axis, y_target) @ up_segment, axis @ y_target))


def heading_from_swing(gyr_sensor: np.ndarray, tilt_mount: np.ndarray, prior: np.ndarray,
                       up_segment: np.ndarray, sensor: str, source: str,
                       knee_axis: np.ndarray = KNEE_AXIS) -> tuple[np.ndarray, float, dict, str]:
    """A tilt-aligned shank mounting turned about up so that the model's knee axis is the swing axis.

    ``knee_axis``: the model's knee axis in shank coordinates (y for a plain hinge).

    Returns
    -------
    mounting : ndarray, shape (3, 3)
    yaw_rad : float
        The turn applied, rad.
    quality : dict
        As :func:`swing_axis`.
    sign_rule : str
        As :func:`swing_axis`.

    Raises
    ------
    InputError
        As :func:`swing_axis` (too little swing).
    """
    prior_y = tilt_mount @ prior.T @ np.asarray(knee_axis, dtype=float)
    axis, quality, rule = swing_axis(gyr_sensor, tilt_mount, up_segment, prior_y, sensor, source)
    yaw = swing_yaw(axis, up_segment, knee_axis)
    return rotation_about(up_segment, yaw) @ tilt_mount, yaw, quality, rule
