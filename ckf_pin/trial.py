"""The trial format, version 1: read, validate, write.

A trial is a directory with ``trial.toml``, one CSV per IMU (pelvis,
left_shank, right_shank), and optionally ``distances.csv``,
``reference.csv`` and ``events.csv`` (gait events). See
``docs/trial-format.md``. Every refusal names the file, the column or row,
and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, overload

import numpy as np

from .conventions import POINTS, SEGMENTS, SENSORS, SIDES, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from .errors import InputError
from .tableio import TableFormat, count_rows
from .tomlfile import as_number, as_string, as_table, as_vector, read_toml, refuse_unknown_keys

if TYPE_CHECKING:
    import pandas as pd

FORMAT = "ckf-pin-trial/1"
ReferenceReading = Literal["all", "start", "none"]
REFERENCE_START_FRAMES = 2
DEFAULT_MODEL_FILE = "subject.urdf"
"""The subject model of a trial whose trial.toml names none, when the trial directory has one."""
"""Frames of the reference that ``read_trial(..., reference="start")`` reads (the reference initialisation's)."""
ACC = ("acc_x", "acc_y", "acc_z")
GYR = ("gyr_x", "gyr_y", "gyr_z")
MAG = ("mag_x", "mag_y", "mag_z")
QUAT = ("quat_w", "quat_x", "quat_y", "quat_z")
DISTANCE_COLUMNS = ("pelvis_left_ankle_m", "pelvis_right_ankle_m")
FLAG_COLUMNS = ("left_foot_stationary", "right_foot_stationary")
POINT_COLUMNS = tuple(f"{p}_{a}" for p in POINTS for a in "xyz")
SEGMENT_COLUMNS = tuple(f"{s}_quat_{c}" for s in SEGMENTS for c in "wxyz")
EVENT_COLUMNS = ("time_s", "side", "event")
EVENT_KINDS = ("foot_strike", "foot_off")
EVENTS_FILE = "events.csv"
"""Default name of a trial's gait events, read when present even without an ``[events]`` table."""

UNIT_QUAT_TOLERANCE = 1e-3
RATE_TOLERANCE = 1e-3
"""Relative tolerance between the file's median step and 1/sampling_rate_hz."""
STEP_TOLERANCE = 0.25
"""A single step may deviate from 1/sampling_rate_hz by this fraction."""
GYRO_DEG_S_THRESHOLD = 35.0
"""rad/s; a 99.9th percentile above this (2000 deg/s) means the gyro is in deg/s."""
MAX_IMU_GAP_SAMPLES = 5
"""IMU gaps (NaN) up to this many samples are interpolated; longer bursts are refused."""
MAX_ACC_M_S2 = 2000.0
"""Largest accepted specific-force component, m/s² (about 200 g: beyond any body-worn IMU's range)."""
MAX_GYR_RAD_S = 100.0
"""Largest accepted angular-velocity component, rad/s (5700 deg/s)."""
MAX_MAG = 1e4
"""Largest accepted magnetometer component (µT or a.u.; Earth's field is about 50 µT)."""
MAX_POSITION_M = 1e4
"""Largest accepted joint-centre coordinate of a reference or estimate, m."""
MAX_DISTANCE_M = 1e5
"""Largest distance the reader accepts (the model-based check, :func:`ckf_pin.checks.check_distances`, is stricter)."""
MAX_RATE_HZ = 1e5
MAX_SIGMA_M = 10.0

TOP_KEYS = ("format", "sampling_rate_hz", "name", "movement", "sensors", "distances", "reference", "subject",
            "events")
SENSOR_KEYS = ("file", "segment_from_sensor", "position_m")
TABLE_KEYS = {"distances": ("file", "sigma_m"), "reference": ("file",), "subject": ("model",)}


@dataclass
class SensorRecording:
    """One IMU's samples.

    Attributes
    ----------
    acc : ndarray, shape (N, 3)
        Specific force in the sensor frame, m/s².
    gyr : ndarray, shape (N, 3)
        Angular velocity in the sensor frame, rad/s.
    mag : ndarray or None, shape (N, 3)
    quat_wxyz : ndarray or None, shape (N, 4)
        Sensor-to-world orientation.
    segment_from_sensor : ndarray or None, shape (3, 3)
        Mounting rotation from trial.toml; None when not given (to be calibrated).
    position_m : ndarray or None, shape (3,)
        Sensor origin in the segment frame from trial.toml.
    interpolated_samples : int
        Number of NaN samples that were filled by interpolation on read.
    """

    acc: np.ndarray
    gyr: np.ndarray
    mag: np.ndarray | None = None
    quat_wxyz: np.ndarray | None = None
    segment_from_sensor: np.ndarray | None = None
    position_m: np.ndarray | None = None
    interpolated_samples: int = 0


@dataclass
class Reference:
    """Ground truth in the reference layout (also the estimator's output layout).

    Attributes
    ----------
    points_world : ndarray, shape (N, 7, 3)
        :data:`~ckf_pin.conventions.POINTS`, m.
    rotations_world : ndarray, shape (N, 5, 3, 3)
        :data:`~ckf_pin.conventions.SEGMENTS`, segment to world.
    foot_stationary : ndarray or None, shape (N, 2) of bool
        Ground-truth stationary-foot flags (left, right).
    """

    points_world: np.ndarray
    rotations_world: np.ndarray
    foot_stationary: np.ndarray | None = None

    def point(self, name: str) -> np.ndarray:
        return self.points_world[:, POINTS.index(name)]

    def rotation(self, segment: str) -> np.ndarray:
        return self.rotations_world[:, SEGMENTS.index(segment)]


@dataclass
class Events:
    """Gait events of a trial (foot strikes and foot offs), in time order.

    Attributes
    ----------
    time_s : ndarray, shape (M,)
        Event times on the trial's clock (the same clock as ``Trial.time_s``), s.
    side : tuple of str
        ``"left"`` or ``"right"`` per event.
    event : tuple of str
        ``"foot_strike"`` or ``"foot_off"`` per event.
    """

    time_s: np.ndarray
    side: tuple[str, ...]
    event: tuple[str, ...]

    def __post_init__(self) -> None:
        self.time_s = np.asarray(self.time_s, dtype=float).reshape(-1)
        self.side, self.event = tuple(self.side), tuple(self.event)
        if not len(self.time_s) == len(self.side) == len(self.event):
            raise ValueError(f"{len(self.time_s)} times, {len(self.side)} sides and {len(self.event)} event names")
        order = np.argsort(self.time_s, kind="stable")
        self.time_s = self.time_s[order]
        self.side = tuple(self.side[i] for i in order)
        self.event = tuple(self.event[i] for i in order)

    def __len__(self) -> int:
        return len(self.time_s)

    def times(self, side: str, event: str) -> np.ndarray:
        """Times (s) of one side's events of one kind, in time order."""
        keep = [s == side and e == event for s, e in zip(self.side, self.event, strict=True)]
        return self.time_s[np.asarray(keep, dtype=bool)]


@dataclass
class Trial:
    """A validated trial.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
    sampling_rate_hz : float
    sensors : dict
        ``{"pelvis": SensorRecording, "left_shank": ..., "right_shank": ...}``; may be
        empty for a reference-only trial (before ``ckf-pin simulate``).
    distances_m : ndarray or None, shape (N, 2)
        Pelvis-left-ankle and pelvis-right-ankle distances; NaN = no measurement.
    distance_sigma_m : float or None
    reference : Reference or None
        All of the reference, or only its first frames when ``reference_partial``.
    reference_partial : bool
        True when only the reference's first frames were read (``read_trial(..., reference="start")``).
    model_path : Path or None
        The trial's ``[subject] model``, resolved against the trial directory.
    events : Events or None
        Foot strikes and foot offs (``events.csv``), on the clock of ``time_s``.
    """

    time_s: np.ndarray
    sampling_rate_hz: float
    sensors: dict[str, SensorRecording] = field(default_factory=dict)
    distances_m: np.ndarray | None = None
    distance_sigma_m: float | None = None
    reference: Reference | None = None
    name: str = ""
    movement: str = ""
    model_path: Path | None = None
    path: Path | None = None
    reference_partial: bool = False
    distances_path: Path | None = None
    events: Events | None = None

    @property
    def n_samples(self) -> int:
        return len(self.time_s)

    def to_dataframe(self) -> pd.DataFrame:
        """The trial as a pandas DataFrame indexed by ``time_s``; see :func:`ckf_pin.dataframes.trial_to_dataframe`."""
        from .dataframes import trial_to_dataframe

        return trial_to_dataframe(self)


# --------------------------------------------------------------------------- CSV
def read_csv(path: Path, columns: tuple[str, ...] | list[str] | None = None,
             max_rows: int | None = None) -> tuple[list[str], np.ndarray]:
    """Header and float data of a table of the trial format; empty cells become NaN.

    A CSV, or a Parquet file by its suffix (``.parquet``, ``.pq``); read by
    pyarrow (:func:`ckf_pin.tableio.read_table`). ``columns`` reads only those
    present (the header is then theirs); ``max_rows`` only the first rows.

    Raises
    ------
    InputError
        A missing file, an empty header, no data rows, ragged rows or a cell
        that is not a number (with its row; row 1 is the header).
    """
    from .tableio import read_table

    return read_table(path, columns=columns, max_rows=max_rows)


@overload
def _columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...],
             required: Literal[True] = True) -> np.ndarray: ...


