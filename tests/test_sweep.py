"""Sweeps: parallel, resumable, failures recorded, Dask, and cells equal to the CLI run alone."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ckf_pin.examples import example_path

from ckf_pin.cli import main
from ckf_pin.sweep import load_results, read_experiment, run_sweep

SMALL = """
name = "small"
algorithms = ["ckf-3imu", "ckf-3imu+d"]
sigma_dist_m = [0.0, 0.05, 0.2]
seeds = [0, 1]
[[trials]]
dir = "example:treadmill_walk"
name = "walk (real)"
[[trials]]
movement = "jog"
duration_s = 6
"""


@pytest.fixture
def experiment(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def test_sweep_resumes_and_reruns_do_no_work(experiment, tmp_path):
    out = tmp_path / "res"
    exp = read_experiment(experiment)
    assert len(exp.cells()) == 2 * 2 * (1 + 3)
    first = run_sweep(exp, out, n_jobs=2, progress=False)
    assert first["ran"] == 16 and first["failed"] == 0
    again = run_sweep(exp, out, n_jobs=2, progress=False)
    assert again["ran"] == 0 and again["skipped"] == 16
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[0].startswith("trial,movement,group,seed,sigma_dist_m,algorithm,mode,metric,joint,side,value")
    # CKF-3IMU cells serve every sigma: 2 trials x 2 seeds x 3 sigmas x 2 algorithms x rows per cell
    assert len({tuple(r.split(",")[:6]) for r in rows[1:]}) == 2 * 2 * 3 * 2
    assert {r.split(",")[6] for r in rows[1:]} == {"smoothed"}


def test_killed_sweep_resumes_where_it_stopped(experiment, tmp_path):
    out = tmp_path / "res"
    exe = str(Path(sys.executable).with_name("ckf-pin"))
    proc = subprocess.Popen([exe, "sweep", str(experiment), "-o", str(out), "--jobs", "1", "--no-progress"])
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "cells").glob("*.json"))) < 3:
        time.sleep(0.2)
    proc.kill()
    proc.wait()
    done = len(list((out / "cells").glob("*.json")))
    assert 3 <= done < 16
    with pytest.warns(UserWarning, match=f"stale lock of PID {proc.pid}"):  # the killed sweep's lock
        stats = run_sweep(read_experiment(experiment), out, n_jobs=2, progress=False)
    assert stats["skipped"] == done and stats["ran"] == 16 - done


def test_failing_cell_is_recorded_and_others_finish(tmp_path):
    trial = tmp_path / "trial"
    shutil.copytree(example_path("treadmill_walk"), trial)
    # a broken model: this trial's cells fail, the synthetic trial's cells still run
    (trial / "subject.urdf").write_text("<robot name='x'><link name='pelvis'/></robot>")
    path = tmp_path / "e.toml"
    path.write_text(SMALL.replace('dir = "example:treadmill_walk"', f'dir = "{trial}"'))
    out = tmp_path / "res"
    stats = run_sweep(read_experiment(path), out, n_jobs=2, progress=False)
    assert stats["failed"] == 8 and stats["ran"] == 16
    results, _ = load_results(out)
    errors = [r for r in results if not r["ok"]]
    assert all("lacks required" in r["error"] for r in errors)
    assert main(["report", str(out), "-o", str(tmp_path / "rep")]) == 0
    assert "Failed cells: 8" in (tmp_path / "rep" / "README.md").read_text()


def test_report_numbers_equal_evaluate_on_the_cell_alone(experiment, tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["sweep", str(experiment), "-o", str(out), "--no-progress"]) == 0
    assert main(["report", str(out), "-o", str(tmp_path / "rep")]) == 0
    for name in ("README.md", "movements.png", "sigma.png", "sample_trial.png", "ttd.md"):
        assert (tmp_path / "rep" / name).is_file()
    # a damaged results.csv is refused, naming the file and the column (a report of a healthy one follows)
    good = (out / "results.csv").read_text()
    for damaged, field in (("trial,movement\nx,y\n", "group"), (good.replace(",0.05,", ",abc,", 1), "sigma_dist_m")):
        (out / "results.csv").write_text(damaged)
        capsys.readouterr()
        assert main(["report", str(out), "-o", str(tmp_path / "rep2")]) == 2
        err = capsys.readouterr().err
        assert "results.csv" in err and field in err and "Traceback" not in err
    (out / "results.csv").write_text(good)
    results, _ = load_results(out)
    cell = next(r for r in results if r["cell"]["trial"]["movement"] == "jog"
                and r["cell"]["sigma_dist_m"] == 0.05 and r["cell"]["seed"] == 1)
    # the same cell by hand, with the command line
    trial_dir = tmp_path / "jog"
    from ckf_pin.urdf import template_path
    assert main(["synth", "jog", "--model", str(template_path()), "--duration", "6", "--seed", "0",
                 "-o", str(trial_dir)]) == 0
    assert main(["simulate", str(trial_dir), "--sigma-dist", "0.05", "--seed", "1"]) == 0
    est = tmp_path / "jog.csv"
    assert main(["run", str(trial_dir), "--algorithm", "ckf-3imu+d", "-o", str(est), "--no-progress"]) == 0
    assert main(["evaluate", str(est), str(trial_dir)]) == 0
    alone = json.loads((tmp_path / "jog.metrics.json").read_text())
    for a, b in zip(alone["angles"], cell["metrics"]["angles"], strict=True):
        for key in ("rmse_deg", "rmse_bias_removed_deg", "cc"):
            assert a[key] == pytest.approx(b[key], abs=1e-3), (a["joint"], a["side"], key)
    # and the tidy table holds the same numbers
    line = next(r for r in (out / "results.csv").read_text().splitlines()
                if r.startswith("jog,jog,D,1,0.05,ckf-3imu+d,smoothed,rmse_bias_removed_deg,knee_flexion,mean"))
    want = next(a for a in alone["angles"] if a["joint"] == "knee_flexion" and a["side"] == "mean")
    assert float(line.split(",")[10]) == pytest.approx(want["rmse_bias_removed_deg"], abs=1e-3)


def test_sweep_on_a_dask_local_cluster(experiment, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "res"
        stats = run_sweep(read_experiment(experiment), out, scheduler=cluster.scheduler_address, progress=False)
    assert stats["ran"] == 16 and stats["failed"] == 0


def test_bad_experiment_files_are_refused(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('algorithms = ["ckf-9imu"]\n[[trials]]\nmovement = "jog"\n')
    assert main(["sweep", str(bad), "-o", str(tmp_path / "o")]) == 2
    assert "ckf-9imu" in capsys.readouterr().err
    bad.write_text('[[trials]]\nmovement = "moonwalk"\n')
    assert main(["sweep", str(bad), "-o", str(tmp_path / "o")]) == 2
    assert "moonwalk" in capsys.readouterr().err


# --------------------------------------------------------------------------- the code in the cell keys
TINY = """
name = "tiny"
algorithms = ["ckf-3imu"]
seeds = [0]
[[trials]]
movement = "jog"
duration_s = 3
"""


def test_code_fingerprint_covers_every_source_file_and_the_template_urdf(tmp_path):
    from ckf_pin.urdf import template_path

    from ckf_pin.sweep import code_fingerprint, package_roots

    roots = package_roots()
    # found through the import system: the package and its calibration and viz subpackages
    found = {p.name for r in roots for p in r.rglob("*.py")}
    assert {"sweep.py", "ckf.py", "anthropometry.py", "scene.py"} <= found
    assert code_fingerprint() == code_fingerprint(roots, [template_path()])
    copies = []
    # an installed package holds its subpackages inside it; an editable one may not: copy each tree once
    outer = [r for r in roots if not any(r != o and r.is_relative_to(o) for o in roots)]
    for i, root in enumerate(outer):
        copies.append(tmp_path / f"r{i}" / root.name)
        shutil.copytree(root, copies[-1], ignore=shutil.ignore_patterns("__pycache__"))
    urdf = tmp_path / "lower_body.urdf"
    shutil.copy(template_path(), urdf)
    before = code_fingerprint(copies, [urdf])
    assert before == code_fingerprint(roots, [template_path()])  # same content, same fingerprint
    source = next(f for c in copies for f in c.rglob("anthropometry.py"))
    original = source.read_text()
    source.write_text(original + "\n# a comment changes the code\n")
    assert code_fingerprint(copies, [urdf]) != before
    source.write_text(original)
    assert code_fingerprint(copies, [urdf]) == before
    urdf.write_text(urdf.read_text().replace("</robot>", "<!-- edited --></robot>"))
    assert code_fingerprint(copies, [urdf]) != before


def test_a_changed_code_fingerprint_recomputes_the_cell(tmp_path):
    from ckf_pin.sweep import code_fingerprint, fingerprint

    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    exp = read_experiment(path)
    out = tmp_path / "res"
    assert run_sweep(exp, out, n_jobs=1, progress=False, code="a")["ran"] == 1
    assert run_sweep(exp, out, n_jobs=1, progress=False, code="a")["skipped"] == 1
    changed = run_sweep(exp, out, n_jobs=1, progress=False, code="b")
    assert changed["ran"] == 1 and changed["skipped"] == 0
    # by default the key holds the installed code's fingerprint
    assert run_sweep(exp, out, n_jobs=1, progress=False)["ran"] == 1
    stored = json.loads((out / "experiment.json").read_text())
    assert stored["code"] == code_fingerprint()
    cell = exp.cells()[0]
    assert stored["cells"][0]["key"] == cell.key(fingerprint(cell.trial), code_fingerprint())
    assert len(list((out / "cells").glob("*.json"))) == 3  # a, b and the installed code


def test_modes_are_cells_of_their_own_and_the_report_picks_one(tmp_path, capsys):
    path = tmp_path / "modes.toml"
    path.write_text('name = "modes"\nalgorithms = ["ckf-3imu+d"]\nsigma_dist_m = [0.1]\nseeds = [0]\n'
                    'modes = ["causal", "smoothed"]\n[[trials]]\nmovement = "walk"\nduration_s = 6\n')
    exp = read_experiment(path)
    assert [c.mode for c in exp.cells()] == ["causal", "smoothed"]
    out = tmp_path / "res"
    assert main(["sweep", str(path), "-o", str(out), "--no-progress"]) == 0
    results, _ = load_results(out)
    by_mode = {r["cell"]["mode"]: r for r in results}
    knee = {m: next(a["rmse_bias_removed_deg"] for a in r["metrics"]["angles"]
                    if a["joint"] == "knee_flexion" and a["side"] == "mean") for m, r in by_mode.items()}
    assert knee["causal"] != knee["smoothed"]
    rows = (out / "results.csv").read_text().splitlines()
    assert {r.split(",")[6] for r in rows[1:]} == {"causal", "smoothed"}
    for mode in ("causal", "smoothed"):
        assert main(["report", str(out), "-o", str(tmp_path / mode), "--mode", mode]) == 0
        assert f"Estimates: **{mode}**" in (tmp_path / mode / "README.md").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text().replace('"causal", "smoothed"', '"causal", "offline"'))
    assert main(["sweep", str(bad), "-o", str(tmp_path / "res2")]) == 2
    assert "modes[1]" in capsys.readouterr().err


def test_a_claim_without_its_numbers_is_not_judged():
    """A sweep of CKF-3IMU alone has no C+D numbers: the walking claim is "not measured", not "C+D is worse"."""
    from ckf_pin.report import JOINTS, Table, claims

    rows = [{"algorithm": "ckf-3imu", "trial": "walk", "movement": "walk", "group": "F", "sigma_dist_m": 0.1,
             "metric": "rmse_bias_removed_deg", "joint": joint, "side": "mean", "value": 5.0, "seed": 0}
            for joint, _ in JOINTS]
    verdicts = {claim: verdict for claim, verdict, _ in claims(Table(rows))}
    assert verdicts["At sigma_dist = 0.1 m, walking is similar to CKF-3IMU"].startswith("not measured")
    both = rows + [{**r, "algorithm": "ckf-3imu+d", "value": 9.0} for r in rows]
    verdicts = {claim: verdict for claim, verdict, _ in claims(Table(both))}
    assert verdicts["At sigma_dist = 0.1 m, walking is similar to CKF-3IMU"] == "does not agree: C+D is worse"
