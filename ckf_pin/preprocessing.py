"""Pre-processing (spec 2): segment orientations, free accelerations, stationary-foot flags."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .conventions import GRAVITY_WORLD, SENSORS
from .kernels import kernel
from .model import SubjectModel

STEP_WINDOW_S = 0.25
STEP_VARIANCE_THRESHOLD = 1.0
"""(m/s²)²; moving variance of |u_ankle| below this = stationary foot."""
MIN_RUN_SAMPLES = 6
"""Stationary runs of 5 samples or fewer are dropped."""
QUIET_ACC_MEAN_M_S2 = 0.5
"""A stationary sample whose window mean |u_ankle| is below this is at rest for sure: the speed veto's
integrated ankle velocity restarts from zero there (m/s²; the suite's stationary windows: 0.09 median,
0.15 at the 90th percentile)."""
SPEED_HORIZON_S = 1.0
"""The speed veto integrates at most this long after its last quiet sample (s; about a stride). Beyond it the
integrated velocity is not trusted (a 1 deg tilt error adds 0.17 m/s per second) and nothing is vetoed."""


@dataclass
class Preprocessed:
    """Per-sample inputs of the filter.

    Attributes
    ----------
    rotations : dict
        Segment-to-world rotations (N, 3, 3) of ``pelvis``, ``left_shank``, ``right_shank``.
    free_acceleration : ndarray, shape (N, 9)
        ``u = [u_MP, u_LA, u_RA]`` in the world frame, m/s².
    foot_stationary : ndarray, shape (N, 2) of bool
    foot_touchdown : ndarray, shape (N, 2) of bool, optional
        Feet that touch down without being still (:func:`touchdowns_at_ankle_minima`): a floor
        row, no ZUPT. None: none.
    """

    rotations: dict[str, np.ndarray]
    free_acceleration: np.ndarray
    foot_stationary: np.ndarray
    foot_touchdown: np.ndarray | None = None

    def foot_codes(self) -> np.ndarray:
        """The filter's per-sample foot input (N, 2) int8: 1 stationary, :data:`ckf_pin.ckf.FOOT_TOUCHDOWN`, 0."""
        from .ckf import FOOT_TOUCHDOWN

        codes = np.asarray(self.foot_stationary, dtype=np.int8).copy()
        if self.foot_touchdown is not None:
            codes[self.foot_touchdown & ~np.asarray(self.foot_stationary, dtype=bool)] = FOOT_TOUCHDOWN
        return codes


def segment_rotations(sensor_to_world: np.ndarray, segment_from_sensor: np.ndarray) -> np.ndarray:
    """R_S = R_WI R_BI^T (spec 2.1)."""
    return sensor_to_world @ segment_from_sensor.T


def free_acceleration(sensor_to_world: np.ndarray, acc_sensor: np.ndarray) -> np.ndarray:
    """u = R_WI a + g (spec 2.2), m/s², world frame."""
    return np.einsum("nij,nj->ni", sensor_to_world, acc_sensor) + GRAVITY_WORLD


def angular_acceleration(w: np.ndarray, rate_hz: float, central: bool = True, previous: np.ndarray | None = None,
                         following: np.ndarray | None = None) -> np.ndarray:
    """Angular acceleration (rad/s²) of N angular-velocity samples (rad/s) by finite differences.

    ``central``: ``(w[k+1] - w[k-1]) / (2 dt)``, one-sided where a neighbour is
    missing (as :func:`numpy.gradient`); else the backward difference
    ``(w[k] - w[k-1]) / dt`` (0 at the first sample). ``previous`` and
    ``following`` are the samples just before and after the N given (a stream's
    neighbours), so a stream gets the numbers of the whole trial.
    """
    ext = w
    lead = previous is not None
    if previous is not None:
        ext = np.concatenate([previous[None], ext])
    if central and following is not None:
        ext = np.concatenate([ext, following[None]])
    out = np.zeros_like(ext)
    if central:
        if len(ext) > 1:
            out[1:-1] = (ext[2:] - ext[:-2]) * (rate_hz / 2.0)
            out[0] = (ext[1] - ext[0]) * rate_hz
            out[-1] = (ext[-1] - ext[-2]) * rate_hz
    else:
        out[1:] = (ext[1:] - ext[:-1]) * rate_hz
    start = 1 if lead else 0
    return out[start:start + len(w)]


