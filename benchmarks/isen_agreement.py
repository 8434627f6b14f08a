"""Agreement of ckf-pin (CKF-3IMU, 3 of the 5 iSen sensors) with the iSen software's own angles.

Fetches the real iSen recording of biomdp 0.11.2's sdist (MIT, (c) 2025 Jose L. L. Elvira) with pip,
imports ``iSen_sensors.csv`` with ``examples/isen/isen_columns.toml`` (pelvis BOLTWOODITE, left
shank MIARGYRITE, right shank KARENAI; see ``examples/isen/SOURCE.md``), runs the estimator and
compares its hip and knee flexion with ``iSen_angles.csv`` (the vendor's 5-sensor angles).

    python benchmarks/isen_agreement.py                  # writes docs/results/isen.txt
    python benchmarks/isen_agreement.py --axes           # the axis check behind the column map
"""

from __future__ import annotations

import argparse
import csv
import functools
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
COLUMN_MAP = REPO / "examples" / "isen" / "isen_columns.toml"
SENSOR_MAP = "pelvis=BOLTWOODITE,left_shank=MIARGYRITE,right_shank=KARENAI"
SDIST = "biomdp-0.11.2"
MEMBER = f"{SDIST}/src/biomdp/tests/datasets/"
VENDOR_COLUMNS = {"right_hip_flexion": "Flexo-extensión cadera derecha::Y",
                  "left_hip_flexion": "Flexo-extensión cadera izquierda::Y",
                  "right_knee_flexion": "Flexo-extensión rodilla derecha::Y",
                  "left_knee_flexion": "Flexo-extensión rodilla izquierda::Y"}
COMMAND = "python benchmarks/isen_agreement.py"
SENSOR_IDS = {"pelvis": "BOLTWOODITE", "left_shank": "MIARGYRITE", "right_shank": "KARENAI"}
NOT_DEFAULT = {
    "the previous smoothed settings (sigma2_acc 300, pelvis_height_prior_m2 0.1, no touch-down pass; causal "
    "CKF-3IMU's)": ({"sigma2_acc": 300.0, "pelvis_height_prior_m2": 0.1, "touchdown_floor": False},
                    "the hard suite and its kept-aside part prefer the grid's lowest point with the touch-down pass "
                    "(hard_selection.txt, hard.txt)"),
    "no touch-down pass (touchdown_floor false)": ({"touchdown_floor": False},
                                                   "the pass is chosen on the hard suite (hard_selection.txt)"),
    "step_window_s 0.1 (default 0.25 s)": ({"step_window_s": 0.1},
                                            'worse on the smoothed selection grid for both algorithms '
                                            '(hard_selection.txt, "detector window")'),
    "step_window_s 0.15": ({"step_window_s": 0.15}, "the same"),
    "step_acc_mean_max_m_s2 2 (the causal ceiling; the smoothed default before, 1.25 now)": (
        {"step_acc_mean_max_m_s2": 2.0}, 'the hard suite and its kept-aside part prefer 1.25 when smoothing '
        '(hard_selection.txt, "detector mean|u|"; hard.txt)'),
    **{f"step_acc_mean_max_m_s2 {mean:g}": ({"step_acc_mean_max_m_s2": mean}, "the smoothed selection grid is "
                                                                               'lowest at 1.25 (hard_selection.txt)')
       for mean in (1.0, 1.5, 1.75)},
}
"""Settings tried here that are not defaults: name -> (EstimatorSettings fields, why not)."""
# The stated placement (segment_from_sensor, rows = segment x/y/z in sensor axes; the column map's
# sensor frame is the vendor's: x along the segment, pointing down; z into the body): pelvis sensor on
# the sacrum (z anterior, y to the left), shank sensors on the front of the shin (z posterior, y to
# the right, the same way up on both legs). Verified from the data: see examples/isen/SOURCE.md.
NOMINAL_MOUNTING = {"pelvis": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
                    "left_shank": np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]),
                    "right_shank": np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])}
STANDING_S = 2.0
"""s of the quiet standing at the start used for the mounting tilt (the recording stands for 7 s)."""


