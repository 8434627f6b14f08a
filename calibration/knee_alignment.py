"""The knee's hinge of a subject, measured from an optical reference: a frontal offset, or a full hinge fit.

A plain hinge about the shank's y keeps the thigh (hip minus knee) in the shank's sagittal plane
at every flexion. A real knee with varus or valgus alignment, or an optical model whose thigh and
shank frames come from different markers (Plug-in-Gait), holds the thigh out of it (the bundled
Vicon treadmill walk: 8.7 deg left, -18.4 deg right, 3-5 deg spread), and turns the shank frame
against the flexion axis (tibial torsion, marker placement). A hinge forced through the sagittal
plane then moves the knee and ankle to satisfy it, which costs the filter several degrees of
knee flexion and leaves a constant knee offset.

:func:`fit_knee_hinges` fits the general hinge (axis fixed in both segments, from the segment
orientations), which import-c3d and import-mocap write
(:attr:`ckf_pin.calibration.SubjectDimensions.knee_hinge_deg`, a URDF knee origin rotation and
axis that Pinocchio's forward kinematics carry into every leg geometry the filter uses). The
frontal offset (:func:`knee_frontal_offsets_deg`, the roll of the knee joint's origin) is its
special case and stays for subject files and models that give only it. Its least-squares value
for a hinge about y is ``asin`` of the mean of the thigh direction's y component in the shank frame
(for a hinge about y that component is ``sin(offset)`` at every flexion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ckf_pin.conventions import POINTS, SEGMENTS, SIDES, rot_x, rot_y, rot_z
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


HINGE_RIDGE = 0.01
"""Weight of the pull of the fitted hinge rotations towards zero (per rad, against the RMS misfit in rad).

It settles a reference whose knee barely flexes, where the split of a constant rotation between thigh
and shank is undetermined. On the bundled walk it moves the shank rotations by up to 3 deg along a flat
valley of the misfit, which stays within 0.05 deg of the unregularised fit's.
"""

MAX_HINGE_ROTATION_DEG = 45.0
"""Largest accepted angle of each rotation of a fitted knee hinge (frame definitions and alignment), deg."""


@dataclass(frozen=True)
class KneeHingeFit:
    """A knee hinge fitted to reference segment orientations (see :func:`fit_knee_hinges`).

    Attributes
    ----------
    hinge_deg : tuple of float
        ``(thigh_z, thigh_x, shank_z, shank_x)``, deg: the thigh-to-shank rotation is
        ``Rz(thigh_z) Rx(thigh_x) Ry(flexion) Rz(shank_z) Rx(shank_x)``.
    misfit_deg : float
        RMS angle between the reference's thigh-to-shank rotation and the hinge's at each
        frame's best flexion, deg.
    frontal_offset_misfit_deg : float
        The same for the frontal-offset hinge (:func:`knee_frontal_offsets_deg`), deg.
    flexion_range_deg : float
        Range (5th to 95th percentile) of the fitted flexion over the frames, deg.
    """

    hinge_deg: tuple[float, float, float, float]
    misfit_deg: float
    frontal_offset_misfit_deg: float
    flexion_range_deg: float


def straightest_flexion_rad(before: np.ndarray, after: np.ndarray) -> float:
    """The angle of ``before Ry(theta) after`` at which the thigh's line is closest to the shank's (rad).

    The thigh's z in the shank frame is ``after^T Ry(-theta) before^T z``; its cosine with the shank's z
    is largest where the x-z plane angles of ``before^T z`` and ``after z`` coincide.
    """
    u, w = before.T[:, 2], after[:, 2]
    return float(np.arctan2(u[0], u[2]) - np.arctan2(w[0], w[2]))


def hinge_rotations(hinge_deg) -> tuple[np.ndarray, np.ndarray]:
    """The rotations before and after the hinge of ``(thigh_z, thigh_x, shank_z, shank_x)`` (deg).

    ``before`` is ``Rz(thigh_z) Rx(thigh_x) Ry(zero)`` with ``zero`` the straightest leg
    (:func:`straightest_flexion_rad`), so that flexion 0 of ``before Ry(flexion) after`` is, as for a
    plain hinge, the straightest the hinge allows (the knee's range of motion starts there); a frontal
    offset alone has zero 0.
    """
    a = np.radians(np.asarray(hinge_deg, dtype=float))
    before, after = rot_z(a[0]) @ rot_x(a[1]), rot_z(a[2]) @ rot_x(a[3])
    return before @ rot_y(straightest_flexion_rad(before, after)), after


def check_hinge(hinge_deg, source: str, field: str) -> None:
    """Refuse a knee hinge that no subject model accepts (the checks of a loaded URDF, named here).

    Raises
    ------
    InputError
        An angle beyond :data:`MAX_HINGE_ROTATION_DEG`, or a straightest leg whose thigh and shank
        lines are further apart than the loaded model's check allows
        (:data:`ckf_pin.checks.MIN_DOWNWARD_COSINE`). The knee axis's tilt from the shank's y,
        ``acos(cos(shank_z) cos(shank_x))``, is at most 60 deg within the angle bound, the loaded
        model's limit (:data:`ckf_pin.checks.MAX_KNEE_AXIS_TILT_RAD`), so it needs no test here.
    """
    from ckf_pin.checks import MIN_DOWNWARD_COSINE

    worst = max(abs(float(v)) for v in hinge_deg)
    if worst > MAX_HINGE_ROTATION_DEG:
        raise InputError(source, field, f"an angle of {worst:.1f} deg; expected each within "
                         f"±{MAX_HINGE_ROTATION_DEG:g} deg (are the thigh and shank orientations of the same leg?)")
    before, after = hinge_rotations(hinge_deg)
    bend = float(np.degrees(np.arccos(np.clip((before @ after)[2, 2], -1.0, 1.0))))
    if bend > np.degrees(np.arccos(MIN_DOWNWARD_COSINE)):
        raise InputError(source, field, f"leaves the straightest leg bent by {bend:.0f} deg between the thigh's and "
                         f"the shank's lines; expected at most {np.degrees(np.arccos(MIN_DOWNWARD_COSINE)):.0f} deg")


def hinge_residual(thigh_to_shank: np.ndarray, before: np.ndarray, after: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the angle (rad) between ``thigh_to_shank`` and ``before Ry(theta) after`` at the best theta; theta.

    ``thigh_to_shank`` is (N, 3, 3); ``before`` and ``after`` are single rotations (3, 3).
    """
    m = before.T @ thigh_to_shank @ after.T
    theta = np.arctan2(m[:, 0, 2] - m[:, 2, 0], m[:, 0, 0] + m[:, 2, 2])
    c, s = np.cos(theta), np.sin(theta)
    # trace of Ry(theta)^T m
    trace = c * (m[:, 0, 0] + m[:, 2, 2]) + s * (m[:, 0, 2] - m[:, 2, 0]) + m[:, 1, 1]
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)), theta


