"""The filter core: one implementation, validated settings, real streaming, model knee limits (issue 9)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from ckf_pin.urdf import template_path

from ckf_pin import InputError, SubjectModel
from ckf_pin.ckf import COUNTER_NAMES, FilterSettings
from ckf_pin.cli import main
from ckf_pin.conventions import SENSORS
from ckf_pin.estimator import Estimator, EstimatorSettings, StreamingEstimator, StreamSample
from ckf_pin.initialisation import ReferenceStart
from ckf_pin.movements import synthesize
from ckf_pin.simulate import SimulationSettings, simulate_trial


@pytest.fixture(scope="module")
def template_model() -> SubjectModel:
    return SubjectModel.from_urdf(template_path())


def _walk(model, seconds=8.0, standing=0.0, seed=7, **sim):
    ref = synthesize("walk", model, duration_s=seconds, seed=seed, standing_start_s=standing)
    return simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(seed=seed, **sim))


def _stream(settings, trial, model, **start):
    stream = StreamingEstimator(settings)
    stream.start(model, trial.sampling_rate_hz, distance_sigma_m=trial.distance_sigma_m,
                 position_m={s: trial.sensors[s].position_m for s in SENSORS}, **start)
    samples = (StreamSample.from_trial(trial, k) for k in range(trial.n_samples))  # no access to the future
    estimates = list(stream.run(samples))
    assert [e.index for e in estimates] == list(range(trial.n_samples))
    return np.array([e.state for e in estimates]), np.array([e.foot_stationary for e in estimates])


@pytest.mark.parametrize("algorithm", ["ckf-3imu+d", "ckf-3imu"])
def test_stream_equals_batch_causal_reference_start(template_model, algorithm):
    trial = _walk(template_model, sigma_dist_m=0.1, dropout_fraction=0.2, outlier_fraction=0.02)
    assert np.isnan(trial.distances_m).any()
    settings = EstimatorSettings(algorithm=algorithm)
    batch = Estimator(settings.causal()).estimate(trial, template_model)
    states, flags = _stream(settings, trial, template_model,
                            reference_start=ReferenceStart.from_reference(trial.reference),
                            segment_from_sensor={s: trial.sensors[s].segment_from_sensor for s in SENSORS})
    np.testing.assert_allclose(states, batch.state, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(flags, batch.pose.foot_stationary)
    if algorithm == "ckf-3imu+d":
        assert batch.counters["distances_missing"] > 0


def test_stream_equals_batch_causal_standing_start_with_online_vqf(template_model):
    """No quaternions (VQF's causal filter, 9D), a standing start, distance dropouts."""
    trial = _walk(template_model, standing=1.5, sigma_dist_m=0.05, dropout_fraction=0.1, orientation="none")
    assert all(trial.sensors[s].quat_wxyz is None for s in SENSORS)
    settings = EstimatorSettings(init="standing")
    batch = Estimator(settings.causal()).estimate(replace(trial, reference=None), template_model)
    states, _ = _stream(settings, trial, template_model,
                        segment_from_sensor={s: trial.sensors[s].segment_from_sensor for s in SENSORS})
    np.testing.assert_allclose(states, batch.state, rtol=0, atol=1e-9)
    # and the causal estimate differs from the offline one (the stream does not see the future)
    offline = Estimator(settings).estimate(replace(trial, reference=None), template_model)
    assert np.abs(offline.state - batch.state).max() > 1e-6


def test_stream_refusals(template_model):
    stream = StreamingEstimator(EstimatorSettings())
    with pytest.raises(InputError, match="start"):
        stream.push(StreamSample({s: np.zeros(3) for s in SENSORS}, {s: np.zeros(3) for s in SENSORS}))
    with pytest.raises(InputError, match="reference_start"):
        stream.start(template_model, 100.0)
    with pytest.raises(InputError, match="sampling_rate_hz"):
        StreamingEstimator(EstimatorSettings(init="standing")).start(template_model, -1.0)
    standing = StreamingEstimator(EstimatorSettings(init="standing"))
    standing.start(template_model, 100.0)
    sample = StreamSample({s: np.array([0.0, 0.0, 9.81]) for s in SENSORS}, {s: np.zeros(3) for s in SENSORS},
                          distances_m=np.array([0.8, 0.8]))
    assert standing.push(sample) == []  # waiting for the standing second
    with pytest.raises(InputError, match="standing"):
        standing.finish()


UNJITTED = r"""
import json, sys
import numpy as np
from ckf_pin.urdf import template_path
from ckf_pin import SubjectModel
from ckf_pin.estimator import Estimator, EstimatorSettings
from ckf_pin.movements import synthesize
from ckf_pin.simulate import SimulationSettings, simulate_trial
model = SubjectModel.from_urdf(template_path())
ref = synthesize("walk", model, duration_s=1.5, seed=3)
trial = simulate_trial(ref.time_s, 100.0, ref.reference, model,
                       SimulationSettings(sigma_dist_m=0.0, dropout_fraction=0.2, outlier_fraction=0.05,
                                          outlier_factor=0.7, seed=3))
out = {}
for name, kwargs in (("d", {}), ("imu", {"algorithm": "ckf-3imu"}), ("projection", {"solver": "projection"})):
    r = Estimator(EstimatorSettings(**kwargs)).estimate(trial, model)
    out[name] = {"state": r.state.tolist(), "counters": r.counters}
print("RESULT " + json.dumps(out))
"""


def _run_core(disable_jit: bool) -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable_jit else "0")
    done = subprocess.run([sys.executable, "-P", "-c", UNJITTED], capture_output=True, text=True, env=env, check=True,
                          timeout=600)
    line = next(ln for ln in done.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def test_the_same_source_runs_uncompiled():
    """NUMBA_DISABLE_JIT=1 runs the very functions the compiled run uses, with the same numbers."""
    compiled, python = _run_core(False), _run_core(True)
    for name in compiled:
        np.testing.assert_allclose(np.array(python[name]["state"]), np.array(compiled[name]["state"]), rtol=0,
                                   atol=1e-9)
        assert python[name]["counters"] == compiled[name]["counters"]
    assert compiled["d"]["counters"]["distances_rejected_gate"] + compiled["d"]["counters"]["distances_missing"] > 0


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"algorithm": "ckf-3imu+D"}, "algorithm"),
    ({"solver": "SCKF"}, "solver"),
    ({"solver": "magic"}, "solver"),
    ({"init": "sitting"}, "init"),
    ({"distance_noise": "loud"}, "distance_noise"),
    ({"mode": "offline"}, "mode"),
    ({"sigma_dist_m": -5.0}, "sigma_dist_m"),
    ({"sigma_dist_m": float("nan")}, "sigma_dist_m"),
    ({"sigma_dist_m": True}, "sigma_dist_m"),
    ({"sigma2_acc": 0.0}, "sigma2_acc"),
    ({"sigma2_acc": float("inf")}, "sigma2_acc"),
    ({"paper": 1}, "paper"),
    ({"lever_arm": "yes"}, "lever_arm"),
])
def test_settings_are_validated(kwargs, field):
    with pytest.raises(InputError) as info:
        EstimatorSettings(**kwargs)
    assert info.value.field == field and "expected" in str(info.value)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"r_zupt": -1.0}, "r_zupt"), ({"sckf_max_iterations": 1.5}, "sckf_max_iterations"),
    ({"sckf_max_iterations": True}, "sckf_max_iterations"), ({"knee_fold_paper": 0}, "knee_fold_paper"),
    ({"chi2_gate": 0.0}, "chi2_gate"), ({"solver": "SCKF"}, "solver")])
