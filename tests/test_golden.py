"""The filter core reproduces the estimates recorded before its rewrite (issue 9, item 7).

The golden files were recorded by ``python tests/golden/record.py`` at commit 30653e5 (the
commit before the single-implementation core). The cases exercise distance dropouts
(``distances_missing``), outliers rejected by reach and by the innovation gate, the
constraint step guard (``constraint_failures``), the knee range-of-motion rows, the paper's
fold and cap, the projection solver and the three distance-noise modes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ckf_pin.examples import example_path

from ckf_pin import SubjectModel
from ckf_pin.estimator import Estimator, EstimatorSettings
from ckf_pin.trial import read_trial

GOLDEN = Path(__file__).parent / "golden"
def _recorder():
    """tests/golden/record.py, whose CONFIGS and CASES recorded the files (one definition of both)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("golden_record", GOLDEN / "record.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_RECORD = _recorder()
CONFIGS = _RECORD.CONFIGS
LEGACY = {"angular_acceleration": "backward", "mode": "causal", "step_gyro_max_rad_s": None,
          "step_acc_mean_max_m_s2": 0.0, "gate_reacquire_samples": 0, "sigma2_acc": 100.0,
          "step_min_run_samples": 6, "step_speed_max_m_s": None, "scale_large_constraint_steps": False,
          "pelvis_height_prior_m2": 0.1, "floor_gate_m": 0.0}
"""Settings whose default changed since the recording (issues 10, 13), or may change (the pelvis-height prior,
the paper's still), pinned to the recorded behaviour."""
CASES = tuple(_RECORD.CASES)


@pytest.fixture(scope="module")
def trials():
    out = {}
    for case in CASES:
        trial = read_trial(example_path("treadmill_walk") if case == "example" else GOLDEN / "trials" / case)
        out[case] = (trial, SubjectModel.from_urdf(_RECORD.EXAMPLE_MODEL if case == "example" else trial.model_path))
    return out


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("case", CASES)
def test_core_reproduces_the_recorded_estimates(trials, case, config):
    golden = np.load(GOLDEN / f"{case}__{config}.npz")
    trial, model = trials[case]
    result = Estimator(EstimatorSettings(**CONFIGS[config], **LEGACY)).estimate(trial, model)
    np.testing.assert_allclose(result.state, golden["state"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.covariance_diagonal, golden["covariance_diagonal"], rtol=1e-7, atol=1e-12)
    recorded = dict(zip(golden["counter_names"].tolist(), golden["counters"].tolist(), strict=True))
    for name, value in recorded.items():
        assert result.counters[name] == value, name


def test_the_cases_reach_every_branch():
    """The recorded runs did exercise what the golden test claims to cover."""
    total: dict[str, int] = {}
    for case in CASES:
        for config in CONFIGS:
            golden = np.load(GOLDEN / f"{case}__{config}.npz")
            for name, value in zip(golden["counter_names"].tolist(), golden["counters"].tolist(), strict=True):
                total[name] = total.get(name, 0) + int(value)
    for name in ("distances_missing", "distances_rejected_reach", "distances_rejected_gate", "rom_active",
                 "constraint_failures"):
        assert total[name] > 0, name


@pytest.mark.parametrize("case", ["high-knee-jog", "jog-noisy"])
def test_scaled_constraint_steps_keep_the_legs_together_where_the_guard_gave_up(trials, case):
    """CKF-3IMU on the recorded cases where the 0.5 m step guard abandoned constraint updates (37 and 20
    times): the thigh then stretched by 0.56 m and 0.18 m. Scaling such a step down to 0.5 m and going on
    (the default, ``scale_large_constraint_steps``) leaves no failure and the thigh within 4 cm."""
    trial, model = trials[case]
    lengths = {}
    for scale in (False, True):
        settings = EstimatorSettings(**CONFIGS["imu-default"], **{**LEGACY, "scale_large_constraint_steps": scale})
        result = Estimator(settings).estimate(trial, model)
        pose = result.pose
        stretch = max(float(np.max(np.abs(np.linalg.norm(pose.point(f"{s}_hip") - pose.point(f"{s}_knee"), axis=1)
                                          - model.thigh_length_m(s)))) for s in ("left", "right"))
        lengths[scale] = (result.counters["constraint_failures"], stretch)
    assert lengths[False][0] > 0 and lengths[False][1] > 0.15, lengths
    assert lengths[True][0] == 0 and lengths[True][1] < 0.04, lengths
    assert EstimatorSettings().filter_settings().scale_large_constraint_steps
    assert not EstimatorSettings(paper=True).filter_settings().scale_large_constraint_steps
