"""Sensor-to-segment calibration as a step of its own: ``mounts.toml`` from a static and a functional trial.

Each IMU's mounting ``segment_from_sensor`` (R_BI of spec 2.1: maps sensor coordinates to segment
coordinates) has three degrees of freedom, found in two parts:

* **Tilt** (two) from a static trial of quiet standing: the mean accelerometer reading over the
  quiet start is the world's up direction in sensor coordinates; the standing pose says where up
  is in segment coordinates (``pose="upright"``: the segment's z, the pelvis optionally tilted
  anteriorly by ``pelvis_tilt_deg``; ``pose="reference"``: the static trial's optical reference
  over the same window). The mounting maps the one onto the other.
* **Heading** (the rotation about the vertical of the standing pose):

  - *shanks*, from a functional trial (walking): the principal axis of the shank's angular
    velocity across the segment is its knee (y) axis, at any yaw, signed by forward walking
    (:func:`ckf_pin.mounting.heading_from_swing`; the estimator's standing start uses the same axis but,
    not knowing the walking direction, signs it by the pelvis's heading or the prior).
  - *pelvis*, by the common-heading rule: while standing the pelvis faces the mean heading of the
    two shanks (symmetric toe-out cancels). This needs orientations that share one heading (the
    trial's quaternions, or a magnetometer on every sensor for VQF's 9D filter); otherwise the
    prior's heading is kept and the method says so. Walking-based alternatives were rejected:
    the pelvis's horizontal acceleration is dominated by turning and sway in our references and
    its tilt and obliquity rates are of similar size in real gait, so neither axis is robust.

The prior of a sensor is the trial's stated mounting, else the model's sensor frame; it only
chooses among solutions (the minimal tilt correction, a sign) and never sets the result when the
data decide. :func:`apply_mounts` puts the mountings into a trial (``ckf-pin run --mounts``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from .conventions import SENSORS, matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_y
from .errors import InputError
from .initialisation import STANDING_ACC_STD_MAX, STANDING_GYRO_MAX, mean_rotation, stated_or_model_mountings
from .model import SubjectModel
from .mounting import heading_from_swing, rotation_about, tilt_mounting
from .orientation import heading_of, headings_shared, orientation_from_imu
from .safeio import write_text_atomic
from .tomlfile import as_list, as_number, as_string, read_toml, refuse_unknown_keys
from .trial import UNIT_QUAT_TOLERANCE, Trial

MOUNTS_FORMAT = "ckf-pin-mounts/1"
SHANKS = ("left_shank", "right_shank")
StandingPose = Literal["upright", "reference"]

QUIET_GYRO_MAX = 0.2
"""rad/s: a sample belongs to the quiet start while every sensor turns slower than this."""
QUIET_ACC_DEV_MAX = 0.5
"""m/s²: ... and its |acc| stays this close to its median over the first 0.2 s."""
QUIET_MARGIN_S = 0.2
"""s dropped before the first moving sample (movement onset)."""
STATIC_SECONDS_MIN = 1.0
"""s: shortest quiet start accepted as a static trial."""
GRAVITY_RANGE_M_S2 = (9.0, 10.6)
"""Mean |acc| accepted in the static window, m/s²."""

_TOP_KEYS = ("format", "calibration", "sensors")
_CALIBRATION_KEYS = ("static_trial", "functional_trial", "static_window_s", "standing_pose", "pelvis_tilt_deg",
                     "created_by")
_SENSOR_KEYS = ("segment_from_sensor", "tilt_method", "yaw_method", "quality")
_QUALITY_KEYS = ("static_gyro_peak_rad_s", "static_gyro_std_rad_s", "static_acc_norm_mean_m_s2",
                 "static_acc_norm_std_m_s2", "static_acc_direction_std_deg", "swing_samples",
                 "swing_eigenvalue_ratio", "swing_skewness", "yaw_change_deg", "tilt_change_deg")


@dataclass
class Mounts:
    """Sensor mountings and how they were found.

    Attributes
    ----------
    segment_from_sensor : dict
        Per sensor (a subset of ``pelvis, left_shank, right_shank``), the rotation (3, 3) that maps
        sensor coordinates to segment coordinates.
    methods : dict
        Per sensor, ``{"tilt_method": ..., "yaw_method": ...}`` (free text read from the file).
    quality : dict
        Per sensor, residuals and quality numbers (units in the key names, see docs/trial-format.md).
    calibration : dict
        Metadata: source files, static window (s), standing pose, pelvis tilt (deg), creator.
    source : Path or None
        The file read, if any.
    """

    segment_from_sensor: dict[str, np.ndarray]
    methods: dict[str, dict[str, str]] = field(default_factory=dict)
    quality: dict[str, dict[str, float]] = field(default_factory=dict)
    calibration: dict[str, object] = field(default_factory=dict)
    source: Path | None = None


# --------------------------------------------------------------------------- geometry helpers
def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation ``a.T @ b`` between two rotations (3, 3), deg."""
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0))))