def test_filter_settings_are_validated(kwargs, field):
    with pytest.raises(InputError) as info:
        FilterSettings(**kwargs)
    assert info.value.field == field


def test_valid_settings_pass_and_name_allowed_values():
    EstimatorSettings(algorithm="ckf-3imu", solver="projection", sigma_dist_m=0, paper=True, lever_arm=None)
    with pytest.raises(InputError, match="'sckf', 'projection'"):
        EstimatorSettings(solver="SCKF")


def test_cli_refuses_bad_numbers(tmp_path, capsys):
    from ckf_pin.examples import example_path

    out = tmp_path / "e.csv"
    assert main(["run", str(example_path("treadmill_walk")), "--sigma-dist", "-5", "-o", str(out)]) == 2
    assert "sigma_dist_m" in capsys.readouterr().err and not out.exists()


def test_counters_are_defined_once(template_model):
    trial = _walk(template_model, seconds=3.0, sigma_dist_m=0.1)
    result = Estimator(EstimatorSettings(mode="causal")).estimate(trial, template_model)
    assert tuple(result.counters) == COUNTER_NAMES
    smoothed = Estimator().estimate(trial, template_model)
    assert tuple(smoothed.counters)[:len(COUNTER_NAMES)] == COUNTER_NAMES
    assert all(name.removeprefix("backward_") in COUNTER_NAMES for name in smoothed.counters)


