"""Input handling found wanting by an audit: each test failed before its fix.

* import-imu of microsecond-stamped files: the grid's last time past the sources' last time (NaN
  row), and a report that counted only the long gaps' NaN;
* trial tables: double-quoted header names, CR-only line endings, Parquet bytes in a ``.csv``;
* a BVH file that starts with a UTF-8 byte-order mark;
* an IMU column with no number at all, named.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
from ckf_pin.calibration import dimensions_from_inputs, urdf_string
from ckf_pin.examples import example_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.cli import main
from ckf_pin.imu_import import build_trial, import_imu
from ckf_pin.imu_readers import RawStream
from ckf_pin.mocap_formats import read_bvh
from ckf_pin.movements import synthesize
from ckf_pin.resample import overlap_grid
from ckf_pin.tableio import iter_table, read_header, read_table, write_table
from ckf_pin.trial import read_trial

TESTS = Path(__file__).parent
BOM = b"\xef\xbb\xbf"
US_COLUMNS = ('[time]\ncolumn="t"\nunit="us"\n[acc]\ncolumns=["ax","ay","az"]\nunit="m/s^2"\n'
              '[gyr]\ncolumns=["gx","gy","gz"]\nunit="rad/s"\n')
US_MAP = "pelvis=P,left_shank=L,right_shank=R"


def _test_module(name: str):
    spec = importlib.util.spec_from_file_location(f"audit_{name}", TESTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_us_csvs(d: Path, rate_hz: float, n: int = 1000, seed: int = 0) -> None:
    """P.csv, L.csv, R.csv: ``t`` in µs from 12.345 s, regular at ``rate_hz``, and the column map c.toml."""
    rng = np.random.default_rng(seed)
    t = (12.345 + np.arange(n) / rate_hz) * 1e6
    for name in "PLR":
        acc = rng.normal(size=(n, 3)) + [0.0, 0.0, 9.81]
        gyr = rng.normal(scale=0.5, size=(n, 3))
        rows = np.column_stack([t, acc, gyr])
        text = "t,ax,ay,az,gx,gy,gz\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows)
        (d / f"{name}.csv").write_text(text)
    (d / "c.toml").write_text(US_COLUMNS)


# --------------------------------------------------------------------------- 1. the grid's end, the NaN count
@pytest.mark.parametrize("rate_hz", [60.0, 100.0, 120.0, 400.0, 1000.0])
def test_import_of_microsecond_stamps_has_no_nan_last_row(tmp_path, rate_hz):
    _write_us_csvs(tmp_path, rate_hz)
    files = [tmp_path / f"{n}.csv" for n in "PLR"]
    report = import_imu(files, US_MAP, tmp_path / "ust", column_map=tmp_path / "c.toml")
    assert report.n_samples == 1000
    assert all(s.gaps.nan_samples == 0 for s in report.sensors)
    for seg in ("pelvis", "left_shank", "right_shank"):
        header, data = read_table(tmp_path / "ust" / f"{seg}.csv")
        assert np.isfinite(data).all(), f"{seg}: NaN rows {np.flatnonzero(~np.isfinite(data).all(axis=1))}"
    read_trial(tmp_path / "ust")  # `ckf-pin run` reads it: no "samples of NaN at the end"


def test_overlap_grid_never_passes_the_overlap():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        rate = float(rng.choice([60.0, 100.0, 120.0, 128.0, 400.0, 1000.0, 37.0]))
        t0 = float(rng.uniform(0, 2e9)) if rng.random() < 0.5 else float(rng.uniform(0, 100))
        n = int(rng.integers(2, 5000))
        ends = [t0 + (n - 1) / rate, (t0 * 1e6 + (n - 1) / rate * 1e6) * 1e-6]
        grid = overlap_grid([t0, t0], ends, rate)
        assert grid[0] >= t0 and grid[-1] <= min(ends)
        assert len(grid) >= n - 1 and np.all(np.diff(grid) > 0)


def _stream(sid: str, n: int = 300, rate: float = 100.0, seed: int = 0) -> RawStream:
    rng = np.random.default_rng(seed)
    return RawStream(sensor_id=sid, source=Path(f"{sid}.csv"), layout="columns", time_s=np.arange(n) / rate,
                     acc=rng.normal(size=(n, 3)) + [0.0, 0.0, 9.81], gyr=rng.normal(size=(n, 3)) * 0.5,
                     period_s=1.0 / rate)


def test_report_counts_every_nan_row_of_the_import():
    """NaN values in the source (no time gap) give NaN grid rows; the report counts them."""
    chosen = {"pelvis": _stream("P"), "left_shank": _stream("L", seed=1), "right_shank": _stream("R", seed=2)}
    chosen["left_shank"].acc[[50, 51, 200], 1] = np.nan
    trial, report = build_trial(chosen)
    for s in report.sensors:
        rec = trial.sensors[s.segment]
        nan_rows = int(np.sum(~np.all(np.isfinite(np.hstack([rec.acc, rec.gyr])), axis=1)))
        assert s.gaps.nan_samples == nan_rows
    assert report.sensors[1].gaps.nan_samples == 3 and report.sensors[1].gaps.n_gaps == 0


# --------------------------------------------------------------------------- 2. quoted header names
def _quote_header(path: Path) -> None:
    lines = path.read_bytes().split(b"\n", 1)
    names = lines[0].rstrip(b"\r").split(b",")
    path.write_bytes(b",".join(b'"' + n + b'"' for n in names) + b"\n" + lines[1])


def test_quoted_header_names_read_as_the_unquoted_file(tmp_path):
    src = example_path("treadmill_walk")
    trial_dir = tmp_path / "quoted"
    shutil.copytree(src, trial_dir)
    for name in ("pelvis.csv", "left_shank.csv", "right_shank.csv", "distances.csv", "reference.csv"):
        _quote_header(trial_dir / name)
        assert (trial_dir / name).read_text().startswith('"')
        plain, quoted = read_table(src / name), read_table(trial_dir / name)
        assert quoted[0] == plain[0] and np.array_equal(quoted[1], plain[1], equal_nan=True)
        assert read_header(trial_dir / name) == plain[0]
        chunks = list(iter_table(trial_dir / name, chunk_rows=100))
        assert chunks[0][0] == plain[0]
        assert np.array_equal(np.concatenate([c[1] for c in chunks]), plain[1], equal_nan=True)
    want, got = read_trial(src), read_trial(trial_dir)
    for seg, rec in want.sensors.items():
        for attr in ("acc", "gyr", "mag", "quat_wxyz"):
            assert np.array_equal(getattr(got.sensors[seg], attr), getattr(rec, attr), equal_nan=True)
    assert np.array_equal(got.distances_m, want.distances_m, equal_nan=True)
    assert want.reference is not None and got.reference is not None
    assert np.array_equal(got.reference.points_world, want.reference.points_world, equal_nan=True)


def test_quoted_names_with_spaces_and_doubled_quotes(tmp_path):
    (tmp_path / "t.csv").write_text(' "time_s" ,"a ""b""",c\n0,1,2\n0.01,3,4\n')
    header, data = read_table(tmp_path / "t.csv")
    assert header == ["time_s", 'a "b"', "c"]
    assert np.array_equal(data, [[0, 1, 2], [0.01, 3, 4]])


