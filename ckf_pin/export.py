"""Export an estimate to OpenSim (``.mot`` coordinates, OpenSense ``.sto`` orientations) and C3D.

Every convention change between ckf-pin and OpenSim happens in this module, once.

Target model
------------
The coordinates are those of **Rajagopal et al. 2016** (``Rajagopal2016.osim`` in the
``opensim-org/opensim-models`` repository, ``Models/Rajagopal/``; the OpenSense examples use its
``Rajagopal2015_opensense.osim`` variant, which has the same lower-limb joints). Read from that
file's ``JointSet``:

* ``ground_pelvis`` (CustomJoint, ground and pelvis offset frames identity): rotation1
  ``pelvis_tilt`` about z, rotation2 ``pelvis_list`` about x, rotation3 ``pelvis_rotation``
  about y (a body-fixed Z-X-Y sequence), then ``pelvis_tx/ty/tz`` along ground x, y, z.
* ``hip_r``: ``hip_flexion_r`` about z, ``hip_adduction_r`` about x, ``hip_rotation_r`` about y
  (Z-X-Y), joint frames without rotation; pelvis-side frame at (-0.056276, -0.07849, 0.07726) m
  in the pelvis. ``hip_l``: the same axes with coefficient -1 on adduction and rotation, frame
  at z = -0.07726 m. So flexion, adduction and internal rotation are positive on both sides.
* ``walker_knee_r/l``: ``knee_angle_r/l`` in [0, 120 deg], **flexion positive** (gait2392's
  ``knee_angle`` is the opposite, flexion negative, in [-120, 10 deg]); the walker knee's
  coupled secondary rotations and translations follow from ``knee_angle`` inside OpenSim.

Frames
------
OpenSim's ground and body frames are x anterior, **y up**, z to the subject's right; ours (spec
section 1) are x anterior, y left, **z up**. One proper rotation maps our coordinates to
OpenSim's, for the world and for every segment alike::

    C = [[1, 0, 0],        x_os =  x
         [0, 0, 1],        y_os =  z
         [0, -1, 0]]       z_os = -y        (C = Rx(-90 deg))

so a segment rotation becomes ``R_os = C R C^T`` and a point ``p_os = C p``. Because our
Y-X-Z joint-angle sequence maps onto OpenSim's Z-X-Y with the same order, the hip coordinates
equal our clinical hip angles and ``knee_angle`` equals our knee flexion; the pelvis angles are
the Z-X-Y angles of ``C R_pelvis C^T`` (``pelvis_tilt`` positive = posterior tilt, i.e. the
negative of our sagittal pelvis angle).

``pelvis_tx/ty/tz`` are the position of the model's pelvis *origin*, which in Rajagopal 2016
lies above and in front of the hip centres: by default we place it so that the generic model's
hip-centre midpoint (-0.056276, -0.07849, 0) m coincides with our ``mid_pelvis``;
``pelvis_origin="mid-pelvis"`` writes our mid-pelvis itself (then ``pelvis_ty`` is our z).

File formats
------------
* ``.mot``: OpenSim's Storage text format (``Coordinates``, ``version=1``, ``nRows``,
  ``nColumns``, ``inDegrees=yes``, ``endheader``, then a tab-separated table with ``time``
  first), angles in degrees, translations in metres; read back by ``opensim.Storage`` and
  ``opensim.TimeSeriesTable`` in the tests.
* ``.sto``: the OpenSense orientation table (header ``DataRate``, ``DataType=Quaternion``,
  ``version=3``, ``OpenSimVersion``, ``endheader``; columns ``time`` and ``<body>_imu`` with
  cells ``w,x,y,z``), as read by ``opensim.TimeSeriesTableQuaternion`` and OpenSense's
  ``IMUPlacer``/``IMUInverseKinematicsTool``. Each quaternion is the segment frame (in OpenSim
  body axes) relative to OpenSim's ground, i.e. a virtual IMU aligned with the body, already
  in OpenSim's frame (so ``sensor_to_opensim_rotations`` is ``0 0 0``). Bodies:
  ``pelvis_imu``, ``femur_r_imu``/``femur_l_imu`` (our thighs), ``tibia_r_imu``/``tibia_l_imu``
  (our shanks).
* ``.c3d``: the seven joint centres as points in millimetres in our world frame (z up; C3D
  consumers conventionally expect a z-up lab), ``POINT:UNITS = mm``, and Plug-in-Gait-style
  angle points ``LHipAngles``, ``LKneeAngles``, ``RHipAngles``, ``RKneeAngles`` (degrees:
  x flexion, y adduction, z internal rotation, all positive as in spec section 6) listed in
  ``POINT:ANGLES`` with ``POINT:ANGLE_UNITS = deg``; written with ezc3d at the estimate's rate.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .conventions import POINTS, SEGMENTS, hip_angles, knee_angles, matrix_to_quat_wxyz
from .errors import InputError
from .safeio import atomic_file, check_output
from .trial import Reference, read_reference

FORMATS = ("mot", "sto", "c3d")

OPENSIM_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""``C``: our coordinates (x anterior, y left, z up) to OpenSim's (x anterior, y up, z right)."""