def lever_arm_acceleration(rotation_segment: np.ndarray, gyr_segment: np.ndarray, lever_segment: np.ndarray,
                           rate_hz: float, central: bool = True, previous_gyr_segment: np.ndarray | None = None,
                           following_gyr_segment: np.ndarray | None = None) -> np.ndarray:
    """World acceleration of a point at ``lever_segment`` from the sensor, relative to the sensor, m/s².

    ``R (w_dot x c + w x (w x c))`` with w the segment angular velocity (rad/s,
    segment frame) and w_dot from :func:`angular_acceleration`.
    """
    w = gyr_segment
    w_dot = angular_acceleration(w, rate_hz, central, previous_gyr_segment, following_gyr_segment)
    rel = np.cross(w_dot, lever_segment) + np.cross(w, np.cross(w, lever_segment))
    return np.einsum("nij,nj->ni", rotation_segment, rel)


@kernel
def window_variance(values: np.ndarray, lo: int, hi: int) -> float:
    """Variance of values[lo:hi] (two-pass; the same arithmetic for a whole trial and for a stream)."""
    cnt = hi - lo
    mean = 0.0
    for i in range(lo, hi):
        mean += values[i]
    mean /= cnt
    acc = 0.0
    for i in range(lo, hi):
        acc += (values[i] - mean) * (values[i] - mean)
    return acc / cnt


