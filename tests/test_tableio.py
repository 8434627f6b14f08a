"""The data layer: CSV and Parquet tables, partial reference reading, the chunked causal runner, lazy imports."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from ckf_pin.examples import example_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.chunked import run_causal_chunked
from ckf_pin.estimator import Estimator, EstimatorSettings, write_estimate
from ckf_pin.tableio import count_rows, iter_table, read_table, write_table
from ckf_pin.trial import read_csv, read_trial, write_trial


@pytest.fixture(scope="module")
def example():
    trial = read_trial(example_path("treadmill_walk"))
    return trial, SubjectModel.from_urdf(trial.model_path)


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def test_csv_and_parquet_tables_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(0)
    cols = {"time_s": np.arange(500) / 100.0, "a": rng.normal(size=500) * 1e3, "b": rng.normal(size=500) / 7}
    cols["b"][[3, 4, 99]] = np.nan
    for name in ("t.csv", "t.parquet"):
        write_table(tmp_path / name, cols)
        header, data = read_table(tmp_path / name)
        assert header == list(cols)
        assert _same(data, np.column_stack(list(cols.values())))  # shortest round-trip decimals: exact
        assert count_rows(tmp_path / name) == 500
        chunks = list(iter_table(tmp_path / name, chunk_rows=64))
        assert [c[2] for c in chunks] == list(range(0, 500, 64))
        assert _same(np.concatenate([c[1] for c in chunks]), data)
        assert _same(read_table(tmp_path / name, max_rows=2)[1], data[:2])
        assert read_table(tmp_path / name, columns=["b", "time_s"])[0] == ["b", "time_s"]
    text = (tmp_path / "t.csv").read_text().splitlines()
    assert text[0] == "time_s,a,b" and text[4].endswith(",")  # NaN is an empty cell; the header is not quoted
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically


@pytest.mark.parametrize(("body", "pattern"), [
    ("time_s,a\n0,1\n0.01\n", r"t.csv: row 3: 1 values, but the header has 2"),
    ("time_s,a\n0,1\n0.01,abc\n", r"t.csv: a \(row 3\): 'abc' is not a number"),
    ("time_s,a\n", r"t.csv: rows: no data rows"),
    ("", r"t.csv: header: empty file"),
])
def test_csv_refusals_name_row_and_column(tmp_path, body, pattern):
    (tmp_path / "t.csv").write_text(body)
    with pytest.raises(InputError, match=pattern):
        read_table(tmp_path / "t.csv")


def test_empty_cells_and_nan_spellings_are_nan(tmp_path):
    (tmp_path / "t.csv").write_text("time_s,a,b\n0,,1\n0.01,nan,NaN\n0.02, 2 ,3\n")
    _, data = read_table(tmp_path / "t.csv")
    assert _same(data, np.array([[0, np.nan, 1], [0.01, np.nan, np.nan], [0.02, 2, 3]]))


def test_parquet_trial_equals_csv_trial_every_file_type(example, tmp_path):
    trial, model = example
    csv_dir = write_trial(tmp_path / "csv", trial, model_file=str(trial.model_path))
    pq_dir = write_trial(tmp_path / "pq", trial, model_file=str(trial.model_path), table_format="parquet")
    assert {p.name for p in pq_dir.glob("*.parquet")} == {"pelvis.parquet", "left_shank.parquet",
                                                         "right_shank.parquet", "distances.parquet",
                                                         "reference.parquet"}
    for name in ("pelvis", "left_shank", "right_shank", "distances", "reference"):
        h_csv, d_csv = read_csv(csv_dir / f"{name}.csv")
        h_pq, d_pq = read_csv(pq_dir / f"{name}.parquet")
        assert h_csv == h_pq and _same(d_csv, d_pq), name
    a, b = read_trial(csv_dir), read_trial(pq_dir)
    for s in a.sensors:
        assert _same(a.sensors[s].acc, b.sensors[s].acc) and _same(a.sensors[s].quat_wxyz, b.sensors[s].quat_wxyz)
    assert _same(a.distances_m, b.distances_m) and _same(a.reference.points_world, b.reference.points_world)
    # estimates too: the same estimate written as CSV and as Parquet reads back the same
    result = Estimator(EstimatorSettings(mode="causal")).estimate(b, model)
    write_estimate(tmp_path / "e.csv", result)
    write_estimate(tmp_path / "e.parquet", result)
    assert _same(read_csv(tmp_path / "e.csv")[1], read_csv(tmp_path / "e.parquet")[1])


def test_reference_start_reads_only_the_first_frames(example, tmp_path):
    trial, _ = example
    d = tmp_path / "t"
    shutil.copytree(example_path("treadmill_walk"), d)
    start = read_trial(d, reference="start")
    assert start.reference_partial and len(start.reference.points_world) == 2
    assert start.reference.foot_stationary is None
    assert _same(start.reference.points_world, trial.reference.points_world[:2])
    assert read_trial(d, reference="none").reference is None
    # a broken row past the first frames is not parsed by "start", but refused by "all"
    lines = (d / "reference.csv").read_text().splitlines()
    lines[500] = ",".join(["abc"] * len(lines[500].split(",")))
    (d / "reference.csv").write_text("\n".join(lines) + "\n")
    assert read_trial(d, reference="start").reference_partial
    with pytest.raises(InputError, match=r"reference.csv: time_s \(row 501\): 'abc' is not a number"):
        read_trial(d)
    # the row count is still checked
    (d / "reference.csv").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(InputError, match=r"reference.csv: rows: 1203 samples, but the IMUs have 1206"):
        read_trial(d, reference="start")


@pytest.mark.parametrize("settings", [
    {}, {"algorithm": "ckf-3imu"}, {"paper": True}, {"angular_acceleration": "backward"}, {"init": "standing"}])
def test_chunked_causal_run_equals_the_whole_trial(example, tmp_path, settings):
    trial, model = example
    d = tmp_path / "t"
    if settings.get("init") == "standing":
        from ckf_pin.movements import synthesize
        from ckf_pin.simulate import SimulationSettings, simulate_trial

        ref = synthesize("walk", model, duration_s=8.0, seed=1, standing_start_s=1.5)
        trial = simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(orientation="vqf"))
        write_trial(d, trial, model_file=str(example[0].model_path))
    else:
        shutil.copytree(example_path("treadmill_walk"), d)
    st = EstimatorSettings(mode="causal", **settings)
    whole = Estimator(st).estimate(read_trial(d), model)
    write_estimate(tmp_path / "whole.csv", whole)
    header, expected = read_csv(tmp_path / "whole.csv")
    points = [i for i, h in enumerate(header) if h.endswith(("_x", "_y", "_z"))]
    # 7 and 13 rows split the 25-sample step-detection window and the 6-sample shortest run
    for chunk_rows in (7, 13, 250):
        run = run_causal_chunked(d, model, st, tmp_path / "chunked.csv", chunk_rows=chunk_rows)
        h, got = read_csv(tmp_path / "chunked.csv")
        assert h == header and got.shape == expected.shape and run.chunks > 1
        assert np.max(np.abs(got[:, points] - expected[:, points])) <= 1e-9  # m
        assert np.nanmax(np.abs(got - expected)) <= 1e-6  # angles (deg), quaternions, flags
        assert run.counters == whole.counters


def test_chunked_run_carries_imu_gaps_across_chunks(example, tmp_path):
    _, model = example
    d = tmp_path / "t"
    shutil.copytree(example_path("treadmill_walk"), d)
    lines = (d / "pelvis.csv").read_text().splitlines()
    header = lines[0].split(",")
    for row in range(298, 302):  # data rows 297..300 straddle the chunk boundary at 300
        cells = lines[row].split(",")
        cells[header.index("acc_x")] = ""
        lines[row] = ",".join(cells)
    (d / "pelvis.csv").write_text("\n".join(lines) + "\n")
    st = EstimatorSettings(mode="causal")
    write_estimate(tmp_path / "whole.csv", Estimator(st).estimate(read_trial(d), model))
    run_causal_chunked(d, model, st, tmp_path / "chunked.csv", chunk_rows=100)
    assert np.nanmax(np.abs(read_csv(tmp_path / "chunked.csv")[1] - read_csv(tmp_path / "whole.csv")[1])) < 1e-9


def test_chunked_run_refuses_what_read_trial_refuses(example, tmp_path):
    _, model = example
    d = tmp_path / "t"
    shutil.copytree(example_path("treadmill_walk"), d)
    lines = (d / "left_shank.csv").read_text().splitlines()
    (d / "left_shank.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match="left_shank.csv: rows: 1205 samples, but pelvis.csv has more"):
        run_causal_chunked(d, model, EstimatorSettings(), tmp_path / "e.csv", chunk_rows=200)
    assert not (tmp_path / "e.csv").exists()  # nothing half-written


def test_progress_bar_on_a_long_trial(example, tmp_path, capsys):
    _, model = example
    run_causal_chunked(example_path("treadmill_walk"), model, EstimatorSettings(), tmp_path / "e.csv",
                       chunk_rows=200, progress=True, progress_min_frames=1000)
    assert "causal" in capsys.readouterr().err  # tqdm writes to stderr
    run_causal_chunked(example_path("treadmill_walk"), model, EstimatorSettings(), tmp_path / "e.csv",
                       chunk_rows=200, progress=True)  # 1206 frames: a short trial shows none
    assert "causal" not in capsys.readouterr().err


def test_help_imports_neither_numba_nor_pinocchio():
    code = ("import sys\nfrom ckf_pin.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('HEAVY', sorted(m for m in ('numba', 'pinocchio', 'scipy', 'pyarrow') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "HEAVY []" in out and "run" in out and "synth" in out


def test_every_command_has_a_summary_and_builds():
    from ckf_pin import cli

    assert set(cli.SUMMARIES) == set(cli._COMMANDS)
    parser = cli.build_parser()  # every sub-command built at once
    assert parser.parse_args(["run", "t", "-o", "e.parquet", "--causal"]).causal


def test_chunked_run_checks_distances_once_the_ranging_starts(example, tmp_path, monkeypatch):
    """Distances missing over the first rows of a long trial are not refused while later rows have them; a file
    with none at all is refused at its end (WHOLE_SIGNAL_CHECK_ROWS made small to keep the trial short)."""
    import ckf_pin.chunked as chunked

    _, model = example
    monkeypatch.setattr(chunked, "WHOLE_SIGNAL_CHECK_ROWS", 300)
    d = tmp_path / "t"
    shutil.copytree(example_path("treadmill_walk"), d)
    lines = (d / "distances.csv").read_text().splitlines()
    header = lines[0].split(",")

    def blank(rows: range) -> None:
        for row in rows:
            cells = lines[row].split(",")
            for name in ("pelvis_left_ankle_m", "pelvis_right_ankle_m"):
                cells[header.index(name)] = ""
            lines[row] = ",".join(cells)
        (d / "distances.csv").write_text("\n".join(lines) + "\n")

    blank(range(1, 501))  # the first 500 samples: ranging not started yet
    st = EstimatorSettings(mode="causal")
    run = run_causal_chunked(d, model, st, tmp_path / "late.csv", chunk_rows=100)
    assert run.n_samples == 1206 and run.counters["distances_used"] > 0
    blank(range(1, len(lines)))
    with pytest.raises(InputError, match="no measured distance"):
        run_causal_chunked(d, model, st, tmp_path / "none.csv", chunk_rows=100)
    assert not (tmp_path / "none.csv").exists()


def test_written_files_have_the_usual_permissions_not_owner_only(tmp_path):
    """Files and imported trial directories are readable as the umask allows (a shared lab drive), not 0600."""
    import os
    import stat

    from ckf_pin.mocap import import_mocap
    from ckf_pin.tableio import write_table

    old = os.umask(0o022)
    try:
        out = tmp_path / "estimate.csv"
        write_table(out, {"time_s": np.arange(3.0)})
        assert stat.S_IMODE(out.stat().st_mode) == 0o644
        out.chmod(0o600)  # a replaced file gets the usual mode again
        write_table(out, {"time_s": np.arange(4.0)})
        assert stat.S_IMODE(out.stat().st_mode) == 0o644
        from pathlib import Path

        data = Path(__file__).parent / "data" / "acclaim_playground"
        trial = tmp_path / "jumps"
        import_mocap(data / "playground.amc", trial, asf=data / "playground.asf")
        assert stat.S_IMODE(trial.stat().st_mode) == 0o755
        assert {stat.S_IMODE(p.stat().st_mode) for p in trial.iterdir()} == {0o644}
    finally:
        os.umask(old)


def test_subpackages_import_from_the_source_checkout():
    """Python started in the clone finds its ./ckf_pin first: the folders the package maps in still import."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", "import ckf_pin, ckf_pin.viz, ckf_pin.calibration, ckf_pin.examples, "
                           "ckf_pin.urdf; print(ckf_pin.__file__); print(ckf_pin.calibration.__file__)"],
                          cwd=root, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    package, calibration = done.stdout.split()
    assert Path(package).parent == root / "ckf_pin" and Path(calibration).parent == root / "calibration"