RAJAGOPAL_HIP_MIDPOINT_IN_PELVIS_M = np.array([-0.056276, -0.07849, 0.0])
"""Midpoint of ``hip_r``/``hip_l`` pelvis-side joint frames in Rajagopal2016.osim, OpenSim pelvis axes, m."""

PELVIS_ORIGINS = ("rajagopal2016", "mid-pelvis")

MOT_COLUMNS = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz",
               "hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r",
               "hip_flexion_l", "hip_adduction_l", "hip_rotation_l", "knee_angle_l")
"""Coordinates written to ``.mot``, in Rajagopal 2016's names and order (lower limb only)."""

IMU_BODIES = {"pelvis_imu": "pelvis", "femur_r_imu": "right_thigh", "tibia_r_imu": "right_shank",
              "femur_l_imu": "left_thigh", "tibia_l_imu": "left_shank"}
"""OpenSense IMU column -> our segment."""

OPENSIM_VERSION = "4.6"
"""Written to the ``.sto`` header's ``OpenSimVersion`` (the version the tests read it with)."""

_SIDE_SUFFIX = {"left": "l", "right": "r"}


# --------------------------------------------------------------------------- conversions
def to_opensim_rotation(rotation: np.ndarray) -> np.ndarray:
    """Segment-to-world rotations in OpenSim axes: ``C R C^T``.

    Parameters
    ----------
    rotation : ndarray, shape (..., 3, 3)
        Our segment-to-world rotations (spec section 1 axes).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        OpenSim body-to-ground rotations.
    """
    return OPENSIM_FROM_WORLD @ np.asarray(rotation, dtype=float) @ OPENSIM_FROM_WORLD.T


def to_opensim_point(point: np.ndarray) -> np.ndarray:
    """Points of our world in OpenSim's ground: ``C p``; shape (..., 3), m."""
    return np.asarray(point, dtype=float) @ OPENSIM_FROM_WORLD.T


def _zxy_deg(rotation_os: np.ndarray) -> np.ndarray:
    """Body-fixed Z-X-Y angles (OpenSim's rotation1/2/3 = z, x, y), degrees, shape (N, 3)."""
    return Rotation.from_matrix(rotation_os).as_euler("ZXY", degrees=True)


