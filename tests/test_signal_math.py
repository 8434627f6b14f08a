"""The run path's own numerics against scipy (which the run path no longer imports)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import median_filter
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation

from ckf_pin.conventions import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from ckf_pin.preprocessing import MEDIAN_BLOCK_SAMPLES, running_median
from ckf_pin.smoothing import butterworth2, lowpass


def test_quaternion_conversions_equal_scipy():
    q = np.random.default_rng(0).normal(size=(2000, 4))
    q[:5, 0] = 0.0  # half-turns
    expected = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), expected, atol=1e-14)
    back = matrix_to_quat_wxyz(expected)
    want = Rotation.from_matrix(expected).as_quat()[:, [3, 0, 1, 2]]
    assert np.all(back[:, 0] >= 0.0)
    np.testing.assert_allclose(np.abs(np.sum(back * want, axis=1)), 1.0, atol=1e-14)  # q and -q: one rotation
    np.testing.assert_allclose(quat_wxyz_to_matrix(back), expected, atol=1e-14)
    assert quat_wxyz_to_matrix(q[0]).shape == (3, 3) and matrix_to_quat_wxyz(np.eye(3)).shape == (4,)
    assert np.all(np.isnan(quat_wxyz_to_matrix(np.array([np.nan, 0.0, 0.0, 0.0]))))
    # the compiled matrix-to-quaternion: half-turns about each axis, non-finite matrices, read-only input
    turns = np.stack([np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])])
    np.testing.assert_allclose(np.abs(matrix_to_quat_wxyz(turns)), np.eye(4)[1:], atol=1e-15)
    broken = np.repeat(np.eye(3)[None], 3, axis=0)
    broken[0, 0, 1], broken[1, 2, 2], broken[2, 1, 1] = np.nan, np.inf, -np.inf
    assert np.all(np.isnan(matrix_to_quat_wxyz(broken)).any(axis=1))  # never a finite quaternion
    frozen = expected.copy()
    frozen.flags.writeable = False
    np.testing.assert_array_equal(matrix_to_quat_wxyz(frozen), back)


@pytest.mark.parametrize(("cutoff_hz", "rate_hz"), [(6.0, 100.0), (0.6, 100.0), (10.0, 120.0), (45.0, 100.0)])
def test_butterworth_filtfilt_equals_scipy(cutoff_hz, rate_hz):
    b, a = butterworth2(cutoff_hz, rate_hz)
    bs, as_ = butter(2, cutoff_hz / (rate_hz / 2))
    np.testing.assert_allclose(b, bs, atol=1e-15)
    np.testing.assert_allclose(a, as_, atol=1e-15)
    rng = np.random.default_rng(1)
    for n in (30, 61, 5000):
        x = rng.normal(size=(n, 3)).cumsum(axis=0)
        want = filtfilt(bs, as_, x, axis=0, padlen=min(60, n - 1))
        np.testing.assert_allclose(lowpass(x, rate_hz, cutoff_hz), want, atol=1e-10 * max(1.0, np.abs(x).max()))


def test_running_median_equals_scipy_across_blocks():
    x = np.random.default_rng(2).normal(size=2 * MEDIAN_BLOCK_SAMPLES + 17).cumsum()
    for half in (1, 25):
        np.testing.assert_array_equal(running_median(x, half), median_filter(x, size=2 * half + 1, mode="nearest"))
    short = x[:7]
    np.testing.assert_array_equal(running_median(short, 25), median_filter(short, size=51, mode="nearest"))


def test_parquet_integers_beyond_float_precision_are_read(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ckf_pin.tableio import read_table

    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({"time_s": pa.array([0, 1], pa.int64()),
                             "stamp_ns": pa.array([1_700_000_000_000_000_001, 2], pa.int64())}), path)
    header, data = read_table(path)
    assert header == ["time_s", "stamp_ns"]
    np.testing.assert_array_equal(data[:, 0], [0.0, 1.0])
    assert data[0, 1] == pytest.approx(1.7e18)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 11, 1000, 1001])
def test_median_and_percentile_equal_numpys(n):
    """The checks' median and percentile (which avoid numpy.ma's import on every run) are numpy's."""
    from ckf_pin.checks import median_of, percentile_of

    x = np.random.default_rng(n).normal(size=n) * 10.0 ** np.random.default_rng(n + 1).integers(-3, 4)
    assert median_of(x) == float(np.median(x))
    for q in (0.0, 25.0, 50.0, 99.9, 100.0):
        assert percentile_of(x, q) == pytest.approx(float(np.percentile(x, q)), rel=1e-12, abs=1e-300)
    x[n // 2] = np.nan
    assert np.isnan(median_of(x)) and np.isnan(percentile_of(x, 50.0))
