"""Subject dimensions: what a calibration produces, validated before any URDF is written."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ckf_pin.errors import InputError
from ckf_pin.tomlfile import as_number, as_string, as_table, as_vector, read_toml, refuse_unknown_keys

from .anthropometry import lengths_from_stature
from .knee_alignment import MAX_HINGE_ROTATION_DEG, check_hinge

SEXES = ("male", "female")

# Plausibility limits (metres, or ratios to stature), shared with the checks of a loaded URDF
# (ckf_pin.checks). Wide enough for children from about 6 years to tall adults; a value outside is
# almost surely a typo or a unit error (mm for m).
from ckf_pin.checks import LIMITS_M, MAX_LEFT_RIGHT_DIFFERENCE, MAX_SENSOR_OFFSET_M, SEGMENT_TO_STATURE  # noqa: E402

MAX_KNEE_FRONTAL_OFFSET_DEG = 30.0
"""Largest accepted knee frontal offset, deg (varus/valgus alignment and frame definitions)."""


def default_sensor_positions(shank_left_m: float, shank_right_m: float) -> dict[str, np.ndarray]:
    """Default IMU positions in their segment frames, metres.

    Pelvis: over the sacrum, 0.10 m behind and 0.05 m above mid-pelvis.
    Shanks: on the anterior tibia, 0.04 m in front of the shank axis, at 80 %
    of the shank length below the knee (near the ankle, where the paper's
    filter treats the shank IMU as the ankle).
    """
    return {
        "pelvis": np.array([-0.10, 0.0, 0.05]),
        "left_shank": np.array([0.04, 0.0, -0.8 * shank_left_m]),
        "right_shank": np.array([0.04, 0.0, -0.8 * shank_right_m]),
    }


@dataclass(frozen=True)
class SubjectDimensions:
    """Geometry of one subject, metres.

    Attributes
    ----------
    pelvis_width_m : float
        Distance between the two hip joint centres.
    thigh_m, shank_m : dict
        ``{"left": ..., "right": ...}`` hip-knee and knee-ankle lengths.
    sensor_position_m : dict
        Sensor origin in its segment frame, per sensor name.
    stature_m, sex : optional
        Kept for plausibility checks and written into the URDF as a comment.
    name : str
        Robot name in the URDF.
    knee_frontal_offset_deg : dict
        ``{"left": ..., "right": ...}``, deg (missing: 0): the thigh's angle out of the shank's
        sagittal plane, a rotation about the shank's x axis that holds at every flexion (the
        hinge is about the shank's y); positive tilts the thigh towards the shank's +y (left).
        Written as the roll of the knee joint's origin; measured by
        :func:`ckf_pin.calibration.knee_frontal_offsets_deg`.
    knee_hinge_deg : dict
        ``{"left": (thigh_z, thigh_x, shank_z, shank_x), ...}``, deg (missing: the frontal offset's
        hinge): the knee as ``Rz(thigh_z) Rx(thigh_x) Ry(flexion) Rz(shank_z) Rx(shank_x)`` from
        the thigh frame to the shank frame, a hinge whose axis is fixed in both segments. Written
        as the knee joint origin's rotation and axis; fitted by
        :func:`ckf_pin.calibration.fit_knee_hinges`. A side has this or a frontal offset, not both.
    """

    pelvis_width_m: float
    thigh_m: dict[str, float]
    shank_m: dict[str, float]
    sensor_position_m: dict[str, np.ndarray] = field(default_factory=dict)
    stature_m: float | None = None
    sex: str | None = None
    name: str = "subject"
    knee_frontal_offset_deg: dict[str, float] = field(default_factory=dict)
    knee_hinge_deg: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)

    def knee_hinge_of(self, side: str) -> tuple[float, float, float, float]:
        """The knee hinge ``(thigh_z, thigh_x, shank_z, shank_x)`` of a side, deg (a frontal offset: thigh_x)."""
        if side in self.knee_hinge_deg:
            return tuple(float(v) for v in self.knee_hinge_deg[side])  # type: ignore[return-value]
        return (0.0, float(self.knee_frontal_offset_deg.get(side, 0.0)), 0.0, 0.0)

    def with_default_sensors(self) -> SubjectDimensions:
        """Fill in sensor positions that were not given."""
        positions = default_sensor_positions(self.shank_m["left"], self.shank_m["right"])
        positions.update({k: np.asarray(v, float) for k, v in self.sensor_position_m.items()})
        return replace(self, sensor_position_m=positions)

    def validate(self, source: str = "subject") -> SubjectDimensions:
        """Refuse impossible or implausible values.

        Raises
        ------
        InputError
            Naming the value, the accepted range and the source.
        """
        def check_range(name: str, value: float, lo: float, hi: float) -> None:
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise InputError(source, name, f"must be a positive length in metres, got {value!r}")
            if not lo <= value <= hi:
                raise InputError(
                    source, name, f"{value:g} m is not a plausible human value "
                    f"(expected {lo:g} to {hi:g} m; lengths are in metres, not mm)")

        if self.stature_m is not None:
            check_range("height", self.stature_m, *LIMITS_M["stature_m"])
        if self.sex is not None and self.sex not in SEXES:
            raise InputError(source, "sex", f"expected 'male' or 'female', got {self.sex!r}")
        check_range("pelvis_width", self.pelvis_width_m, *LIMITS_M["pelvis_width_m"])
        for seg, lengths in (("thigh", self.thigh_m), ("shank", self.shank_m)):
            for side in ("left", "right"):
                value = lengths[side]
                check_range(f"{side}_{seg}", value, *LIMITS_M[f"{seg}_m"])
                if self.stature_m is not None:
                    ratio = value / self.stature_m
                    lo, hi = SEGMENT_TO_STATURE
                    if not lo <= ratio <= hi:
                        raise InputError(
                            source, f"{side}_{seg}",
                            f"{value:g} m is {ratio:.2f} of the height {self.stature_m:g} m; "
                            f"a human {seg} is {lo:.2f} to {hi:.2f} of stature")
            diff = abs(lengths["left"] - lengths["right"]) / max(lengths["left"], lengths["right"])
            if diff > MAX_LEFT_RIGHT_DIFFERENCE:
                raise InputError(
                    source, f"left_{seg}/right_{seg}",
                    f"left {lengths['left']:g} m and right {lengths['right']:g} m differ by "
                    f"{100 * diff:.0f} %; at most {100 * MAX_LEFT_RIGHT_DIFFERENCE:.0f} % accepted")
        for side, offset in self.knee_frontal_offset_deg.items():
            if side not in ("left", "right"):
                raise InputError(source, f"knee_frontal_offset_deg.{side}", "unknown side; expected left or right")
            if (isinstance(offset, bool) or not isinstance(offset, (int, float)) or not math.isfinite(offset)
                    or abs(offset) > MAX_KNEE_FRONTAL_OFFSET_DEG):
                raise InputError(source, f"knee_frontal_offset_deg.{side}",
                                 f"expected a finite angle within ±{MAX_KNEE_FRONTAL_OFFSET_DEG:g} deg, got {offset!r}")
        for side, hinge in self.knee_hinge_deg.items():
            name = f"knee_hinge_deg.{side}"
            if side not in ("left", "right"):
                raise InputError(source, name, "unknown side; expected left or right")
            values = list(hinge) if isinstance(hinge, (list, tuple, np.ndarray)) else None
            if (values is None or len(values) != 4
                    or any(isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v)
                           for v in values)):
                raise InputError(source, name, f"expected 4 finite angles (thigh z, thigh x, shank z, shank x) within "
                                 f"±{MAX_HINGE_ROTATION_DEG:g} deg, got {hinge!r}")
            check_hinge(values, source, name)
            if self.knee_frontal_offset_deg.get(side, 0.0) != 0.0:
                raise InputError(source, f"knee_frontal_offset_deg.{side}, {name}",
                                 "a knee has a frontal offset or a hinge fit, not both (the hinge's thigh x is the "
                                 "frontal offset)")
        for sensor, pos in self.sensor_position_m.items():
            if sensor not in ("pelvis", "left_shank", "right_shank"):
                raise InputError(source, f"sensor {sensor}",
                                 "unknown sensor; expected pelvis, left_shank or right_shank")
            arr = np.asarray(pos, dtype=float)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InputError(source, f"{sensor}_imu", f"expected 3 finite numbers (x y z, m), got {pos!r}")
            if np.linalg.norm(arr) > MAX_SENSOR_OFFSET_M:
                raise InputError(source, f"{sensor}_imu",
                                 f"{arr.tolist()} is {np.linalg.norm(arr):.2f} m from the segment origin; "
                                 f"at most {MAX_SENSOR_OFFSET_M} m accepted")
        return self


def dimensions_from_inputs(
    *,
    height_m: float | None = None,
    sex: str | None = None,
    pelvis_width_m: float | None = None,
    thigh_m: float | None = None,
    shank_m: float | None = None,
    left_thigh_m: float | None = None,
    right_thigh_m: float | None = None,
    left_shank_m: float | None = None,
    right_shank_m: float | None = None,
    sensor_position_m: dict[str, list[float]] | None = None,
    name: str = "subject",
    source: str = "command line",
    knee_frontal_offset_deg: dict[str, float] | None = None,
    knee_hinge_deg: dict[str, tuple[float, float, float, float]] | None = None,
) -> SubjectDimensions:
    """Combine anthropometric predictions and measured lengths.

    Measured lengths win; anything not measured comes from stature and sex
    (Dumas 2007). Per-side lengths win over the symmetric ones.

    Raises
    ------
    InputError
        If a length is neither measured nor predictable, or a value is implausible.
    """
    predicted = None
    if height_m is not None:
        if sex is None:
            raise InputError(source, "sex", "needed with height to use the anthropometric table "
                             "(expected 'male' or 'female')")
        if sex not in SEXES:
            raise InputError(source, "sex", f"expected 'male' or 'female', got {sex!r}")
        _positive(source, "height", height_m)
        predicted = lengths_from_stature(height_m, sex)

    def pick(name_: str, *candidates: float | None, predicted_value: float | None) -> float:
        for value in candidates:
            if value is not None:
                return float(value)
        if predicted_value is not None:
            return predicted_value
        raise InputError(source, name_, "not given; give the measured length in metres, "
                         "or --height and --sex to predict it")

    pred_pelvis, pred_thigh, pred_shank = ((None, None, None) if predicted is None else
                                           (predicted.pelvis_width_m, predicted.thigh_m, predicted.shank_m))
    dims = SubjectDimensions(
        pelvis_width_m=pick("pelvis_width", pelvis_width_m,
                            predicted_value=pred_pelvis),
        thigh_m={
            "left": pick("left_thigh", left_thigh_m, thigh_m, predicted_value=pred_thigh),
            "right": pick("right_thigh", right_thigh_m, thigh_m, predicted_value=pred_thigh),
        },
        shank_m={
            "left": pick("left_shank", left_shank_m, shank_m, predicted_value=pred_shank),
            "right": pick("right_shank", right_shank_m, shank_m, predicted_value=pred_shank),
        },
        sensor_position_m={k: np.asarray(v, dtype=float) for k, v in (sensor_position_m or {}).items()},
        knee_frontal_offset_deg=dict(knee_frontal_offset_deg or {}),
        knee_hinge_deg=dict(knee_hinge_deg or {}),
        stature_m=height_m,
        sex=sex,
        name=name,
    )
    return dims.validate(source).with_default_sensors().validate(source)


def _positive(source: str, name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(source, name, f"must be a positive number, got {value!r}")


SUBJECT_FILE_KEYS = {
    "name", "height_m", "sex", "pelvis_width_m", "thigh_m", "shank_m",
    "left_thigh_m", "right_thigh_m", "left_shank_m", "right_shank_m", "sensor_position_m",
    "knee_frontal_offset_deg", "knee_hinge_deg",
}


def dimensions_from_toml(path: str | Path) -> SubjectDimensions:
    """Read a subject TOML file (same keys as the command-line options).

    Example::

        name = "S01"
        height_m = 1.75
        sex = "male"
        left_thigh_m = 0.44
        [sensor_position_m]
        pelvis = [-0.10, 0.0, 0.05]
    """
    path = Path(path)
    data = read_toml(path, "subject file not found")
    refuse_unknown_keys(path, data, SUBJECT_FILE_KEYS)
    for key, value in data.items():
        if key.endswith("_m") and key != "sensor_position_m":
            data[key] = as_number(path, key, value, positive=True, unit="m")  # true is not 1.0 m
        elif key in ("name", "sex"):
            as_string(path, key, value, SEXES if key == "sex" else None)
    if "sensor_position_m" in data:
        table = as_table(path, "sensor_position_m", data["sensor_position_m"])
        refuse_unknown_keys(path, table, ("pelvis", "left_shank", "right_shank"), prefix="sensor_position_m.",
                            noun="sensor name")
        data["sensor_position_m"] = {k: as_vector(path, f"sensor_position_m.{k}", v, 3, unit="m")
                                     for k, v in table.items()}
    if "knee_frontal_offset_deg" in data:
        table = as_table(path, "knee_frontal_offset_deg", data["knee_frontal_offset_deg"])
        refuse_unknown_keys(path, table, ("left", "right"), prefix="knee_frontal_offset_deg.", noun="side")
        data["knee_frontal_offset_deg"] = {k: as_number(path, f"knee_frontal_offset_deg.{k}", v, unit="deg")
                                           for k, v in table.items()}
    if "knee_hinge_deg" in data:
        table = as_table(path, "knee_hinge_deg", data["knee_hinge_deg"])
        refuse_unknown_keys(path, table, ("left", "right"), prefix="knee_hinge_deg.", noun="side")
        data["knee_hinge_deg"] = {k: tuple(as_vector(path, f"knee_hinge_deg.{k}", v, 4, unit="deg"))
                                  for k, v in table.items()}
    return dimensions_from_inputs(source=str(path), **data)