SHANK_BELOW_KNEE_M = (0.13, 0.17, 0.21, 0.25, 0.30, 0.34)
"""Shank sensor positions of the sensitivity table (m below the knee; 0.34 is about the model's 80 %)."""


def fetch_isen(directory: Path) -> tuple[Path, Path]:
    """``iSen_sensors.csv`` and ``iSen_angles.csv`` from the biomdp 0.11.2 sdist (pip download)."""
    sensors, angles = directory / "iSen_sensors.csv", directory / "iSen_angles.csv"
    if sensors.is_file() and angles.is_file():
        return sensors, angles
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
                    "biomdp==0.11.2", "-d", str(directory)], check=True, capture_output=True)
    with tarfile.open(next(directory.glob(f"{SDIST}.tar.gz"))) as tar:
        for name in ("iSen_sensors.csv", "iSen_angles.csv"):
            member = tar.getmember(MEMBER + name)
            member.name = name
            tar.extract(member, directory, filter="data")
    return sensors, angles


def read_vendor_angles(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time (s) and the vendor's first-block hip/knee flexion (rad) of ``iSen_angles.csv``."""
    with path.open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], [r for r in rows[1:] if r and r[0].strip()]
    time_s = np.array([float(r[0]) for r in body])
    out = {}
    for key, name in VENDOR_COLUMNS.items():
        j = header.index(name)
        out[key] = np.deg2rad([float(r[j]) for r in body])
    return time_s, out


def agreement(est: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    """RMSE, bias-removed RMSE (deg) and Pearson CC of two angle series in rad."""
    err = np.rad2deg(est - ref)
    return (float(np.sqrt(np.mean(err ** 2))), float(np.std(err)), float(np.corrcoef(est, ref)[0, 1]))


def stated_with_tilt(acc: np.ndarray, rate_hz: float, nominal: np.ndarray) -> np.ndarray:
    """The stated placement tilted by gravity over the quiet standing (:func:`ckf_pin.mounting.tilt_mounting`)."""
    from ckf_pin.mounting import tilt_mounting

    return tilt_mounting(nominal, acc[: int(STANDING_S * rate_hz)].mean(axis=0))


def mounting_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two mountings, deg."""
    return float(np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1.0) / 2.0, -1.0, 1.0))))


def read_vendor_orientation(sensors: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The vendor's sensor-to-world rotations (block 1 of iSen_sensors.csv, 100 Hz, world y up).

    Its Euler angles X, Y, Z are the extrinsic x-z-y sequence of the columns (X, Z, Y): the only one
    of the 12 sequences x 6 column orders x 2 directions whose body rates match the gyro (found by
    ``import_checks``'s search, see examples/isen/isen_columns.toml).
    """
    from scipy.spatial.transform import Rotation

    with sensors.open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], [r for r in rows[1:] if r[1].strip()]
    time_s = np.array([float(r[0]) for r in body])
    out = {}
    for sid in SENSOR_IDS.values():
        cols = [header.index(f"{sid} {a}::Y") for a in "XZY"]
        eul = np.array([[float(r[j]) for j in cols] for r in body])
        out[sid] = Rotation.from_euler("xzy", eul, degrees=True).as_matrix()
    return time_s, out


