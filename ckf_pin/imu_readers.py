"""Readers of vendor IMU exports: each returns :class:`RawStream` objects in SI units.

Layouts and their sources (the units are converted here, at the boundary, and nowhere else):

* **Xsens MT Manager text export** (``.txt``; MTi, MTw Awinda). Header lines start with ``//``
  (``// Start Time:``, ``// Update Rate: 100.0Hz``, ``// Filter Profile:``, ``// Firmware
  Version:``), then one line of column names, tab-separated by default (``,`` and ``;`` are MT
  Manager options too): ``PacketCounter, SampleTimeFine, Acc_X/Y/Z, Gyr_X/Y/Z, Mag_X/Y/Z,
  Quat_q0..q3``. Units (MTw Awinda User Manual, "exported data" table): Acc m/s², Gyr rad/s, Mag
  arbitrary units (1 = field at Xsens' lab), Quat a unit quaternion ``q0`` = w, sensor to local
  earth frame (ENU, z up). SampleTimeFine counts 10 kHz ticks (1e-4 s) and wraps at 2³²; the
  PacketCounter is 16 bit (wraps at 65536). One file per sensor; the device ID is the last
  8-hex-digit group of the MT Manager file name (``MT_012005D6_000-000_00B4A1B2.txt``) or a
  ``// Device ID:`` header line.
* **Movella (Xsens) DOT CSV export** (``.csv``). Optional ``Key:,value`` lines (e.g.
  ``DeviceTag``, ``FirmwareVersion``, ``OutputRate``, ``FilterProfile``), then ``PacketCounter,
  SampleTimeFine`` and the chosen outputs: ``Quat_W..Z`` or ``Euler_X..Z``, ``FreeAcc_X..Z``,
  ``Acc_X..Z``, ``Gyr_X..Z``, ``Mag_X..Z``, ``Status``. Units (Xsens DOT User Manual XD0502P rev. E,
  4.2): acceleration and free acceleration m/s², angular velocity deg/s, magnetic field a.u.;
  SampleTimeFine in µs (1 MHz ticks of the device clock, synchronised across sensors after the
  app's sync), wrapping at 2³²; free acceleration is in the local earth frame with gravity
  removed, so the specific force is recovered as ``R_WSᵀ (free + [0, 0, 9.81])``; without
  ``Gyr_*`` columns the angular velocity is differentiated from the quaternions. The sensor is
  identified by its file name (the app names files ``<tag>_<MAC>_<date>.csv``) or ``DeviceTag``.
* **APDM Opal HDF5** (``.h5``; Mobility Lab / Motion Studio). ``/Sensors/<case ID>/``
  ``Accelerometer`` (N, 3) m/s², ``Gyroscope`` (N, 3) rad/s, ``Magnetometer`` (N, 3) µT and
  ``Time`` (N,) µs since the Unix epoch (a common clock for all monitors); the monitor's label is
  the ``Label 0`` attribute of ``/Sensors/<id>/Configuration``. The sensor is identified by its
  case ID or label. Read with h5py (imported when such a file is read).
* **Generic CSV/TSV described by a column-map TOML** (:mod:`ckf_pin.imu_columns`).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload

import numpy as np

from .conventions import STANDARD_GRAVITY, quat_wxyz_to_matrix
from .errors import InputError

XYZ = ("X", "Y", "Z")


@dataclass
class RawStream:
    """One sensor's samples as recorded, converted to SI.

    Attributes
    ----------
    sensor_id : str
        The ID the sensor is known by (device ID, case ID, column-map ID).
    aliases : set of str
        Other names that identify it (labels, tags, file name).
    source : Path
    layout : str
        ``xsens``, ``dot``, ``apdm`` or ``columns``.
    time_s : ndarray, shape (N,)
        Sample times on the recording's clock, s, strictly increasing.
    acc : ndarray, shape (N, 3)
        Specific force in the sensor frame, m/s².
    gyr : ndarray, shape (N, 3)
        Angular velocity in the sensor frame, rad/s.
    mag, quat_wxyz : ndarray or None
        Magnetic field (any unit), sensor-to-world quaternion ``w, x, y, z``.
    period_s : float
        Nominal sample period, s.
    dropped_packets : int
        Packets missing according to the packet counter (or the time steps when there is none).
    """

    sensor_id: str
    source: Path
    layout: str
    time_s: np.ndarray
    acc: np.ndarray
    gyr: np.ndarray
    mag: np.ndarray | None = None
    quat_wxyz: np.ndarray | None = None
    period_s: float = 0.01
    dropped_packets: int = 0
    aliases: set[str] = field(default_factory=set)


# --------------------------------------------------------------------------- helpers
def unwrap_counter(raw: np.ndarray, modulus: float | None) -> np.ndarray:
    """Undo the wrap-around of a hardware counter.

    Parameters
    ----------
    raw : ndarray, shape (N,)
        Counter values as recorded (e.g. SampleTimeFine, PacketCounter).
    modulus : float or None
        The counter's range (2³² for a 32-bit counter); None: no wrap.

    Returns
    -------
    ndarray, shape (N,)
        Monotonic counter (float).
    """
    raw = np.asarray(raw, dtype=float)
    if modulus is None or len(raw) < 2:
        return raw
    steps = np.diff(raw)
    steps = np.where(steps < -modulus / 2, steps + modulus, steps)
    return np.concatenate([[raw[0]], raw[0] + np.cumsum(steps)])


def counter_modulus(raw: np.ndarray) -> float:
    """2¹⁶ for a counter that never exceeds 65535, else 2³²."""
    return 65536.0 if np.nanmax(raw) < 65536 else 4294967296.0


def dropped_from_counter(counter: np.ndarray) -> int:
    """Missing packets implied by an unwrapped packet counter."""
    steps = np.diff(counter)
    return int(np.sum(np.clip(steps - 1, 0, None)))


def dropped_from_time(time_s: np.ndarray, period_s: float) -> int:
    """Missing samples implied by the time steps (for streams without a packet counter)."""
    steps = np.diff(time_s) / period_s
    return int(np.sum(np.clip(np.round(steps) - 1, 0, None)))


def median_period(path: Path, time_s: np.ndarray) -> float:
    """The median sample step, s; refuses a stream whose time does not increase."""
    steps = np.diff(time_s)
    if len(steps) == 0:
        raise InputError(str(path), "rows", "fewer than two samples")
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        raise InputError(str(path), f"time (sample {bad[0] + 2})",
                         f"time does not increase ({time_s[bad[0]]:.9g} then {time_s[bad[0] + 1]:.9g} s)")
    return float(np.median(steps))


def angular_velocity_from_quaternions(time_s: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity from sensor-to-world quaternions, rad/s (central differences).

    ``ω(k) = log(R(k-1)ᵀ R(k+1)) / (t(k+1) - t(k-1))``, one-sided at the ends.
    """
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(np.asarray(quat_wxyz)[:, [1, 2, 3, 0]])
    n = len(time_s)
    i0 = np.clip(np.arange(n) - 1, 0, n - 1)
    i1 = np.clip(np.arange(n) + 1, 0, n - 1)
    rel = (rot[i0].inv() * rot[i1]).as_rotvec()
    return rel / (time_s[i1] - time_s[i0])[:, None]