def opensim_coordinates(points_world: np.ndarray, rotations_world: np.ndarray,
                        pelvis_origin: str = "rajagopal2016") -> dict[str, np.ndarray]:
    """Rajagopal 2016 coordinate values of a pose trajectory.

    Parameters
    ----------
    points_world : ndarray, shape (N, 7, 3)
        Joint centres (:data:`~ckf_pin.conventions.POINTS`), m, our world.
    rotations_world : ndarray, shape (N, 5, 3, 3)
        Segment-to-world rotations (:data:`~ckf_pin.conventions.SEGMENTS`).
    pelvis_origin : {"rajagopal2016", "mid-pelvis"}
        Where ``pelvis_tx/ty/tz`` point: the generic model's pelvis origin placed so that its
        hip-centre midpoint is our mid-pelvis, or our mid-pelvis itself.

    Returns
    -------
    dict
        :data:`MOT_COLUMNS` -> (N,) arrays; rotations in degrees, translations in metres.
    """
    if pelvis_origin not in PELVIS_ORIGINS:
        raise ValueError(f"pelvis_origin must be one of {PELVIS_ORIGINS}, got {pelvis_origin!r}")
    pts = np.asarray(points_world, dtype=float)
    rots = np.asarray(rotations_world, dtype=float)
    r_pelvis = rots[:, SEGMENTS.index("pelvis")]
    r_pelvis_os = to_opensim_rotation(r_pelvis)
    tilt_list_rot = _zxy_deg(r_pelvis_os)
    origin_os = to_opensim_point(pts[:, POINTS.index("mid_pelvis")])
    if pelvis_origin == "rajagopal2016":
        origin_os = origin_os - r_pelvis_os @ RAJAGOPAL_HIP_MIDPOINT_IN_PELVIS_M
    out = {"pelvis_tilt": tilt_list_rot[:, 0], "pelvis_list": tilt_list_rot[:, 1],
           "pelvis_rotation": tilt_list_rot[:, 2],
           "pelvis_tx": origin_os[:, 0], "pelvis_ty": origin_os[:, 1], "pelvis_tz": origin_os[:, 2]}
    for side in ("right", "left"):
        s = _SIDE_SUFFIX[side]
        r_thigh = rots[:, SEGMENTS.index(f"{side}_thigh")]
        hip = _zxy_deg(to_opensim_rotation(np.swapaxes(r_pelvis, -1, -2) @ r_thigh))
        # hip_l has coefficient -1 on adduction (x) and rotation (y): negate to read the coordinate
        sign = 1.0 if side == "right" else -1.0
        out[f"hip_flexion_{s}"] = hip[:, 0]
        out[f"hip_adduction_{s}"] = sign * hip[:, 1]
        out[f"hip_rotation_{s}"] = sign * hip[:, 2]
        knee = knee_angles(r_thigh, rots[:, SEGMENTS.index(f"{side}_shank")], side)
        out[f"knee_angle_{s}"] = np.rad2deg(knee[:, 0])
    return {name: out[name] for name in MOT_COLUMNS}


def opensense_orientations(rotations_world: np.ndarray) -> dict[str, np.ndarray]:
    """OpenSense IMU orientations: the segment frames in OpenSim axes and ground.

    Parameters
    ----------
    rotations_world : ndarray, shape (N, 5, 3, 3)

    Returns
    -------
    dict
        :data:`IMU_BODIES` column -> (N, 4) unit quaternions ``w, x, y, z`` (w >= 0).
    """
    rots = np.asarray(rotations_world, dtype=float)
    return {col: matrix_to_quat_wxyz(to_opensim_rotation(rots[:, SEGMENTS.index(seg)]))
            for col, seg in IMU_BODIES.items()}


# --------------------------------------------------------------------------- writers
def _atomic_write(path: Path, force: bool, write: Callable[[Path], None], suffix: str | None = None) -> Path:
    """Refuse an existing output without ``force``, then write through :func:`ckf_pin.safeio.atomic_file`.

    ``suffix``: the temporary file's exact suffix (ezc3d appends ``.c3d`` to any other name).
    """
    path = check_output(path, force=force, option="output")
    with atomic_file(path, keep_suffix=True, suffix=suffix) as tmp:
        write(tmp)
        if tmp.stat().st_size == 0:
            raise InputError(str(path), "output", "the writer produced an empty file; nothing was replaced")
    return path