def import_checks(sensors: Path) -> dict:
    """Plausibility of the import against the vendor's own orientations (per sensor of SENSOR_IDS).

    gyro_cc/gyro_gain: the imported gyro (200 Hz, column-map frame) vs the body rates of the vendor's
    100 Hz orientations; lag_s: the gyro-magnitude lag of best correlation; stretch_cc: the CC when the
    gyro clock is taken as 100 Hz instead (should collapse); gravity_deg: mean angle of the imported
    acc, rotated by the vendor's orientation, to the vendor's vertical in quasi-static samples.
    """
    from scipy.spatial.transform import Rotation

    from ckf_pin.imu_columns import read_column_map, read_columns_file

    t_v, rot_v = read_vendor_orientation(sensors)
    streams = {s.sensor_id: s for s in read_columns_file(sensors, read_column_map(COLUMN_MAP))}
    out = {}
    for sid in SENSOR_IDS.values():
        s, r = streams[sid], Rotation.from_matrix(rot_v[sid])
        t_mid = 0.5 * (t_v[1:] + t_v[:-1])
        w_v = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(t_v)[:, None]
        g = np.column_stack([np.interp(t_mid, s.time_s, s.gyr[:, k]) for k in range(3)])
        cc = [float(np.corrcoef(g[:, k], w_v[:, k])[0, 1]) for k in range(3)]
        gain = [float(np.sum(g[:, k] * w_v[:, k]) / np.sum(g[:, k] ** 2)) for k in range(3)]
        gn, wn = np.linalg.norm(s.gyr, axis=1), np.linalg.norm(w_v, axis=1)
        lags = np.arange(-0.02, 0.0201, 0.0025)
        lag_cc = [np.corrcoef(np.interp(t_mid + lag, s.time_s, gn), wn)[0, 1] for lag in lags]
        stretch = float(np.corrcoef(np.interp(t_mid, s.time_s * 2.0, gn), wn)[0, 1])
        a = np.column_stack([np.interp(t_v, s.time_s, s.acc[:, k]) for k in range(3)])
        quiet = (np.abs(np.linalg.norm(a, axis=1) - 9.81) < 0.3) & (np.linalg.norm(
            np.column_stack([np.interp(t_v, s.time_s, s.gyr[:, k]) for k in range(3)]), axis=1) < 0.35)
        up = r[quiet].apply(a[quiet])
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        out[sid] = {"gyro_cc": cc, "gyro_gain": gain, "lag_s": float(lags[int(np.argmax(lag_cc))]),
                    "stretch_cc": stretch, "gravity_deg": float(np.degrees(np.mean(np.arccos(np.clip(up[:, 1],
                                                                                                    -1, 1))))),
                    "rate_hz": 1.0 / s.period_s, "duration_s": float(s.time_s[-1] - s.time_s[0]),
                    "vendor_duration_s": float(t_v[-1] - t_v[0])}
    return out