def _first_lines(path: Path, n: int = 60) -> list[str]:
    with path.open(encoding="utf-8-sig", errors="replace") as fh:
        lines = []
        for _ in range(n):
            line = fh.readline()
            if not line:
                break
            lines.append(line.rstrip("\r\n"))
    return lines


def sniff_delimiter(line: str) -> str:
    """Tab, semicolon or comma: whichever splits the header line into most fields."""
    return max(("\t", ";", ","), key=lambda d: len(line.split(d)))


def read_table(path: Path, header_index: int, delimiter: str, decimal: str = ".") -> tuple[list[str], np.ndarray]:
    """Column names (line ``header_index``, 0-based) and the float rows after it.

    Empty cells become NaN; trailing empty columns (a delimiter at the end of each line) are
    dropped. A decimal comma is read when ``decimal == ","``.
    """
    with path.open(encoding="utf-8-sig", errors="replace", newline="") as fh:
        reader = csv.reader(fh, delimiter=delimiter) if delimiter != " " else (ln.split() for ln in fh)
        rows = list(reader)
    header = [h.strip() for h in rows[header_index]]
    while header and header[-1] == "":
        header.pop()
    body = [r for r in rows[header_index + 1:] if any(c.strip() for c in r)]
    data = np.full((len(body), len(header)), np.nan)
    for i, row in enumerate(body):
        for j, cell in enumerate(row[:len(header)]):
            cell = cell.strip()
            if cell:
                try:
                    data[i, j] = float(cell.replace(",", ".") if decimal == "," else cell)
                except ValueError:
                    raise InputError(str(path), f"{header[j]} (line {header_index + i + 2})",
                                     f"not a number: {cell!r}") from None
    if len(data) == 0:
        raise InputError(str(path), "rows", "no data rows after the header")
    return header, data