def test_knee_limits_come_from_the_urdf(tmp_path, template_model):
    """A model whose knee stops at 45 deg bounds the estimate (the filter used to hard-code 0-160 deg)."""
    import re

    text = template_path().read_text()
    stiff = re.sub(r'(<joint name="(?:left|right)_knee_flexion".*?upper=")([0-9.eE+-]+)"',
                   rf'\g<1>{float(np.deg2rad(45.0))!r}"', text, flags=re.S)
    assert stiff != text
    path = tmp_path / "stiff.urdf"
    path.write_text(stiff)
    stiff_model = SubjectModel.from_urdf(path)
    assert stiff_model.knee_limits_rad("left")[1] == pytest.approx(np.deg2rad(45))
    trial = _walk(template_model, seconds=8.0, seed=1, sigma_dist_m=0.0)

    def knee_max_deg(algorithm, model):
        r = Estimator(EstimatorSettings(algorithm=algorithm)).estimate(trial, model)
        return np.rad2deg(max(r.joint_angles_rad[f"{s}_knee_flexion"].max() for s in ("left", "right")))

    # measured: free 65.6 / 62.7 deg; limited 48.2 (CKF-3IMU+D: the SCKF leaves a residual) / 45.0
    assert knee_max_deg("ckf-3imu", template_model) > 55.0
    assert knee_max_deg("ckf-3imu", stiff_model) < 45.5
    assert knee_max_deg("ckf-3imu+d", template_model) > 55.0
    assert knee_max_deg("ckf-3imu+d", stiff_model) < 50.0


def test_a_run_continued_on_new_arrays_equals_one_run(template_model):
    """ConstrainedKalmanFilter.run called twice (a chunked run) predicts the first sample of the second call."""
    from ckf_pin.estimator import build_filter, pack_geometry, prepare_trial

    trial = _walk(template_model, seconds=4.0, sigma_dist_m=0.1)
    settings = EstimatorSettings(mode="causal")
    prepared = prepare_trial(trial, template_model, settings)
    geo = pack_geometry(prepared.geometry)
    pre = prepared.pre
    whole, _ = build_filter(settings, prepared.start, 100.0, 0.1).run(pre.free_acceleration, pre.foot_stationary,
                                                                      prepared.distances_m, geo)
    kf = build_filter(settings, prepared.start, 100.0, 0.1)
    parts = [kf.run(pre.free_acceleration[a:b], pre.foot_stationary[a:b], prepared.distances_m[a:b], geo[a:b])[0]
             for a, b in ((0, 137), (137, 250), (250, trial.n_samples))]
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-12)