@overload
def _columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...],
             required: bool) -> np.ndarray | None: ...


def _columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...],
             required: bool = True) -> np.ndarray | None:
    """The named columns of a CSV; None when ``required`` is False and all of them are absent.

    Raises
    ------
    InputError
        When some (or, if required, any) of the columns are missing.
    """
    missing = [n for n in names if n not in header]
    if missing:
        if not required and len(missing) == len(names):
            return None
        raise InputError(str(path), ", ".join(missing), f"column missing; expected columns {', '.join(names)}")
    return data[:, [header.index(n) for n in names]]


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write named 1-D columns (CSV, or Parquet by the suffix), atomically; NaN is written as an empty cell.

    Floats are written with the shortest decimal that reads back to the same double.
    """
    from .tableio import write_table

    write_table(path, columns)


# --------------------------------------------------------------------------- checks
def _check_time(path: Path, time_s: np.ndarray, rate_hz: float, first_row: int = 0) -> None:
    """Refuse missing, non-increasing or irregular times (``first_row``: data row of ``time_s[0]``, for messages)."""
    _check_increasing(path, time_s, first_row)
    steps = np.diff(time_s)
    if len(steps) == 0:
        return
    dt = 1.0 / rate_hz
    from .checks import median_of

    median = median_of(steps)
    if abs(median - dt) > RATE_TOLERANCE * dt:
        raise InputError(str(path), "time_s", f"median step {median:.6g} s is {1 / median:.4g} Hz, but trial.toml "
                         f"says sampling_rate_hz = {rate_hz:g}")
    irregular = np.flatnonzero(np.abs(steps - dt) > STEP_TOLERANCE * dt)
    if irregular.size:
        k = irregular[0]
        raise InputError(str(path), f"time_s (row {k + 3 + first_row})",
                         f"irregular step {steps[k]:.6g} s; expected {dt:.6g} s (resample to a constant rate)")


def _check_increasing(path: Path, time_s: np.ndarray, first_row: int = 0) -> None:
    """Finite, strictly increasing times (for files without a stated rate, such as estimates; ``first_row``: the
    data row of ``time_s[0]``, for messages)."""
    if np.any(~np.isfinite(time_s)):
        row = int(np.flatnonzero(~np.isfinite(time_s))[0]) + 2 + first_row
        raise InputError(str(path), f"time_s (row {row})", "missing time; every row needs a time")
    bad = np.flatnonzero(np.diff(time_s) <= 0)
    if bad.size:
        raise InputError(str(path), f"time_s (row {bad[0] + 3 + first_row})",
                         f"time does not increase ({time_s[bad[0]]:.6g} then {time_s[bad[0] + 1]:.6g} s)")


def _fill_short_gaps(path: Path, label: str, values: np.ndarray, first_row: int = 0) -> tuple[np.ndarray, int]:
    """Interpolate NaN runs of at most MAX_IMU_GAP_SAMPLES; refuse longer bursts (``first_row``: for messages)."""
    bad = ~np.all(np.isfinite(values), axis=1)
    if not bad.any():
        return values, 0
    idx = np.flatnonzero(bad)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    for run in runs:
        if len(run) > MAX_IMU_GAP_SAMPLES or run[0] == 0 or run[-1] == len(values) - 1:
            where = "at the start" if run[0] == 0 else "at the end" if run[-1] == len(values) - 1 else ""
            raise InputError(str(path), f"{label} (rows {run[0] + 2 + first_row}-{run[-1] + 2 + first_row})",
                             f"{len(run)} samples of NaN {where}; at most {MAX_IMU_GAP_SAMPLES} consecutive "
                             "missing IMU samples inside the trial can be interpolated (trim or split the trial)")
    good = np.flatnonzero(~bad)
    out = values.copy()
    for j in range(values.shape[1]):
        out[bad, j] = np.interp(idx, good, values[good, j])
    return out, int(bad.sum())


def _check_unit_quaternions(path: Path, label: str, q: np.ndarray, first_row: int = 0) -> np.ndarray:
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= UNIT_QUAT_TOLERANCE))  # NaN too
    if bad.size:
        raise InputError(str(path), f"{label} (row {bad[0] + 2 + first_row})",
                         f"quaternion norm {norm[bad[0]]:.6g}; expected unit quaternions w, x, y, z")
    return q / norm[:, None]


# --------------------------------------------------------------------------- reading
def _file_of(toml_path: Path, directory: Path, table: dict, key: str, default: str, files: dict[Path, str]) -> Path:
    """The file a table names (``file = "..."``), refused when another key already names it."""
    name = as_string(toml_path, f"{key}.file", table.get("file", default))
    if not name.strip():
        raise InputError(str(toml_path), f"{key}.file", "empty; expected a file name")
    path = directory / name
    resolved = path.resolve()
    if resolved in files:
        raise InputError(str(toml_path), f"{key}.file", f"{name!r} is also {files[resolved]}; expected one file "
                         "per sensor (and separate distances and reference files)")
    files[resolved] = f"{key}.file"
    return path


@dataclass
class TrialFiles:
    """What ``trial.toml`` says, validated, without reading the data files.

    Attributes
    ----------
    directory : Path
    sampling_rate_hz : float
    sensor_files : dict
        Per sensor, the path of its table (a sensor whose entry or table is missing is absent
        when sensors are not required).
    segment_from_sensor, position_m : dict
        Per sensor, the stated mounting (3 x 3) and position (segment frame, m), or None.
    distance_file : Path or None
    distance_sigma_m : float or None
        The ranging system's stated noise, m.
    reference_file : Path or None
    model_path : Path or None
    events_file : Path or None
        ``[events] file``, else events.csv when it exists.
    name, movement : str
    """

    directory: Path
    sampling_rate_hz: float
    sensor_files: dict[str, Path] = field(default_factory=dict)
    segment_from_sensor: dict[str, np.ndarray | None] = field(default_factory=dict)
    position_m: dict[str, np.ndarray | None] = field(default_factory=dict)
    distance_file: Path | None = None
    distance_sigma_m: float | None = None
    reference_file: Path | None = None
    model_path: Path | None = None
    events_file: Path | None = None
    name: str = ""
    movement: str = ""

    @property
    def path(self) -> Path:
        """The trial directory (as :attr:`Trial.path`)."""
        return self.directory

    @property
    def toml_path(self) -> Path:
        """The trial's ``trial.toml``."""
        return self.directory / "trial.toml"


