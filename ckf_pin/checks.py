"""Plausibility checks of inputs: CSV tables, subject models and measured distances.

Each check raises :class:`~ckf_pin.errors.InputError` (or
:class:`~ckf_pin.errors.ModelError` for a URDF) naming the file, the field
(column, row, joint, key) and what was expected, so that the command line
refuses the input with exit code 2 instead of computing a wrong result.

The human-size limits here are the ones :mod:`ckf_pin.calibration` applies
before it writes a URDF, so a loaded URDF is held to the same standard as a
calibrated one.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError, ModelError
from .tomlfile import decode_utf8

if TYPE_CHECKING:
    from .model import SubjectModel
    from .trial import Trial

# ----------------------------------------------------------------------------- limits (shared with calibration)
LIMITS_M = {
    "stature_m": (0.9, 2.5),
    "pelvis_width_m": (0.08, 0.40),
    "thigh_m": (0.18, 0.70),
    "shank_m": (0.18, 0.70),
}
"""Plausible human sizes, metres (children from about 6 years to tall adults)."""
SEGMENT_TO_STATURE = (0.17, 0.33)
"""Accepted thigh/stature and shank/stature ratios (Dumas 2007: 0.24)."""
MAX_LEFT_RIGHT_DIFFERENCE = 0.25
"""Largest accepted relative left/right difference of a segment length."""
MAX_SENSOR_OFFSET_M = 0.5
"""Largest accepted distance of a sensor from its segment's origin, m."""
KNEE_LOWER_LIMIT_RAD = (math.radians(-20.0), math.radians(30.0))
"""Accepted range of the knee's lower flexion limit (hyperextension to slight flexion)."""
KNEE_UPPER_LIMIT_RAD = (math.radians(20.0), math.radians(180.0))
"""Accepted range of the knee's upper flexion limit."""
MAX_KNEE_AXIS_TILT_RAD = math.radians(60.0)
"""Largest angle between a model's knee axis and its shank's y (a fitted hinge's axis: 27 / 44 deg on the
bundled walk's Plug-in-Gait frames; an axis about x or reversed is an error)."""
MIN_DOWNWARD_COSINE = 0.8
"""At the neutral pose thigh (hip to knee) and shank (knee to ankle) point down: cosine with -z above this."""

MIN_TRIAL_SAMPLES = 10
"""Fewest samples a trial may have (time steps, filters and the smoother need several)."""

MAX_SYNTH_SAMPLES = 5e6
"""Most samples of a synthetic trial (``synth``, a sweep's recipes): about 14 h at 100 Hz."""


def check_synth_duration(source: str, field: str, duration_s: float, rate_hz: float) -> None:
    """Refuse a synthetic trial too short for the estimator, or absurdly long, before synthesizing it.

    Raises
    ------
    InputError
        Naming ``source`` and ``field``, with the sample count and the accepted range.
    """
    n = duration_s * rate_hz
    if n < MIN_TRIAL_SAMPLES:
        raise InputError(source, field, f"{duration_s:g} s at {rate_hz:g} Hz is {n:.3g} samples; expected at least "
                         f"{MIN_TRIAL_SAMPLES} ({MIN_TRIAL_SAMPLES / rate_hz:g} s)")
    if n > MAX_SYNTH_SAMPLES:
        raise InputError(source, field, f"{duration_s:g} s at {rate_hz:g} Hz is {n:.3g} samples; expected at most "
                         f"{MAX_SYNTH_SAMPLES:g}")

DISTANCE_MEDIAN_RANGE = (0.3, 1.3)
"""Accepted median pelvis-ankle distance as a fraction of the model's reach (straight leg)."""
DISTANCE_SENSOR_MARGIN_M = 0.3
"""Extra reach allowed for distances measured between sensors rather than joints."""