def _check_time(time_s: np.ndarray, source: str) -> float:
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise InputError(source, "time_s", f"expected at least 2 samples, got {t.size}")
    steps = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(steps <= 0):
        raise InputError(source, "time_s", "expected finite, strictly increasing times (s)")
    return float(1.0 / np.median(steps))


def write_mot(path: str | Path, time_s: np.ndarray, coordinates: dict[str, np.ndarray],
              force: bool = False) -> Path:
    """Write an OpenSim motion file (``inDegrees=yes``).

    Parameters
    ----------
    path : path
    time_s : ndarray, shape (N,)
    coordinates : dict
        Coordinate name -> (N,) values (degrees for rotations, metres for translations).
    force : bool
        Overwrite an existing file.
    """
    path = Path(path)
    names = list(coordinates)
    table = np.column_stack([time_s] + [coordinates[n] for n in names])

    def write(tmp: Path) -> None:
        with tmp.open("w") as fh:
            fh.write(f"Coordinates\nversion=1\nnRows={table.shape[0]}\nnColumns={table.shape[1]}\n"
                     "inDegrees=yes\n\n"
                     "Units are S.I. units (second, meters, Newtons, ...)\n"
                     "Angles are in degrees; exported by ckf-pin for the Rajagopal 2016 model.\n\n"
                     "endheader\n")
            fh.write("\t".join(["time"] + names) + "\n")
            for row in table:
                fh.write("\t".join(f"{v:.10f}" for v in row) + "\n")
    return _atomic_write(path, force, write)


def write_opensense_sto(path: str | Path, time_s: np.ndarray, quaternions_wxyz: dict[str, np.ndarray],
                        rate_hz: float, force: bool = False) -> Path:
    """Write an OpenSense orientation file.

    Parameters
    ----------
    path : path
    time_s : ndarray, shape (N,)
    quaternions_wxyz : dict
        Column name (``<body>_imu``) -> (N, 4) unit quaternions ``w, x, y, z``.
    rate_hz : float
        ``DataRate``, Hz.
    force : bool
    """
    path = Path(path)
    names = list(quaternions_wxyz)

    def write(tmp: Path) -> None:
        with tmp.open("w") as fh:
            fh.write(f"DataRate={rate_hz:.6f}\nDataType=Quaternion\nversion=3\n"
                     f"OpenSimVersion={OPENSIM_VERSION}\nendheader\n")
            fh.write("\t".join(["time"] + names) + "\n")
            for k, t in enumerate(time_s):
                cells = [",".join(f"{v:.10f}" for v in quaternions_wxyz[n][k]) for n in names]
                fh.write("\t".join([f"{t:.6f}"] + cells) + "\n")
    return _atomic_write(path, force, write)


C3D_ANGLE_POINTS = {"LHipAngles": ("left", "hip"), "LKneeAngles": ("left", "knee"),
                    "RHipAngles": ("right", "hip"), "RKneeAngles": ("right", "knee")}
"""C3D angle point -> (side, joint); components (x, y, z) = flexion, adduction, internal rotation, deg."""


def c3d_angle_points_deg(rotations_world: np.ndarray) -> dict[str, np.ndarray]:
    """Plug-in-Gait-style angle points of a pose trajectory, degrees, each (N, 3)."""
    rots = np.asarray(rotations_world, dtype=float)
    out = {}
    for label, (side, joint) in C3D_ANGLE_POINTS.items():
        prox, dist = ("pelvis", f"{side}_thigh") if joint == "hip" else (f"{side}_thigh", f"{side}_shank")
        fn = hip_angles if joint == "hip" else knee_angles
        out[label] = np.rad2deg(fn(rots[:, SEGMENTS.index(prox)], rots[:, SEGMENTS.index(dist)], side))
    return out