def true_runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a boolean series, as (start, stop) sample indices (stop exclusive)."""
    padded = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(int)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def drop_short_runs(flags: np.ndarray, min_length: int) -> np.ndarray:
    """Clear runs of True shorter than ``min_length`` samples."""
    flags = np.asarray(flags, dtype=bool).copy()
    for start, stop in true_runs(flags):
        if stop - start < min_length:
            flags[start:stop] = False
    return flags


class StepDetection(NamedTuple):
    """Parameters of the stationary-foot detector (spec 2.3 and ours).

    Attributes
    ----------
    window_s : float
        Centred window, s (the paper's 0.25).
    variance_threshold : float
        Moving variance of |u_ankle| below this = stationary, (m/s²)² (the paper's 1).
    min_run_samples : int
        Stationary runs shorter than this are dropped.
    gyro_max_rad_s : float
        Ours: also require the shank's angular rate to stay below this over the
        window, rad/s (inf: off, the paper).
    acc_mean_max_m_s2 : float
        Ours: also require the mean |u_ankle| over the window below this, m/s² (inf: off).
    speed_max_m_s : float
        Ours: refuse a flag while the ankle velocity integrated from u_ankle since the last quiet
        stationary sample (:data:`QUIET_ACC_MEAN_M_S2`, within :data:`SPEED_HORIZON_S`) is faster
        than this, m/s (inf: off). A slow shuffling step or glide keeps |u_ankle| smooth (a low
        variance) and below the mean test, but the velocity it builds up shows that the foot moves.
    """

    window_s: float = STEP_WINDOW_S
    variance_threshold: float = STEP_VARIANCE_THRESHOLD
    min_run_samples: int = MIN_RUN_SAMPLES
    gyro_max_rad_s: float = math.inf
    acc_mean_max_m_s2: float = math.inf
    speed_max_m_s: float = math.inf


PAPER_STEP_DETECTION = StepDetection()
"""The paper's detector: variance of |u_ankle| over 0.25 s below 1 (m/s²)²."""


def step_half_window(rate_hz: float, window_s: float = STEP_WINDOW_S) -> int:
    """Half width (samples) of the centred step-detection window of spec 2.3."""
    return max(1, int(round(window_s * rate_hz / 2)))


def speed_horizon_samples(rate_hz: float) -> int:
    """:data:`SPEED_HORIZON_S` in samples."""
    return max(1, int(round(SPEED_HORIZON_S * rate_hz)))


def step_context(rate_hz: float, detection: StepDetection) -> int:
    """Samples on either side that make a sample's flag the same as in the whole trial."""
    half = step_half_window(rate_hz, detection.window_s)
    veto = speed_horizon_samples(rate_hz) + half if detection.speed_max_m_s < math.inf else 0
    return half + detection.min_run_samples - 1 + veto


@kernel
def speed_veto_step(state: np.ndarray, raw: bool, quiet: bool, acc: np.ndarray, dt: float, speed_max: float,
                    horizon: int) -> bool:
    """One sample of the speed veto: ``state`` = [vx, vy, vz, samples since the last quiet sample].

    Returns the vetoed flag (the same arithmetic for a whole trial and for a stream).
    """
    if raw and quiet:
        state[0] = state[1] = state[2] = 0.0
        state[3] = 0.0
        return True
    for i in range(3):
        state[i] += acc[i] * dt
    state[3] += 1.0
    if raw and state[3] <= horizon and state[0] ** 2 + state[1] ** 2 + state[2] ** 2 > speed_max ** 2:
        return False
    return raw


@kernel
def _speed_veto(raw: np.ndarray, acc: np.ndarray, acc_norm: np.ndarray, half: int, dt: float, speed_max: float,
                horizon: int) -> np.ndarray:
    n = len(raw)
    out = raw.copy()
    state = np.array([0.0, 0.0, 0.0, horizon + 1.0])
    for k in range(n):
        quiet = window_mean(acc_norm, max(0, k - half), min(n, k + half + 1)) < QUIET_ACC_MEAN_M_S2
        out[k] = speed_veto_step(state, raw[k], quiet, acc[k], dt, speed_max, horizon)
    return out


@kernel
def window_max(values: np.ndarray, lo: int, hi: int) -> float:
    """Largest of values[lo:hi]."""
    out = -np.inf
    for i in range(lo, hi):
        out = max(out, values[i])
    return out


@kernel
def window_mean(values: np.ndarray, lo: int, hi: int) -> float:
    """Mean of values[lo:hi]."""
    acc = 0.0
    for i in range(lo, hi):
        acc += values[i]
    return acc / (hi - lo)


@kernel
def raw_stationary(acc_norm: np.ndarray, gyr_norm: np.ndarray, lo: int, hi: int, variance_threshold: float,
                   gyro_max: float, acc_mean_max: float) -> bool:
    """The raw stationary test of one sample over values[lo:hi] (its centred window)."""
    if not window_variance(acc_norm, lo, hi) < variance_threshold:
        return False
    if gyro_max < np.inf and not window_max(gyr_norm, lo, hi) < gyro_max:
        return False
    return not (acc_mean_max < np.inf and not window_mean(acc_norm, lo, hi) < acc_mean_max)


@kernel
def _raw_flags(acc_norm: np.ndarray, gyr_norm: np.ndarray, half: int, variance_threshold: float,
               gyro_max: float, acc_mean_max: float) -> np.ndarray:
    n = len(acc_norm)
    out = np.empty(n, np.bool_)
    for k in range(n):
        out[k] = raw_stationary(acc_norm, gyr_norm, max(0, k - half), min(n, k + half + 1), variance_threshold,
                                gyro_max, acc_mean_max)
    return out


def window_mean_acc_norm(ankle_free_acc: np.ndarray, rate_hz: float, window_s: float = STEP_WINDOW_S) -> np.ndarray:
    """The detector's centred window mean of |u_ankle| at every sample (what ``acc_mean_max_m_s2`` is held to), m/s².

    The same windows as :func:`detect_stationary` (``step_half_window`` samples either side, cut at the ends).
    """
    norm = np.linalg.norm(ankle_free_acc, axis=1)
    half = step_half_window(rate_hz, window_s)
    k = np.arange(len(norm))
    lo, hi = np.maximum(k - half, 0), np.minimum(k + half + 1, len(norm))
    csum = np.concatenate([[0.0], np.cumsum(norm)])
    return (csum[hi] - csum[lo]) / (hi - lo)


def detect_stationary(ankle_free_acc: np.ndarray, rate_hz: float, shank_gyr: np.ndarray | None = None,
                      detection: StepDetection = PAPER_STEP_DETECTION) -> np.ndarray:
    """Stationary-foot flags of one leg (spec 2.3), a whole trial.

    Parameters
    ----------
    ankle_free_acc : ndarray, shape (N, 3)
        The ankle's free acceleration, m/s².
    rate_hz : float
    shank_gyr : ndarray, shape (N, 3), optional
        The shank's angular rate (any frame), rad/s; needed for ``gyro_max_rad_s``.
    detection : StepDetection
    """
    acc_norm = np.ascontiguousarray(np.linalg.norm(ankle_free_acc, axis=1))
    gyr_norm = (np.zeros_like(acc_norm) if shank_gyr is None
                else np.ascontiguousarray(np.linalg.norm(shank_gyr, axis=1)))
    half = step_half_window(rate_hz, detection.window_s)
    raw = _raw_flags(acc_norm, gyr_norm, half, detection.variance_threshold, detection.gyro_max_rad_s,
                     detection.acc_mean_max_m_s2)
    if detection.speed_max_m_s < math.inf:
        raw = _speed_veto(raw, np.ascontiguousarray(ankle_free_acc, dtype=np.float64), acc_norm, half,
                          1.0 / rate_hz, detection.speed_max_m_s, speed_horizon_samples(rate_hz))
    return drop_short_runs(raw, detection.min_run_samples)


class StreamingStationaryDetector:
    """The flags of :func:`detect_stationary`, one sample at a time.

    The window is centred, so a sample's raw flag is known ``half`` samples
    later, and a run is kept only once it is ``min_run_samples`` long: a
    sample's final flag comes at most ``half + min_run_samples - 1`` samples
    after it (0.17 s at 100 Hz with the default 6-sample run). :meth:`push` takes one sample's ankle
    free-acceleration magnitude (m/s²) and shank angular-rate magnitude (rad/s), and for
    ``speed_max_m_s`` the free-acceleration vector, and returns the flags decided by it, in order;
    :meth:`finish` those of the end (truncated window, as for a whole trial).
    """

    def __init__(self, rate_hz: float, detection: StepDetection = PAPER_STEP_DETECTION) -> None:
        self.detection = detection
        self.half = step_half_window(rate_hz, detection.window_s)
        self.min_run = detection.min_run_samples
        self._acc = np.empty(0)
        self._gyr = np.empty(0)
        self._vec = np.empty((0, 3))
        self._dt = 1.0 / rate_hz
        self._horizon = speed_horizon_samples(rate_hz)
        self._veto_state = np.array([0.0, 0.0, 0.0, self._horizon + 1.0])
        self._offset = 0  # global index of self._acc[0]
        self._n = 0  # samples pushed
        self._next_raw = 0  # next sample whose raw flag is to be computed
        self._run = 0  # length of the open run of raw True not yet decided
        self._run_kept = False  # the open run is already min_run long

    def _raw(self, k: int) -> bool:
        lo, hi = max(0, k - self.half), min(self._n, k + self.half + 1)
        d = self.detection
        raw = bool(raw_stationary(self._acc, self._gyr, lo - self._offset, hi - self._offset, d.variance_threshold,
                                  d.gyro_max_rad_s, d.acc_mean_max_m_s2))
        if d.speed_max_m_s == math.inf:
            return raw
        quiet = window_mean(self._acc, lo - self._offset, hi - self._offset) < QUIET_ACC_MEAN_M_S2
        return bool(speed_veto_step(self._veto_state, raw, quiet, self._vec[k - self._offset], self._dt,
                                    d.speed_max_m_s, self._horizon))

    def _decide(self, raw: bool, out: list[bool]) -> None:
        if raw:
            if self._run_kept:
                out.append(True)
                return
            self._run += 1
            if self._run >= self.min_run:
                out.extend([True] * self._run)
                self._run, self._run_kept = 0, True
            return
        out.extend([False] * self._run)
        self._run, self._run_kept = 0, False
        out.append(False)

    def _trim(self) -> None:
        keep_from = max(0, self._next_raw - self.half)
        if keep_from - self._offset > 4096:
            self._acc = self._acc[keep_from - self._offset:].copy()
            self._gyr = self._gyr[keep_from - self._offset:].copy()
            self._vec = self._vec[keep_from - self._offset:].copy()
            self._offset = keep_from

    def push(self, ankle_acc_norm: float, shank_gyr_norm: float = 0.0,
             ankle_acc: np.ndarray | None = None) -> list[bool]:
        """Add one sample; returns the final flags this sample decided (oldest first)."""
        if ankle_acc is None and self.detection.speed_max_m_s < math.inf:
            raise ValueError("the speed veto (speed_max_m_s) needs the ankle's free-acceleration vector")
        self._acc = np.append(self._acc, float(ankle_acc_norm))
        self._gyr = np.append(self._gyr, float(shank_gyr_norm))
        vec = np.zeros(3) if ankle_acc is None else np.asarray(ankle_acc, dtype=np.float64).reshape(3)
        self._vec = np.concatenate([self._vec, vec[None]])
        self._n += 1
        out: list[bool] = []
        while self._next_raw + self.half < self._n:
            self._decide(self._raw(self._next_raw), out)
            self._next_raw += 1
        self._trim()
        return out

    def finish(self) -> list[bool]:
        """The flags of the remaining samples (the end of the recording)."""
        out: list[bool] = []
        while self._next_raw < self._n:
            self._decide(self._raw(self._next_raw), out)
            self._next_raw += 1
        out.extend([self._run_kept] * self._run)
        self._run = 0
        return out


POSITION_NOTE_M = 0.02
"""A stated sensor position this far (m) from the model's sensor frame is reported."""
POSITION_MAX_FROM_SEGMENT_M = 0.3
"""A stated sensor position farther than this (m) from its segment is refused (trial format)."""


def _distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _xyz_text(v: np.ndarray) -> str:
    """A 3-vector for a message: ``[0.003, 0.094, -0.100]``."""
    return "[" + ", ".join(f"{float(c):.3f}" for c in v) + "]"


def lever_arms_segment(model: SubjectModel, stated_positions: dict[str, np.ndarray | None] | None = None,
                       source: str = "trial") -> tuple[dict[str, np.ndarray], list[str]]:
    """Per sensor, the vector (segment frame, m) from the sensor to the point it drives (mid-pelvis, ankle).

    The sensor position is the trial's ``position_m`` where stated (segment frame,
    origin mid-pelvis / the knee joint centre; trial format "Segment frame
    origins"), else the model's sensor frame. Returns the vectors and notes on
    stated positions more than 2 cm from the model's.

    Raises
    ------
    InputError
        A stated position more than 0.3 m from its segment (the hip-hip line of
        the pelvis, the knee-ankle line of a shank).
    """
    from .errors import InputError

    out, notes = {}, []
    for sensor in SENSORS:
        _, model_pos = model.sensor_placement(sensor)
        target = np.zeros(3)
        half = model.pelvis_width_m / 2
        ends = (np.array([0.0, half, 0.0]), np.array([0.0, -half, 0.0]))
        if sensor != "pelvis":
            target = np.array([0.0, 0.0, -model.shank_length_m(sensor.split("_")[0])])
            ends = (np.zeros(3), target)
        position = model_pos
        stated = None if stated_positions is None else stated_positions.get(sensor)
        if stated is not None:
            stated = np.asarray(stated, dtype=float)
            away = _distance_to_segment(stated, *ends)
            if away > POSITION_MAX_FROM_SEGMENT_M:
                raise InputError(source, f"sensors.{sensor}.position_m",
                                 f"{_xyz_text(stated)} is {away:.2f} m from the {sensor.replace('_', ' ')}; "
                                 f"expected within {POSITION_MAX_FROM_SEGMENT_M} m (segment frame, origin "
                                 "mid-pelvis / knee joint centre, metres)")
            if np.linalg.norm(stated - model_pos) > POSITION_NOTE_M:
                notes.append(f"{sensor}: the trial's position_m {_xyz_text(stated)} m overrides the "
                             f"model's sensor frame {_xyz_text(model_pos)} m")
            position = stated
        out[sensor] = target - position
    return out, notes


def segment_motion(sensor_to_world: dict[str, np.ndarray], acc: dict[str, np.ndarray], gyr: dict[str, np.ndarray],
                   segment_from_sensor: dict[str, np.ndarray], lever_arms: dict[str, np.ndarray] | None,
                   rate_hz: float, central: bool = True, previous_gyr_segment: dict[str, np.ndarray] | None = None,
                   following_gyr_segment: dict[str, np.ndarray] | None = None,
                   ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Segment rotations and free accelerations u = [u_MP, u_LA, u_RA] (m/s², world) of N samples.

    ``lever_arms`` (from :func:`lever_arms_segment`) moves each sensor's
    acceleration to the point it drives (ours); None uses it as is (the paper).
    ``previous_gyr_segment`` / ``following_gyr_segment`` are a stream's
    neighbouring segment-frame gyro samples (for the angular acceleration).
    """
    rotations, accel = {}, []
    for sensor in SENSORS:
        r_wi = sensor_to_world[sensor]
        r_s = segment_rotations(r_wi, segment_from_sensor[sensor])
        rotations[sensor] = r_s
        u = free_acceleration(r_wi, acc[sensor])
        if lever_arms is not None:
            gyr_seg = gyr[sensor] @ segment_from_sensor[sensor].T
            prev = None if previous_gyr_segment is None else previous_gyr_segment.get(sensor)
            nxt = None if following_gyr_segment is None else following_gyr_segment.get(sensor)
            u = u + lever_arm_acceleration(r_s, gyr_seg, lever_arms[sensor], rate_hz, central, prev, nxt)
        accel.append(u)
    return rotations, np.concatenate(accel, axis=1)


def preprocess(sensor_to_world: dict[str, np.ndarray], acc: dict[str, np.ndarray], gyr: dict[str, np.ndarray],
               segment_from_sensor: dict[str, np.ndarray], lever_arms: dict[str, np.ndarray] | None, rate_hz: float,
               central: bool = True, detection: StepDetection = PAPER_STEP_DETECTION) -> Preprocessed:
    """Segment rotations, free accelerations of MP/LA/RA and step flags for a whole trial.

    Parameters
    ----------
    sensor_to_world, acc, gyr, segment_from_sensor : dict
        Per sensor name (``pelvis``, ``left_shank``, ``right_shank``): (N, 3, 3),
        m/s² (sensor frame), rad/s (sensor frame), (3, 3).
    lever_arms : dict or None
        Ours (:func:`lever_arms_segment`): move each sensor's acceleration to the
        point it drives (mid-pelvis, ankle). None: as is (the paper).
    rate_hz : float
    central : bool
        Central (else backward) differences for the lever arm's angular acceleration.
    detection : StepDetection
    """
    rotations, u_all = segment_motion(sensor_to_world, acc, gyr, segment_from_sensor, lever_arms, rate_hz, central)
    flags = np.stack([detect_stationary(u_all[:, 3 + 3 * leg:6 + 3 * leg], rate_hz, gyr[shank], detection)
                      for leg, shank in enumerate(("left_shank", "right_shank"))], axis=1)
    return Preprocessed(rotations, u_all, flags)


TOUCHDOWN_PROMINENCE_M = 0.02
"""A local minimum of an estimated ankle height is a touch-down if the ankle rose at least this much on both
sides of it (m; ``scipy.signal.find_peaks`` prominence)."""
TOUCHDOWN_FLAG_GAP_S = 0.3
"""... and no stationary flag of that leg lies within this time of it (s): there the ZUPT already holds the foot."""
TOUCHDOWN_HALF_S = 0.02
"""Half the span around a touch-down's minimum that gets the floor row, s."""
TOUCHDOWN_MIN_SPACING_S = 0.2
"""Touch-downs of one leg at least this far apart, s (running steps of one leg are 0.3 s or more apart)."""


def touchdowns_at_ankle_minima(ankle_z_m: np.ndarray, foot_stationary: np.ndarray, rate_hz: float) -> np.ndarray:
    """Where each foot touched down without being still, from an estimate of the ankle heights (N, 2) bool.

    A foot in the air must come down to the floor before it rises again, so each local minimum of
    the ankle's height that stands out by :data:`TOUCHDOWN_PROMINENCE_M` is a contact, even where the
    ankle is never still (running or hopping on the forefoot) and the stationary detector finds
    nothing. Minima within :data:`TOUCHDOWN_FLAG_GAP_S` of a stationary flag are left to it.

    Parameters
    ----------
    ankle_z_m : ndarray, shape (N, 2)
        Estimated ankle heights (left, right), m, world z (a first smoothing pass).
    foot_stationary : ndarray, shape (N, 2) of bool
    rate_hz : float
    """
    from scipy.ndimage import maximum_filter1d
    from scipy.signal import find_peaks

    stationary = np.asarray(foot_stationary, dtype=bool)
    out = np.zeros(stationary.shape, dtype=bool)
    half = int(round(TOUCHDOWN_HALF_S * rate_hz))
    gap = int(round(TOUCHDOWN_FLAG_GAP_S * rate_hz))
    for leg in range(2):
        near_flag = maximum_filter1d(stationary[:, leg].astype(np.uint8), 2 * gap + 1, mode="nearest").astype(bool)
        z = np.asarray(ankle_z_m[:, leg], dtype=float)
        if not np.isfinite(z).any():
            continue
        if not np.isfinite(z).all():
            z = np.interp(np.arange(len(z)), np.flatnonzero(np.isfinite(z)), z[np.isfinite(z)])
        minima, _ = find_peaks(-z, prominence=TOUCHDOWN_PROMINENCE_M,
                               distance=max(1, int(round(TOUCHDOWN_MIN_SPACING_S * rate_hz))))
        for k in minima[~near_flag[minima]]:
            out[max(0, k - half):k + half + 1, leg] = True
    return out & ~stationary


OUTLIER_WINDOW_S = 0.5
"""Running-median window of the distance outlier test, s."""
OUTLIER_MADS = 5.0
"""A distance farther than this many median absolute deviations (and 0.1 m) from the running median is an outlier."""


MEDIAN_BLOCK_SAMPLES = 8192
"""Samples per block of :func:`running_median` (memory: block x window values)."""


def running_median(x: np.ndarray, half: int) -> np.ndarray:
    """Median over ``[k - half, k + half]`` of a 1-D signal, edges repeated (``scipy.ndimage.median_filter``'s
    "nearest"), computed block by block so memory stays at :data:`MEDIAN_BLOCK_SAMPLES` windows."""
    padded = np.concatenate([np.full(half, x[0]), x, np.full(half, x[-1])])
    out = np.empty(len(x))
    width = 2 * half + 1
    for lo in range(0, len(x), MEDIAN_BLOCK_SAMPLES):
        hi = min(len(x), lo + MEDIAN_BLOCK_SAMPLES)
        out[lo:hi] = np.median(np.lib.stride_tricks.sliding_window_view(padded[lo:hi + width - 1], width), axis=1)
    return out


def lowpass_distances(distances_m: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass of measured distances (smoothed mode), keeping missing samples missing.

    Per leg: samples far from a running median (outliers, which a low-pass
    would smear over their neighbours) are dropped, the gaps are interpolated
    for filtering only, a 4th-order zero-phase Butterworth low-pass is applied,
    and the missing and dropped samples are NaN again.

    Parameters
    ----------
    distances_m : ndarray, shape (N, 2)
        m; NaN = missing.
    rate_hz, cutoff_hz : float
    """
    from .smoothing import lowpass

    out = np.array(distances_m, dtype=float, copy=True)
    n = len(out)
    t = np.arange(n)
    half = max(1, int(round(OUTLIER_WINDOW_S * rate_hz / 2)))
    for leg in range(out.shape[1]):
        d = out[:, leg]
        ok = np.isfinite(d)
        if ok.sum() < 30:
            continue
        filled = np.interp(t, t[ok], d[ok])
        med = running_median(filled, half)
        resid = np.abs(filled - med)
        mad = float(np.median(resid[ok])) * 1.4826
        bad = ok & (resid > max(OUTLIER_MADS * mad, 0.1))
        ok &= ~bad
        if ok.sum() < 30:
            continue
        smooth = lowpass(np.interp(t, t[ok], d[ok]), rate_hz, cutoff_hz)
        out[:, leg] = np.where(ok, smooth, np.nan)
    return out


def flag_scores(detected: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Precision and recall of stationary flags against ground truth (both legs pooled)."""
    detected = np.asarray(detected, bool)
    truth = np.asarray(truth, bool)
    tp = float(np.sum(detected & truth))
    precision = tp / max(float(detected.sum()), 1.0)
    recall = tp / max(float(truth.sum()), 1.0)
    return {"precision": precision, "recall": recall}