@overload
def columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...], layout: str,
            required: Literal[True] = True) -> np.ndarray: ...


@overload
def columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...], layout: str,
            required: bool) -> np.ndarray | None: ...


def columns(path: Path, header: list[str], data: np.ndarray, names: tuple[str, ...], layout: str,
            required: bool = True) -> np.ndarray | None:
    """The named columns, or None when all are absent and not required."""
    missing = [n for n in names if n not in header]
    if missing:
        if not required and len(missing) == len(names):
            return None
        raise InputError(str(path), ", ".join(missing), f"column missing for the {layout} layout; expected "
                         f"{', '.join(names)}")
    return data[:, [header.index(n) for n in names]]


def refuse_empty_columns(path: Path, names: list[str], values: np.ndarray, what: str) -> None:
    """Refuse columns that hold no number at all (every cell empty or NaN), naming them.

    Parameters
    ----------
    path : Path
    names : list of str
        Column names, one per column of ``values``.
    values : ndarray, shape (N, K)
    what : str
        What the columns should hold, for the message (e.g. ``"the time, acc and gyr values"``).

    Raises
    ------
    InputError
        Naming the empty column(s).
    """
    empty = [n for n, v in zip(names, np.asarray(values).T, strict=True) if not np.isfinite(v).any()]
    if empty:
        raise InputError(str(path), ", ".join(empty), f"{'column has' if len(empty) == 1 else 'columns have'} no "
                         f"number in any of the {len(values)} rows (empty or NaN); expected {what}")


def _refuse_empty_present(path: Path, header: list[str], data: np.ndarray, names: list[str], what: str) -> None:
    """:func:`refuse_empty_columns` for those of ``names`` that are in the header."""
    present = [n for n in names if n in header]
    refuse_empty_columns(path, present, data[:, [header.index(n) for n in present]], what)


def _drop_incomplete(time_s: np.ndarray, *arrays):
    keep = np.isfinite(time_s)
    return (time_s[keep],) + tuple(None if a is None else a[keep] for a in arrays)


# --------------------------------------------------------------------------- layout detection
XSENS_EXPECTED = "PacketCounter, SampleTimeFine, Acc_X, Acc_Y, Acc_Z, Gyr_X, Gyr_Y, Gyr_Z (optional Mag_*, Quat_q0..q3)"
DOT_EXPECTED = "PacketCounter, SampleTimeFine, Quat_W..Quat_Z with FreeAcc_X..Z, or Acc_X..Z and Gyr_X..Z"


def _header_index(lines: list[str]) -> int | None:
    for i, line in enumerate(lines):
        if "PacketCounter" in line or "SampleTimeFine" in line:
            return i
    return None


def detect_layout(path: Path) -> str:
    """``xsens``, ``dot`` or ``apdm`` from the file's content; refuses anything else.

    Raises
    ------
    InputError
        Naming the file, the columns found and the columns each layout expects.
    """
    if path.suffix.lower() in (".h5", ".hdf5"):
        return "apdm"
    if not path.is_file():
        raise InputError(str(path), "file", "not found")
    lines = _first_lines(path)
    idx = _header_index(lines)
    if idx is not None:
        fields = [f.strip() for f in re.split(r"[\t;,]", lines[idx])]
        has = set(fields)
        comment = any(ln.startswith("//") for ln in lines[:idx])
        if "Quat_q0" in has or comment or "\t" in lines[idx]:
            if {"Acc_X", "Gyr_X"} <= has:
                return "xsens"
        elif "SampleTimeFine" in has and ({"Quat_W", "FreeAcc_X"} <= has or {"Acc_X", "Gyr_X"} <= has
                                          or "Quat_W" in has):
            return "dot"
    found = lines[idx] if idx is not None else next((ln for ln in lines if ln.strip()), "")
    raise InputError(str(path), "columns", f"unknown layout (found: {found[:200]!r}); expected Xsens MT Manager "
                     f"({XSENS_EXPECTED}), Movella DOT ({DOT_EXPECTED}), APDM .h5 (/Sensors/<id>/Accelerometer, "
                     "Gyroscope, Time), or a column map (--columns MAP.toml)")