def _wrap(angle_rad: float) -> float:
    return float((angle_rad + np.pi) % (2 * np.pi) - np.pi)


# --------------------------------------------------------------------------- static part
def quiet_window(trial: Trial, source: str, max_seconds: float | None = None) -> slice:
    """Samples of the quiet start of a static trial (every sensor still), as a slice.

    The window ends :data:`QUIET_MARGIN_S` before the first sample at which any sensor turns
    faster than :data:`QUIET_GYRO_MAX` (rad/s) or its |acc| leaves its initial median by more than
    :data:`QUIET_ACC_DEV_MAX` (m/s²); ``max_seconds`` (s) caps it.

    Raises
    ------
    InputError
        When the quiet start is shorter than :data:`STATIC_SECONDS_MIN` (not a standing trial),
        naming the sensor that moved and when.
    """
    rate = trial.sampling_rate_hz
    n = trial.n_samples
    n_head = max(2, int(0.2 * rate))
    first_move = n
    mover = ""
    for sensor in SENSORS:
        rec = trial.sensors[sensor]
        acc_norm = np.linalg.norm(rec.acc, axis=1)
        moving = (np.linalg.norm(rec.gyr, axis=1) > QUIET_GYRO_MAX) | (
            np.abs(acc_norm - np.median(acc_norm[:n_head])) > QUIET_ACC_DEV_MAX)
        if moving.any() and int(np.argmax(moving)) < first_move:
            first_move, mover = int(np.argmax(moving)), sensor
    end = first_move if first_move == n else max(0, first_move - int(round(QUIET_MARGIN_S * rate)))
    if max_seconds is not None:
        end = min(end, int(round(max_seconds * rate)))
    if end < STATIC_SECONDS_MIN * rate:
        where = (f"{mover} moves at {trial.time_s[first_move] - trial.time_s[0]:.2f} s" if mover
                 else f"the window is {end / rate:.2f} s")
        raise InputError(source, f"sensors.{mover or 'pelvis'} (static window)",
                         f"not a standing trial: {where}; expected at least {STATIC_SECONDS_MIN:g} s of quiet "
                         f"standing at the start (every sensor below {QUIET_GYRO_MAX} rad/s, |acc| within "
                         f"{QUIET_ACC_DEV_MAX} m/s²)")
    return slice(0, end)


