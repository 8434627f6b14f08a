"""Import skeleton motion capture (BVH, ASF/AMC) as a reference-only trial (``ckf-pin import-mocap``).

The files are read by :mod:`ckf_pin.mocap_formats`. Here the skeleton's joints are mapped to the
reference layout's points (hips, knees, ankles; mid-pelvis is the midpoint of the hips), converted to
metres and a z-up world, and the segment frames are **built from the joint positions** in the
spec's convention (x anterior, y left, z along the segment from distal to proximal, the same axes
on both legs) instead of trusting each format's bone axes:

* the rest pose (every channel zero) defines the skeleton's left ``y0 = unit(left hip - right hip)``,
  up ``e_z`` and forward ``f = y0 x e_z``;
* pelvis: ``y = unit(left hip - right hip)`` per frame; ``z`` is the rest pose's up carried by the
  pelvis joint's rotation, made orthogonal to ``y``; ``x = y x z``;
* thigh (shank): ``z = unit(hip - knee)`` (``unit(knee - ankle)``) per frame; ``x`` is the forward
  direction of the rest pose (made orthogonal to the rest segment) carried by the hip (knee) joint's
  rotation, made orthogonal to ``z``; ``y = z x x``. For a hinge knee (CMU's ``ltibia`` has one dof)
  the thigh and shank ``y`` are then the knee's flexion axis.

Units are detected from the leg length (hip-knee-ankle, 0.3-1.4 m) among ``m, cm, mm`` for BVH and
``inch, m, mm`` for ASF (whose numbers are first divided by ``:units length``; CMU/Vicon local units
are inches), or given with ``unit``. The up axis (``+y`` or ``+z``) is detected from the mean
direction from the ankles to the hips, or given with ``up``; a y-up file is turned z-up by +90 deg
about x. AMC files state no frame rate: ``rate_hz`` (default 120 Hz, the CMU database's rate).
Frames that are missing from an AMC's numbering are filled by resampling onto the regular grid
(linear for points, SLERP for rotations).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .conventions import POINTS, SEGMENTS, SIDES, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from .errors import InputError
from .mocap_formats import SkeletonMotion, asf_motion, bvh_motion, read_amc, read_asf, read_bvh
from .tomlfile import read_toml, refuse_unknown_keys
from .trial import Reference, Trial, write_trial, write_trial_toml

if TYPE_CHECKING:
    from .calibration import SubjectDimensions

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
"""Length units accepted by ``--unit``, in metres."""
UPS = ("y", "z")
LEG_LENGTH_RANGE_M = (0.3, 1.4)
"""A plausible hip-to-ankle length (thigh + shank), m: decides the unit."""
DEFAULT_AMC_RATE_HZ = 120.0
"""AMC files carry no frame rate; the CMU motion-capture database records at 120 Hz."""
MIN_UP_ALIGNMENT = 0.8
ROLES = POINTS[1:]
"""Joints the import needs: hips, knees and ankles of both legs (mid-pelvis is derived)."""
JOINT_KEYS = ("pelvis",) + ROLES
_SIDE_NAMES = {"left": ("Left", "L", "l", "L_", "l_"), "right": ("Right", "R", "r", "R_", "r_")}
_LIMB_NAMES = {
    "hip": ("UpLeg", "Thigh", "UpperLeg", "Hip", "femur"),
    "knee": ("Leg", "Shin", "LowerLeg", "Knee", "tibia", "Calf"),
    "ankle": ("Foot", "Ankle"),
}
PELVIS_NAMES = ("Hips", "Pelvis", "Hip", "root")
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""+90 deg about x, world = A @ file: a y-up file's x stays, its y becomes world z and its z world -y."""


def default_joint_names(key: str) -> tuple[str, ...]:
    """Names tried, in order, for a joint key (``pelvis``, ``left_hip``, ...; case-insensitive).

    Covers Xsens MVN (``LeftUpperLeg, LeftLowerLeg, LeftFoot``), Rokoko (``LeftThigh, LeftShin``),
    Mixamo (``LeftUpLeg, LeftLeg``; a ``mixamorig:`` style prefix is ignored), the CMU BVH
    conversions (``LeftUpLeg``) and CMU ASF (``lfemur, ltibia, lfoot``).
    """
    if key == "pelvis":
        return PELVIS_NAMES
    side, limb = key.split("_")
    return tuple(f"{s}{n}" for n in _LIMB_NAMES[limb] for s in _SIDE_NAMES[side])