# --------------------------------------------------------------------------- 3. CR-only line endings
def test_cr_only_line_endings_are_refused_clearly(tmp_path):
    rng = np.random.default_rng(1)
    write_table(tmp_path / "lf.csv", {"time_s": np.arange(400) / 100.0, "a": np.round(rng.normal(size=400), 2)})
    (tmp_path / "t.csv").write_bytes((tmp_path / "lf.csv").read_bytes().replace(b"\n", b"\r"))
    pattern = r"t\.csv: line endings: lines end with CR alone .*expected LF or CRLF"
    for read in (read_table, read_header, lambda p: list(iter_table(p))):
        with pytest.raises(InputError, match=pattern):
            read(tmp_path / "t.csv")
    crlf = tmp_path / "crlf.csv"  # CRLF is still read, the same as LF
    crlf.write_bytes((tmp_path / "lf.csv").read_bytes().replace(b"\n", b"\r\n"))
    assert np.array_equal(read_table(crlf)[1], read_table(tmp_path / "lf.csv")[1])


def test_cr_only_trial_file_names_the_line_endings(tmp_path):
    trial_dir = tmp_path / "cr"
    shutil.copytree(example_path("treadmill_walk"), trial_dir)
    path = trial_dir / "distances.csv"
    path.write_bytes(path.read_bytes().replace(b"\r\n", b"\n").replace(b"\n", b"\r"))
    with pytest.raises(InputError, match=r"distances\.csv: line endings: .*CR alone"):
        read_trial(trial_dir)


# --------------------------------------------------------------------------- 4. binary data in a .csv
def test_parquet_bytes_in_a_csv_name_are_refused(tmp_path):
    columns = {"time_s": np.arange(50) / 100.0, "acc_x": np.linspace(0, 1, 50)}
    write_table(tmp_path / "p.parquet", columns)
    shutil.copy(tmp_path / "p.parquet", tmp_path / "pelvis.csv")
    for read in (read_table, read_header, lambda p: list(iter_table(p))):
        with pytest.raises(InputError, match=r"pelvis\.csv: file: binary data, not CSV text.*name it \.parquet") as e:
            read(tmp_path / "pelvis.csv")
        assert "PAR1" in str(e.value) and "\x00" not in str(e.value)
    (tmp_path / "blob.csv").write_bytes(b"time_s,a\n" + bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"blob\.csv: file: binary data \(NUL bytes\), not CSV text"):
        read_table(tmp_path / "blob.csv")