def read_trial_files(directory: str | Path, require_sensors: bool = True) -> TrialFiles:
    """``trial.toml`` of a trial, validated (every refusal that needs no data file), its files located.

    The one reader of trial.toml: :func:`read_trial` and the chunked causal run
    (:func:`ckf_pin.chunked.run_causal_chunked`) both start here.

    Raises
    ------
    InputError
        Unknown keys at every level, wrong types (booleans are not numbers), a missing or
        out-of-range sampling rate, one file named for two sensors (or for a sensor and the
        distances or reference), a missing sensor table (when required), a stated mounting that is
        not a unit quaternion, a position beyond 0.5 m, an implausible ``distances.sigma_m``, a
        subject model that does not exist.
    """
    from .checks import MAX_SENSOR_OFFSET_M

    directory = Path(directory)
    toml_path = directory / "trial.toml"
    if not directory.is_dir():
        raise InputError(str(directory), "directory", "trial directory not found")
    meta = read_toml(toml_path, "not found; every trial needs trial.toml")
    refuse_unknown_keys(toml_path, meta, TOP_KEYS)
    if meta.get("format") != FORMAT:
        raise InputError(str(toml_path), "format", f"expected {FORMAT!r}, got {meta.get('format')!r}")
    if "sampling_rate_hz" not in meta:
        raise InputError(str(toml_path), "sampling_rate_hz", "missing; expected the sampling rate (Hz)")
    rate = as_number(toml_path, "sampling_rate_hz", meta["sampling_rate_hz"], positive=True, unit="Hz")
    if rate > MAX_RATE_HZ:
        raise InputError(str(toml_path), "sampling_rate_hz", f"{rate:g} Hz; expected at most {MAX_RATE_HZ:g} Hz")
    name = as_string(toml_path, "name", meta.get("name", directory.name))
    if "name" in meta and not name.strip():
        raise InputError(str(toml_path), "name", "empty; expected the trial's name (or leave the key out)")
    movement = as_string(toml_path, "movement", meta.get("movement", ""))
    sensors_meta = as_table(toml_path, "sensors", meta.get("sensors", {}))
    refuse_unknown_keys(toml_path, sensors_meta, SENSORS, prefix="sensors.", noun="sensor name")
    for key, allowed in TABLE_KEYS.items():
        if key in meta:
            refuse_unknown_keys(toml_path, as_table(toml_path, key, meta[key]), allowed, prefix=f"{key}.")
    out = TrialFiles(directory, rate, name=name, movement=movement)
    files: dict[Path, str] = {}
    for sensor in SENSORS:
        if sensor not in sensors_meta:
            if require_sensors:
                raise InputError(str(toml_path), f"sensors.{sensor}",
                                 f"missing; a trial needs the sensors {', '.join(SENSORS)}")
            continue
        smeta = as_table(toml_path, f"sensors.{sensor}", sensors_meta[sensor])
        refuse_unknown_keys(toml_path, smeta, SENSOR_KEYS, prefix=f"sensors.{sensor}.")
        path = _file_of(toml_path, directory, smeta, f"sensors.{sensor}", f"{sensor}.csv", files)
        if not path.is_file():
            if require_sensors:
                raise InputError(str(path), "file", f"not found (sensor {sensor})")
            continue
        mount = None
        if "segment_from_sensor" in smeta:
            field_name = f"sensors.{sensor}.segment_from_sensor"
            q = np.asarray(as_vector(toml_path, field_name, smeta["segment_from_sensor"], 4))
            if abs(np.linalg.norm(q) - 1.0) > UNIT_QUAT_TOLERANCE:
                raise InputError(str(toml_path), field_name,
                                 f"expected a unit quaternion [w, x, y, z], got {smeta['segment_from_sensor']!r}")
            mount = quat_wxyz_to_matrix(q / np.linalg.norm(q))
        position = None
        if "position_m" in smeta:
            position = np.asarray(as_vector(toml_path, f"sensors.{sensor}.position_m", smeta["position_m"], 3,
                                            unit="m"))
            if np.linalg.norm(position) > MAX_SENSOR_OFFSET_M:
                raise InputError(str(toml_path), f"sensors.{sensor}.position_m",
                                 f"{position.tolist()} is {np.linalg.norm(position):.3g} m from the segment origin; "
                                 f"expected at most {MAX_SENSOR_OFFSET_M:g} m (metres, not mm)")
        out.sensor_files[sensor] = path
        out.segment_from_sensor[sensor] = mount
        out.position_m[sensor] = position
    if "distances" in meta:
        dmeta = meta["distances"]
        out.distance_file = _file_of(toml_path, directory, dmeta, "distances", "distances.csv", files)
        sigma = dmeta.get("sigma_m")
        out.distance_sigma_m = (None if sigma is None else
                                as_number(toml_path, "distances.sigma_m", sigma, minimum=0.0, unit="m"))
        if out.distance_sigma_m is not None and out.distance_sigma_m > MAX_SIGMA_M:
            raise InputError(str(toml_path), "distances.sigma_m",
                             f"{out.distance_sigma_m:g} m; expected at most {MAX_SIGMA_M:g} m (metres, not mm)")
    if "reference" in meta:
        out.reference_file = _file_of(toml_path, directory, meta["reference"], "reference", "reference.csv", files)
    if "subject" in meta and "model" in meta["subject"]:
        model = as_string(toml_path, "subject.model", meta["subject"]["model"])
        if not model.strip():
            raise InputError(str(toml_path), "subject.model", "empty; expected the subject URDF's path")
        out.model_path = (directory / model).resolve()
        if not out.model_path.is_file():
            raise InputError(str(toml_path), "subject.model", f"{model!r}: {out.model_path} not found; expected "
                             "the subject URDF's path relative to the trial directory")
    elif (directory / DEFAULT_MODEL_FILE).is_file():  # no [subject] model: the trial's own subject.urdf
        out.model_path = (directory / DEFAULT_MODEL_FILE).resolve()
    if "events" in meta:
        emeta = meta["events"]
        if not isinstance(emeta, dict):
            raise InputError(str(toml_path), "events", f"expected a table [events] with file = ..., got {emeta!r}")
        out.events_file = directory / str(emeta.get("file", EVENTS_FILE))
    elif (directory / EVENTS_FILE).is_file():
        out.events_file = directory / EVENTS_FILE
    return out