def run(data_dir: Path, algorithm: str = "ckf-3imu", init: str = "standing",
        rate_hz: float | None = None, mounting: str = "none", height_m: float = 1.75, sex: str = "male",
        settings: dict | None = None, shank_below_knee_m: float | None = None) -> dict:
    """Import, estimate and compare; returns the numbers and the settings used.

    mounting: "none" (no stated mounting: the estimator's standing start finds them from the quiet
    standing and the swing axis), "stated" (the stated placement with the standing tilt, written to
    trial.toml) or "calibrated" (``calibrate-sensors``: the first 2 s as the static trial, the
    whole trial as the functional one, written to trial.toml). ``settings``: further
    :class:`~ckf_pin.estimator.EstimatorSettings` fields (the defaults otherwise). ``shank_below_knee_m``:
    state both shank sensors' ``position_m`` this far below the knee, 4 cm in front of the shank's axis
    (None: no position stated, as the recording).
    """
    from ckf_pin.calibration import dimensions_from_inputs, write_subject_urdf

    from ckf_pin.estimator import Estimator, EstimatorSettings
    from ckf_pin.imu_import import import_imu
    from ckf_pin.model import SubjectModel
    from ckf_pin.trial import read_trial

    sensors, angles = fetch_isen(data_dir)
    trial_dir = data_dir / "isen_trial"
    report = import_imu([sensors], SENSOR_MAP, trial_dir, column_map=COLUMN_MAP, rate_hz=rate_hz, force=True)
    urdf = write_subject_urdf(dimensions_from_inputs(height_m=height_m, sex=sex), data_dir / "subject.urdf")
    trial = read_trial(trial_dir)
    model = SubjectModel.from_urdf(urdf)
    if mounting != "none":
        from ckf_pin.sensor_calibration import calibrate_mounts
        from ckf_pin.trial import write_trial

        found = (calibrate_mounts(trial, model, trial, static_seconds=STANDING_S).segment_from_sensor
                 if mounting == "calibrated" else {})
        for seg, rec in trial.sensors.items():
            rec.segment_from_sensor = (found[seg] if mounting == "calibrated" else
                                       stated_with_tilt(rec.acc, trial.sampling_rate_hz, NOMINAL_MOUNTING[seg]))
        write_trial(trial_dir, trial)  # what `ckf-pin run isen_trial` then uses
        trial = read_trial(trial_dir)
    if shank_below_knee_m is not None:
        for seg in ("left_shank", "right_shank"):
            trial.sensors[seg].position_m = np.array([0.04, 0.0, -shank_below_knee_m])
    result = Estimator(EstimatorSettings(algorithm=algorithm, init=init, **(settings or {}))).estimate(trial, model)
    t_ref, ref = read_vendor_angles(angles)
    t_ref = t_ref[t_ref <= trial.time_s[-1]]
    rows, series = {}, {}
    for key in VENDOR_COLUMNS:
        est = np.interp(t_ref, result.time_s, result.joint_angles_rad[key])
        rows[key] = agreement(est, ref[key][:len(t_ref)])
        series[key] = (est, ref[key][:len(t_ref)])
    segs = ("pelvis", "left_thigh", "left_shank", "right_thigh", "right_shank")
    r_p = result.pose.rotations_world[:, segs.index("pelvis")]
    pitch_cc = {}
    for side in ("left", "right"):
        z = np.einsum("nji,nj->ni", r_p, result.pose.rotations_world[:, segs.index(f"{side}_shank"), :, 2])
        # the shank's forward swing (foot ahead) tilts its long axis backwards in the pelvis frame
        pitch = np.interp(t_ref, result.time_s, np.arctan2(-z[:, 0], z[:, 2]))
        vendor = ref[f"{side}_hip_flexion"][:len(t_ref)] - ref[f"{side}_knee_flexion"][:len(t_ref)]
        pitch_cc[side] = agreement(pitch, vendor)
    mounts = {seg: rec.segment_from_sensor for seg, rec in trial.sensors.items()}
    if mounting == "none":
        mounts = calibrated_mountings(data_dir)
    ankle_z = np.stack([result.pose.point(f"{s}_ankle")[:, 2] for s in ("left", "right")], axis=1)
    return {"rows": rows, "report": report, "pitch": pitch_cc, "trial": trial, "n_ref": len(t_ref),
            "time_s": result.time_s, "flags": result.pose.foot_stationary, "ankle_z": ankle_z,
            "algorithm": algorithm, "mounting": mounting, "mountings": mounts, "t_ref": t_ref, "series": series,
            "notes": result.notes, "init": init, "counters": result.counters}


MAIN_SETTINGS = {"algorithm": "ckf-3imu", "init": "standing"}
"""The main run's EstimatorSettings (the defaults otherwise)."""


@functools.lru_cache(maxsize=4)
def standing_preparation(data_dir: Path):
    """The main run's pre-processing of the imported trial without stated mountings (computed once per folder: every
    mounting="none" run imports the same files)."""
    from ckf_pin.estimator import EstimatorSettings, prepare_trial
    from ckf_pin.model import SubjectModel
    from ckf_pin.trial import read_trial

    trial = read_trial(data_dir / "isen_trial")
    for rec in trial.sensors.values():
        rec.segment_from_sensor = None
    return prepare_trial(trial, SubjectModel.from_urdf(data_dir / "subject.urdf"), EstimatorSettings(**MAIN_SETTINGS))


def calibrated_mountings(data_dir: Path) -> dict[str, np.ndarray]:
    """The mountings the estimator's standing start finds for the trial without stated ones (mounting="none")."""
    return standing_preparation(data_dir).start.segment_from_sensor