# ----------------------------------------------------------------------------- CSV tables
def read_table(path: str | Path, max_rows: int | None = None) -> tuple[list[str], np.ndarray]:
    """Header and float data of a table of the trial format (CSV or Parquet), every cell checked.

    :func:`ckf_pin.trial.read_csv` parses the numbers with pyarrow, refusing
    ragged rows and cells that are not numbers (naming row and column); around
    it this checks that the header is UTF-8 with distinct, non-empty names and
    that every cell is a finite number or empty / ``nan`` (a missing value):
    ``inf`` and values that overflow to it are refused. ``max_rows``: only the
    first rows.

    Raises
    ------
    InputError
        Naming the file, the row (1 = header) and column of the first bad cell.
    """
    from .tableio import table_format
    from .trial import read_csv

    path = Path(path)
    if not path.is_file():
        raise InputError(str(path), "file", "not found" if not path.exists() else "not a file")
    if table_format(path) == "csv":
        from .tableio import check_csv_text

        try:
            with path.open("rb") as fh:
                check_csv_text(path, fh.read(1 << 16))  # binary data, CR-only line endings
                fh.seek(0)
                first = fh.readline()
        except OSError as exc:
            raise InputError(str(path), "file", f"cannot be read: {exc.strerror or exc}") from None
        header_line = decode_utf8(path, first).strip()
        if not header_line:
            raise InputError(str(path), "header", "empty file; expected a header line of column names")
        names = [h.strip() for h in header_line.split(",")]
        for j, name in enumerate(names):
            if not name:
                raise InputError(str(path), f"header (column {j + 1})", "empty column name")
            if name in names[:j]:
                raise InputError(str(path), f"header (column {j + 1})", f"column {name!r} appears twice")
    header, data = read_csv(path, max_rows=max_rows)
    check_table_cells(path, header, data)
    return header, data


def check_table_cells(path: str | Path, header: list[str], data: np.ndarray, first_row: int = 0) -> None:
    """Refuse a repeated column name and infinite cells (rows from ``first_row``, 0 = the first data row).

    Raises
    ------
    InputError
        Naming the file, the column and row.
    """
    if len(header) != len(set(header)):
        j = next(i for i, h in enumerate(header) if h in header[:i])
        raise InputError(str(path), f"header (column {j + 1})", f"column {header[j]!r} appears twice")
    with np.errstate(invalid="ignore"):
        bad = np.argwhere(np.isinf(data))
    if bad.size:
        r, c = bad[0]
        raise InputError(str(path), f"{header[c]} (row {r + 2 + first_row})",
                         f"{data[r, c]!r} is not a finite number; expected a number or an empty cell (missing)")


def median_of(values: np.ndarray) -> float:
    """``np.median`` of all the values (NaN if one is NaN), without its import of numpy.ma (7 ms of every run)."""
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0 or np.isnan(x).any():
        return float("nan")
    k = x.size // 2
    if x.size % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, [k - 1, k])
    return float((part[k - 1] + part[k]) / 2.0)