def write_c3d(path: str | Path, points_world: np.ndarray, rotations_world: np.ndarray, rate_hz: float,
              force: bool = False) -> Path:
    """Write joint centres (mm) and joint angles (deg) as C3D points with ezc3d.

    Parameters
    ----------
    path : path
    points_world : ndarray, shape (N, 7, 3)
        m, our world (z up).
    rotations_world : ndarray, shape (N, 5, 3, 3)
    rate_hz : float
        ``POINT:RATE``, Hz.
    force : bool
    """
    import ezc3d

    path = Path(path)
    pts = np.asarray(points_world, dtype=float)
    angles = c3d_angle_points_deg(rotations_world)
    labels = list(POINTS) + list(angles)
    n = len(pts)
    data = np.zeros((4, len(labels), n))
    data[:3, :len(POINTS)] = np.transpose(pts * 1000.0, (2, 1, 0))
    for j, label in enumerate(angles):
        data[:3, len(POINTS) + j] = angles[label].T
    data[3] = 1.0

    def write(tmp: Path) -> None:
        c3d = ezc3d.c3d()
        c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
        c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
        c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
        c3d["data"]["points"] = data
        c3d.add_parameter("POINT", "ANGLES", list(angles))
        c3d.add_parameter("POINT", "ANGLE_UNITS", ["deg"])
        c3d.write(str(tmp))
    return _atomic_write(path, force, write, suffix=".c3d")


# --------------------------------------------------------------------------- front door
def export_pose(time_s: np.ndarray, pose: Reference, output: str | Path, fmt: str | None = None,
                force: bool = False, pelvis_origin: str = "rajagopal2016", source: str = "estimate") -> Path:
    """Export a pose trajectory (an estimate's ``pose`` or a reference) to ``.mot``, ``.sto`` or ``.c3d``.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        s.
    pose : Reference
    output : path
    fmt : {"mot", "sto", "c3d"} or None
        None: from the output's suffix.
    force : bool
        Overwrite an existing output.
    pelvis_origin : {"rajagopal2016", "mid-pelvis"}
        ``.mot`` only; see :func:`opensim_coordinates`.
    source : str
        Named in error messages.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    InputError
        Unknown format, bad times, non-finite poses, or an existing output without ``force``.
    """
    output = Path(output)
    fmt = (fmt or output.suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise InputError(str(output), "--format", f"expected one of {', '.join(FORMATS)}, got {fmt!r}")
    rate = _check_time(time_s, source)
    if not (np.all(np.isfinite(pose.points_world)) and np.all(np.isfinite(pose.rotations_world))):
        raise InputError(source, "pose", "non-finite joint positions or orientations; expected a complete estimate")
    if fmt == "mot":
        return write_mot(output, time_s, opensim_coordinates(pose.points_world, pose.rotations_world,
                                                             pelvis_origin), force)
    if fmt == "sto":
        return write_opensense_sto(output, time_s, opensense_orientations(pose.rotations_world), rate, force)
    return write_c3d(output, pose.points_world, pose.rotations_world, rate, force)


def export_estimate(estimate_csv: str | Path, output: str | Path, fmt: str | None = None, force: bool = False,
                    pelvis_origin: str = "rajagopal2016") -> Path:
    """Export an estimate CSV (``ckf-pin run``'s output, the reference layout).

    See :func:`export_pose` for the parameters; raises :class:`~ckf_pin.errors.InputError` on bad input.
    """
    estimate_csv = Path(estimate_csv)
    time_s, pose = read_reference(estimate_csv)
    return export_pose(time_s, pose, output, fmt, force, pelvis_origin, source=str(estimate_csv))


__all__ = ["C3D_ANGLE_POINTS", "FORMATS", "IMU_BODIES", "MOT_COLUMNS", "OPENSIM_FROM_WORLD",
           "RAJAGOPAL_HIP_MIDPOINT_IN_PELVIS_M", "c3d_angle_points_deg", "export_estimate", "export_pose",
           "opensense_orientations", "opensim_coordinates", "to_opensim_point", "to_opensim_rotation",
           "write_c3d", "write_mot", "write_opensense_sto"]