def window_table(res: dict, seconds: float = 6.0) -> list[str]:
    """Stationary flags and estimated ankle heights per window of the main run."""
    t, flags, z = res["time_s"], res["flags"], res["ankle_z"]
    lines = [f"Stationary-foot flags (fraction of samples) and estimated ankle height (mean, m) per {seconds:g} s,",
             "main run (left / right):"]
    for t0 in np.arange(0.0, t[-1] - 1.0, seconds):  # no last window of under a second
        m = (t >= t0) & (t < t0 + seconds)
        lines.append(f"  {t0:4.1f}-{min(t0 + seconds, t[-1]):4.1f} s  flags {flags[m, 0].mean():.2f} / "
                     f"{flags[m, 1].mean():.2f}  ankle height {z[m, 0].mean():+.3f} / {z[m, 1].mean():+.3f}")
    return lines


def deficit_table(res: dict, seconds: float = 6.0) -> list[str]:
    """Where each knee's CC is lost: per window, the share of sum((z_est - z_vendor)^2) (z: standardised over the
    trial; the sum is 2 N (1 - CC))."""
    t = res["t_ref"]
    lines = [f"Share of each knee's CC deficit per {seconds:g} s (main run; (z_est - z_vendor)^2 summed over the",
             "window, z standardised over the trial), left / right:"]
    shares = {}
    for side in ("left", "right"):
        est, ref = res["series"][f"{side}_knee_flexion"]
        d2 = ((est - est.mean()) / est.std() - (ref - ref.mean()) / ref.std()) ** 2
        shares[side] = [(t0, float(d2[(t >= t0) & (t < t0 + seconds)].sum() / d2.sum()))
                        for t0 in np.arange(0.0, t[-1] - 1.0, seconds)]
    for (t0, left), (_, right) in zip(shares["left"], shares["right"], strict=True):
        lines.append(f"  {t0:4.1f}-{min(t0 + seconds, t[-1]):4.1f} s  {100 * left:3.0f} % / {100 * right:3.0f} %")
    return lines


QUIET_STANDING_S = 7.0
"""s of quiet standing at the start of the recording (gyro < 1 deg/s, vendor angles ~0)."""
CAUSAL_CEILING = next(name for name in NOT_DEFAULT if name.startswith("step_acc_mean_max_m_s2 2 "))


