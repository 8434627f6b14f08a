"""The stationary-foot detector's speed veto: a smooth slow glide is not a standing foot."""

from __future__ import annotations

import numpy as np
import pytest

from ckf_pin.errors import InputError
from ckf_pin.estimator import EstimatorSettings
from ckf_pin.preprocessing import StreamingStationaryDetector, detect_stationary

RATE_HZ = 100.0


def _glides(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Ankle free acceleration (m/s²) of a foot standing 1 s, gliding sideways at a smooth 1.8 m/s² for 0.4 s
    and braking, three times over, with 0.05 m/s² sensor noise; and the true ankle speed (m/s)."""
    rng = np.random.default_rng(seed)
    pieces = []
    for _ in range(3):
        pieces += [np.zeros((100, 3)), np.tile([0.0, 1.8, 0.0], (40, 1)), np.tile([0.0, -1.8, 0.0], (40, 1))]
    true = np.concatenate(pieces + [np.zeros((100, 3))])
    speed = np.linalg.norm(np.cumsum(true, axis=0) / RATE_HZ, axis=1)
    return true + rng.normal(0.0, 0.05, true.shape), speed


def test_the_speed_veto_refuses_a_smooth_glide_and_keeps_the_standing_foot():
    acc, speed = _glides()
    # the causal ceiling on the window's mean |u_ankle| (2 m/s²) lets the 1.8 m/s² glide through; the veto does not
    detection = EstimatorSettings(mode="causal").step_detection()
    assert detection.speed_max_m_s == 0.2
    vetoed = detect_stationary(acc, RATE_HZ, np.zeros_like(acc), detection)
    plain = detect_stationary(acc, RATE_HZ, np.zeros_like(acc), detection._replace(speed_max_m_s=np.inf))
    # without the veto the glide's smooth acceleration passes the variance and mean tests
    assert np.sum(plain & (speed > 0.3)) > 50
    assert not np.any(vetoed & (speed > 0.3))
    # the standing foot is still found (away from the window's reach into the glides)
    standing = speed < 1e-9
    assert np.mean(vetoed[standing]) > 0.8 and np.mean(vetoed[standing]) == np.mean(plain[standing])


def test_the_streaming_detector_gives_the_whole_trial_flags_with_the_veto():
    acc, _ = _glides(seed=1)
    # a stream is causal, and the causal ceiling lets the glide through to the veto
    detection = EstimatorSettings(mode="causal").step_detection()
    gyr = np.abs(np.random.default_rng(2).normal(0.0, 0.3, len(acc)))
    whole = detect_stationary(acc, RATE_HZ, np.c_[gyr, np.zeros((len(acc), 2))], detection)
    stream = StreamingStationaryDetector(RATE_HZ, detection)
    flags: list[bool] = []
    for k in range(len(acc)):
        flags += stream.push(float(np.linalg.norm(acc[k])), float(gyr[k]), acc[k])
    flags += stream.finish()
    np.testing.assert_array_equal(np.array(flags), whole)
    unvetoed = detect_stationary(acc, RATE_HZ, np.c_[gyr, np.zeros((len(acc), 2))],
                                 detection._replace(speed_max_m_s=np.inf))
    assert np.sum(unvetoed & ~whole) > 50  # the veto is what tells the glides apart here
    # the veto needs the vector; a stream without it is refused rather than silently unvetoed
    with pytest.raises(ValueError, match="speed_max_m_s"):
        StreamingStationaryDetector(RATE_HZ, detection).push(1.0, 0.0)


def test_the_mean_ceiling_is_the_modes_own_and_zero_turns_it_off():
    from ckf_pin.estimator import SMOOTHED_STEP_ACC_MEAN_MAX_M_S2, STEP_ACC_MEAN_MAX_M_S2

    assert SMOOTHED_STEP_ACC_MEAN_MAX_M_S2 < STEP_ACC_MEAN_MAX_M_S2
    smoothed = EstimatorSettings()
    assert smoothed.step_detection().acc_mean_max_m_s2 == SMOOTHED_STEP_ACC_MEAN_MAX_M_S2
    assert smoothed.causal().step_detection().acc_mean_max_m_s2 == STEP_ACC_MEAN_MAX_M_S2
    assert EstimatorSettings(mode="causal").step_detection().acc_mean_max_m_s2 == STEP_ACC_MEAN_MAX_M_S2
    for mode in ("smoothed", "causal"):
        assert EstimatorSettings(mode=mode, step_acc_mean_max_m_s2=1.6).step_detection().acc_mean_max_m_s2 == 1.6
        assert EstimatorSettings(mode=mode, step_acc_mean_max_m_s2=0.0).step_detection().acc_mean_max_m_s2 == np.inf
        assert EstimatorSettings(mode=mode, paper=True).step_detection().acc_mean_max_m_s2 == np.inf
    with pytest.raises(InputError, match="step_acc_mean_max_m_s2"):
        EstimatorSettings(step_acc_mean_max_m_s2=-1.0)


def test_the_smoothed_ceiling_refuses_a_foot_that_accelerates_steadily():
    """A raised foot swaying on a slow circle: |u_ankle| a steady 1.6 m/s² (no variance), so only the mean test
    can tell it from a standing foot; the veto is left out to test the ceiling alone."""
    t = np.arange(0.0, 3.0, 1.0 / RATE_HZ)
    sway = (t >= 1.0) & (t < 2.5)
    w = 2.0 * np.pi * 0.5
    acc = np.zeros((len(t), 3))
    acc[sway, 0], acc[sway, 1] = 1.6 * np.cos(w * t[sway]), 1.6 * np.sin(w * t[sway])
    acc += np.random.default_rng(3).normal(0.0, 0.05, acc.shape)
    gyr = np.zeros_like(acc)
    flags = {}
    for mode in ("smoothed", "causal"):
        detection = EstimatorSettings(mode=mode).step_detection()._replace(speed_max_m_s=np.inf)
        flags[mode] = detect_stationary(acc, RATE_HZ, gyr, detection)
    inside = (t >= 1.2) & (t < 2.3)  # away from the window's reach into the standing parts
    assert np.all(flags["causal"][inside]) and not np.any(flags["smoothed"][inside])
    standing = (t < 0.8) | (t > 2.7)
    assert np.all(flags["smoothed"][standing]) and np.all(flags["causal"][standing])


def test_the_window_mean_helper_is_what_the_detectors_mean_test_sees():
    from ckf_pin.preprocessing import StepDetection, window_mean_acc_norm

    acc, _ = _glides(seed=4)
    mean = window_mean_acc_norm(acc, RATE_HZ)
    for ceiling in (0.3, 1.0, 1.6):  # only the mean test acts: no variance, rate or speed test, no shortest run
        only_mean = StepDetection(variance_threshold=1e9, min_run_samples=1, acc_mean_max_m_s2=ceiling)
        np.testing.assert_array_equal(detect_stationary(acc, RATE_HZ, np.zeros_like(acc), only_mean), mean < ceiling)
