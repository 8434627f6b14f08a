"""End-to-end speed and peak memory of ``ckf-pin run``, today's code against an earlier commit (not a test).

Usage::

    python benchmarks/io_speed.py [--baseline 30653e5] [--long] [--target-runs 15] [-o docs/results/io.txt]

* **speed**: ``ckf-pin run`` as a subprocess (interpreter start, imports,
  reading, filtering, writing), wall time, best of 2 after a warm-up run that
  fills numba's cache, on a 4-minute 100 Hz synthetic walk (24,000 frames)
  written as CSV and as Parquet; smoothed (default) and ``--causal``; each with
  the ahead-of-time kernels (``ckf-pin build-kernels``, built first if missing)
  and with numba's JIT (``CKF_PIN_KERNELS=jit``). The issue's targets (the
  causal run from CSV and from Parquet) are checked on the median of
  ``--target-runs`` (15) further runs, with their fastest and slowest.
* **memory** (``--long``): peak RSS of ``ckf-pin run`` on 1-hour and 10-hour
  trials made by tiling a 5-minute synthetic walk (written chunk by chunk with
  :class:`ckf_pin.tableio.TableWriter`): causal for both, smoothed for 1 hour.

``--baseline COMMIT`` builds that commit into a temporary directory
(``git worktree`` + ``pip install --no-deps --target``) and runs its
``ckf-pin run`` (``python -m ckf_pin.cli`` with PYTHONPATH) on the same CSV
trials in the same run (it reads CSV only; its ``run`` has one mode, the
causal filter).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ckf_pin import kernels

REPO = Path(__file__).resolve().parents[1]
RSS_WRAPPER = ("import resource, subprocess, sys, time\nt0 = time.perf_counter()\n"
               "done = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
               "wall = time.perf_counter() - t0\n"
               "print('RESULT', done.returncode, wall, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
               "sys.stderr.write(done.stderr[-2000:])\n")


def measure(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of a command."""
    out = subprocess.run([sys.executable, "-c", RSS_WRAPPER, *cmd], capture_output=True, text=True, env=env)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT")), None)
    if line is None or line.split()[1] != "0":
        raise RuntimeError(f"{cmd} failed: {out.stderr[-2000:]}")
    _, _, wall, rss = line.split()
    return float(wall), float(rss) / 1024.0


def make_trials(root: Path, seconds: float) -> dict[str, Path]:
    """A synthetic walk written as CSV and as Parquet trials."""
    from ckf_pin.urdf import template_path

    from ckf_pin import SubjectModel
    from ckf_pin.movements import synthesize
    from ckf_pin.simulate import SimulationSettings, simulate_trial
    from ckf_pin.trial import write_trial

    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("5-minute-walk", model, duration_s=seconds, seed=0)
    trial = simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(sigma_dist_m=0.1))
    trial.reference = ref.reference
    out = {}
    for fmt in ("csv", "parquet"):
        out[fmt] = write_trial(root / f"walk-{int(seconds)}s-{fmt}", trial, model_file=str(template_path()),
                               table_format=fmt)  # type: ignore[arg-type]
    return out


def tile_trial(src: Path, dst: Path, times: int, fmt: str) -> Path:
    """``src`` repeated ``times`` times (times continued), written file by file in chunks."""
    from ckf_pin.tableio import TableWriter, read_table
    from ckf_pin.tomlfile import read_toml
    from ckf_pin.trial import write_trial_toml

    meta = read_toml(src / "trial.toml", "not found")
    dst.mkdir(parents=True, exist_ok=True)
    ext = ".parquet" if fmt == "parquet" else ".csv"
    rate = float(meta["sampling_rate_hz"])
    entries = [meta["sensors"][s] for s in meta["sensors"]] + [meta["distances"], meta["reference"]]
    for entry in entries:
        name = Path(entry["file"])
        header, data = read_table(src / name)
        n = len(data)
        with TableWriter(dst / (name.stem + ext), header) as writer:
            for k in range(times):
                block = data.copy()
                block[:, header.index("time_s")] = (np.arange(n) + k * n) / rate
                writer.write({h: block[:, j] for j, h in enumerate(header)})
        entry["file"] = name.stem + ext
    write_trial_toml(dst / "trial.toml", meta)
    return dst


@contextlib.contextmanager
def baseline_env(commit: str) -> Iterator[dict]:
    """PYTHONPATH of an earlier commit built into a temporary directory."""
    with tempfile.TemporaryDirectory(prefix="ckf-pin-baseline-") as tmp:
        wt, target = Path(tmp) / "src", Path(tmp) / "site"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(wt), commit], check=True,
                       capture_output=True)
        try:
            subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                            str(wt)], check=True, capture_output=True)
            yield dict(os.environ, PYTHONPATH=str(target))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], capture_output=True)


def run_cmd(trial: Path, output: Path, causal: bool, baseline: bool = False) -> list[str]:
    # -P: the baseline from PYTHONPATH, not the checkout in the working directory
    cmd = [sys.executable, "-P", "-m", "ckf_pin.cli"] if baseline else [str(Path(sys.executable).parent / "ckf-pin")]
    # --force: the warm-up run leaves the output (the baseline commit had no such flag and overwrote)
    return (cmd + ["run", str(trial), "-o", str(output), "--no-progress"] + (["--causal"] if causal else [])
            + ([] if baseline else ["--force"]))