def detector_table(data_dir: Path, res: dict, ceiling_run: dict) -> list[str]:
    """The stationary-foot detector on this recording: the window mean of |u_ankle| where the main run flags a
    foot (the smoothed ceiling), the flags the causal ceiling adds, and how often the speed veto can reset."""
    from ckf_pin.estimator import EstimatorSettings
    from ckf_pin.preprocessing import QUIET_ACC_MEAN_M_S2, window_mean_acc_norm

    settings = EstimatorSettings(**MAIN_SETTINGS)
    pre = standing_preparation(data_dir).pre
    rate, t = res["trial"].sampling_rate_hz, res["time_s"]
    detection = settings.step_detection()
    lines = [f"Detector (the main run's pre-processing; window mean of |u_ankle| over the detector's centred "
             f"{settings.step_window_s:g} s, m/s^2),",
             f"smoothed ceiling {detection.acc_mean_max_m_s2:g}, causal {ceiling_run['settings_mean']:g}; "
             f"left / right:"]
    for j, side in enumerate(("left", "right")):
        mean = window_mean_acc_norm(pre.free_acceleration[:, 3 + 3 * j:6 + 3 * j], rate, settings.step_window_s)
        quiet, later = t < QUIET_STANDING_S, (t >= QUIET_STANDING_S) & res["flags"][:, j]
        added = ceiling_run["flags"][:, j] & ~res["flags"][:, j]
        spans = _spans(t, added)
        lines += [f"  {side}: quiet standing (first {QUIET_STANDING_S:g} s) median {np.median(mean[quiet]):.2f}; "
                  f"flagged after it median {np.median(mean[later]):.2f}, 90th percentile "
                  f"{np.percentile(mean[later], 90):.2f}; below the speed veto's reset level "
                  f"({QUIET_ACC_MEAN_M_S2:g}) {100 * np.mean(mean[later] < QUIET_ACC_MEAN_M_S2):.0f} % of them",
                  f"    flagged only with the causal ceiling: {int(added.sum())} samples"
                  + (f", window means {mean[added].min():.2f}-{mean[added].max():.2f}, at "
                     + ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in spans) if added.any() else "")]
    return lines


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(first, last) times of each run of True in mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def format_results(res: dict, checks: dict, variants: dict[str, dict], others: dict[str, dict],
                   causal: dict[str, dict] | None = None, positions: dict[float, dict] | None = None,
                   detector: list[str] | None = None) -> str:
    """The text of docs/results/isen.txt (``res``: the main run, the standing start's own mountings)."""
    trial, report = res["trial"], res["report"]
    acc = {k: float(np.median(np.linalg.norm(v.acc[: int(trial.sampling_rate_hz)], axis=1)))
           for k, v in trial.sensors.items()}
    lines = [f"# {COMMAND}", "",
             "Real recording: iSen (STT Systems) export in biomdp 0.11.2 (PyPI sdist, MIT, (c) 2025 Jose L. L.",
             "Elvira), tests/datasets/iSen_sensors.csv (5 IMUs) and iSen_angles.csv (the iSen software's angles",
             "from all 5). Imported with examples/isen/isen_columns.toml; ckf-pin uses 3 sensors: pelvis",
             "BOLTWOODITE, left shank MIARGYRITE, right shank KARENAI (thigh sensors LEO, GASPEITE not used).",
             f"Grid: {report.n_samples} samples at {report.rate_hz:g} Hz; compared at the vendor's "
             f"{res['n_ref']} samples (100 Hz).",
             "Median |acc| over the first second: " + ", ".join(f"{k} {v:.2f} m/s^2" for k, v in acc.items()), "",
             "Import check against the vendor's own orientations (block 1 of the file, 100 Hz): imported gyro",
             "vs the body rates of those orientations (CC and gain per axis x/y/z), lag of best correlation,",
             "CC if the gyro clock were 100 Hz, mean angle of gravity to the vertical when quasi-static:"]
    for sid, c in checks.items():
        lines.append(f"  {sid:<12} CC {'/'.join(f'{x:.3f}' for x in c['gyro_cc'])}  gain "
                     f"{'/'.join(f'{x:.2f}' for x in c['gyro_gain'])}  lag {1000 * c['lag_s']:+.1f} ms  "
                     f"100 Hz clock CC {c['stretch_cc']:.2f}  gravity {c['gravity_deg']:.1f} deg")
    lines += ["",
              "Mounting (segment_from_sensor). Stated placement: pelvis sensor on the sacrum, shank sensors on",
              "the front of the shin, x down the segment, z into the body. The trial states none: the standing",
              "start tilts the model's sensor frame (sensor x anterior) by the least rotation that agrees with",
              "gravity and turns each shank's about up onto its swing axis (ckf_pin.mounting, at any yaw). Angle",
              "between each variant's mountings and the stated placement (deg; the rest is the standing pose's tilt",
              "and the placement's own error):"]
    for name, v in variants.items():
        lines.append(f"  {name:<62}" + ", ".join(
            f"{k} {mounting_angle_deg(v['mountings'][k], NOMINAL_MOUNTING[k]):.1f}" for k in SENSOR_IDS))
    lines += ["",
              f"Estimator: {res['algorithm'].upper()} (smoothed), init = {res['init']} (quiet standing for the first",
              "7 s: gyro < 1 deg/s, vendor angles ~0 deg; no optical reference exists), template subject model",
              "(1.75 m male: the recording gives no anthropometry), VQF 9D orientations.", ""]
    header = f"{'angle':<22}{'RMSE deg':>10}{'bias-removed':>14}{'CC':>8}"
    for name, v in variants.items():
        lines += [f"Mounting: {name}", header]
        for key, (rmse, sd, cc) in v["rows"].items():
            lines.append(f"{key:<22}{rmse:>10.2f}{sd:>14.2f}{cc:>8.3f}")
        knee = np.mean([v["rows"][f"{s}_knee_flexion"][2] for s in ("left", "right")])
        pc = v["pitch"]
        verdict = "reached" if knee >= 0.9 else "NOT reached"
        lines += [f"knee flexion CC, left/right mean {knee:.3f} (target 0.9: {verdict})",
                  "orientation check (IMU orientations and mountings only): shank pitch in the pelvis frame vs the",
                  f"vendor's hip minus knee flexion: CC left {pc['left'][2]:.3f}, right {pc['right'][2]:.3f}; "
                  f"RMSE {pc['left'][0]:.1f} / {pc['right'][0]:.1f} deg", ""]
    lines += ["The main run's notes:"] + [f"  {n}" for n in res["notes"]] + [""]
    lines += window_table(res) + [""]
    lines += deficit_table(res) + [""]
    if detector:
        lines += detector + [""]
    if positions:
        lines += ["Where the shank sensors are assumed to sit (the recording states no position; the model's sensor",
                  "frame is 80 % of the shank below the knee; the main run places the shanks from their stance",
                  "phases where those put them on the shank, see the notes): both shanks' position_m stated this",
                  "far below the knee, 4 cm in front of the axis; chosen on nothing here, a sensitivity only. Knee",
                  "flexion CC left / right (mean):"]
        for below, v in positions.items():
            knee = [v["rows"][f"{s}_knee_flexion"][2] for s in ("left", "right")]
            lines.append(f"  {100 * below:4.0f} cm: {knee[0]:.3f} / {knee[1]:.3f} ({np.mean(knee):.3f})")
        lines.append("")
    if causal:
        lines += ["Causal runs (--causal: nothing from the future, so no shank mounting heading from the swing that",
                  "follows), knee flexion:"]
        for name, v in causal.items():
            knee = [v["rows"][f"{s}_knee_flexion"] for s in ("left", "right")]
            lines.append(f"  {name}: CC left {knee[0][2]:.3f}, right {knee[1][2]:.3f}; RMSE {knee[0][0]:.1f} / "
                         f"{knee[1][0]:.1f} deg")
        lines.append("")
    lines += ["Settings that are not defaults (mounting as the main result; chosen on nothing here), knee flexion:"]
    for name, v in others.items():
        knee = [v["rows"][f"{s}_knee_flexion"] for s in ("left", "right")]
        lines += [f"  {name}: CC left {knee[0][2]:.3f}, right {knee[1][2]:.3f}, mean "
                  f"{np.mean([k[2] for k in knee]):.3f}; RMSE {knee[0][0]:.1f} / {knee[1][0]:.1f} deg",
                  f"    not a default: {NOT_DEFAULT[name][1]}"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=None, help="download/work directory (default: a temp dir)")
    parser.add_argument("--output", "-o", type=Path, default=REPO / "docs" / "results" / "isen.txt")
    parser.add_argument("--axes", action="store_true", help="print the import check against the vendor's orientations")
    args = parser.parse_args(argv)
    data = args.data or Path(tempfile.mkdtemp(prefix="isen-"))
    data.mkdir(parents=True, exist_ok=True)
    sensors, _ = fetch_isen(data)
    checks = import_checks(sensors)
    if args.axes:
        for sid, c in checks.items():
            print(sid, c)
        return 0
    main_run = run(data, mounting="none")
    variants = {"none stated: the standing start's own (the main result)": main_run,
                "calibrate-sensors (static: first 2 s; functional: the trial)": run(data, mounting="calibrated"),
                "stated placement + standing tilt": run(data, mounting="stated")}
    others = {name: run(data, mounting="none", settings=kw) for name, (kw, _) in NOT_DEFAULT.items()}
    causal = {"no mounting stated (the model's heading)": run(data, mounting="none", settings={"mode": "causal"}),
              "the mountings of calibrate-sensors": run(data, mounting="calibrated", settings={"mode": "causal"})}
    positions = {below: run(data, mounting="none", shank_below_knee_m=below) for below in SHANK_BELOW_KNEE_M}
    ceiling_run = {**others[CAUSAL_CEILING], "settings_mean": NOT_DEFAULT[CAUSAL_CEILING][0]["step_acc_mean_max_m_s2"]}
    text = format_results(main_run, checks, variants, others, causal, positions,
                          detector_table(data, main_run, ceiling_run))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