def _static_quality(acc: np.ndarray, gyr: np.ndarray, sensor: str, source: str) -> dict[str, float]:
    """Spread of a sensor's signals over the static window; refuses a window that is not standing still."""
    gyro_norm = np.linalg.norm(gyr, axis=1)
    acc_norm = np.linalg.norm(acc, axis=1)
    direction = acc / acc_norm[:, None]
    mean_dir = direction.mean(axis=0)
    mean_dir /= np.linalg.norm(mean_dir)
    spread = np.rad2deg(np.arccos(np.clip(direction @ mean_dir, -1.0, 1.0)))
    quality = {"static_gyro_peak_rad_s": float(gyro_norm.max()),
               "static_gyro_std_rad_s": float(np.std(gyr, axis=0).max()),
               "static_acc_norm_mean_m_s2": float(acc_norm.mean()), "static_acc_norm_std_m_s2": float(acc_norm.std()),
               "static_acc_direction_std_deg": float(np.sqrt(np.mean(spread ** 2)))}
    lo, hi = GRAVITY_RANGE_M_S2
    if (quality["static_gyro_peak_rad_s"] > STANDING_GYRO_MAX or quality["static_acc_norm_std_m_s2"]
            > STANDING_ACC_STD_MAX or not lo <= quality["static_acc_norm_mean_m_s2"] <= hi):
        raise InputError(source, f"sensors.{sensor} (static window)",
                         f"not quiet standing: peak rate {quality['static_gyro_peak_rad_s']:.2f} rad/s, |acc| "
                         f"mean {quality['static_acc_norm_mean_m_s2']:.2f} and std "
                         f"{quality['static_acc_norm_std_m_s2']:.2f} m/s²; expected below {STANDING_GYRO_MAX} rad/s, "
                         f"|acc| within {lo}-{hi} m/s² and std below "
                         f"{STANDING_ACC_STD_MAX} m/s²")
    return quality


def _up_in_segment(trial: Trial, sensor: str, window: slice, pose: StandingPose, pelvis_tilt_deg: float,
                   source: str) -> np.ndarray:
    """World up in segment coordinates during the static window (unit 3-vector)."""
    if pose == "reference":
        if trial.reference is None:
            raise InputError(source, "reference", "--pose reference needs the static trial's reference.csv")
        up = trial.reference.rotation(sensor)[window][:, 2, :].mean(axis=0)  # row 2 of R: world z in segment axes
        return up / np.linalg.norm(up)
    tilt = rot_y(np.deg2rad(pelvis_tilt_deg)) if sensor == "pelvis" else np.eye(3)
    return tilt.T @ np.array([0.0, 0.0, 1.0])


def _world_orientations(trial: Trial, window: slice) -> tuple[dict[str, np.ndarray], bool]:
    """Sensor-to-world rotations over the window and whether the sensors share one heading."""
    out = {}
    for sensor in SENSORS:
        rec = trial.sensors[sensor]
        if rec.quat_wxyz is not None:
            out[sensor] = quat_wxyz_to_matrix(rec.quat_wxyz[window])
            continue
        quat = orientation_from_imu(rec.acc, rec.gyr, rec.mag, trial.sampling_rate_hz, mode="offline")
        out[sensor] = quat_wxyz_to_matrix(quat[window])
    return out, headings_shared({s: trial.sensors[s] for s in SENSORS})