def ensure_build() -> str:
    """The ahead-of-time kernels of this source, built first if missing (what ``ckf-pin run`` then uses)."""
    kernels.reset()
    if kernels._load() is None:
        from ckf_pin.kernel_build import build_kernels

        build_kernels()
    return kernels.aot_status()


def ensure_bytecode() -> str:
    """The package's modules compiled to bytecode, as ``pip install`` leaves them.

    An editable install compiles on first import, unless ``PYTHONDONTWRITEBYTECODE``
    is set (as on some CI machines): every run would then compile the sources again.
    """
    import compileall

    import ckf_pin

    package = Path(ckf_pin.__file__).parent
    compileall.compile_dir(str(package), quiet=1)
    return f"bytecode: {package} compiled first (what pip install does)"


def best(cmd: list[str], env: dict | None = None, repeat: int = 2) -> tuple[float, float]:
    measure(cmd, env)  # warm-up: numba's cache, the page cache
    runs = [measure(cmd, env) for _ in range(repeat)]
    return min(r[0] for r in runs), max(r[1] for r in runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="30653e5")
    ap.add_argument("--seconds", type=float, default=240.0)
    ap.add_argument("--long", action="store_true", help="also 1-hour and 10-hour trials (peak RSS)")
    ap.add_argument("--target-runs", type=int, default=15, help="runs whose median is checked against the targets")
    ap.add_argument("-o", "--output", default=str(REPO / "docs/results/io.txt"))
    args = ap.parse_args()
    lines = []
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="ckf-pin-io-") as tmp_name:
        tmp = Path(tmp_name)
        trials = make_trials(tmp, args.seconds)
        frames = int(round(args.seconds * 100))
        lines.append(f"trial: {frames} frames ({args.seconds:g} s at 100 Hz), `ckf-pin run` as a subprocess, "
                     "wall time best of 2 after a warm-up run")
        lines.append(f"kernels: {ensure_build()}; 'numba JIT' rows: the same with {kernels.ENV_MODE}=jit")
        lines.append(ensure_bytecode())
        jit_env = dict(os.environ, **{kernels.ENV_MODE: "jit"})
        for fmt, path in trials.items():
            for causal in (False, True):
                for label, env in (("", None), (" numba JIT", jit_env)):
                    wall, rss = best(run_cmd(path, tmp / f"e.{fmt}", causal), env)
                    key = f"current {fmt} {'causal' if causal else 'smoothed'}{label}"
                    results[key] = {"wall_s": wall, "frames_per_s": frames / wall, "peak_rss_mib": rss}
        # the targets: the median of more runs, as the best of 2 moves with this shared machine's load
        for fmt, path in trials.items():
            walls = sorted(measure(run_cmd(path, tmp / f"e.{fmt}", True))[0] for _ in range(args.target_runs))
            results[f"current {fmt} causal, median of {args.target_runs}"] = {
                "wall_s": float(np.median(walls)), "frames_per_s": frames / float(np.median(walls)),
                "fastest_s": walls[0], "slowest_s": walls[-1]}
        with baseline_env(args.baseline) as env:
            wall, rss = best(run_cmd(trials["csv"], tmp / "b.csv", False, baseline=True), env)
            results[f"{args.baseline} csv causal (its only mode)"] = {"wall_s": wall, "frames_per_s": frames / wall,
                                                                      "peak_rss_mib": rss}
            if args.long:
                five = make_trials(tmp / "five", 300.0)["csv"]
                hour_csv = tile_trial(five, tmp / "hour-csv", 12, "csv")
                hour_pq = tile_trial(five, tmp / "hour-pq", 12, "parquet")
                ten_pq = tile_trial(five, tmp / "ten-pq", 120, "parquet")
                for label, cmd, e in (
                        ("1 h csv causal", run_cmd(hour_csv, tmp / "h.csv", True), None),
                        ("1 h csv smoothed", run_cmd(hour_csv, tmp / "h.csv", False), None),
                        ("1 h parquet causal", run_cmd(hour_pq, tmp / "h.parquet", True), None),
                        ("10 h parquet causal", run_cmd(ten_pq, tmp / "t.parquet", True), None),
                        (f"{args.baseline} 1 h csv causal", run_cmd(hour_csv, tmp / "b.csv", False, True), env)):
                    t0 = time.perf_counter()
                    wall, rss = measure(cmd, e)
                    n = 360000 * (10 if label.startswith("10 h") else 1)
                    results[label] = {"wall_s": wall, "frames_per_s": n / wall, "peak_rss_mib": rss}
                    print(label, results[label], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    for key, r in results.items():
        if "median" in key:
            lines.append(f"{key:42s} {r['frames_per_s']:8.0f} frames/s ({r['wall_s']:6.2f} s; runs "
                         f"{r['fastest_s']:.2f}-{r['slowest_s']:.2f} s)")
            continue
        lines.append(f"{key:42s} {r['frames_per_s']:8.0f} frames/s ({r['wall_s']:6.1f} s)  "
                     f"peak RSS {r['peak_rss_mib']:6.0f} MiB")
    for fmt, target in (("csv", 25000.0), ("parquet", 40000.0)):  # issue 12, the causal run
        got = results[f"current {fmt} causal, median of {args.target_runs}"]["frames_per_s"]
        lines.append(f"{'PASS' if got >= target else 'FAIL'}  causal `ckf-pin run` from {fmt}, median of "
                     f"{args.target_runs} runs: {got:.0f} frames/s (target >= {target:.0f})")
    lines.append("machine: 2 cores, shared with other work during the run (numbers are indicative)")
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.output).write_text(text)
    Path(args.output).with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