# --------------------------------------------------------------------------- 5. BVH with a byte-order mark
@pytest.fixture(scope="module")
def bvh_pair(tmp_path_factory):
    """The same short BVH walk without and with a UTF-8 byte-order mark."""
    mocap = _test_module("test_mocap")
    model = SubjectModel.from_urdf_string(urdf_string(dimensions_from_inputs(height_m=1.72, sex="female")))
    walk = synthesize("walk", model, duration_s=1.0, seed=3, rate_hz=100.0)
    d = tmp_path_factory.mktemp("bvh")
    mocap.write_bvh(d / "walk.bvh", walk, model, mocap.STANDARD)
    (d / "bom.bvh").write_bytes(BOM + (d / "walk.bvh").read_bytes())
    return d / "walk.bvh", d / "bom.bvh"


def test_bvh_with_a_byte_order_mark_is_read(bvh_pair, tmp_path):
    plain, bom = bvh_pair
    a, b = read_bvh(plain), read_bvh(bom)
    assert [j.name for j in b.joints] == [j.name for j in a.joints]
    assert np.array_equal(b.motion, a.motion) and b.frame_time_s == a.frame_time_s
    assert main(["import-mocap", str(plain), "-o", str(tmp_path / "plain")]) == 0
    assert main(["import-mocap", str(bom), "-o", str(tmp_path / "bom")]) == 0
    assert (tmp_path / "bom" / "reference.csv").read_bytes() == (tmp_path / "plain" / "reference.csv").read_bytes()


# --------------------------------------------------------------------------- 6. a column with no number
def _blank_columns(path: Path, indices: list[int], sep: str = ",", header_lines: int = 1) -> None:
    lines = path.read_text().splitlines()
    out = lines[:header_lines]
    for line in lines[header_lines:]:
        cells = line.split(sep)
        for i in indices:
            cells[i] = ""
        out.append(sep.join(cells))
    path.write_text("\n".join(out) + "\n")


def test_empty_gyro_column_is_named(tmp_path, capsys):
    _write_us_csvs(tmp_path, 100.0, n=200)
    _blank_columns(tmp_path / "L.csv", [5])
    files = [tmp_path / f"{n}.csv" for n in "PLR"]
    with pytest.raises(InputError, match=r"L\.csv: gy: column has no number in any of the 200 rows"):
        import_imu(files, US_MAP, tmp_path / "out", column_map=tmp_path / "c.toml")
    _blank_columns(tmp_path / "L.csv", [4])
    code = main(["import-imu", *map(str, files), "--columns", str(tmp_path / "c.toml"), "--map", US_MAP,
                 "-o", str(tmp_path / "out")])
    assert code == 2 and not (tmp_path / "out").exists()
    assert "L.csv: gx, gy: columns have no number in any of the 200 rows" in capsys.readouterr().err


def test_rows_never_complete_are_explained(tmp_path):
    """Every column has numbers, but never all in one row: the columns are named, not 'fewer than two samples'."""
    _write_us_csvs(tmp_path, 100.0, n=20)
    lines = (tmp_path / "L.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for k, cells in enumerate(rows):
        cells[1 if k % 2 else 4] = ""
    (tmp_path / "L.csv").write_text("\n".join([lines[0], *(",".join(c) for c in rows)]) + "\n")
    with pytest.raises(InputError, match=r"L\.csv: t, ax, ay, az, gx, gy, gz: only 0 of the 20 rows have a number"):
        import_imu([tmp_path / f"{n}.csv" for n in "PLR"], US_MAP, tmp_path / "out", column_map=tmp_path / "c.toml")


def test_empty_column_of_a_vendor_export_is_named(tmp_path):
    """Xsens MT Manager: an empty Gyr_Y used to become an all-NaN trial column."""
    rng = np.random.default_rng(0)
    ids = ["00B40001", "00B40002", "00B40003"]
    for i, sid in enumerate(ids):
        lines = ["// Update Rate: 100.0Hz",
                 "\t".join(["PacketCounter", "SampleTimeFine"] + [f"{q}_{a}" for q in ("Acc", "Gyr") for a in "XYZ"])]
        for k in range(200):
            cells = [str(k), str(k * 100)] + [f"{v:.6f}" for v in (*(rng.normal(size=3) + [0, 0, 9.81]),
                                                                      *rng.normal(size=3) * 0.5)]
            if i == 1:
                cells[6] = ""
            lines.append("\t".join(cells))
        (tmp_path / f"MT_012005D6_000-000_{sid}.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"00B40002\.txt: Gyr_Y: column has no number in any of the 200 rows"):
        import_imu([tmp_path], ",".join(f"{s}={i}" for s, i in zip(("pelvis", "left_shank", "right_shank"), ids,
                                                                      strict=True)), tmp_path / "out")
    assert not (tmp_path / "out").exists()