def read_joint_map(path: str | Path) -> dict[str, str]:
    """A joint map TOML: ``left_knee = "LeftShin"`` etc. (keys among pelvis and the ROLES).

    Raises
    ------
    InputError
        For unknown keys and non-string values.
    """
    data = read_toml(path, "joint map file not found")
    refuse_unknown_keys(path, data, JOINT_KEYS)
    for key, value in data.items():
        if not isinstance(value, str) or not value:
            raise InputError(str(path), key, f"expected a joint name (a string), got {value!r}")
    return dict(data)


def _bare(name: str) -> str:
    return name.rsplit(":", 1)[-1].lower()


def resolve_joints(motion: SkeletonMotion, joint_map: dict[str, str] | None = None,
                   map_source: str = "--joints") -> dict[str, int]:
    """Index of the skeleton joint for each of ``pelvis`` and the ROLES.

    Raises
    ------
    InputError
        Naming the motion file and every joint key without a match (with the names tried), or a
        knee not below its hip or an ankle not below its knee.
    """
    joint_map = joint_map or {}
    exact = {n: i for i, n in enumerate(motion.joint_names)}
    loose: dict[str, int] = {}
    for i, n in enumerate(motion.joint_names):
        loose.setdefault(_bare(n), i)
    found: dict[str, int] = {}
    missing = []
    for key in JOINT_KEYS:
        tried = (joint_map[key],) if key in joint_map else default_joint_names(key)
        hit = next((exact[n] for n in tried if n in exact), None)
        if hit is None:
            hit = next((loose[_bare(n)] for n in tried if _bare(n) in loose), None)
        if hit is None:
            missing.append(f"{key} (tried {', '.join(tried)})")
        else:
            found[key] = hit
    if missing:
        raise InputError(motion.source, "joints", "no joint found for " + "; ".join(missing)
                         + f". The skeleton has: {', '.join(motion.joint_names)}. Map them with "
                         "--joints map.toml (e.g. left_knee = \"LeftShin\")")
    names = motion.joint_names
    for side in SIDES:
        for upper, lower in (("hip", "knee"), ("knee", "ankle")):
            a, b = found[f"{side}_{upper}"], found[f"{side}_{lower}"]
            if not motion.is_descendant(b, a):
                raise InputError(motion.source, f"joints {side}_{lower}",
                                 f"{names[b]} is not below {side}_{upper} {names[a]} in the hierarchy")
    return found


def detect_unit(motion: SkeletonMotion, index: dict[str, int], unit: str = "auto") -> str:
    """The length unit: ``unit`` itself, or the candidate that makes the leg 0.3-1.4 m long.

    Raises
    ------
    InputError
        For an unknown ``unit``, or when no candidate gives a plausible leg length.
    """
    if unit != "auto":
        if unit not in UNITS_M:
            raise InputError("command line", "--unit", f"unknown unit {unit!r}; expected auto, "
                             f"{', '.join(UNITS_M)}")
        return unit
    p = motion.positions
    legs = [np.linalg.norm(p[:, index[f"{s}_hip"]] - p[:, index[f"{s}_knee"]], axis=1)
            + np.linalg.norm(p[:, index[f"{s}_knee"]] - p[:, index[f"{s}_ankle"]], axis=1) for s in SIDES]
    leg = float(np.mean(legs))
    lo, hi = LEG_LENGTH_RANGE_M
    for candidate in motion.unit_candidates:
        if lo <= leg * UNITS_M[candidate] <= hi:
            return candidate
    raise InputError(motion.source, "unit", f"the leg (hip-knee-ankle) is {leg:g} file units long, which is "
                     f"{lo:g}-{hi:g} m in none of {', '.join(motion.unit_candidates)}; pass --unit")


