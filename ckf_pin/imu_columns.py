"""Generic CSV/TSV IMU exports described by a column-map TOML.

Example (``examples/isen/isen_columns.toml`` is a real one)::

    delimiter = ","            # ",", ";", "\\t" or " " (any whitespace); default: sniffed
    decimal = "."              # "," for a decimal comma (then the delimiter is ";" or "\\t")
    header_line = 1            # 1-based line of the column names (lines before it are skipped)
    ids = ["A1", "B2"]         # sensors in this file; "{id}" in column names is replaced by each
    rate_hz = 100.0            # optional nominal rate (default: the median time step)

    [time]
    column = "time"            # "name#k" picks the k-th column of that name (1-based)
    unit = "ms"                # s, ms, us (= µs), ns, or ticks with scale = seconds per tick
    wrap = 4294967296          # optional: the raw counter wraps at this value

    [counter]                  # optional packet counter, for the dropped-packet count
    column = "packet"
    wrap = 65536

    [acc]
    columns = ["{id}_ax", "{id}_ay", "-{id}_az"]   # a leading "-" negates the column
    unit = "g"                 # m/s^2 (m/s2, m/s²), g, mg
    [gyr]
    columns = ["{id}_gx", "{id}_gy", "{id}_gz"]
    unit = "deg/s"             # rad/s, deg/s (dps), mrad/s
    [mag]                      # optional, any unit
    columns = ["{id}_mx", "{id}_my", "{id}_mz"]
    [quat]                     # optional
    columns = ["{id}_qx", "{id}_qy", "{id}_qz", "{id}_qw"]
    order = "xyzw"             # or "wxyz"
    frame = "sensor-to-world"  # or "world-to-sensor" (conjugated on import)

Without ``ids`` the file holds one sensor, named by the file's stem (or by the ``--map`` IDs when
the column names contain ``{id}``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .errors import InputError
from .imu_readers import (
    RawStream,
    dropped_from_counter,
    dropped_from_time,
    median_period,
    read_table,
    refuse_empty_columns,
    sniff_delimiter,
    unwrap_counter,
)
from .tomlfile import as_integer, as_list, as_number, as_string, read_toml, refuse_repeats, refuse_unknown_keys

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9}
ACC_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "g": 9.80665, "mg": 9.80665e-3}
GYR_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180.0, "dps": np.pi / 180.0, "°/s": np.pi / 180.0, "mrad/s": 1e-3}
TOP_KEYS = {"layout", "delimiter", "decimal", "header_line", "ids", "rate_hz", "time", "counter", "acc", "gyr",
            "mag", "quat"}
TABLE_KEYS = {"time": {"column", "unit", "scale", "wrap"}, "counter": {"column", "wrap"},
              "acc": {"columns", "unit"}, "gyr": {"columns", "unit"}, "mag": {"columns", "unit"},
              "quat": {"columns", "order", "frame"}}


def read_column_map(path: str | Path) -> dict:
    """Parse and check a column-map TOML.

    Raises
    ------
    InputError
        Naming the key that is unknown, missing or of the wrong kind.
    """
    path = Path(path)
    spec = read_toml(path, "column map not found")
    refuse_unknown_keys(path, spec, TOP_KEYS)
    for table, keys in TABLE_KEYS.items():
        if table in spec:
            if not isinstance(spec[table], dict):
                raise InputError(str(path), table, "expected a table")
            refuse_unknown_keys(path, spec[table], keys, prefix=f"{table}.")
    for table in ("time", "acc", "gyr"):
        if table not in spec:
            raise InputError(str(path), table, "missing; a column map needs [time], [acc] and [gyr]")
    for table, n in (("acc", 3), ("gyr", 3), ("mag", 3), ("quat", 4)):
        if table in spec:
            cols = spec[table].get("columns")
            if not isinstance(cols, list) or len(cols) != n or not all(isinstance(c, str) for c in cols):
                raise InputError(str(path), f"{table}.columns", f"expected a list of {n} column names")
    units = (("time", TIME_UNITS | {"ticks": None}), ("acc", ACC_UNITS), ("gyr", GYR_UNITS))
    for table, allowed in units:
        unit = spec[table].get("unit", "s" if table == "time" else None)
        if not isinstance(unit, str) or unit not in allowed:
            raise InputError(str(path), f"{table}.unit", f"got {unit!r}; expected one of {sorted(allowed)}")
    if spec["time"].get("unit") == "ticks" and "scale" not in spec["time"]:
        raise InputError(str(path), "time.scale", "expected seconds per tick with unit = \"ticks\"")
    if "quat" in spec:
        if spec["quat"].get("order", "wxyz") not in ("wxyz", "xyzw"):
            raise InputError(str(path), "quat.order", "expected \"wxyz\" or \"xyzw\"")
        if spec["quat"].get("frame", "sensor-to-world") not in ("sensor-to-world", "world-to-sensor"):
            raise InputError(str(path), "quat.frame", "expected \"sensor-to-world\" or \"world-to-sensor\"")
    if spec.get("decimal", ".") not in (".", ","):
        raise InputError(str(path), "decimal", "expected \".\" or \",\"")
    _check_column_map_types(path, spec)
    spec["_path"] = path
    return spec


RATE_TOLERANCE = 0.05
"""A column map's ``rate_hz`` may differ from the time column's median step by this fraction."""


def _check_column_map_types(path: Path, spec: dict) -> None:
    """Types of the scalar keys (booleans are not numbers; a wrong type is refused, not guessed)."""
    if "layout" in spec:
        as_string(path, "layout", spec["layout"], ["columns"])
    if "delimiter" in spec:
        as_string(path, "delimiter", spec["delimiter"], [",", ";", "\t", " "])
    if "header_line" in spec:
        as_integer(path, "header_line", spec["header_line"], minimum=1)
    if "ids" in spec:
        ids = as_list(path, "ids", spec["ids"])
        for i, v in enumerate(ids):
            as_string(path, f"ids[{i}]", v)
        refuse_repeats(path, "ids", ids)
    if "rate_hz" in spec:
        as_number(path, "rate_hz", spec["rate_hz"], positive=True, unit="Hz")
    for table in ("time", "counter"):
        if table in spec:
            if "column" not in spec[table]:
                raise InputError(str(path), f"{table}.column", "missing; expected the column's name")
            as_string(path, f"{table}.column", spec[table]["column"])
            if "wrap" in spec[table]:
                as_number(path, f"{table}.wrap", spec[table]["wrap"], positive=True)
    if "scale" in spec["time"]:
        as_number(path, "time.scale", spec["time"]["scale"], positive=True, unit="s per tick")


def _column_index(header: list[str], spec: str) -> tuple[int | None, float]:
    """Index and sign of a column spec ``[-]name[#k]``; None when absent."""
    sign = -1.0 if spec.startswith("-") else 1.0
    name = spec[1:] if spec.startswith("-") else spec
    k = 1
    m = re.fullmatch(r"(.*)#(\d+)", name)
    if m and name not in header:
        name, k = m.group(1), int(m.group(2))
    hits = [i for i, h in enumerate(header) if h == name]
    return (hits[k - 1] if len(hits) >= k else None), sign


def _pick(path: Path, header: list[str], data: np.ndarray, specs: list[str], sensor_id: str,
          what: str) -> np.ndarray | None:
    """The columns for one sensor, or None when any is missing."""
    out = []
    for s in specs:
        idx, sign = _column_index(header, s.replace("{id}", sensor_id))
        if idx is None:
            return None
        out.append(sign * data[:, idx])
    return np.column_stack(out)


def _refuse_empty(path: Path, header: list[str], spec: dict, sensor_id: str, t_raw: np.ndarray,
                  acc_raw: np.ndarray, gyr_raw: np.ndarray, kept: int) -> None:
    """Refuse a sensor left with fewer than two complete rows, naming the columns without numbers.

    Raises
    ------
    InputError
        Naming the time, acc or gyr column(s) that hold no number at all, or else the columns
        whose numbers never share a row.
    """
    specs = [spec["time"]["column"], *spec["acc"]["columns"], *spec["gyr"]["columns"]]
    names = [header[i] for i in (_column_index(header, n.replace("{id}", sensor_id))[0] for n in specs)
             if i is not None]
    values = np.column_stack([t_raw, acc_raw, gyr_raw])
    mp = spec["_path"]
    refuse_empty_columns(path, names, values, f"the time, acc and gyr values of sensor {sensor_id} (column map {mp})")
    raise InputError(str(path), ", ".join(names), f"only {kept} of the {len(values)} rows have a number in every "
                     f"one of these columns; expected at least two complete samples of sensor {sensor_id} "
                     f"(column map {mp})")


def read_columns_file(path: Path, spec: dict, wanted_ids: list[str] | None = None) -> list[RawStream]:
    """The sensors of one file described by a column map (from :func:`read_column_map`).

    Parameters
    ----------
    path : Path
    spec : dict
    wanted_ids : list of str, optional
        The IDs asked for by the mapping; used when the map has ``{id}`` columns but no ``ids``.

    Raises
    ------
    InputError
        Naming the file and the expected columns when a listed sensor's columns are missing.
    """
    if not path.is_file():
        raise InputError(str(path), "file", "not found")
    header_index = int(spec.get("header_line", 1)) - 1
    with path.open(encoding="utf-8-sig", errors="replace") as fh:
        lines = [fh.readline() for _ in range(header_index + 1)]
    if len(lines) <= header_index or not lines[header_index].strip():
        raise InputError(str(path), f"line {header_index + 1}", "no header line there (column map header_line)")
    delimiter = spec.get("delimiter") or sniff_delimiter(lines[header_index])
    header, data = read_table(path, header_index, delimiter, spec.get("decimal", "."))
    templated = any("{id}" in c for t in ("time", "acc", "gyr", "mag", "quat") if t in spec
                    for c in spec[t].get("columns", [spec[t].get("column", "")]))
    if "ids" in spec:
        ids, explicit = [str(i) for i in spec["ids"]], True
    elif templated:
        ids, explicit = list(wanted_ids or []), False
    else:
        ids, explicit = [path.stem], True
    mp = spec["_path"]
    t_idx, _ = _column_index(header, spec["time"]["column"])
    if t_idx is None:
        raise InputError(str(path), spec["time"]["column"], f"time column missing (column map {mp}); "
                         f"found columns {header[:12]}{' ...' if len(header) > 12 else ''}")
    t_raw = data[:, t_idx]
    unit = spec["time"].get("unit", "s")
    scale = float(spec["time"]["scale"]) if unit == "ticks" else TIME_UNITS[unit]
    counter_raw = None
    if "counter" in spec:
        c_idx, _ = _column_index(header, spec["counter"]["column"])
        if c_idx is None:
            raise InputError(str(path), spec["counter"]["column"], f"counter column missing (column map {mp})")
        counter_raw = data[:, c_idx]
    streams = []
    for sid in ids:
        picked = {}
        for table in ("acc", "gyr", "mag", "quat"):
            if table in spec:
                picked[table] = _pick(path, header, data, spec[table]["columns"], sid, table)
                if picked[table] is None:
                    present = [c for c in spec[table]["columns"]
                               if _column_index(header, c.replace("{id}", sid))[0] is not None]
                    if present:  # some of this sensor's columns are here, others not
                        expected = [c.replace("{id}", sid) for c in spec[table]["columns"]]
                        raise InputError(str(path), f"{table} columns of sensor {sid}",
                                         f"incomplete; expected columns {expected} (column map {mp})")
                    break
        else:
            acc_raw, gyr_raw = picked["acc"], picked["gyr"]
            mag_raw, quat_raw = picked.get("mag"), picked.get("quat")
            assert acc_raw is not None and gyr_raw is not None  # the loop breaks on a missing table
            keep = np.isfinite(t_raw) & np.all(np.isfinite(acc_raw), axis=1) & np.all(np.isfinite(gyr_raw), axis=1)
            if keep.sum() < 2:
                _refuse_empty(path, header, spec, sid, t_raw, acc_raw, gyr_raw, int(keep.sum()))
            t = unwrap_counter(t_raw[keep], spec["time"].get("wrap")) * scale
            acc = acc_raw[keep] * ACC_UNITS[spec["acc"]["unit"]]
            gyr = gyr_raw[keep] * GYR_UNITS[spec["gyr"]["unit"]]
            mag = mag_raw[keep] if mag_raw is not None else None
            quat = quat_raw[keep] if quat_raw is not None else None
            if quat is not None:
                if spec["quat"].get("order", "wxyz") == "xyzw":
                    quat = quat[:, [3, 0, 1, 2]]
                if spec["quat"].get("frame", "sensor-to-world") == "world-to-sensor":
                    quat = quat * np.array([1.0, -1.0, -1.0, -1.0])
            measured = median_period(path, t)
            period = 1.0 / float(spec["rate_hz"]) if "rate_hz" in spec else measured
            if abs(measured / period - 1.0) > RATE_TOLERANCE:
                raise InputError(str(spec.get("_path", "column map")), "rate_hz",
                                 f"{1.0 / period:g} Hz, but the time column of {path} steps by {measured * 1e3:.4g} ms "
                                 f"({1.0 / measured:.4g} Hz, median); expected the file's own rate (or leave rate_hz "
                                 "out)")
            if counter_raw is not None:
                dropped = dropped_from_counter(unwrap_counter(counter_raw[keep], spec["counter"].get("wrap")))
            else:
                dropped = dropped_from_time(t, period)
            streams.append(RawStream(sensor_id=sid, source=path, layout="columns", time_s=t, acc=acc, gyr=gyr,
                                     mag=mag, quat_wxyz=quat, period_s=period, dropped_packets=dropped,
                                     aliases={sid}))
    if explicit and not streams:
        like = [c.replace("{id}", ids[0]) for t in ("acc", "gyr") for c in spec[t]["columns"]]
        raise InputError(str(path), "columns", f"none of the sensors {ids} found; expected columns like "
                         f"{like} (column map {mp}); found columns "
                         f"{header[:12]}{' ...' if len(header) > 12 else ''}")
    return streams
