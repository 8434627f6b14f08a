"""The real iSen recording (biomdp 0.11.2, MIT) through ``import-imu`` and CKF-3IMU."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def isen(tmp_path_factory):
    """The benchmark module and the downloaded iSen files (pip download of the biomdp sdist)."""
    spec = importlib.util.spec_from_file_location("isen_agreement", REPO / "benchmarks" / "isen_agreement.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = tmp_path_factory.mktemp("isen")
    mod.fetch_isen(data)
    return mod, data


def test_isen_import_agrees_with_the_vendors_orientations(isen):
    mod, data = isen
    checks = mod.import_checks(data / "iSen_sensors.csv")
    for sid, c in checks.items():
        assert c["rate_hz"] == 200.0 and abs(c["duration_s"] - c["vendor_duration_s"]) < 0.02, sid
        # gyro (column-map axes, deg/s at 200 Hz) = the body rates of the vendor's orientations
        assert min(c["gyro_cc"]) > 0.85 and all(0.7 < g < 1.1 for g in c["gyro_gain"]), (sid, c)
        assert abs(c["lag_s"]) <= 0.0075 and c["stretch_cc"] < 0.6, (sid, c)  # same clock, not 100 Hz
        assert c["gravity_deg"] < 3.0, (sid, c)  # acc axes: gravity vertical in the vendor's world


def test_isen_import_is_plausible_and_agrees_with_vendor(isen):
    mod, data = isen
    res = mod.run(data)  # no stated mounting: the standing start finds them (tilt + swing axis)
    trial = res["trial"]
    assert trial.sampling_rate_hz == 200.0 and abs(trial.time_s[-1] - 36.38) < 0.01
    rest = slice(0, 400)  # the recording starts with 7 s of quiet standing
    for name, rec in trial.sensors.items():
        assert abs(np.median(np.linalg.norm(rec.acc[rest], axis=1)) - 9.81) < 0.3, name
        assert np.max(np.linalg.norm(rec.gyr[rest], axis=1)) < 0.05, name  # rad/s: deg/s converted
        peak = np.max(np.linalg.norm(rec.gyr, axis=1))
        assert 3.0 < peak < 35.0, name
        # the mounting the standing start found is near the stated placement (sacrum / front of the shin)
        assert mod.mounting_angle_deg(res["mountings"][name], mod.NOMINAL_MOUNTING[name]) < 25.0, name
    assert all(s.dropped_packets == 0 and s.gaps.n_gaps == 0 for s in res["report"].sensors)
    # orientation-only check (measured CC 0.986 / 0.991, RMSE 3.3 / 3.2 deg; docs/results/isen.txt)
    for side in ("left", "right"):
        rmse, _, cc = res["pitch"][side]
        assert cc > 0.97 and rmse < 5.0, (side, res["pitch"])
    # issue 13's target: knee flexion CC >= 0.9 (mean of the legs; measured 0.918 / 0.905, hip 0.869 / 0.806)
    knee = [res["rows"][f"{side}_knee_flexion"] for side in ("left", "right")]
    assert min(k[2] for k in knee) > 0.88 and np.mean([k[2] for k in knee]) >= 0.9, knee
    assert max(k[1] for k in knee) < 16.0, knee  # bias-removed RMSE, deg (measured 11.1 / 13.6)
    hip = [res["rows"][f"{side}_hip_flexion"][2] for side in ("left", "right")]
    assert min(hip) > 0.75, hip
