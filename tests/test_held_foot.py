"""A foot held still in the air: the leg-raise movement and the floor gate of stationary feet."""

import numpy as np
import pytest
from ckf_pin.urdf import template_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.ckf import FOOT_TOUCHDOWN, C, FilterSettings, measurement_rows, new_counters, new_workspace
from ckf_pin.conventions import POINTS
from ckf_pin.estimator import Estimator, EstimatorSettings
from ckf_pin.evaluation import angle_metrics
from ckf_pin.movements import synthesize

FLOOR_Z = 0.08


def test_a_stationary_foot_in_the_air_gets_no_floor_row():
    settings = FilterSettings(algorithm="ckf-3imu+d", floor_gate_m=0.05)
    ws, P = new_workspace(), np.eye(18)
    x = np.zeros(18)
    x[5], x[8] = FLOOR_Z + 0.20, FLOOR_Z + 0.01  # left ankle 20 cm up, right ankle on the floor
    counters = new_counters()
    n = measurement_rows(ws, settings.core(), x, P, np.array([1, 1], np.int8), FLOOR_Z, 0.9, counters)
    # both feet keep their ZUPT rows (velocities 12-17); only the right, on the floor, has a floor row (8)
    assert n == 7 and sorted(ws.row_index[:n, 0].tolist()) == [8, 12, 13, 14, 15, 16, 17]
    assert counters[C.floor_rows_skipped] == 1
    # without the gate (the paper), both feet are pulled to the floor
    off = FilterSettings(algorithm="ckf-3imu+d", floor_gate_m=0.0)
    n = measurement_rows(ws, off.core(), x, P, np.array([1, 1], np.int8), FLOOR_Z, 0.9, new_counters())
    assert n == 8 and sorted(ws.row_index[:n, 0].tolist()) == [5, 8, 12, 13, 14, 15, 16, 17]
    # the other foot not on the floor: the raised foot keeps its floor row (drift cannot lift both feet)
    counters = new_counters()
    n = measurement_rows(ws, settings.core(), x, P, np.array([1, 0], np.int8), FLOOR_Z, 0.9, counters)
    assert n == 4 and sorted(ws.row_index[:n, 0].tolist()) == [5, 12, 13, 14]
    assert counters[C.floor_rows_skipped] == 0
    # the other foot touching down counts as on the floor
    n = measurement_rows(ws, settings.core(), x, P, np.array([1, FOOT_TOUCHDOWN], np.int8), FLOOR_Z, 0.9,
                         new_counters())
    assert sorted(ws.row_index[:n, 0].tolist()) == [8, 12, 13, 14]
    # the mirror: the right foot up, the left on the floor
    x[5], x[8] = FLOOR_Z + 0.01, FLOOR_Z + 0.20
    n = measurement_rows(ws, settings.core(), x, P, np.array([1, 1], np.int8), FLOOR_Z, 0.9, new_counters())
    assert sorted(ws.row_index[:n, 0].tolist()) == [5, 12, 13, 14, 15, 16, 17]
    # 2 cm apart (under the 5 cm gate): both keep their floor rows
    x[5], x[8] = FLOOR_Z, FLOOR_Z + 0.02
    n = measurement_rows(ws, settings.core(), x, P, np.array([1, 1], np.int8), FLOOR_Z, 0.9, new_counters())
    assert n == 8


def test_the_paper_setting_keeps_every_floor_row():
    core = EstimatorSettings(paper=True).filter_settings(0.1).core()
    assert core.floor_gate_m == 0.0


def test_leg_raises_hold_a_still_foot_in_the_air():
    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("leg-raise-hold", model, duration_s=30.0, seed=1)
    rate = ref.sampling_rate_hz
    for side in ("left", "right"):
        ankle = ref.reference.points_world[:, POINTS.index(f"{side}_ankle")]
        speed = np.linalg.norm(np.gradient(ankle, axis=0), axis=1) * rate
        held = (speed < 0.01) & (ankle[:, 2] > FLOOR_Z + 0.1)
        assert held.sum() >= 1.0 * rate  # at least a second held still, 10 cm or more above stance
        flags = ref.reference.foot_stationary[:, ("left", "right").index(side)]
        assert not flags[held].any()  # not a contact
        assert np.allclose(ankle[flags][:, 2], FLOOR_Z)  # every contact is on the floor, where it stood
        assert np.ptp(ankle[flags][:, :2], axis=0).max() < 1e-9


@pytest.fixture(scope="module")
def raise_trial(realistic_trial):
    return realistic_trial("leg-raise-hold", 20.0)


def _knee_error_deg(trial, model, **settings) -> tuple[float, dict]:
    result = Estimator(EstimatorSettings(algorithm="ckf-3imu+d", **settings)).estimate(trial, model)
    rows = {r["joint"]: r for r in angle_metrics(result.pose, trial.reference) if r["side"] == "mean"}
    return rows["knee_flexion"]["rmse_bias_removed_deg"], result.counters


@pytest.mark.parametrize("mode", ["smoothed", "causal"])
def test_the_floor_gate_keeps_a_held_foot_in_the_air(raise_trial, mode):
    trial, model = raise_trial
    gated, counters = _knee_error_deg(trial, model, mode=mode)
    pulled, counters_off = _knee_error_deg(trial, model, mode=mode, floor_gate_m=0.0)
    assert counters["floor_rows_skipped"] > 0 and counters_off["floor_rows_skipped"] == 0
    assert pulled > 15.0  # each held foot pulled to the floor: the knee wrong by tens of degrees
    assert gated < 10.0 and gated < pulled / 2


@pytest.mark.parametrize("value", [-0.1, 11.0, float("nan")])
def test_bad_floor_gates_are_refused(value):
    with pytest.raises(InputError, match="floor_gate_m"):
        EstimatorSettings(floor_gate_m=value)


def test_the_smoothed_mean_ceiling_keeps_a_slowly_moving_raised_foot_unflagged(realistic_trial):
    """Seed 1's raises: with the causal ceiling (2 m/s²) the smoothed detector flags a foot that still moves
    (its |u_ankle| smooth, under 2 m/s²), and the knee follows the clamp; the smoothed ceiling does not."""
    trial, model = realistic_trial("leg-raise-hold", 20.0, seed=1)
    rate = trial.sampling_rate_hz
    moving = np.stack([np.linalg.norm(np.gradient(trial.reference.points_world[:, POINTS.index(f"{s}_ankle")],
                                                  axis=0), axis=1) * rate > 0.05 for s in ("left", "right")], axis=1)
    found = {}
    for name, ceiling in (("smoothed", None), ("causal", 2.0)):
        result = Estimator(EstimatorSettings(algorithm="ckf-3imu+d", step_acc_mean_max_m_s2=ceiling)).estimate(
            trial, model)
        rows = {r["joint"]: r for r in angle_metrics(result.pose, trial.reference) if r["side"] == "mean"}
        found[name] = (int(np.sum(result.pose.foot_stationary & moving)), rows["knee_flexion"]["rmse_bias_removed_deg"])
    assert found["causal"][0] >= 30 and found["smoothed"][0] <= 10
    assert found["smoothed"][1] < found["causal"][1] - 1.0