# --------------------------------------------------------------------------- functional part
def calibrate_mounts(static: Trial, model: SubjectModel, functional: Trial | None = None, *,
                     pose: StandingPose = "upright", pelvis_tilt_deg: float = 0.0,
                     static_seconds: float | None = None) -> Mounts:
    """Sensor mountings from a static (standing) trial and optionally a functional (walking) trial.

    Parameters
    ----------
    static : Trial
        Starts with at least 1 s of quiet standing (the rest of the trial is ignored).
    model : SubjectModel
        Gives the prior mounting of sensors the static trial does not state.
    functional : Trial, optional
        Walking (or a swing about the knee) with the same sensor mountings: the shanks' heading.
        Without it the shanks keep the prior's heading.
    pose : {"upright", "reference"}
        The standing pose: segments upright (pelvis tilted anteriorly by ``pelvis_tilt_deg``) or
        the static trial's optical reference over the static window.
    pelvis_tilt_deg : float
        Anterior tilt of the pelvis frame while standing (rotation about its y axis), deg; upright pose only.
    static_seconds : float, optional
        Use at most this much of the quiet start, s.

    Returns
    -------
    Mounts
    """
    source = str(static.path or "static trial")
    f_source = str(functional.path or "functional trial") if functional is not None else ""
    for trial, src in ((static, source), (functional, f_source)):
        if trial is None:
            continue
        for sensor in SENSORS:
            if sensor not in trial.sensors:
                raise InputError(src, f"sensors.{sensor}", "missing; calibration needs the pelvis, left_shank and "
                                 "right_shank IMUs")
    window = quiet_window(static, source, static_seconds)
    r_wi, shared_heading = _world_orientations(static, window)
    mounts: dict[str, np.ndarray] = {}
    methods: dict[str, dict[str, str]] = {}
    quality: dict[str, dict[str, float]] = {}
    ups: dict[str, np.ndarray] = {}
    priors = stated_or_model_mountings(model, {s: static.sensors[s].segment_from_sensor for s in SENSORS})
    for sensor in SENSORS:
        rec = static.sensors[sensor]
        quality[sensor] = _static_quality(rec.acc[window], rec.gyr[window], sensor, source)
        prior = priors[sensor]
        up_sensor = rec.acc[window].mean(axis=0)
        up_sensor /= np.linalg.norm(up_sensor)
        up_seg = _up_in_segment(static, sensor, window, pose, pelvis_tilt_deg, source)
        ups[sensor] = up_seg
        mounts[sensor] = tilt_mounting(prior, up_sensor, up_seg)
        quality[sensor]["tilt_change_deg"] = rotation_angle_deg(prior, mounts[sensor])
        tilt_name = "gravity, upright" if pose == "upright" else "gravity, reference pose"
        if sensor == "pelvis" and pose == "upright" and pelvis_tilt_deg:
            tilt_name += f" (pelvis tilted {pelvis_tilt_deg:g} deg)"
        methods[sensor] = {"tilt_method": tilt_name, "yaw_method": "prior"}
    for sensor in SHANKS:
        if functional is None:
            continue
        mounts[sensor], yaw, swing_q, rule = heading_from_swing(
            functional.sensors[sensor].gyr, mounts[sensor], priors[sensor], ups[sensor], sensor, f_source,
            model.knee_axis_shank(sensor.removesuffix("_shank")))
        quality[sensor].update(swing_q)
        quality[sensor]["yaw_change_deg"] = float(np.rad2deg(yaw))
        methods[sensor]["yaw_method"] = f"swing axis (sign: {rule})"
    if shared_heading:
        shank_headings = [float(heading_of(mean_rotation(r_wi[s]) @ mounts[s].T)) for s in SHANKS]
        target = float(np.arctan2(np.mean(np.sin(shank_headings)), np.mean(np.cos(shank_headings))))
        current = float(heading_of(mean_rotation(r_wi["pelvis"]) @ mounts["pelvis"].T))
        yaw = _wrap(current - target)
        mounts["pelvis"] = rotation_about(ups["pelvis"], yaw) @ mounts["pelvis"]
        quality["pelvis"]["yaw_change_deg"] = float(np.rad2deg(yaw))
        methods["pelvis"]["yaw_method"] = "common heading (mean of the shanks' headings while standing)"
    else:
        methods["pelvis"]["yaw_method"] = ("prior (the sensors share no heading: no quaternions and no "
                                           "magnetometer on every sensor)")
    from . import __version__

    calibration: dict[str, object] = {
        "static_trial": source, "static_window_s": [float(window.start) / static.sampling_rate_hz,
                                                    float(window.stop) / static.sampling_rate_hz],
        "standing_pose": pose, "pelvis_tilt_deg": float(pelvis_tilt_deg), "created_by": f"ckf-pin {__version__}"}
    if functional is not None:
        calibration["functional_trial"] = f_source
    return Mounts(mounts, methods, quality, calibration)


# --------------------------------------------------------------------------- files and trials
def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(float(v)) for v in value) + "]"
    return repr(float(value))  # type: ignore[arg-type]