def read_trial(directory: str | Path, require_sensors: bool = True, reference: ReferenceReading = "all",
               progress: bool = False) -> Trial:
    """Read and validate a trial directory.

    Parameters
    ----------
    directory : path
    require_sensors : bool
        False for a reference-only trial (input of ``ckf-pin simulate``).
    reference : {"all", "start", "none"}
        How much of the reference to read: all of it; only its first two frames
        (what the reference initialisation needs: ``trial.reference`` then holds
        those frames without flags, ``trial.reference_partial`` is True, and the
        file's rows are counted, not parsed); or none (``trial.reference`` is None).
    progress : bool
        A bar over the files on long trials.

    Raises
    ------
    InputError
        Naming the file, the key or column (and row) and what was expected: unknown keys at every
        level of trial.toml, wrong types (booleans are not numbers), one file named for two
        sensors, non-UTF-8 or non-numeric cells, NaN or out-of-range values, dead sensors, units
        (deg/s, g), too few samples.
    """
    from .checks import check_imu_units, check_min_samples, check_not_constant, check_range, read_table
    from .progress import progress_bar

    meta = read_trial_files(directory, require_sensors)
    directory, toml_path, rate = meta.directory, meta.toml_path, meta.sampling_rate_hz
    n_files = len(meta.sensor_files) + (meta.distance_file is not None) + (meta.reference_file is not None
                                                                            and reference != "none")
    frames = count_rows(next(iter(meta.sensor_files.values()))) if progress and meta.sensor_files else 0
    bar = progress_bar(progress, frames, n_files, "read", unit="file")
    try:
        trial = Trial(time_s=np.empty(0), sampling_rate_hz=rate, name=meta.name, movement=meta.movement, path=directory)
        time_ref: np.ndarray | None = None
        time_source = toml_path  # the file time_ref came from
        for sensor, csv_path in meta.sensor_files.items():
            header, data = read_table(csv_path)
            time_s = _columns(csv_path, header, data, ("time_s",))[:, 0]
            _check_time(csv_path, time_s, rate)
            if time_ref is None:
                check_min_samples(csv_path, len(time_s), rate)
                time_ref, time_source = time_s, csv_path
            elif len(time_s) != len(time_ref):
                raise InputError(str(csv_path), "rows", f"{len(time_s)} samples, but {time_source.name} has "
                                 f"{len(time_ref)}; all sensors must share the same sample times")
            elif np.max(np.abs(time_s - time_ref)) > 1e-6:
                raise InputError(str(csv_path), "time_s", f"sample times differ from {time_source.name}; "
                                 "all sensors must share the same sample times")
            raw_acc = _columns(csv_path, header, data, ACC)
            raw_gyr = _columns(csv_path, header, data, GYR)
            check_range(csv_path, ACC, raw_acc, MAX_ACC_M_S2, "m/s²")
            acc, n_acc = _fill_short_gaps(csv_path, "acc", raw_acc)
            gyr, n_gyr = _fill_short_gaps(csv_path, "gyr", raw_gyr)
            check_not_constant(csv_path, "acc_x, acc_y, acc_z", acc)
            check_not_constant(csv_path, "gyr_x, gyr_y, gyr_z", gyr)
            mag = _columns(csv_path, header, data, MAG, required=False)
            if mag is not None:
                check_range(csv_path, MAG, mag, MAX_MAG, "µT")
            quat = _columns(csv_path, header, data, QUAT, required=False)
            if quat is not None:
                quat, _ = _fill_short_gaps(csv_path, "quat", quat)
                quat = _check_unit_quaternions(csv_path, "quat_w..quat_z", quat)
            check_imu_units(csv_path, acc, gyr)
            check_range(csv_path, GYR, raw_gyr, MAX_GYR_RAD_S, "rad/s")
            trial.sensors[sensor] = SensorRecording(acc=acc, gyr=gyr, mag=mag, quat_wxyz=quat,
                                                    segment_from_sensor=meta.segment_from_sensor[sensor],
                                                    position_m=meta.position_m[sensor],
                                                    interpolated_samples=max(n_acc, n_gyr))
            bar.update(1)
        if meta.distance_file is not None:
            d_path = meta.distance_file
            header, data = read_table(d_path)
            d_time = _columns(d_path, header, data, ("time_s",))[:, 0]
            dist = _columns(d_path, header, data, DISTANCE_COLUMNS)
            if time_ref is not None:
                if len(d_time) != len(time_ref):
                    raise InputError(str(d_path), "rows", f"{len(d_time)} samples, but the IMUs have {len(time_ref)}; "
                                     "distances.csv needs one row per IMU sample (NaN where missing)")
                if np.max(np.abs(d_time - time_ref)) > 1e-6:
                    raise InputError(str(d_path), "time_s", "sample times differ from the IMUs'")
            else:
                _check_time(d_path, d_time, rate)
            negative = np.argwhere(np.nan_to_num(dist, nan=0.0) < 0)
            if negative.size:
                r, c = negative[0]
                raise InputError(str(d_path), f"{DISTANCE_COLUMNS[c]} (row {r + 2})",
                                 f"negative distance {dist[r, c]:g}; expected metres >= 0")
            check_range(d_path, DISTANCE_COLUMNS, dist, MAX_DISTANCE_M, "m")
            trial.distances_m = dist
            trial.distances_path = d_path
            trial.distance_sigma_m = meta.distance_sigma_m
            bar.update(1)
        if reference not in ("all", "start", "none"):
            raise ValueError(f"reference must be 'all', 'start' or 'none', got {reference!r}")
        if meta.reference_file is not None and (reference == "all" or (reference == "start" and time_ref is not None)):
            r_path = meta.reference_file
            if reference == "all":
                ref_time, trial.reference = read_reference(r_path, rate)
                n_ref = len(ref_time)
            else:
                ref_time, start = read_reference(r_path, rate, max_rows=REFERENCE_START_FRAMES)
                trial.reference = Reference(start.points_world, start.rotations_world, None)
                trial.reference_partial = True
                n_ref = count_rows(r_path)
            if time_ref is None:
                check_min_samples(r_path, len(ref_time), rate)
                time_ref = ref_time
            elif n_ref != len(time_ref):
                raise InputError(str(r_path), "rows", f"{n_ref} samples, but the IMUs have {len(time_ref)}")
            elif np.max(np.abs(ref_time - time_ref[:len(ref_time)])) > 1e-6:
                raise InputError(str(r_path), "time_s", "sample times differ from the IMUs'")
            bar.update(1)
    finally:
        bar.close()
    trial.model_path = meta.model_path
    if meta.events_file is not None:
        trial.events = read_events(meta.events_file)
    if time_ref is None:
        raise InputError(str(toml_path), "sensors", "no sensor or reference data in this trial")
    trial.time_s = time_ref
    return trial