# --------------------------------------------------------------------------- Xsens MT Manager
def read_xsens_txt(path: Path) -> list[RawStream]:
    """One Xsens MT Manager text export (see the module docstring for the layout and units)."""
    lines = _first_lines(path)
    idx = _header_index(lines)
    if idx is None:
        raise InputError(str(path), "columns", f"no header line; expected {XSENS_EXPECTED}")
    meta = {}
    for ln in lines[:idx]:
        if ln.startswith("//") and ":" in ln:
            k, v = ln[2:].split(":", 1)
            meta[k.strip().lower()] = v.strip()
    header, data = read_table(path, idx, sniff_delimiter(lines[idx]))
    _refuse_empty_present(path, header, data, ["SampleTimeFine" if "SampleTimeFine" in header else "PacketCounter",
                                               *(f"{q}_{a}" for q in ("Acc", "Gyr") for a in XYZ)],
                          "the time, Acc_* and Gyr_* values of every sample (Xsens MT Manager)")
    stf = columns(path, header, data, ("SampleTimeFine",), "Xsens MT Manager", required=False)
    pc = columns(path, header, data, ("PacketCounter",), "Xsens MT Manager", required=False)
    acc = columns(path, header, data, tuple(f"Acc_{a}" for a in XYZ), "Xsens MT Manager")
    gyr = columns(path, header, data, tuple(f"Gyr_{a}" for a in XYZ), "Xsens MT Manager")
    mag = columns(path, header, data, tuple(f"Mag_{a}" for a in XYZ), "Xsens MT Manager", required=False)
    quat = columns(path, header, data, tuple(f"Quat_q{i}" for i in range(4)), "Xsens MT Manager", required=False)
    rate = None
    if "update rate" in meta:
        m = re.search(r"[\d.]+", meta["update rate"])
        rate = float(m.group()) if m else None
    counter = None
    if pc is not None:
        raw = pc[:, 0]
        counter = unwrap_counter(raw, counter_modulus(raw[np.isfinite(raw)]))
    if stf is not None:
        time_s = unwrap_counter(stf[:, 0], 4294967296.0) * 1e-4
    elif counter is not None and rate:
        time_s = counter / rate
    else:
        raise InputError(str(path), "SampleTimeFine", f"column missing; expected {XSENS_EXPECTED} "
                         "(or PacketCounter with a '// Update Rate:' line)")
    time_s, acc, gyr, mag, quat, counter = _drop_incomplete(time_s, acc, gyr, mag, quat, counter)
    period = 1.0 / rate if rate else median_period(path, time_s)
    median_period(path, time_s)
    dropped = dropped_from_counter(counter) if counter is not None else dropped_from_time(time_s, period)
    ids = re.findall(r"[0-9A-Fa-f]{8}", path.stem)
    sensor_id = meta.get("device id") or meta.get("deviceid") or (ids[-1] if ids else path.stem)
    return [RawStream(sensor_id=sensor_id, source=path, layout="xsens", time_s=time_s, acc=acc, gyr=gyr, mag=mag,
                      quat_wxyz=quat, period_s=period, dropped_packets=dropped,
                      aliases={sensor_id, path.stem, path.name, *ids})]