def detect_up(motion: SkeletonMotion, index: dict[str, int], up: str = "auto") -> str:
    """The file's up axis: ``up`` itself, or the axis along the mean ankles-to-hips direction.

    Raises
    ------
    InputError
        For an unknown ``up``, or when the direction is not within 37 deg of +y or +z.
    """
    if up != "auto":
        if up not in UPS:
            raise InputError("command line", "--up", f"expected auto, y or z, got {up!r}")
        return up
    p = motion.positions
    hips = 0.5 * (p[:, index["left_hip"]] + p[:, index["right_hip"]])
    ankles = 0.5 * (p[:, index["left_ankle"]] + p[:, index["right_ankle"]])
    v = np.mean(hips - ankles, axis=0)
    v = v / np.linalg.norm(v)
    for axis, k in (("y", 1), ("z", 2)):
        if v[k] >= MIN_UP_ALIGNMENT:
            return axis
    raise InputError(motion.source, "up", f"the skeleton's ankles-to-hips direction is {np.round(v, 2).tolist()} "
                     "in the file's axes, neither +y nor +z; pass --up")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _orthogonal(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit component of ``v`` orthogonal to the unit ``axis`` (both shape (..., 3))."""
    return _unit(v - np.sum(v * axis, axis=-1, keepdims=True) * axis)


def _frame_from_zx(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    x = _orthogonal(x_hint, z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def segment_frames(points: dict[str, np.ndarray], rest: dict[str, np.ndarray],
                   rotations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Segment-to-world rotations built from joint positions (see the module docstring).

    Parameters
    ----------
    points : dict
        ``left_hip`` ... ``right_ankle`` -> (N, 3) world positions, m (z up).
    rest : dict
        The same keys -> (3,) positions of the rest pose, world axes.
    rotations : dict
        ``pelvis, left_hip, ..., right_knee`` -> (N, 3, 3) the joints' global rotations (rest pose to
        frame) in world axes.

    Returns
    -------
    dict
        :data:`~ckf_pin.conventions.SEGMENTS` -> (N, 3, 3).
    """
    up = np.array([0.0, 0.0, 1.0])
    y0 = _unit(rest["left_hip"] - rest["right_hip"])
    z0 = _orthogonal(up, y0)
    forward = np.cross(y0, z0)
    y = _unit(points["left_hip"] - points["right_hip"])
    z = _orthogonal(np.einsum("nij,j->ni", rotations["pelvis"], z0), y)
    out = {"pelvis": np.stack([np.cross(y, z), y, z], axis=-1)}
    for side in SIDES:
        for segment, top, bottom in (("thigh", "hip", "knee"), ("shank", "knee", "ankle")):
            z_rest = _unit(rest[f"{side}_{top}"] - rest[f"{side}_{bottom}"])
            x_rest = _orthogonal(forward, z_rest)
            z_now = _unit(points[f"{side}_{top}"] - points[f"{side}_{bottom}"])
            x_now = np.einsum("nij,j->ni", rotations[f"{side}_{top}"], x_rest)
            out[f"{side}_{segment}"] = _frame_from_zx(z_now, x_now)
    return out


@dataclass
class MocapImport:
    """A skeleton recording in the reference layout.

    Attributes
    ----------
    source, format : str
        The motion file and ``"bvh"`` or ``"asf/amc"``.
    time_s : ndarray, shape (N,)
        Regular grid from 0, s.
    rate_hz : float
    reference : Reference
    unit, up : str
        The file's length unit and up axis (detected or given).
    joints : dict
        Joint key -> the skeleton's joint name.
    source_frames : int
    resampled : bool
        Whether frames were missing and the grid was interpolated.
    """

    source: str
    format: str
    time_s: np.ndarray
    rate_hz: float
    reference: Reference
    unit: str
    up: str
    joints: dict[str, str]
    source_frames: int
    resampled: bool = False


def read_skeleton(path: str | Path, asf: str | Path | None = None, rate_hz: float | None = None) -> SkeletonMotion:
    """Read a BVH file, or an AMC file with its ASF skeleton (``rate_hz`` default 120 Hz).

    Raises
    ------
    InputError
        For an unknown file type, an AMC without ``asf``, ``rate_hz`` with a BVH, a bad rate.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".bvh" or (suffix != ".amc" and asf is None and _looks_like_bvh(path)):
        if asf is not None:
            raise InputError("command line", "--asf", "only for AMC motion files; a BVH file holds its skeleton")
        if rate_hz is not None:
            raise InputError("command line", "--rate", "only for AMC files; a BVH file states its Frame Time")
        return bvh_motion(read_bvh(path))
    if suffix == ".asf":
        raise InputError(str(path), "file", "is an ASF skeleton; give the AMC motion file and --asf SKELETON.asf")
    if asf is None:
        raise InputError(str(path), "--asf", "an AMC motion file needs its skeleton: --asf SKELETON.asf "
                         "(or give a .bvh file)")
    rate = DEFAULT_AMC_RATE_HZ if rate_hz is None else float(rate_hz)
    if not np.isfinite(rate) or rate <= 0:
        raise InputError("command line", "--rate", f"expected a positive frame rate in Hz, got {rate_hz!r}")
    skeleton = read_asf(asf)
    return asf_motion(skeleton, read_amc(path, skeleton), rate)


def _looks_like_bvh(path: Path) -> bool:
    try:
        with path.open(encoding="utf-8-sig", errors="replace") as fh:
            return fh.readline().strip().upper() == "HIERARCHY"
    except OSError:
        return False


def _to_world(motion: SkeletonMotion, unit: str, up: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (m), global rotations and rest positions (m) in the z-up world."""
    a = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    scale = UNITS_M[unit]
    positions = np.einsum("ij,nkj->nki", a, motion.positions) * scale
    rotations = a @ motion.rotations @ a.T
    rest = motion.rest_positions @ a.T * scale
    return positions, rotations, rest


def _regular_grid(time_s: np.ndarray, rate_hz: float, points: np.ndarray,
                  rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Points and rotations on the regular grid ``k / rate_hz`` (linear and SLERP) when frames are missing."""
    from .resample import resample_linear, resample_slerp

    n = int(round(time_s[-1] * rate_hz)) + 1
    grid = np.arange(n) / rate_hz
    if n == len(time_s) and np.allclose(time_s, grid, atol=1e-9):
        return grid, points, rotations, False
    pts = resample_linear(time_s, points.reshape(len(time_s), -1), grid).reshape(n, *points.shape[1:])
    quats = matrix_to_quat_wxyz(rotations)
    rots = np.stack([quat_wxyz_to_matrix(resample_slerp(time_s, quats[:, s], grid))
                     for s in range(rotations.shape[1])], axis=1)
    return grid, pts, rots, True


def _check_rest_pose(motion: SkeletonMotion, rest: dict[str, np.ndarray], index: dict[str, int]) -> None:
    """Refuse a rest pose whose hips coincide or whose thigh or shank has no length (no frame can be built)."""
    pairs = [("left_hip", "right_hip")] + [(f"{s}_{a}", f"{s}_{b}") for s in SIDES
                                           for a, b in (("hip", "knee"), ("knee", "ankle"))]
    for a, b in pairs:
        if np.linalg.norm(rest[a] - rest[b]) < 1e-3:
            names = motion.joint_names
            raise InputError(motion.source, f"joints {a}/{b}", f"{names[index[a]]} and {names[index[b]]} coincide "
                             "in the rest pose (all channels zero); expected a leg-length apart")


def skeleton_to_reference(motion: SkeletonMotion, joint_map: dict[str, str] | None = None, unit: str = "auto",
                          up: str = "auto") -> MocapImport:
    """Map, convert and build the segment frames of a skeleton recording (see the module docstring).

    Raises
    ------
    InputError
        Missing joints, unknown or undetectable unit or up axis.
    """
    from .c3d import stationary_flags

    index = resolve_joints(motion, joint_map)
    unit = detect_unit(motion, index, unit)
    up = detect_up(motion, index, up)
    positions, rotations, rest = _to_world(motion, unit, up)
    pts = {key: positions[:, index[key]] for key in ROLES}
    rest_pts = {key: rest[index[key]] for key in ROLES}
    _check_rest_pose(motion, rest_pts, index)
    rots = {key: rotations[:, index[key]] for key in ("pelvis",) + ROLES}
    frames = segment_frames(pts, rest_pts, rots)
    pts["mid_pelvis"] = 0.5 * (pts["left_hip"] + pts["right_hip"])
    points = np.stack([pts[p] for p in POINTS], axis=1)
    seg_rots = np.stack([frames[s] for s in SEGMENTS], axis=1)
    grid, points, seg_rots, resampled = _regular_grid(motion.frame_s, motion.rate_hz, points, seg_rots)
    flags = stationary_flags(points, motion.rate_hz)
    return MocapImport(source=motion.source, format=motion.format, time_s=grid, rate_hz=motion.rate_hz,
                       reference=Reference(points, seg_rots, flags), unit=unit, up=up,
                       joints={k: motion.joint_names[i] for k, i in index.items()},
                       source_frames=len(motion.frame_s), resampled=resampled)


def subject_dimensions(imported: MocapImport, name: str = "subject") -> SubjectDimensions:
    """Subject dimensions from the skeleton's own segment lengths (means over frames), validated.

    Pelvis width = hip-hip, thigh = hip-knee, shank = knee-ankle, per side, and each knee's
    hinge (:func:`ckf_pin.calibration.fit_knee_hinges`); through
    :func:`ckf_pin.calibration.dimensions_from_inputs` (plausibility checks, default sensor positions).
    """
    from .calibration import dimensions_from_inputs, fit_knee_hinge_deg

    ref = imported.reference

    def mean_dist(a: str, b: str) -> float:
        return float(np.mean(np.linalg.norm(ref.point(a) - ref.point(b), axis=1)))

    return dimensions_from_inputs(
        pelvis_width_m=mean_dist("left_hip", "right_hip"),
        left_thigh_m=mean_dist("left_hip", "left_knee"), right_thigh_m=mean_dist("right_hip", "right_knee"),
        left_shank_m=mean_dist("left_knee", "left_ankle"), right_shank_m=mean_dist("right_knee", "right_ankle"),
        knee_hinge_deg=fit_knee_hinge_deg(ref.points_world, ref.rotations_world, imported.source),
        name=name, source=imported.source)


def _check_output(output: Path, force: bool) -> None:
    if output.exists() and not output.is_dir():
        raise InputError(str(output), "--output", "exists and is not a directory")
    if output.is_dir() and any(output.iterdir()) and not force:
        raise InputError(str(output), "--output", "already exists and is not empty; pass --force to overwrite")


def _report(imported: MocapImport, asf: str | Path | None) -> dict:
    meta: dict = {"source": imported.source, "format": imported.format, "unit": imported.unit,
                  "unit_m": UNITS_M[imported.unit], "up": imported.up, "rate_hz": imported.rate_hz,
                  "source_frames": imported.source_frames, "n_samples": len(imported.time_s),
                  "resampled": imported.resampled}
    if asf is not None:
        meta["skeleton"] = str(asf)
    meta["joints"] = dict(imported.joints)
    return meta


def write_mocap_trial(output: str | Path, imported: MocapImport, movement: str = "", force: bool = False,
                      asf: str | Path | None = None) -> Path:
    """Write ``reference.csv``, ``subject.urdf``, ``trial.toml`` and ``import_report.toml``.

    Everything is written into a temporary directory beside ``output`` first; a new directory is
    then renamed into place, an existing one (``force``) gets the files renamed in, trial.toml last.

    Raises
    ------
    InputError
        When ``output`` exists and is not empty and ``force`` is False (nothing is written), or the
        skeleton's segment lengths are implausible.
    """
    from .calibration import write_subject_urdf
    from .safeio import usual_permissions

    output = Path(output)
    _check_output(output, force)
    dims = subject_dimensions(imported, name=output.name or "subject")
    output.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{output.name}.import-mocap-", dir=output.parent))
    try:
        write_subject_urdf(dims, staging / "subject.urdf")
        trial = Trial(time_s=imported.time_s, sampling_rate_hz=imported.rate_hz, reference=imported.reference,
                      name=output.name, movement=movement)
        write_trial(staging, trial, model_file="subject.urdf")
        write_trial_toml(staging / "import_report.toml", _report(imported, asf))
        if not output.exists():
            usual_permissions(staging)  # mkdtemp's directory is owner-only (0700)
            os.rename(staging, output)
        else:
            for f in sorted(staging.iterdir(), key=lambda p: p.name == "trial.toml"):
                os.replace(f, output / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return output


def import_mocap(path: str | Path, output: str | Path, asf: str | Path | None = None,
                 joints: str | Path | None = None, unit: str = "auto", up: str = "auto",
                 rate_hz: float | None = None, movement: str = "", force: bool = False) -> MocapImport:
    """The whole ``ckf-pin import-mocap``: read, convert, write the trial; nothing is written on an error.

    Parameters
    ----------
    path : path
        A ``.bvh`` file, or an ``.amc`` file with ``asf``.
    output : path
        Trial directory.
    joints : path, optional
        Joint map TOML overriding the default joint names.
    unit : {"auto", "m", "cm", "mm", "inch"}
        Length unit of the file (ASF: after dividing by ``:units length``).
    up : {"auto", "y", "z"}
    rate_hz : float, optional
        AMC frame rate, Hz (default 120).
    """
    output = Path(output)
    _check_output(output, force)
    joint_map = read_joint_map(joints) if joints is not None else None
    if unit != "auto" and unit not in UNITS_M:
        raise InputError("command line", "--unit", f"unknown unit {unit!r}; expected auto, {', '.join(UNITS_M)}")
    if up != "auto" and up not in UPS:
        raise InputError("command line", "--up", f"expected auto, y or z, got {up!r}")
    with np.errstate(over="ignore", invalid="ignore"):  # absurd values are refused just below
        imported = skeleton_to_reference(read_skeleton(path, asf, rate_hz), joint_map, unit, up)
    from .trial import MAX_POSITION_M

    points = imported.reference.points_world.reshape(len(imported.time_s), -1)
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.isfinite(points) & (np.abs(points) <= MAX_POSITION_M), axis=1)
    if bad.any():
        frame = int(np.flatnonzero(bad)[0])
        raise InputError(str(path), f"frame {frame + 1}", f"joint positions beyond ±{MAX_POSITION_M:g} m or not finite "
                         "(a damaged frame?); expected the skeleton's channel values")
    write_mocap_trial(output, imported, movement=movement, force=force, asf=asf)
    return imported