def write_mounts(path: str | Path, mounts: Mounts) -> Path:
    """Write ``mounts.toml`` atomically (layout: docs/trial-format.md)."""
    lines = [f'format = "{MOUNTS_FORMAT}"']
    if mounts.calibration:
        lines.append("\n[calibration]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in mounts.calibration.items())
    for sensor in SENSORS:
        if sensor not in mounts.segment_from_sensor:
            continue
        lines.append(f"\n[sensors.{sensor}]")
        quat = matrix_to_quat_wxyz(mounts.segment_from_sensor[sensor])
        quat = quat if quat[0] >= 0 else -quat
        lines.append(f"segment_from_sensor = {_toml_value(quat)}")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in mounts.methods.get(sensor, {}).items())
        if mounts.quality.get(sensor):
            lines.append(f"\n[sensors.{sensor}.quality]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in mounts.quality[sensor].items())
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_mounts(path: str | Path) -> Mounts:
    """Read and validate ``mounts.toml``.

    Raises
    ------
    InputError
        Missing file, bad TOML, wrong ``format``, unknown keys or sensors, a
        ``segment_from_sensor`` that is not a unit quaternion ``[w, x, y, z]``.
    """
    path = Path(path)
    data = read_toml(path, "mounts file not found")
    refuse_unknown_keys(path, data, _TOP_KEYS)
    fmt = data.get("format")
    if fmt != MOUNTS_FORMAT:
        raise InputError(str(path), "format", f'expected "{MOUNTS_FORMAT}", got {fmt!r}')
    calibration = data.get("calibration", {})
    if not isinstance(calibration, dict):
        raise InputError(str(path), "calibration", "expected a table [calibration]")
    refuse_unknown_keys(path, calibration, _CALIBRATION_KEYS, prefix="calibration.")
    sensors = data.get("sensors")
    if not isinstance(sensors, dict) or not sensors:
        raise InputError(str(path), "sensors", "expected tables [sensors.pelvis], [sensors.left_shank], ...")
    refuse_unknown_keys(path, sensors, SENSORS, prefix="sensors.", noun="sensor")
    out = Mounts({}, calibration=dict(calibration), source=path)
    for sensor, entry in sensors.items():
        prefix = f"sensors.{sensor}"
        if not isinstance(entry, dict):
            raise InputError(str(path), prefix, "expected a table")
        refuse_unknown_keys(path, entry, _SENSOR_KEYS, prefix=f"{prefix}.")
        if "segment_from_sensor" not in entry:
            raise InputError(str(path), f"{prefix}.segment_from_sensor", "missing; expected [w, x, y, z]")
        raw = as_list(path, f"{prefix}.segment_from_sensor", entry["segment_from_sensor"])
        quat = np.array([as_number(path, f"{prefix}.segment_from_sensor", v) for v in raw])
        if quat.shape != (4,) or abs(np.linalg.norm(quat) - 1.0) > UNIT_QUAT_TOLERANCE:
            raise InputError(str(path), f"{prefix}.segment_from_sensor",
                             f"expected a unit quaternion [w, x, y, z], got {raw!r}")
        out.segment_from_sensor[sensor] = quat_wxyz_to_matrix(quat / np.linalg.norm(quat))
        out.methods[sensor] = {k: as_string(path, f"{prefix}.{k}", entry[k])
                               for k in ("tilt_method", "yaw_method") if k in entry}
        quality = entry.get("quality", {})
        if not isinstance(quality, dict):
            raise InputError(str(path), f"{prefix}.quality", "expected a table")
        refuse_unknown_keys(path, quality, _QUALITY_KEYS, prefix=f"{prefix}.quality.")
        out.quality[sensor] = {k: as_number(path, f"{prefix}.quality.{k}", v) for k, v in quality.items()}
    return out


def apply_mounts(trial: Trial, mounts: Mounts) -> Trial:
    """The trial with its sensors' ``segment_from_sensor`` replaced by the mountings given.

    Sensors the mounts do not name keep theirs; the trial is not modified (new recordings).

    Raises
    ------
    InputError
        When the mounts name a sensor the trial does not have.
    """
    sensors = dict(trial.sensors)
    for sensor, mount in mounts.segment_from_sensor.items():
        if sensor not in sensors:
            raise InputError(str(mounts.source or "mounts"), f"sensors.{sensor}",
                             f"the trial {trial.path or trial.name} has no such sensor")
        sensors[sensor] = replace(sensors[sensor], segment_from_sensor=np.array(mount, dtype=float))
    return replace(trial, sensors=sensors)