# --------------------------------------------------------------------------- Movella DOT
def read_dot_csv(path: Path) -> list[RawStream]:
    """One Movella DOT CSV export (see the module docstring for the layout and units)."""
    lines = _first_lines(path)
    idx = _header_index(lines)
    if idx is None:
        raise InputError(str(path), "columns", f"no header line; expected {DOT_EXPECTED}")
    meta = {}
    for ln in lines[:idx]:
        parts = [p.strip() for p in re.split(r"[,;\t]", ln, maxsplit=1)]
        if parts and parts[0].endswith(":"):
            meta[parts[0][:-1].strip().lower()] = parts[1] if len(parts) > 1 else ""
        elif ":" in ln:
            k, v = ln.split(":", 1)
            meta[k.strip().lower()] = v.strip(" ,")
    header, data = read_table(path, idx, ",")
    _refuse_empty_present(path, header, data, ["SampleTimeFine", *(f"{q}_{a}" for q in ("Acc", "FreeAcc", "Gyr")
                                                                   for a in XYZ), *(f"Quat_{c}" for c in "WXYZ")],
                          "the time and the Quat_*, Acc_* (or FreeAcc_*) and Gyr_* values of every sample "
                          "(Movella DOT)")
    name = "Movella DOT"
    stf = columns(path, header, data, ("SampleTimeFine",), name)[:, 0]
    pc = columns(path, header, data, ("PacketCounter",), name, required=False)
    quat = columns(path, header, data, tuple(f"Quat_{c}" for c in "WXYZ"), name, required=False)
    acc = columns(path, header, data, tuple(f"Acc_{a}" for a in XYZ), name, required=False)
    free = columns(path, header, data, tuple(f"FreeAcc_{a}" for a in XYZ), name, required=False)
    gyr = columns(path, header, data, tuple(f"Gyr_{a}" for a in XYZ), name, required=False)
    mag = columns(path, header, data, tuple(f"Mag_{a}" for a in XYZ), name, required=False)
    time_s = unwrap_counter(stf, 4294967296.0) * 1e-6
    counter = None if pc is None else unwrap_counter(pc[:, 0], counter_modulus(pc[np.isfinite(pc[:, 0]), 0]))
    time_s, quat, acc, free, gyr, mag, counter = _drop_incomplete(time_s, quat, acc, free, gyr, mag, counter)
    if acc is None:
        if free is None or quat is None:
            raise InputError(str(path), "Acc_X, Acc_Y, Acc_Z", f"column missing; expected {DOT_EXPECTED}")
        rot = quat_wxyz_to_matrix(quat)
        acc = np.einsum("nji,nj->ni", rot, free + np.array([0.0, 0.0, STANDARD_GRAVITY]))
    if gyr is None:
        if quat is None:
            raise InputError(str(path), "Gyr_X, Gyr_Y, Gyr_Z", f"column missing; expected {DOT_EXPECTED}")
        gyr = angular_velocity_from_quaternions(time_s, quat)
    else:
        gyr = np.deg2rad(gyr)
    rate = None
    if "outputrate" in meta:
        m = re.search(r"[\d.]+", meta["outputrate"])
        rate = float(m.group()) if m else None
    period = 1.0 / rate if rate else median_period(path, time_s)
    median_period(path, time_s)
    dropped = dropped_from_counter(counter) if counter is not None else dropped_from_time(time_s, period)
    tag = meta.get("devicetag", "")
    macs = re.findall(r"(?:[0-9A-Fa-f]{2}[:\-]){5}[0-9A-Fa-f]{2}", path.stem)
    parts = path.stem.split("_")
    sensor_id = macs[0] if macs else (parts[1] if len(parts) >= 2 else path.stem)
    return [RawStream(sensor_id=sensor_id, source=path, layout="dot", time_s=time_s, acc=acc, gyr=gyr, mag=mag,
                      quat_wxyz=quat, period_s=period, dropped_packets=dropped,
                      aliases={a for a in (sensor_id, tag, path.stem, path.name, *macs) if a})]


# --------------------------------------------------------------------------- APDM
def read_apdm_h5(path: Path) -> list[RawStream]:
    """Every monitor in an APDM Opal HDF5 file (see the module docstring for the layout and units)."""
    try:
        import h5py  # type: ignore[import-untyped]  # h5py ships no type information
    except ImportError:  # pragma: no cover - h5py is a dependency
        raise InputError(str(path), "file", "reading APDM .h5 files needs h5py (pip install h5py)") from None
    if not path.is_file():
        raise InputError(str(path), "file", "not found")
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(str(path), "file", f"not an HDF5 file: {exc}") from None
    streams = []
    with fh:
        if "Sensors" not in fh:
            raise InputError(str(path), "/Sensors", f"group missing; expected /Sensors/<id>/Accelerometer, "
                             f"Gyroscope, Time (found groups {sorted(fh.keys())})")
        for sid, grp in fh["Sensors"].items():
            need = [k for k in ("Accelerometer", "Gyroscope", "Time") if k not in grp]
            if need:
                raise InputError(str(path), f"/Sensors/{sid}/{need[0]}", "dataset missing; expected "
                                 "Accelerometer (m/s²), Gyroscope (rad/s), Time (µs), optional Magnetometer")
            time_s = np.asarray(grp["Time"][()], dtype=np.float64) * 1e-6
            acc = np.asarray(grp["Accelerometer"][()], dtype=float)
            gyr = np.asarray(grp["Gyroscope"][()], dtype=float)
            mag = np.asarray(grp["Magnetometer"][()], dtype=float) if "Magnetometer" in grp else None
            aliases = {sid}
            rate = None
            if "Configuration" in grp:
                attrs = grp["Configuration"].attrs
                label = attrs.get("Label 0")
                if label is not None:
                    label = label.decode() if isinstance(label, bytes) else str(label)
                    aliases.add(label.strip("\x00 "))
                if "Sample Rate" in attrs:
                    rate = float(np.asarray(attrs["Sample Rate"]).ravel()[0])
            src = f"{path}:/Sensors/{sid}"
            period = 1.0 / rate if rate else median_period(Path(src), time_s)
            median_period(Path(src), time_s)
            streams.append(RawStream(sensor_id=sid, source=path, layout="apdm", time_s=time_s, acc=acc, gyr=gyr,
                                     mag=mag, period_s=period, dropped_packets=dropped_from_time(time_s, period),
                                     aliases=aliases))
    return streams
