"""The stationary-foot detector's speed veto: a smooth slow glide is not a standing foot."""

from __future__ import annotations

import numpy as np
import pytest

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
    detection = EstimatorSettings().step_detection()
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
    detection = EstimatorSettings().step_detection()
    gyr = np.abs(np.random.default_rng(2).normal(0.0, 0.3, len(acc)))
    whole = detect_stationary(acc, RATE_HZ, np.c_[gyr, np.zeros((len(acc), 2))], detection)
    stream = StreamingStationaryDetector(RATE_HZ, detection)
    flags: list[bool] = []
    for k in range(len(acc)):
        flags += stream.push(float(np.linalg.norm(acc[k])), float(gyr[k]), acc[k])
    flags += stream.finish()
    np.testing.assert_array_equal(np.array(flags), whole)
    # the veto needs the vector; a stream without it is refused rather than silently unvetoed
    with pytest.raises(ValueError, match="speed_max_m_s"):
        StreamingStationaryDetector(RATE_HZ, detection).push(1.0, 0.0)