def read_reference(path: Path, rate_hz: float | None = None,
                   max_rows: int | None = None) -> tuple[np.ndarray, Reference]:
    """Read a reference.csv (or an estimate in the same layout; or Parquet), all of it or its first ``max_rows``.

    Raises
    ------
    InputError
        For bad cells (see :func:`ckf_pin.checks.read_table`), times, missing or huge joint
        positions, non-unit quaternions and flags other than 0 and 1.
    """
    from .checks import check_range, read_table

    header, data = read_table(path, max_rows=max_rows)
    time_s = _columns(path, header, data, ("time_s",))[:, 0]
    if rate_hz is not None and max_rows is None:  # a few first rows say nothing of the median step
        _check_time(path, time_s, rate_hz)
    else:
        _check_increasing(path, time_s)
    pts = _columns(path, header, data, POINT_COLUMNS)
    check_range(path, POINT_COLUMNS, pts, MAX_POSITION_M, "m")
    if np.any(~np.isfinite(pts)):
        row = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0]) + 2
        raise InputError(str(path), f"row {row}", "missing joint position; the reference must be complete")
    _check_point_unit(path, pts.reshape(-1, len(POINTS), 3))
    quats = _columns(path, header, data, SEGMENT_COLUMNS).reshape(-1, len(SEGMENTS), 4)
    for i, seg in enumerate(SEGMENTS):
        quats[:, i] = _check_unit_quaternions(path, f"{seg}_quat_w..z", quats[:, i])
    flags = _columns(path, header, data, FLAG_COLUMNS, required=False)
    if flags is not None:
        if not np.all(np.isin(flags, (0.0, 1.0))):
            raise InputError(str(path), ", ".join(FLAG_COLUMNS), "expected 0 or 1")
        flags = flags.astype(bool)
    return time_s, Reference(pts.reshape(-1, len(POINTS), 3), quat_wxyz_to_matrix(quats), flags)


