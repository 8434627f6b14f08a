"""Resampling irregular IMU streams onto one time grid, with gap bookkeeping.

Linear interpolation for vector signals (acc, gyr, mag) and SLERP for unit quaternions
(``w, x, y, z``). A *gap* is a step between consecutive source samples longer than 1.5 nominal
periods (dropped packets, radio loss); grid samples inside a gap whose missing duration exceeds
``max_gap_s`` are NaN, shorter gaps are interpolated across.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAP_FACTOR = 1.5
"""A step longer than this many nominal periods is a gap."""


@dataclass
class GapSummary:
    """Gaps of one source stream, as seen from the target grid.

    Attributes
    ----------
    n_gaps : int
        Steps longer than 1.5 nominal periods in the source.
    interpolated_gaps, long_gaps : int
        Gaps of missing duration <= ``max_gap_s`` (interpolated) and longer (left NaN).
    interpolated_samples, nan_samples : int
        Grid samples inside interpolated gaps and inside long gaps (:func:`ckf_pin.imu_import.build_trial`
        sets ``nan_samples`` to every grid sample left NaN, whatever the cause).
    longest_gap_s : float
        Longest missing duration, s (0 when there is no gap).
    """

    n_gaps: int = 0
    interpolated_gaps: int = 0
    long_gaps: int = 0
    interpolated_samples: int = 0
    nan_samples: int = 0
    longest_gap_s: float = 0.0


def overlap_grid(starts_s: list[float], ends_s: list[float], rate_hz: float) -> np.ndarray:
    """A grid at ``rate_hz`` from the latest start to the earliest end of the streams.

    Parameters
    ----------
    starts_s, ends_s : list of float
        First and last sample time of each stream, s (a common clock).
    rate_hz : float
        Grid rate, Hz.

    Returns
    -------
    ndarray, shape (M,)
        Grid times, s, on the streams' clock (``t0 + k / rate_hz``), all within ``[t0, t1]``:
        a last time that rounding puts up to 1e-3 sample past ``t1`` is set to ``t1`` (outside
        the span :func:`resample_linear` and :func:`resample_slerp` return NaN).
    """
    t0, t1 = max(starts_s), min(ends_s)
    if t1 <= t0:
        return np.empty(0)
    n = int(np.floor((t1 - t0) * rate_hz + 1e-3)) + 1  # 1e-3 sample: clock rounding (epoch times)
    return np.minimum(t0 + np.arange(n) / rate_hz, t1)


def gap_mask(t_src: np.ndarray, t_grid: np.ndarray, period_s: float, max_gap_s: float) -> tuple[np.ndarray, GapSummary]:
    """Grid samples that fall inside long gaps of the source, and the gap counts.

    Parameters
    ----------
    t_src : ndarray, shape (N,)
        Strictly increasing source sample times, s.
    t_grid : ndarray, shape (M,)
        Target grid, s.
    period_s : float
        Nominal source sample period, s.
    max_gap_s : float
        Longest missing duration (step minus one period) that is interpolated, s.

    Returns
    -------
    nan_mask : ndarray of bool, shape (M,)
        True where the grid sample lies inside a gap longer than ``max_gap_s``.
    summary : GapSummary
    """
    steps = np.diff(t_src)
    gaps = np.flatnonzero(steps > GAP_FACTOR * period_s)
    summary = GapSummary(n_gaps=int(gaps.size))
    nan_mask = np.zeros(len(t_grid), dtype=bool)
    for g in gaps:
        missing = float(steps[g] - period_s)
        summary.longest_gap_s = max(summary.longest_gap_s, missing)
        inside = (t_grid > t_src[g] + 1e-9) & (t_grid < t_src[g + 1] - 1e-9)
        if missing > max_gap_s + 1e-9:
            summary.long_gaps += 1
            summary.nan_samples += int(inside.sum())
            nan_mask |= inside
        else:
            summary.interpolated_gaps += 1
            summary.interpolated_samples += int(inside.sum())
    return nan_mask, summary


def resample_linear(t_src: np.ndarray, values: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column onto ``t_grid`` (NaN outside the source span).

    Parameters
    ----------
    t_src : ndarray, shape (N,)
    values : ndarray, shape (N, K)
    t_grid : ndarray, shape (M,)

    Returns
    -------
    ndarray, shape (M, K)
    """
    out = np.empty((len(t_grid), values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t_grid, t_src, values[:, j], left=np.nan, right=np.nan)
    return out


def resample_slerp(t_src: np.ndarray, quat_wxyz: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions onto ``t_grid``.

    Parameters
    ----------
    t_src : ndarray, shape (N,)
    quat_wxyz : ndarray, shape (N, 4)
        Unit quaternions; consecutive signs are aligned first (q and -q are the same rotation).
    t_grid : ndarray, shape (M,)

    Returns
    -------
    ndarray, shape (M, 4)
        Unit quaternions, NaN outside the source span.
    """
    q = np.array(quat_wxyz, dtype=float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    flips = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    out = np.full((len(t_grid), 4), np.nan)
    inside = (t_grid >= t_src[0]) & (t_grid <= t_src[-1])
    tg = t_grid[inside]
    i = np.clip(np.searchsorted(t_src, tg, side="right") - 1, 0, len(t_src) - 2)
    u = ((tg - t_src[i]) / (t_src[i + 1] - t_src[i]))[:, None]
    q0, q1 = q[i], q[i + 1]
    dot = np.clip(np.sum(q0 * q1, axis=1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin_t = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / sin_t)
    w1 = np.where(small, u, np.sin(u * theta) / sin_t)
    r = w0 * q0 + w1 * q1
    out[inside] = r / np.linalg.norm(r, axis=1, keepdims=True)
    return out
