"""``ckf-pin import-imu``: vendor IMU exports to a trial directory.

Reads the exports (:mod:`ckf_pin.imu_readers`, :mod:`ckf_pin.imu_columns`), picks the three
sensors named by the sensor-to-segment map, resamples them onto one common grid covering their
overlap (:mod:`ckf_pin.resample`: linear for acc/gyr/mag, SLERP for quaternions), and writes the
trial plus an ``import_report.toml`` with the dropped packets and gaps of each sensor. Files are
written to temporary names and renamed into place.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .conventions import SENSORS
from .errors import InputError
from .imu_columns import read_column_map, read_columns_file
from .imu_readers import RawStream, detect_layout, read_apdm_h5, read_dot_csv, read_xsens_txt
from .resample import GapSummary, gap_mask, overlap_grid, resample_linear, resample_slerp
from .safeio import atomic_directory, check_output, write_text_atomic
from .tomlfile import read_toml, refuse_unknown_keys
from .trial import SensorRecording, Trial, _toml_value, write_trial

LAYOUTS = ("auto", "xsens", "dot", "apdm", "columns")
DEFAULT_MAX_GAP_S = 0.1
READERS = {"xsens": read_xsens_txt, "dot": read_dot_csv, "apdm": read_apdm_h5}
INPUT_SUFFIXES = (".txt", ".csv", ".tsv", ".h5", ".hdf5")


@dataclass
class SensorImport:
    """What happened to one sensor on import (one table of ``import_report.toml``)."""

    segment: str
    sensor_id: str
    file: str
    layout: str
    source_rate_hz: float
    source_samples: int
    first_time_s: float
    last_time_s: float
    dropped_packets: int
    gaps: GapSummary


@dataclass
class ImportReport:
    """Summary of an import: the grid and each sensor's packets and gaps."""

    rate_hz: float
    start_time_s: float
    n_samples: int
    max_gap_s: float
    sensors: list[SensorImport] = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable summary, one line per sensor."""
        out = [f"common grid: {self.n_samples} samples at {self.rate_hz:g} Hz "
               f"({self.n_samples / self.rate_hz:.2f} s of overlap, from t = {self.start_time_s:.6f} s "
               "on the recording clock)"]
        for s in self.sensors:
            g = s.gaps
            out.append(f"  {s.segment:<11} {s.sensor_id} ({s.layout}, {Path(s.file).name}): "
                       f"{s.source_samples} samples at {s.source_rate_hz:g} Hz, {s.dropped_packets} dropped "
                       f"packets, {g.n_gaps} gaps ({g.interpolated_gaps} interpolated <= {self.max_gap_s:g} s, "
                       f"{g.long_gaps} longer left NaN: {g.nan_samples} samples)")
        return out

    def toml(self) -> str:
        """The report as TOML text."""
        lines = ["# written by ckf-pin import-imu", f"rate_hz = {_toml_value(float(self.rate_hz))}",
                 f"start_time_s = {_toml_value(float(self.start_time_s))}", f"n_samples = {self.n_samples}",
                 f"max_gap_s = {_toml_value(float(self.max_gap_s))}"]
        for s in self.sensors:
            g = s.gaps
            lines += ["", f"[sensors.{s.segment}]"]
            for k, v in (("sensor_id", s.sensor_id), ("file", s.file), ("layout", s.layout),
                         ("source_rate_hz", float(s.source_rate_hz)), ("source_samples", s.source_samples),
                         ("first_time_s", float(s.first_time_s)), ("last_time_s", float(s.last_time_s)),
                         ("dropped_packets", s.dropped_packets), ("gaps", g.n_gaps),
                         ("interpolated_gaps", g.interpolated_gaps), ("interpolated_samples", g.interpolated_samples),
                         ("long_gaps", g.long_gaps), ("nan_samples", g.nan_samples),
                         ("longest_gap_s", float(g.longest_gap_s))):
                lines.append(f"{k} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the map
def parse_map(text: str) -> dict[str, str]:
    """The sensor-to-segment map from ``pelvis=ID,left_shank=ID,right_shank=ID`` or a TOML file.

    The TOML file has the keys ``pelvis``, ``left_shank``, ``right_shank`` (top level or in a
    ``[map]`` table). A value is a sensor ID (or an input file's name).

    Raises
    ------
    InputError
        Naming the segment that is missing, unknown, given twice, or shares its ID with another.
    """
    source = "--map"
    if text.endswith(".toml") or (os.path.sep in text and Path(text).is_file()):
        source = text
        raw = read_toml(text, "map file not found")
        if "map" in raw:
            refuse_unknown_keys(text, raw, {"map"}, noun="key (the segments go in [map])")
            raw = raw["map"]
        if not isinstance(raw, dict):
            raise InputError(text, "map", f"expected a table [map], got {raw!r}")
        refuse_unknown_keys(text, raw, SENSORS, noun="segment")
        mapping = {}
        for k, v in raw.items():
            if isinstance(v, bool) or not isinstance(v, (str, int)):
                raise InputError(text, k, f"expected a sensor ID string, got {v!r}")
            if not str(v).strip():
                raise InputError(text, k, "empty sensor ID")
            mapping[k] = str(v)
    else:
        mapping = {}
        for item in filter(None, (p.strip() for p in text.split(","))):
            if "=" not in item:
                raise InputError(source, item, "expected segment=ID (e.g. pelvis=00B4A1B2)")
            seg, sid = (s.strip() for s in item.split("=", 1))
            if seg not in SENSORS:
                raise InputError(source, seg, f"unknown segment; expected {', '.join(SENSORS)}")
            if seg in mapping:
                raise InputError(source, seg, "given twice")
            if not sid:
                raise InputError(source, seg, "empty sensor ID")
            mapping[seg] = sid
    for seg in SENSORS:
        if seg not in mapping:
            raise InputError(source, seg, f"missing; the map needs {', '.join(SENSORS)}")
    seen: dict[str, str] = {}
    for seg in SENSORS:
        sid = mapping[seg]
        if sid in seen:
            raise InputError(source, seg, f"duplicate sensor ID {sid!r}: also mapped to {seen[sid]}")
        seen[sid] = seg
    return mapping


def input_files(inputs: list[str | Path]) -> list[Path]:
    """The files named, with directories expanded to their IMU-looking files (sorted)."""
    files = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in INPUT_SUFFIXES
                            and not f.name.startswith("."))
        elif p.is_file():
            files.append(p)
        else:
            raise InputError(str(p), "file", "input not found")
    if not files:
        raise InputError(", ".join(map(str, inputs)), "inputs", "no IMU files found")
    return files


def read_inputs(files: list[Path], layout: str = "auto", column_map: str | Path | None = None,
                wanted_ids: list[str] | None = None) -> list[RawStream]:
    """Every sensor stream in the input files."""
    if layout not in LAYOUTS:
        raise InputError("--layout", layout, f"expected one of {', '.join(LAYOUTS)}")
    spec = read_column_map(column_map) if column_map is not None else None
    if layout == "columns" and spec is None:
        raise InputError("--layout", "columns", "needs --columns MAP.toml")
    streams = []
    for f in files:
        if spec is not None:
            streams += read_columns_file(f, spec, wanted_ids)
        else:
            streams += READERS[detect_layout(f) if layout == "auto" else layout](f)
    return streams


def resolve_map(mapping: dict[str, str], streams: list[RawStream]) -> dict[str, RawStream]:
    """The stream of each segment.

    An ID matches a stream whose ID or alias equals it, else a single-sensor file whose name
    contains it.

    Raises
    ------
    InputError
        ``--map``/segment named: ID not found (the IDs found are listed), ambiguous, or the same
        single-sensor file mapped to two segments.
    """
    found = sorted({s.sensor_id for s in streams})
    per_file: dict[Path, int] = {}
    for s in streams:
        per_file[s.source] = per_file.get(s.source, 0) + 1
    chosen: dict[str, RawStream] = {}
    for seg in SENSORS:
        sid = mapping[seg]
        hits = [s for s in streams if sid == s.sensor_id] or [s for s in streams if sid in s.aliases]
        if not hits:
            hits = [s for s in streams if per_file[s.source] == 1 and sid.lower() in s.source.name.lower()]
        if not hits:
            raise InputError("--map", seg, f"sensor ID {sid!r} not found in the inputs; found IDs {found}")
        if len(hits) > 1:
            raise InputError("--map", seg, f"sensor ID {sid!r} is ambiguous: matches "
                             f"{[f'{h.sensor_id} ({h.source.name})' for h in hits]}")
        chosen[seg] = hits[0]
    for i, a in enumerate(SENSORS):
        for b in SENSORS[i + 1:]:
            if chosen[a] is chosen[b] or (chosen[a].source == chosen[b].source and per_file[chosen[a].source] == 1):
                raise InputError("--map", b, f"the same file {chosen[b].source} is also mapped to {a}; "
                                 "each segment needs its own sensor")
    return chosen


# --------------------------------------------------------------------------- import
MIN_IMU_RATE_HZ, MAX_IMU_RATE_HZ = 10.0, 10000.0
"""Sampling rates of IMU recordings accepted for gait, Hz (outside: a wrong time unit, most likely)."""


def build_trial(chosen: dict[str, RawStream], rate_hz: float | None = None,
                max_gap_s: float = DEFAULT_MAX_GAP_S, name: str = "", movement: str = "") -> tuple[Trial, ImportReport]:
    """Resample the three streams onto their common grid.

    Parameters
    ----------
    chosen : dict
        ``{segment: RawStream}`` for pelvis, left_shank, right_shank.
    rate_hz : float, optional
        Grid rate, Hz. Default: the lowest of the sensors' nominal rates.
    max_gap_s : float
        Gaps (missing duration) up to this long are interpolated; longer ones are left NaN, s.

    Returns
    -------
    trial : Trial
        ``time_s`` starts at 0 at the beginning of the overlap.
    report : ImportReport
    """
    if max_gap_s < 0:
        raise InputError("--max-gap-s", str(max_gap_s), "expected a duration >= 0 (s)")
    for s in chosen.values():
        source_hz = 1.0 / s.period_s
        if not MIN_IMU_RATE_HZ <= source_hz <= MAX_IMU_RATE_HZ:
            raise InputError(str(s.source), "time", f"sensor {s.sensor_id} is sampled at {source_hz:.4g} Hz (median "
                             f"step {s.period_s:.4g} s); expected {MIN_IMU_RATE_HZ:g} to {MAX_IMU_RATE_HZ:g} Hz for "
                             "gait: is the time column's unit right (s, ms, us)?")
    if rate_hz is None:
        rate_hz = min(round(1.0 / s.period_s, 6) for s in chosen.values())
    if not rate_hz > 0:
        raise InputError("--rate", str(rate_hz), "expected a positive rate (Hz)")
    if not MIN_IMU_RATE_HZ <= rate_hz <= MAX_IMU_RATE_HZ:
        raise InputError("command line", "--rate", f"{rate_hz:g} Hz; expected {MIN_IMU_RATE_HZ:g} to "
                         f"{MAX_IMU_RATE_HZ:g} Hz")
    grid = overlap_grid([s.time_s[0] for s in chosen.values()], [s.time_s[-1] for s in chosen.values()], rate_hz)
    if len(grid) < 2:
        spans = {seg: (round(float(s.time_s[0]), 3), round(float(s.time_s[-1]), 3)) for seg, s in chosen.items()}
        raise InputError("--map", ", ".join(SENSORS), f"the sensors' recordings do not overlap in time: {spans} s")
    report = ImportReport(rate_hz=float(rate_hz), start_time_s=float(grid[0]), n_samples=len(grid),
                          max_gap_s=float(max_gap_s))
    sensors = {}
    for seg in SENSORS:
        s = chosen[seg]
        nan, gaps = gap_mask(s.time_s, grid, s.period_s, max_gap_s)

        def lin(values, nan=nan, s=s):
            out = resample_linear(s.time_s, values, grid)
            out[nan] = np.nan
            return out

        quat = None
        if s.quat_wxyz is not None:
            quat = resample_slerp(s.time_s, s.quat_wxyz, grid)
            quat[nan] = np.nan
        rec = SensorRecording(acc=lin(s.acc), gyr=lin(s.gyr), mag=None if s.mag is None else lin(s.mag),
                              quat_wxyz=quat)
        sensors[seg] = rec
        # the NaN rows as written (gaps, NaN in the source, a grid past its span), not just the long gaps'
        written = [a for a in (rec.acc, rec.gyr, rec.mag, rec.quat_wxyz) if a is not None]
        gaps.nan_samples = int(np.sum(~np.all(np.isfinite(np.hstack(written)), axis=1)))
        report.sensors.append(SensorImport(
            segment=seg, sensor_id=s.sensor_id, file=str(s.source), layout=s.layout,
            source_rate_hz=round(1.0 / s.period_s, 6), source_samples=len(s.time_s),
            first_time_s=float(s.time_s[0]), last_time_s=float(s.time_s[-1]),
            dropped_packets=s.dropped_packets, gaps=gaps))
    trial = Trial(time_s=grid - grid[0], sampling_rate_hz=float(rate_hz), sensors=sensors, name=name,
                  movement=movement)
    return trial, report


IMPORT_FILES = ["trial.toml", "pelvis.csv", "left_shank.csv", "right_shank.csv", "import_report.toml"]
"""The files an import writes into its trial directory."""


def write_import(directory: str | Path, trial: Trial, report: ImportReport, force: bool = False) -> Path:
    """Write the trial and ``import_report.toml`` through :func:`ckf_pin.safeio.atomic_directory`.

    Raises
    ------
    InputError
        When ``directory`` already holds a trial (or other files) and ``force`` is False.
    """
    directory = Path(directory)
    with atomic_directory(directory, force=force) as staging:
        write_trial(staging, trial)
        write_text_atomic(staging / "import_report.toml", report.toml())
    return directory


def import_imu(inputs: list[str | Path], mapping: str | dict[str, str], output: str | Path, layout: str = "auto",
               column_map: str | Path | None = None, rate_hz: float | None = None,
               max_gap_s: float = DEFAULT_MAX_GAP_S, movement: str = "", force: bool = False) -> ImportReport:
    """Import vendor exports into a trial directory (the whole ``ckf-pin import-imu``).

    Parameters
    ----------
    inputs : list of path
        Export files or directories of them.
    mapping : str or dict
        ``pelvis=ID,left_shank=ID,right_shank=ID``, a map TOML path, or a parsed dict.
    output : path
        Trial directory to write.
    layout : str
        ``auto`` (detected per file), ``xsens``, ``dot``, ``apdm`` or ``columns``.
    column_map : path, optional
        Column-map TOML for generic CSV/TSV files.
    rate_hz, max_gap_s : float
        See :func:`build_trial`.

    Returns
    -------
    ImportReport
    """
    mapping_source = mapping if isinstance(mapping, str) and Path(mapping).is_file() else None
    mapping = parse_map(mapping) if isinstance(mapping, str) else parse_map(
        ",".join(f"{k}={v}" for k, v in mapping.items()))
    output = Path(output)
    if output.exists() and not output.is_dir():
        raise InputError(str(output), "--output", "exists and is not a directory")
    if output.is_dir() and any(output.iterdir()) and not force:
        raise InputError(str(output), "--output", "already exists and is not empty; pass --force to overwrite")
    files = input_files(inputs)
    sources = [*files, *([column_map] if column_map else []), *([mapping_source] if mapping_source else [])]
    for name in IMPORT_FILES:
        check_output(output / name, sources, force=True)
    streams = read_inputs(files, layout, column_map, wanted_ids=list(mapping.values()))
    chosen = resolve_map(mapping, streams)
    trial, report = build_trial(chosen, rate_hz, max_gap_s, name=output.name, movement=movement)
    write_import(output, trial, report, force=force)
    return report