THIGH_RANGE_M = (0.1, 1.0)
"""A reference's median hip-knee distance must lie here: outside, its positions are not in metres."""


def _check_point_unit(path: Path, points: np.ndarray) -> None:
    """Refuse joint positions whose thighs are not of human length in metres (millimetres, centimetres)."""
    def thigh(side: str) -> float:
        hip, knee = points[:, POINTS.index(f"{side}_hip")], points[:, POINTS.index(f"{side}_knee")]
        from .checks import median_of

        return median_of(np.linalg.norm(hip - knee, axis=1))

    lengths = [thigh(s) for s in ("left", "right")]
    lo, hi = THIGH_RANGE_M
    for side, length in zip(("left", "right"), lengths, strict=True):
        if not lo <= length <= hi:
            hint = " (millimetres? positions are in metres)" if length > 100 * lo else (
                " (centimetres? positions are in metres)" if length > 10 * lo else "")
            raise InputError(str(path), f"{side}_hip_*, {side}_knee_*", f"the {side} thigh (hip to knee) is "
                             f"{length:.4g} m; expected {lo:g} to {hi:g} m{hint}")


def read_events(path: Path) -> Events:
    """Read an ``events.csv``: columns ``time_s`` (s), ``side`` (left/right), ``event`` (foot_strike/foot_off).

    Raises
    ------
    InputError
        Naming the file, the row and the column of a missing column, a time that is not a finite number,
        or a side or event name outside the allowed ones.
    """
    import csv

    if not path.is_file():
        raise InputError(str(path), "file", "not found")
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise InputError(str(path), "header", f"empty file; expected the header {','.join(EVENT_COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in EVENT_COLUMNS if c not in header]
    if missing:
        raise InputError(str(path), ", ".join(missing), f"column missing; expected columns {', '.join(EVENT_COLUMNS)}")
    it, iside, ievent = (header.index(c) for c in EVENT_COLUMNS)
    times, sides, kinds = [], [], []
    for k, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue  # blank line
        if len(row) != len(header):
            raise InputError(str(path), f"row {k}", f"{len(row)} values, but the header has {len(header)} columns")
        try:
            t = float(row[it])
        except ValueError:
            t = math.nan
        if not math.isfinite(t):
            raise InputError(str(path), f"time_s (row {k})", f"expected a time in seconds, got {row[it]!r}")
        side, kind = row[iside].strip(), row[ievent].strip()
        if side not in SIDES:
            raise InputError(str(path), f"side (row {k})", f"expected one of {', '.join(SIDES)}, got {side!r}")
        if kind not in EVENT_KINDS:
            raise InputError(str(path), f"event (row {k})", f"expected one of {', '.join(EVENT_KINDS)}, got {kind!r}")
        times.append(t)
        sides.append(side)
        kinds.append(kind)
    return Events(np.asarray(times, dtype=float), tuple(sides), tuple(kinds))


def write_events(path: Path, events: Events) -> None:
    """Write an ``events.csv`` (atomically: a temporary file renamed into place)."""
    from .safeio import write_text_atomic

    lines = [",".join(EVENT_COLUMNS)]
    lines += [f"{t:.10g},{s},{e}" for t, s, e in zip(events.time_s, events.side, events.event, strict=True)]
    write_text_atomic(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- writing
def reference_columns(time_s: np.ndarray, points_world: np.ndarray, rotations_world: np.ndarray,
                      joint_angles_deg: dict[str, np.ndarray] | None = None,
                      foot_stationary: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Columns of the reference layout."""
    cols: dict[str, np.ndarray] = {"time_s": time_s}
    for i, p in enumerate(POINTS):
        for j, a in enumerate("xyz"):
            cols[f"{p}_{a}"] = points_world[:, i, j]
    quats = matrix_to_quat_wxyz(rotations_world)
    for i, s in enumerate(SEGMENTS):
        for j, c in enumerate("wxyz"):
            cols[f"{s}_quat_{c}"] = quats[:, i, j]
    if joint_angles_deg:
        cols.update(joint_angles_deg)
    if foot_stationary is not None:
        for j, name in enumerate(FLAG_COLUMNS):
            cols[name] = foot_stationary[:, j].astype(float)
    return cols


def write_reference(path: Path, time_s: np.ndarray, reference: Reference,
                    joint_angles_deg: dict[str, np.ndarray] | None = None) -> None:
    """Write a reference.csv."""
    write_csv(path, reference_columns(time_s, reference.points_world, reference.rotations_world,
                                      joint_angles_deg, reference.foot_stationary))


def write_sensor(path: Path, time_s: np.ndarray, rec: SensorRecording) -> None:
    """Write one IMU CSV."""
    cols = {"time_s": time_s}
    for names, values in ((ACC, rec.acc), (GYR, rec.gyr), (MAG, rec.mag), (QUAT, rec.quat_wxyz)):
        if values is not None:
            cols.update({n: values[:, j] for j, n in enumerate(names)})
    write_csv(path, cols)


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(float(x)) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def write_trial_toml(path: Path, meta: dict) -> None:
    """Write a trial.toml from a nested dict (tables one level deep, plus sensors.*)."""
    lines = []
    tables = {}
    for k, v in meta.items():
        if isinstance(v, dict):
            tables[k] = v
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables.items():
        if k == "sensors":
            for name, sv in v.items():
                lines.append(f"\n[sensors.{name}]")
                lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in sv.items())
        else:
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
    from .safeio import write_text_atomic

    write_text_atomic(path, "\n".join(lines) + "\n")


def write_trial(directory: str | Path, trial: Trial, model_file: str | None = None,
                table_format: TableFormat = "csv", reference_file: str | None = None) -> Path:
    """Write a whole trial directory (trial.toml, sensors, distances, reference, events); each file atomically.

    Parameters
    ----------
    directory : path
        Created when missing.
    trial : Trial
    model_file : str, optional
        ``[subject] model`` as written (relative to ``directory``); default: the trial's model path.
    table_format : {"csv", "parquet"}
        "parquet" writes ``pelvis.parquet`` etc. instead of CSV files.
    reference_file : str, optional
        Name of a reference file already in ``directory`` to point ``[reference] file`` at instead of
        writing the reference (a trial completed in place keeps its reference untouched).
    """
    if trial.reference_partial and reference_file is None:
        raise ValueError("the trial holds only the first frames of its reference (read_trial(reference='start'))")
    ext = {"csv": ".csv", "parquet": ".parquet"}[table_format]
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    meta: dict = {"format": FORMAT, "sampling_rate_hz": float(trial.sampling_rate_hz)}
    if trial.name:
        meta["name"] = trial.name
    if trial.movement:
        meta["movement"] = trial.movement
    sensors = {}
    for name, rec in trial.sensors.items():
        entry: dict = {"file": f"{name}{ext}"}
        if rec.segment_from_sensor is not None:
            entry["segment_from_sensor"] = list(matrix_to_quat_wxyz(rec.segment_from_sensor))
        if rec.position_m is not None:
            entry["position_m"] = list(rec.position_m)
        sensors[name] = entry
        write_sensor(directory / f"{name}{ext}", trial.time_s, rec)  # atomic (write_csv)
    if sensors:
        meta["sensors"] = sensors
    if trial.distances_m is not None:
        meta["distances"] = {"file": f"distances{ext}"}
        if trial.distance_sigma_m is not None:
            meta["distances"]["sigma_m"] = float(trial.distance_sigma_m)
        write_csv(directory / f"distances{ext}", {"time_s": trial.time_s,
                                                  DISTANCE_COLUMNS[0]: trial.distances_m[:, 0],
                                                  DISTANCE_COLUMNS[1]: trial.distances_m[:, 1]})
    if reference_file is not None:
        meta["reference"] = {"file": reference_file}
    elif trial.reference is not None:
        meta["reference"] = {"file": f"reference{ext}"}
        from .angles import joint_angles_deg_columns
        write_reference(directory / f"reference{ext}", trial.time_s, trial.reference,
                        joint_angles_deg_columns(trial.reference.rotations_world))
    model = model_file or (str(trial.model_path) if trial.model_path else None)
    if model:
        meta["subject"] = {"model": model}
    if trial.events is not None:
        meta["events"] = {"file": EVENTS_FILE}
        write_events(directory / EVENTS_FILE, trial.events)
    write_trial_toml(directory / "trial.toml", meta)
    return directory


def trial_files(directory: str | Path) -> list[Path]:
    """The files a trial directory's ``trial.toml`` names (and trial.toml itself), for output checks and keys.

    Sensors, distances, reference, events (also the default ``events.csv``) and the
    subject model, plus the default sensor file names. A trial.toml that cannot
    be parsed names only itself; the files need not exist.
    """
    directory = Path(directory)
    toml_path = directory / "trial.toml"
    files = [toml_path]
    try:
        meta = read_toml(toml_path, "not found")
    except InputError:
        return files
    tables = [meta.get(k) for k in ("distances", "reference", "events")]
    sensors = meta.get("sensors")
    if isinstance(sensors, dict):
        tables += list(sensors.values())
    for t in tables:
        if isinstance(t, dict) and isinstance(t.get("file"), str):
            files.append(directory / t["file"])
    subject = meta.get("subject")
    if isinstance(subject, dict) and isinstance(subject.get("model"), str):
        files.append(directory / subject["model"])
    for name in (*(f"{sensor}.csv" for sensor in SENSORS), EVENTS_FILE):  # the default names, too
        if directory / name not in files:
            files.append(directory / name)
    return files