def test_stream_and_chunks_equal_batch_where_the_speed_veto_fires(template_model, tmp_path):
    """The shuffle's slow glides (seed 2 of the hard suite, realistic sensors) are where the speed veto
    refuses flags: the streaming estimator and the chunked causal run give the batch's flags and states."""
    from ckf_pin.chunked import run_causal_chunked
    from ckf_pin.estimator import write_estimate
    from ckf_pin.trial import read_csv, write_trial

    ref = synthesize("shuffle", template_model, duration_s=30.0, seed=2, knee_non_hinge_deg=4.0)
    trial = simulate_trial(ref.time_s, 100.0, ref.reference, template_model,
                           SimulationSettings(sigma_dist_m=0.1, seed=2, orientation_error_deg=1.0,
                                              sensor_offsets=True, gyro_bias_dps=0.5))
    settings = EstimatorSettings(mode="causal")
    batch = Estimator(settings).estimate(trial, template_model)
    unvetoed = Estimator(replace(settings, step_speed_max_m_s=None)).estimate(trial, template_model)
    changed = int(np.sum(batch.pose.foot_stationary != unvetoed.pose.foot_stationary))
    assert changed > 0  # the veto acts on this trial
    states, flags = _stream(settings, trial, template_model,
                            reference_start=ReferenceStart.from_reference(trial.reference),
                            segment_from_sensor={s: trial.sensors[s].segment_from_sensor for s in SENSORS})
    np.testing.assert_array_equal(flags, batch.pose.foot_stationary)
    np.testing.assert_allclose(states, batch.state, rtol=0, atol=1e-9)
    write_trial(tmp_path / "t", trial, model_file=str(template_path()))
    write_estimate(tmp_path / "whole.csv", batch)
    header, expected = read_csv(tmp_path / "whole.csv")
    for chunk_rows in (7, 50, 333):
        run_causal_chunked(tmp_path / "t", template_model, settings, tmp_path / "chunked.csv", chunk_rows=chunk_rows)
        h, got = read_csv(tmp_path / "chunked.csv")
        assert h == header and np.nanmax(np.abs(got - expected)) <= 1e-6, chunk_rows


def test_the_gate_cannot_lock_out_correct_distances(template_model):
    """A confident, wrong prior (the left ankle moved by 0.3 m with P = 1e-6 I, a tiny process noise
    keeping it confident) makes every exact distance an outlier to the chi² gate: without
    re-acquisition they stay refused and the knee stays wrong; with the default re-acquisition the
    distance is taken back after 5 refusals and the knee ends as good as with no gate (issue 10)."""
    from ckf_pin.angles import joint_angles_rad
    from ckf_pin.estimator import build_filter, pack_geometry, poses_from_states, prepare_trial

    trial = _walk(template_model, seconds=8.0, sigma_dist_m=0.0, imu_noise="none")
    truth = joint_angles_rad(trial.reference.rotations_world)["left_knee_flexion"]

    def run(**kw):
        settings = EstimatorSettings(mode="causal", sigma2_acc=1e-3, **kw)
        prepared = prepare_trial(trial, template_model, settings)
        kf = build_filter(settings, prepared.start, 100.0, 0.0)
        geo, pre, dist = pack_geometry(prepared.geometry), prepared.pre, prepared.distances_m
        parts = [kf.run(pre.free_acceleration[:200], pre.foot_stationary[:200], dist[:200], geo[:200])[0]]
        kf.x[3:6] += np.array([0.3, 0.0, 0.0])
        kf.P[:, :] = 1e-6 * np.eye(18)
        parts.append(kf.run(pre.free_acceleration[200:], pre.foot_stationary[200:], dist[200:], geo[200:])[0])
        pose = poses_from_states(np.concatenate(parts), pre.rotations, prepared.geometry, pre.foot_stationary,
                                 {s: template_model.knee_axis_thigh(s) for s in ("left", "right")})
        err = np.rad2deg(joint_angles_rad(pose.rotations_world)["left_knee_flexion"] - truth)[300:]
        return float(np.sqrt(np.mean(err ** 2))), kf.counters_dict()

    no_gate, _ = run(gate_distances=False)
    locked, locked_counts = run(gate_reacquire_samples=0)
    default, counts = run()
    # measured: no gate 1.06 deg; locked out 31.1 deg, 348 refusals; default 0.75 deg, 5 refusals, 1 re-acquisition
    assert locked > 20.0 and locked_counts["distances_rejected_gate"] > 300
    assert counts["gate_reacquisitions"] >= 1 and counts["distances_rejected_gate"] <= 10
    assert default <= no_gate + 0.2