def percentile_of(values: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` (linear) of finite values, without its import of numpy.ma.

    NaN when a value is not finite (the callers' range checks then name the row of an inf).
    """
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0 or not np.isfinite(x).all():
        return float("nan")
    position = q / 100.0 * (x.size - 1)
    lo = int(np.floor(position))
    hi = min(lo + 1, x.size - 1)
    part = np.partition(x, [lo, hi])
    return float(part[lo] + (part[hi] - part[lo]) * (position - lo))


def check_range(path: str | Path, names: tuple[str, ...], values: np.ndarray, limit: float, unit: str,
                hint: str = "", first_row: int = 0) -> None:
    """Refuse any ``|value| > limit`` of the named columns (NaN cells pass).

    ``first_row``: the data row of ``values[0]`` in the file (0 = the first after the header).

    Raises
    ------
    InputError
        Naming the column and row of the first value out of range.
    """
    with np.errstate(invalid="ignore"):
        over = np.argwhere(np.abs(values) > limit)
    if over.size:
        r, c = over[0]
        raise InputError(str(path), f"{names[c]} (row {r + 2 + first_row})",
                         f"{values[r, c]:.6g} is beyond ±{limit:g} {unit}; expected {unit}{hint}")


def check_imu_units(path: str | Path, acc: np.ndarray, gyr: np.ndarray) -> None:
    """Refuse a gyro that looks like deg/s and an accelerometer that looks like g (both (N, 3)).

    Raises
    ------
    InputError
        Naming the columns and the unit to convert from.
    """
    from .conventions import STANDARD_GRAVITY
    from .trial import GYRO_DEG_S_THRESHOLD

    p999 = percentile_of(np.linalg.norm(gyr, axis=1), 99.9)
    if p999 > GYRO_DEG_S_THRESHOLD:
        raise InputError(str(path), "gyr_x, gyr_y, gyr_z", f"angular velocity reaches {p999:.0f}; expected rad/s "
                         "(this looks like deg/s: multiply by pi/180)")
    acc_median = median_of(np.linalg.norm(acc, axis=1))
    if not 0.3 * STANDARD_GRAVITY < acc_median < 3.0 * STANDARD_GRAVITY:
        raise InputError(str(path), "acc_x, acc_y, acc_z", f"median |acc| is {acc_median:.3g}; expected specific "
                         "force in m/s² (about 9.81 at rest; values near 1 are in g)")


def check_min_samples(source: str | Path, n_samples: int, rate_hz: float, what: str = "the trial") -> None:
    """Refuse a trial with fewer than :data:`MIN_TRIAL_SAMPLES` samples.

    Raises
    ------
    InputError
        Stating the minimum.
    """
    if n_samples < MIN_TRIAL_SAMPLES:
        raise InputError(str(source), "rows", f"{what} has {n_samples} sample{'s' if n_samples != 1 else ''}; "
                         f"expected at least {MIN_TRIAL_SAMPLES} ({MIN_TRIAL_SAMPLES / rate_hz:g} s at "
                         f"{rate_hz:g} Hz)")


def check_not_constant(path: str | Path, label: str, values: np.ndarray) -> None:
    """Refuse a signal that never changes on any axis (a dead or disconnected sensor).

    Raises
    ------
    InputError
        Naming the columns.
    """
    finite = values[np.all(np.isfinite(values), axis=1)]
    if len(finite) >= 2 and np.all(np.ptp(finite, axis=0) == 0):
        raise InputError(str(path), label, f"constant {finite[0].tolist()} on every row; expected a live sensor's "
                         "changing signal (a dead or disconnected sensor?)")


# ----------------------------------------------------------------------------- subject models
def check_model_geometry(model: SubjectModel) -> None:
    """Refuse a subject model whose geometry is not a plausible human's.

    Held to calibration's limits: segment lengths (:data:`LIMITS_M`), the
    left/right difference, segments pointing down at the neutral pose, the
    knee flexion limits and the sensor offsets.

    Raises
    ------
    ModelError
        ``"<urdf>: <field>: <problem>"``.
    """
    src = model.source

    def refuse(field: str, problem: str) -> None:
        raise ModelError(f"{src}: {field}: {problem}")

    def in_range(field: str, value: float, key: str) -> None:
        lo, hi = LIMITS_M[key]
        if not math.isfinite(value) or not lo <= value <= hi:
            refuse(field, f"{value:g} m is not a plausible human value (expected {lo:g} to {hi:g} m, as "
                   "`ckf-pin calibrate` accepts; lengths are in metres)")

    in_range("pelvis width (left_hip to right_hip)", model.pelvis_width_m, "pelvis_width_m")
    for seg, length in (("thigh", model.thigh_length_m), ("shank", model.shank_length_m)):
        a, b = ("hip", "knee") if seg == "thigh" else ("knee", "ankle")
        for side in ("left", "right"):
            in_range(f"{side} {seg} length ({side}_{a} to {side}_{b})", length(side), f"{seg}_m")
        left, right = length("left"), length("right")
        diff = abs(left - right) / max(left, right)
        if diff > MAX_LEFT_RIGHT_DIFFERENCE:
            refuse(f"left/right {seg} length", f"{left:g} m and {right:g} m differ by {100 * diff:.0f} %; at most "
                   f"{100 * MAX_LEFT_RIGHT_DIFFERENCE:.0f} % accepted")
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = model._leg_in_segments[side][0]
        if not sign * hip[1] > 0.0:
            refuse(f"{side}_hip position", f"y = {hip[1]:+.3f} m in the pelvis frame; expected the {side} hip on the "
                   f"{side} ({'+' if sign > 0 else '-'}y: x anterior, y left): left and right swapped?")
    for side in ("left", "right"):
        _, thigh, shank, _ = model._leg_in_segments[side]
        for seg, vec, (a, b) in (("thigh", thigh, ("hip", "knee")), ("shank", shank, ("knee", "ankle"))):
            cos_down = float(-vec[2] / max(np.linalg.norm(vec), 1e-12))
            if cos_down < MIN_DOWNWARD_COSINE:
                refuse(f"{side}_{b} position", f"the {side} {seg} ({side}_{a} to {side}_{b}) points "
                       f"{'up' if vec[2] > 0 else 'sideways'} at the neutral pose ({np.round(vec, 3).tolist()} m); "
                       f"expected the {side}_{b} below the {side}_{a} (a negative length or a sign error?)")
        lower, upper = model.knee_limits_rad(side)
        joint = f"{side}_knee_flexion limit"
        if not (math.isfinite(lower) and math.isfinite(upper)) or lower >= upper:
            refuse(joint, f"lower {lower:g} rad, upper {upper:g} rad; expected lower < upper (inverted limits?)")
        lo, hi = KNEE_LOWER_LIMIT_RAD
        if not lo <= lower <= hi:
            refuse(f"{joint} lower", f"{math.degrees(lower):.1f} deg; expected {math.degrees(lo):g} to "
                   f"{math.degrees(hi):g} deg (radians in the URDF; flexion positive)")
        lo, hi = KNEE_UPPER_LIMIT_RAD
        if not lo <= upper <= hi:
            refuse(f"{joint} upper", f"{math.degrees(upper):.1f} deg; expected {math.degrees(lo):g} to "
                   f"{math.degrees(hi):g} deg (radians in the URDF; flexion positive)")
    for sensor in ("pelvis", "left_shank", "right_shank"):
        _, position = model.sensor_placement(sensor)
        offset = float(np.linalg.norm(position))
        if not math.isfinite(offset) or offset > MAX_SENSOR_OFFSET_M:
            refuse(f"{sensor}_imu position", f"{offset:g} m from the {sensor} origin; at most "
                   f"{MAX_SENSOR_OFFSET_M:g} m accepted")


def model_reach_m(model: SubjectModel) -> float:
    """Longest mid-pelvis to ankle distance of a straight leg, m (either side)."""
    half = 0.5 * model.pelvis_width_m
    return max(math.hypot(half, model.thigh_length_m(s) + model.shank_length_m(s)) for s in ("left", "right"))


# ----------------------------------------------------------------------------- distances
def check_distances(trial: Trial, model: SubjectModel) -> None:
    """Refuse measured pelvis-ankle distances that cannot belong to this subject.

    Each column's median must lie within :data:`DISTANCE_MEDIAN_RANGE` of the
    model's reach (plus :data:`DISTANCE_SENSOR_MARGIN_M` for sensor-to-sensor
    ranging); all-zero, constant and all-missing distances are refused. The
    message suggests the unit when the values look like millimetres or
    centimetres.

    Raises
    ------
    InputError
        Naming ``distances.csv`` and the column.
    """
    if trial.distances_m is None:
        return
    path = trial.distances_path or (trial.path / "distances.csv" if trial.path else "distances.csv")
    check_distance_values(path, trial.distances_m, model)


def check_distance_values(path: str | Path, distances_m: np.ndarray, model: SubjectModel) -> None:
    """:func:`check_distances` on the distances (N, 2) of a file (or the first chunk of a long one)."""
    from .trial import DISTANCE_COLUMNS

    reach = model_reach_m(model)
    dist = np.asarray(distances_m, dtype=float)
    if not np.isfinite(dist).any():
        raise InputError(str(path), ", ".join(DISTANCE_COLUMNS), "no measured distance (every cell missing); "
                         "expected distances in metres (or drop [distances] and use --algorithm ckf-3imu)")
    for j, name in enumerate(DISTANCE_COLUMNS):
        col = dist[np.isfinite(dist[:, j]), j]
        if col.size == 0:
            continue
        if np.all(col == 0):
            raise InputError(str(path), name, "every distance is 0; expected pelvis-ankle distances in metres "
                             f"(about {0.9 * reach:.2f} m for this subject)")
        if col.size >= 2 and np.ptp(col) == 0:
            raise InputError(str(path), name, f"constant {col[0]:g} on every row; expected a measured, changing "
                             "distance (a stuck ranging sensor?)")
        median = median_of(col)
        lo, hi = DISTANCE_MEDIAN_RANGE[0] * reach, DISTANCE_MEDIAN_RANGE[1] * reach + DISTANCE_SENSOR_MARGIN_M
        if not lo <= median <= hi:
            hint = ""
            for factor, unit in ((1000.0, "millimetres: divide by 1000"), (100.0, "centimetres: divide by 100")):
                if lo <= median / factor <= hi:
                    hint = f"; the values look like {unit}"
                    break
            raise InputError(str(path), name, f"median {median:.4g} m, but the model {model.source} reaches at most "
                             f"{reach:.3f} m from mid-pelvis to ankle; expected a median within {lo:.2f} to "
                             f"{hi:.2f} m (metres){hint}")


__all__ = ["LIMITS_M", "MAX_LEFT_RIGHT_DIFFERENCE", "MAX_SENSOR_OFFSET_M", "MIN_TRIAL_SAMPLES", "SEGMENT_TO_STATURE",
           "check_distance_values", "check_distances", "check_imu_units", "check_min_samples", "check_model_geometry",
           "check_not_constant", "check_range", "check_table_cells", "model_reach_m", "read_table"]