def hinge_flexion(thigh_to_shank: np.ndarray, hinge_deg) -> tuple[np.ndarray, np.ndarray]:
    """The hinge angle nearest each thigh-to-shank rotation, and what the hinge leaves of it.

    Parameters
    ----------
    thigh_to_shank : ndarray, shape (N, 3, 3)
        ``R_thigh^T R_shank``.
    hinge_deg : sequence of 4 float
        ``(thigh_z, thigh_x, shank_z, shank_x)``, deg.

    Returns
    -------
    flexion_rad, misfit_rad : ndarray, shape (N,)
        The angle of ``before Ry(flexion) after`` closest to each rotation, and the angle between the two.
    """
    misfit, theta = hinge_residual(np.asarray(thigh_to_shank, dtype=float), *hinge_rotations(hinge_deg))
    return theta, misfit


def fit_knee_hinges(points_world: np.ndarray, rotations_world: np.ndarray,
                    source: str = "reference") -> dict[str, KneeHingeFit]:
    """Per side, the hinge that best maps the reference's thigh orientation onto its shank's.

    The knee is modelled as a hinge whose axis is fixed in both segments: a constant rotation
    from the thigh frame to the hinge, the flexion about the hinge's y, and a constant rotation on
    to the shank frame, ``Rz(a) Rx(b) Ry(flexion) Rz(c) Rx(d)``. A clinical (Grood and Suntay,
    Plug-in-Gait) knee flexes about an axis fixed in the thigh, and the optical model's shank frame
    (ankle and tibia markers) is turned against that axis by tibial torsion and marker placement;
    the frontal-offset hinge (:func:`knee_frontal_offsets_deg`, ``Rx(offset) Ry(flexion)``) is the
    special case ``a = c = d = 0``. The four angles minimise the RMS angle between the two
    rotations at each frame's best flexion (least squares, a small pull to zero:
    :data:`HINGE_RIDGE`). The bundled Vicon treadmill walk: misfit 3.1 / 2.6 deg left / right,
    against 13.8 / 16.9 deg for the frontal offset.

    Parameters
    ----------
    points_world : ndarray, shape (N, 7, 3)
        Reference points (:data:`ckf_pin.conventions.POINTS`), m; used for the frontal-offset
        comparison.
    rotations_world : ndarray, shape (N, 5, 3, 3)
        Reference segment rotations (:data:`ckf_pin.conventions.SEGMENTS`).
    source : str
        Named in errors.

    Returns
    -------
    dict
        ``{"left": KneeHingeFit, "right": KneeHingeFit}``.

    Raises
    ------
    InputError
        Fewer than :data:`MIN_FRAMES` frames with both orientations on a side, or a fitted hinge
        that :func:`check_hinge` refuses (the reference's frames are then not a thigh and a shank
        joined by a knee).
    """
    from scipy.optimize import least_squares

    offsets = knee_frontal_offsets_deg(points_world, rotations_world, source)
    out = {}
    for side in SIDES:
        r_t = rotations_world[:, SEGMENTS.index(f"{side}_thigh")]
        r_s = rotations_world[:, SEGMENTS.index(f"{side}_shank")]
        ok = np.isfinite(r_t).all(axis=(1, 2)) & np.isfinite(r_s).all(axis=(1, 2))
        if ok.sum() < MIN_FRAMES:
            raise InputError(source, f"{side}_thigh, {side}_shank",
                             f"{int(ok.sum())} frames with both orientations; expected at least {MIN_FRAMES} to fit "
                             "the knee's hinge")
        rel = np.swapaxes(r_t[ok], -1, -2) @ r_s[ok]
        scale = 1.0 / np.sqrt(len(rel))

        def residual(p: np.ndarray, rel: np.ndarray = rel, scale: float = scale) -> np.ndarray:
            before, after = hinge_rotations(np.degrees(p))
            return np.concatenate([scale * hinge_residual(rel, before, after)[0], HINGE_RIDGE * p])

        p = least_squares(residual, np.zeros(4)).x
        hinge = tuple(float(v) for v in np.degrees(p))
        check_hinge(hinge, source, f"{side}_thigh, {side}_shank (the fitted knee hinge)")
        err, theta = hinge_residual(rel, *hinge_rotations(hinge))
        err_offset, _ = hinge_residual(rel, *hinge_rotations((0.0, offsets[side], 0.0, 0.0)))
        lo, hi = np.percentile(np.degrees(theta), [5, 95])
        out[side] = KneeHingeFit(
            hinge_deg=hinge,  # type: ignore[arg-type]
            misfit_deg=float(np.degrees(np.sqrt(np.mean(err ** 2)))),
            frontal_offset_misfit_deg=float(np.degrees(np.sqrt(np.mean(err_offset ** 2)))),
            flexion_range_deg=float(hi - lo))
    return out


def fit_knee_hinge_deg(points_world: np.ndarray, rotations_world: np.ndarray,
                       source: str = "reference") -> dict[str, tuple[float, float, float, float]]:
    """The angles of :func:`fit_knee_hinges`, as :attr:`SubjectDimensions.knee_hinge_deg` takes them."""
    return {side: fit.hinge_deg for side, fit in fit_knee_hinges(points_world, rotations_world, source).items()}


def hinge_text(hinge_deg) -> str:
    """``thigh z/x +a/+b, shank z/x +c/+d deg`` of a hinge."""
    a, b, c, d = (float(v) for v in hinge_deg)
    return f"thigh z/x {a:+.1f}/{b:+.1f}, shank z/x {c:+.1f}/{d:+.1f} deg"


def format_knee_hinges(fits: dict[str, KneeHingeFit]) -> str:
    """One line per side: the fitted hinge and its misfit against the frontal-offset hinge's."""
    return "\n".join(
        f"knee hinge {side}: {hinge_text(f.hinge_deg)}; misfit {f.misfit_deg:.1f} deg RMS (frontal offset alone: "
        f"{f.frontal_offset_misfit_deg:.1f}) over {f.flexion_range_deg:.0f} deg of flexion"
        for side, f in fits.items())
