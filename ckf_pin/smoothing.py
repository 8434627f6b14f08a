"""Zero-phase low-pass filtering of trajectories (positions and orientations)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .kernels import kernel

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

PAD_SAMPLES = 60
"""Samples of odd extension at each end of a filtered signal (fewer on short signals)."""


def butterworth2(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital 2nd-order Butterworth low-pass, bilinear transform with pre-warping.

    The coefficients of ``scipy.signal.butter(2, cutoff_hz / (rate_hz / 2))``,
    in closed form (scipy.signal costs half a second of import on every run).

    Returns
    -------
    b, a : ndarray, shape (3,)
        Numerator and denominator, ``a[0] = 1``.
    """
    k = np.tan(np.pi * cutoff_hz / rate_hz)
    norm = 1.0 / (1.0 + np.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    b = np.array([b0, 2.0 * b0, b0])
    a = np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - np.sqrt(2.0) * k + k * k) * norm])
    return b, a


@kernel
def _iir2(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Direct form II transposed 2nd-order IIR along axis 0 of (N, M), state ``zi * x[0]``."""
    n, m = x.shape
    y = np.empty_like(x)
    for j in range(m):
        z0 = zi[0] * x[0, j]
        z1 = zi[1] * x[0, j]
        for i in range(n):
            xi = x[i, j]
            yi = b[0] * xi + z0
            z0 = b[1] * xi - a[1] * yi + z1
            z1 = b[2] * xi - a[2] * yi
            y[i, j] = yi
    return y


def filtfilt2(b: np.ndarray, a: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """Forward-backward 2nd-order IIR along axis 0, as ``scipy.signal.filtfilt`` (odd padding, steady state)."""
    zi = np.linalg.solve(np.array([[1.0 + a[1], -1.0], [a[2], 1.0]]), b[1:] - a[1:] * b[0])
    shape = x.shape
    flat = x.reshape(len(x), -1)
    if padlen > 0:
        left = 2.0 * flat[:1] - flat[padlen:0:-1]
        right = 2.0 * flat[-1:] - flat[-2:-(padlen + 2):-1]
        flat = np.concatenate([left, flat, right])
    y = _iir2(b, a, np.ascontiguousarray(flat), zi)
    y = _iir2(b, a, np.ascontiguousarray(y[::-1]), zi)[::-1]
    if padlen > 0:
        y = y[padlen:-padlen]
    return np.ascontiguousarray(y).reshape(shape)


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass along axis 0 (2nd order run forward and back).

    Returns the input unchanged when the cut-off is not below Nyquist or the
    signal is too short to filter.
    """
    x = np.asarray(x, dtype=float)
    if cutoff_hz <= 0 or cutoff_hz >= rate_hz / 2 or len(x) < 30:
        return x
    b, a = butterworth2(cutoff_hz, rate_hz)
    return filtfilt2(b, a, x, padlen=min(PAD_SAMPLES, len(x) - 1))


def smooth_rotations(rotations: np.ndarray, rate_hz: float, cutoff_hz: float) -> Rotation:
    """Low-pass rotations through sign-continuous quaternion components, renormalised.

    Parameters
    ----------
    rotations : ndarray, shape (N, 3, 3)

    Returns
    -------
    scipy.spatial.transform.Rotation
    """
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(rotations).as_quat()
    flips = np.cumsum(np.r_[0, np.sum(quat[1:] * quat[:-1], axis=1) < 0]) % 2 == 1
    quat[flips] *= -1
    quat = lowpass(quat, rate_hz, cutoff_hz)
    return Rotation.from_quat(quat / np.linalg.norm(quat, axis=1, keepdims=True))
