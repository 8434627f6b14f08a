"""The estimator: a trial (or a stream of samples) and a subject model in, lower-limb kinematics out.

gaitmap-style: :class:`Estimator`'s constructor only stores parameters; its
action method :meth:`Estimator.estimate` takes a trial and a model and returns
an :class:`EstimationResult`. :class:`StreamingEstimator` takes samples one at
a time, knowing nothing of the future. Both build their filter with
:func:`build_filter` and run the one compiled filter step of :mod:`ckf_pin.ckf`;
initialisation lives in :mod:`ckf_pin.initialisation`, pre-processing in
:mod:`ckf_pin.preprocessing`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from .angles import joint_angles_rad
from .ckf import POS, Algorithm, ConstrainedKalmanFilter, DistanceModel, DistanceNoise, FilterSettings, Solver
from .conventions import POINTS, SEGMENTS, SENSORS, SIDES, normalize, quat_wxyz_to_matrix
from .errors import InputError
from .initialisation import (
    STANDING_SECONDS,
    ReferenceStart,
    Start,
    check_standing,
    initial_state_from_reference,
    initial_state_standing,
    reference_headings,
    standing_headings,
    standing_mountings,
    stated_or_model_mountings,
)
from .leg import LegGeometry
from .model import SubjectModel
from .orientation import OnlineOrientation, OrientationMode, headings_shared, orientation_from_imu
from .preprocessing import (
    MIN_RUN_SAMPLES,
    Preprocessed,
    StepDetection,
    StreamingStationaryDetector,
    lever_arms_segment,
    preprocess,
    segment_motion,
)
from .trial import Reference, Trial
from .validation import bounds, validate_fields

InitMode = Literal["reference", "standing"]
INIT_CHOICES = ("auto", "reference", "standing")
"""What the command line's ``--init`` takes: ``auto`` resolves per trial (:func:`resolve_init`)."""


def resolve_init(init: str, has_reference: bool) -> str:
    """``"auto"``: ``"reference"`` for a trial with a reference, else ``"standing"``; other values unchanged."""
    if init == "auto":
        return "reference" if has_reference else "standing"
    return init
Mode = Literal["smoothed", "causal"]
AngularAcceleration = Literal["central", "backward"]
DEFAULT_SIGMA_DIST_M = 0.1
"""Distance noise assumed when neither the settings nor the trial state one, m."""
DEFAULT_DISTANCE_MODEL: DistanceModel = "knee-angle"
DEFAULT_GATE_REACQUIRE_SAMPLES = 5
DEFAULT_ZUPT_GATE_CHI2 = 0.0
DEFAULT_FLOOR_GATE_M = 0.03
"""Height above the other stationary ankle (m) from which a stationary foot gets no floor row (0: always
one; see :class:`~ckf_pin.ckf.FilterSettings`; chosen in hard_selection.txt, "floor gate")."""
PAPER_SIGMA2_ACC = 100.0
"""(m/s²)²: the paper's process noise, the causal filter's default."""
DEFAULT_STEP_MIN_RUN_SAMPLES = MIN_RUN_SAMPLES
"""Shortest kept stationary run, samples. 10 removed the suite's last false detections (shuffle) at equal
suite accuracy (docs/results/hard_selection.txt) but not the kept-aside shuffle's, and cost running with short
stances a lot elsewhere (evaluate_estimator.py section 6, jog: CKF-3IMU 9 -> 35 deg), so it stays 6."""
DEFAULT_STEP_SPEED_MAX_M_S = 0.2
"""m/s: the stationary-foot speed veto, the reference's stationary speed (c3d.STATIONARY_SPEED_M_S). It removed
the suite's last false detections (shuffle: a slow step, and a glide at 0.52 m/s, both with a smooth |u_ankle|)
at equal recall (docs/results/hard.txt)."""
STEP_ACC_MEAN_MAX_M_S2 = 2.0
"""m/s²: the causal detector's ceiling on a window's mean |u_ankle| (a foot that accelerates steadily is not
still; hard_selection.txt, "detector mean|u|": causal CKF-3IMU is best at 1.75 and 2, 13.50 / 13.51 deg, and
1.25 costs it 0.12 deg)."""
SMOOTHED_STEP_ACC_MEAN_MAX_M_S2 = 1.25
"""m/s²: the smoothed detector's ceiling on a window's mean |u_ankle|. The selection grid (hard_selection.txt,
"detector mean|u|", 1 to 2) is lowest at 1.25 for both algorithms at every sigma_dist (at 0.02 m CKF-3IMU+D ties
with 1), and the kept-aside part agrees (hard.txt). A raised leg that lowers slowly or a gliding foot keeps a
smooth |u_ankle| that the variance test passes (the real iSen recording's held knee raise, isen.txt "Detector";
the suite's shuffle glides: 1.7-2.0). Before this default, None meant off; 0 means off now."""
DEFAULT_DISTANCE_NOISE_FLOOR_M2 = 1e-4
"""m² per axis: the smallest noise of the "scaled" distance pseudo-measurement (exact distances get it)."""
SMOOTHED_SIGMA2_ACC = 100.0
"""(m/s²)²: the smoother's process noise."""
CKF_3IMU_SIGMA2_ACC = 300.0
"""(m/s²)²: causal CKF-3IMU's process noise (without distances the hard suite's best lies higher than the
paper's: by bias-removed RMSE 300 against 100 and 1000 at the paper's pelvis-height prior,
docs/results/hard_selection.txt)."""
PAPER_PELVIS_HEIGHT_PRIOR_M2 = 0.1
"""m²: the paper's noise of CKF-3IMU's "pelvis Z = initial height" row (spec 4)."""
CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2 = PAPER_PELVIS_HEIGHT_PRIOR_M2
"""m²: causal CKF-3IMU's noise of that row, the paper's. The selection grid's joint (q, pelvis-z) table
(hard_selection.txt) is lowest at :data:`CKF_3IMU_GRID_LOWEST_POINT` for causal runs too (suite mean 13.51 ->
9.91 deg bias-removed), but with it causal CKF-3IMU+D at 0.1 m would be more than 0.5 deg worse than CKF-3IMU on
7 movements (issue 10's target), so the causal filter keeps the paper's prior."""
CKF_3IMU_GRID_LOWEST_POINT = {"sigma2_acc": 1e4, "pelvis_height_prior_m2": 100.0}
"""The selection grid's lowest CKF-3IMU point (hard_selection.txt): smoothed CKF-3IMU's defaults
(:data:`SMOOTHED_CKF_3IMU_SIGMA2_ACC`, :data:`SMOOTHED_CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2`), not causal ones (see
:data:`CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2`). A narrow dip of a 3-seed grid along the prior's axis (at q 1e4:
10.91 / 10.39 / 11.78 deg at 30 / 100 / 300 m²), kept because the kept-aside part agrees (hard.txt)."""
SMOOTHED_CKF_3IMU_SIGMA2_ACC = CKF_3IMU_GRID_LOWEST_POINT["sigma2_acc"]
"""(m/s²)²: smoothed CKF-3IMU's process noise."""
SMOOTHED_CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2 = CKF_3IMU_GRID_LOWEST_POINT["pelvis_height_prior_m2"]
"""m²: smoothed CKF-3IMU's pelvis-height prior: nearly free, the accelerations and the touch-downs carry it."""
SMOOTHED_DISTANCE_LOWPASS_HZ = 6.0
"""Hz: zero-phase low-pass of the distances before a smoothed run."""
"""Our defaults where the paper has none, chosen on the hard validation suite's trials (not its kept-aside ones):
``python benchmarks/hard_validation.py --select`` -> docs/results/hard_selection.txt."""


@dataclass(frozen=True)
class EstimatorSettings:
    """Parameters of the estimator, validated at construction (a bad value raises InputError).

    Attributes
    ----------
    algorithm : {"ckf-3imu", "ckf-3imu+d"}
    init : {"reference", "standing"}
        Initialise from the trial's reference at the first frame (the paper's
        protocol) or from a standing start without any reference (users).
    paper : bool
        The paper's settings for every choice marked "ours" in the spec.
    lever_arm : bool or None
        Ours: lever-arm correction of accelerations (None = on unless ``paper``).
    distance_noise : {"paper", "scaled", "sigma"} or None
        Distance pseudo-measurement noise per axis (None: "paper" with ``paper``, else
        "scaled"): the paper's 1 m²; "scaled" (ours): 10 m² x sigma_dist / 0.1 m, clipped
        to [1e-4, 20] m²; "sigma": sigma_dist propagated through d tau / d theta.
    sigma_dist_m : float or None
        Distance noise, m (None: the trial's ``sigma_m``, else 0.1 m).
    gate_distances : bool or None
        Ours: reject unreachable distances and innovation outliers (None = on unless ``paper``).
    solver : {"sckf", "projection"}
    cap_knee : bool or None
        The paper's cap of the constraint's knee range at the measurement-updated
        knee angle (None: on for CKF-3IMU and with ``paper``, off for CKF-3IMU+D).
    mode : {"smoothed", "causal"}
        "smoothed" (recorded trials): the forward filter, then the RTS backward
        pass (:mod:`ckf_pin.smoother`), VQF's offline orientation filter for
        sensors without quaternions, the shank mountings' yaw from the walking
        that follows a standing start, zero-phase low-passed distances. "causal":
        nothing uses the future (what :class:`StreamingEstimator` gives).
    sigma2_acc : float or None
        Process noise, (m/s²)² (None: the paper's 100 with ``paper``; for CKF-3IMU
        :data:`CKF_3IMU_SIGMA2_ACC` causal and :data:`SMOOTHED_CKF_3IMU_SIGMA2_ACC` smoothed;
        for CKF-3IMU+D the paper's 100 causal and :data:`SMOOTHED_SIGMA2_ACC` smoothed).
    distance_lowpass_hz : float or None
        Zero-phase low-pass cut-off of the distances before use, Hz (smoothed mode only;
        None: :data:`SMOOTHED_DISTANCE_LOWPASS_HZ`, 0: off).
    smoother_window : int
        Samples per recomputed window of the backward pass (memory, not results).
    angular_acceleration : {"central", "backward"}
        Finite difference of the gyro for the lever arm (central: one sample of latency in a stream).
    distance_model : {"knee-angle", "range"} or None
        How distances enter the filter (:class:`~ckf_pin.ckf.FilterSettings`; None: "knee-angle"
        with ``paper``, else ours).
    distance_model_error_m : float
        Model error added to the declared distance noise, m (joint centres vs the ranging antennas).
    distance_noise_floor_m2 : float or None
        Smallest noise of the "scaled" pseudo-measurement, m² per axis, i.e. what exact distances
        (sigma_dist 0) get (None: :data:`DEFAULT_DISTANCE_NOISE_FLOOR_M2`, also with ``paper``).
    gate_reacquire_samples : int or None
        Consecutive gate refusals after which a leg's distance is re-acquired (0: never;
        None: never with ``paper``, else ours).
    zupt_gate_chi2 : float or None
        Refuse a stationary-foot update whose prior ankle velocity is implausible (0: never;
        None: never with ``paper``, else ours).
    floor_gate_m : float or None
        Ours: while both feet are on the floor by their flags, a stationary foot whose prior ankle is
        more than this (m) above the other ankle gets ZUPT rows only, no floor row (a foot held still
        in the air; 0: never; None: never with ``paper``, else :data:`DEFAULT_FLOOR_GATE_M`).
    shank_positions_from_stance : bool or None
        Ours, smoothed mode: a shank sensor whose trial states no ``position_m`` is placed from the
        trial's stance phases (:mod:`ckf_pin.lever_arm`; None: on unless ``paper``; ignored when causal).
    step_window_s, step_variance_threshold : float
        The stationary-foot detector of spec 2.3: centred window (s) and |u_ankle|
        moving-variance threshold ((m/s²)²), the paper's 0.25 s and 1.
    step_gyro_max_rad_s : float or None
        Ours: also require the shank's angular rate below this over the window
        (rad/s; None: off, and off with ``paper``; a swinging shank turns faster).
    step_acc_mean_max_m_s2 : float or None
        Ours: also require the window's mean |u_ankle| below this (m/s²; 0: off, and off with ``paper``;
        None: :data:`SMOOTHED_STEP_ACC_MEAN_MAX_M_S2` smoothed, :data:`STEP_ACC_MEAN_MAX_M_S2` causal).
    step_speed_max_m_s : float or None
        Ours: refuse a flag while the ankle velocity integrated from u_ankle since the last quiet
        stationary sample is faster than this (m/s; None: off, and off with ``paper``; default the
        reference's own stationary speed, :data:`ckf_pin.c3d.STATIONARY_SPEED_M_S`).
    step_min_run_samples : int or None
        Stationary runs shorter than this many samples are dropped; each estimate of a stream
        waits for it (None: :data:`DEFAULT_STEP_MIN_RUN_SAMPLES`, also with ``paper``).
    scale_large_constraint_steps : bool or None
        A constraint iteration that would move a position by more than 0.5 m is scaled down and
        taken instead of abandoned (:class:`~ckf_pin.ckf.FilterSettings`; None: on, off with ``paper``).
    pelvis_height_prior_m2 : float or None
        Noise of CKF-3IMU's "pelvis Z = initial height" row, m² (None: causal
        :data:`CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2`, smoothed :data:`SMOOTHED_CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2`; the
        paper's 0.1 with ``paper``).
    touchdown_floor : bool or None
        Ours, smoothed mode: a second pass of the smoother with a floor row at each touch-down that the
        first pass's ankle heights show (:func:`ckf_pin.preprocessing.touchdowns_at_ankle_minima`: feet
        that land without ever being still, as on the forefoot). None: on for CKF-3IMU, off for
        CKF-3IMU+D and with ``paper``; ignored in causal mode.
    touchdown_floor_m2 : float
        Noise of that floor row, m² (per sample, over the 50 ms around each touch-down; the row puts the
        ankle :data:`ckf_pin.ckf.FilterSettings` ``touchdown_height_m`` above its standing height).
    """

    algorithm: Algorithm = "ckf-3imu+d"
    init: InitMode = "reference"
    paper: bool = False
    lever_arm: bool | None = None
    distance_noise: DistanceNoise | None = None
    sigma_dist_m: float | None = field(default=None, metadata=bounds(0.0, 10.0))
    gate_distances: bool | None = None
    solver: Solver = "sckf"
    sigma2_acc: float | None = field(default=None, metadata=bounds(0.0, 1e8, min_exclusive=True))
    cap_knee: bool | None = None
    mode: Mode = "smoothed"
    distance_lowpass_hz: float | None = field(default=None, metadata=bounds(0.0, 1000.0))
    smoother_window: int = field(default=6000, metadata=bounds(2, 10**9))
    angular_acceleration: AngularAcceleration = "central"
    distance_model: DistanceModel | None = None
    distance_model_error_m: float = field(default=0.03, metadata=bounds(0.0, 10.0))
    distance_noise_floor_m2: float | None = field(default=None, metadata=bounds(0.0, 1e8, min_exclusive=True))
    gate_reacquire_samples: int | None = field(default=None, metadata=bounds(0, 1000000))
    zupt_gate_chi2: float | None = field(default=None, metadata=bounds(0.0, 1e12))
    floor_gate_m: float | None = field(default=None, metadata=bounds(0.0, 10.0))
    shank_positions_from_stance: bool | None = None
    step_window_s: float = field(default=0.25, metadata=bounds(0.0, 5.0, min_exclusive=True))
    step_variance_threshold: float = field(default=1.0, metadata=bounds(0.0, 1e6, min_exclusive=True))
    step_gyro_max_rad_s: float | None = field(default=2.0, metadata=bounds(0.0, 100.0, min_exclusive=True))
    step_acc_mean_max_m_s2: float | None = field(default=None, metadata=bounds(0.0, 100.0))
    step_speed_max_m_s: float | None = field(default=DEFAULT_STEP_SPEED_MAX_M_S,
                                             metadata=bounds(0.0, 100.0, min_exclusive=True))
    step_min_run_samples: int | None = field(default=None, metadata=bounds(1, 100000))
    scale_large_constraint_steps: bool | None = None
    pelvis_height_prior_m2: float | None = field(default=None, metadata=bounds(0.0, 1e8, min_exclusive=True))
    touchdown_floor: bool | None = None
    touchdown_floor_m2: float = field(default=0.1, metadata=bounds(0.0, 1e6, min_exclusive=True))

    def __post_init__(self) -> None:
        validate_fields(self, owner="settings")

    def causal(self) -> EstimatorSettings:
        """These settings without any use of the future (what :class:`StreamingEstimator` runs)."""
        return replace(self, mode="causal")

    @property
    def orientation(self) -> OrientationMode:
        """VQF's filter for sensors without quaternions: "offline" when smoothing, else "online"."""
        return "offline" if self.mode == "smoothed" else "online"

    @property
    def use_shank_positions_from_stance(self) -> bool:
        """Shank sensors without a stated position are placed from the trial's stance phases (smoothed
        mode only: the whole trial's stance phases are the future of its first samples)."""
        if self.mode != "smoothed":
            return False
        if self.shank_positions_from_stance is not None:
            return self.shank_positions_from_stance
        return not self.paper

    @property
    def shank_yaw_from_walking(self) -> bool:
        """A standing start takes the shank mountings' yaw from the walking that follows (smoothed mode)."""
        return self.mode == "smoothed"

    def distance_cutoff_hz(self, sigma_dist_m: float) -> float:
        """Low-pass cut-off of distances with this noise (m), Hz (0: none).

        Smoothed mode only. Default: :data:`SMOOTHED_DISTANCE_LOWPASS_HZ` at 0.1 m,
        scaled by ``sqrt(0.1 m / sigma)`` (less noise, less filtering) within
        [1.5, 10] Hz, and none below 5 mm (nothing to remove).
        """
        if self.mode != "smoothed" or self.paper:
            return 0.0
        if self.distance_lowpass_hz is not None:
            return self.distance_lowpass_hz
        if sigma_dist_m < 0.005:
            return 0.0
        return float(np.clip(SMOOTHED_DISTANCE_LOWPASS_HZ * math.sqrt(0.1 / sigma_dist_m), 1.5, 10.0))

    def filter_settings(self, trial_sigma_dist_m: float | None = None) -> FilterSettings:
        """The filter parameters these settings mean, given the trial's stated distance noise (m)."""
        sigma = self.sigma_dist_m
        if sigma is None:
            sigma = trial_sigma_dist_m if trial_sigma_dist_m is not None else DEFAULT_SIGMA_DIST_M
        sigma2 = self.sigma2_acc
        if sigma2 is None:
            if self.paper:
                sigma2 = PAPER_SIGMA2_ACC
            elif self.algorithm == "ckf-3imu":
                sigma2 = SMOOTHED_CKF_3IMU_SIGMA2_ACC if self.mode == "smoothed" else CKF_3IMU_SIGMA2_ACC
            else:
                sigma2 = SMOOTHED_SIGMA2_ACC if self.mode == "smoothed" else PAPER_SIGMA2_ACC
        return FilterSettings(
            algorithm=self.algorithm,
            sigma2_acc=sigma2,
            distance_noise=self.distance_noise or ("paper" if self.paper else "scaled"),
            sigma_dist_m=float(sigma),
            knee_fold_paper=self.paper,
            # measured (benchmarks/evaluate_estimator.py): the cap helps CKF-3IMU, hurts CKF-3IMU+D
            cap_knee_at_update=self.cap_knee if self.cap_knee is not None else (
                self.paper or self.algorithm == "ckf-3imu"),
            gate_distances=(not self.paper) if self.gate_distances is None else self.gate_distances,
            solver=self.solver,
            distance_model=self.distance_model or ("knee-angle" if self.paper else DEFAULT_DISTANCE_MODEL),
            distance_model_error_m=self.distance_model_error_m,
            scaled_r_floor_m2=(self.distance_noise_floor_m2 if self.distance_noise_floor_m2 is not None
                               else DEFAULT_DISTANCE_NOISE_FLOOR_M2),
            gate_reacquire_samples=(self.gate_reacquire_samples if self.gate_reacquire_samples is not None
                                    else (0 if self.paper else DEFAULT_GATE_REACQUIRE_SAMPLES)),
            zupt_gate_chi2=(self.zupt_gate_chi2 if self.zupt_gate_chi2 is not None
                            else (0.0 if self.paper else DEFAULT_ZUPT_GATE_CHI2)),
            floor_gate_m=(self.floor_gate_m if self.floor_gate_m is not None
                          else (0.0 if self.paper else DEFAULT_FLOOR_GATE_M)),
            scale_large_constraint_steps=(not self.paper if self.scale_large_constraint_steps is None
                                          else self.scale_large_constraint_steps),
            r_pelvis_z=(self.pelvis_height_prior_m2 if self.pelvis_height_prior_m2 is not None
                        else PAPER_PELVIS_HEIGHT_PRIOR_M2 if self.paper
                        else SMOOTHED_CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2 if self.mode == "smoothed"
                        else CKF_3IMU_PELVIS_HEIGHT_PRIOR_M2),
            r_touchdown_m2=self.touchdown_floor_m2,
        )

    def step_detection(self) -> StepDetection:
        """The stationary-foot detector these settings mean."""
        gyro = self.step_gyro_max_rad_s
        acc = self.step_acc_mean_max_m_s2
        if acc is None:
            acc = SMOOTHED_STEP_ACC_MEAN_MAX_M_S2 if self.mode == "smoothed" else STEP_ACC_MEAN_MAX_M_S2
        speed = self.step_speed_max_m_s
        return StepDetection(window_s=self.step_window_s, variance_threshold=self.step_variance_threshold,
                             min_run_samples=(self.step_min_run_samples if self.step_min_run_samples is not None
                                              else DEFAULT_STEP_MIN_RUN_SAMPLES),
                             gyro_max_rad_s=math.inf if gyro is None or self.paper else gyro,
                             acc_mean_max_m_s2=math.inf if acc == 0.0 or self.paper else acc,
                             speed_max_m_s=math.inf if speed is None or self.paper else speed)

    @property
    def use_touchdown_floor(self) -> bool:
        """Whether a smoothed run makes its second pass with floor rows at the touch-downs."""
        if self.mode != "smoothed":
            return False
        if self.touchdown_floor is not None:
            return self.touchdown_floor
        return self.algorithm == "ckf-3imu" and not self.paper

    @property
    def use_lever_arm(self) -> bool:
        """Whether accelerations are moved to the points they drive."""
        return (not self.paper) if self.lever_arm is None else self.lever_arm


@dataclass
class EstimationResult:
    """What the estimator returns.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
    pose : Reference
        Joint centres and segment orientations (reference layout), with the
        detected stationary-foot flags.
    joint_angles_rad : dict
        ``left_hip_flexion`` ... ``right_knee_flexion``, (N,).
    q : ndarray, shape (N, nq)
        Pinocchio configurations of the subject model.
    state, covariance_diagonal : ndarray, shape (N, 18)
        The estimated state (m, m/s; smoothed or causal, see ``mode``) and the
        diagonal of the forward filter's covariance.
    counters : dict
    settings : EstimatorSettings
    flag_scores : dict
        Precision and recall of the stationary-foot flags where the reference has them.
    notes : list of str
        What the estimator chose that the user should know (e.g. a stated sensor
        position overriding the model's).
    causal_state : ndarray or None, shape (N, 18)
        The forward filter's states of a smoothed run (of its first pass when it makes a touch-down
        pass, see ``touchdown_floor``; None for a causal run).
    """

    time_s: np.ndarray
    pose: Reference
    joint_angles_rad: dict[str, np.ndarray]
    q: np.ndarray
    state: np.ndarray
    covariance_diagonal: np.ndarray
    counters: dict[str, int]
    settings: EstimatorSettings
    flag_scores: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    causal_state: np.ndarray | None = None

    @property
    def mode(self) -> str:
        """"smoothed" or "causal": what ``state`` is."""
        return self.settings.mode

    def to_dataframe(self):  # -> pandas.DataFrame (pandas is imported lazily)
        """The estimate as a pandas DataFrame (time index, unit-suffixed columns; :mod:`ckf_pin.dataframes`)."""
        from .dataframes import estimate_to_dataframe

        return estimate_to_dataframe(self)


# --------------------------------------------------------------------------- shared construction
def build_filter(settings: EstimatorSettings, start: Start, rate_hz: float,
                 trial_sigma_dist_m: float | None) -> ConstrainedKalmanFilter:
    """The initialised filter for a start (one construction for batch and stream)."""
    kf = ConstrainedKalmanFilter(settings.filter_settings(trial_sigma_dist_m), dt=1.0 / rate_hz,
                                 knee_limits_rad=start.knee_limits_rad)
    kf.initialise(start.x0, start.floor_z_m, start.pelvis_z0_m)
    return kf


def pack_geometry(geometry: dict[str, LegGeometry]) -> np.ndarray:
    """(N, 2, 4, 3) array of ``[h, v0, s, a]`` per sample and leg (left, right), for the filter core."""
    return np.ascontiguousarray(np.stack([geometry[side].packed() for side in SIDES], axis=1))


def _start_from(model: SubjectModel, rate_hz: float, sensor_to_world_first: dict[str, np.ndarray],
                mountings: dict[str, np.ndarray], headings: dict[str, np.ndarray],
                reference_start: ReferenceStart | None) -> Start:
    """The initial state once mountings and headings are known, from the geometry of sample 0.

    ``sensor_to_world_first`` are the first sample's orientations with the headings already applied.
    """
    r0 = {s: sensor_to_world_first[s] @ mountings[s].T for s in SENSORS}
    geo_0 = pack_geometry(model.leg_geometry(r0["pelvis"][None], r0["left_shank"][None],
                                             r0["right_shank"][None]))[0]
    if reference_start is not None:
        x0, floor_z, pelvis_z0, limits = initial_state_from_reference(reference_start, geo_0, model, rate_hz)
    else:
        x0, floor_z, pelvis_z0, limits = initial_state_standing(geo_0, model)
    return Start(mountings, headings, x0, floor_z, pelvis_z0, limits)


# --------------------------------------------------------------------------- a whole trial
@dataclass
class PreparedTrial:
    """A trial's inputs of the filter: pre-processing, per-sample leg geometry and the start."""

    pre: Preprocessed
    geometry: dict[str, LegGeometry]
    distances_m: np.ndarray
    start: Start
    notes: list[str]


def _sensor_to_world(trial: Trial, mode: OrientationMode, progress: bool = False) -> dict[str, np.ndarray]:
    from .progress import progress_bar

    out = {}
    with progress_bar(progress, len(trial.time_s), len(SENSORS), "orientation", unit="sensor") as bar:
        for sensor in SENSORS:
            rec = trial.sensors[sensor]
            quat = rec.quat_wxyz if rec.quat_wxyz is not None else orientation_from_imu(
                rec.acc, rec.gyr, rec.mag, trial.sampling_rate_hz, mode=mode)
            out[sensor] = quat_wxyz_to_matrix(quat)
            bar.update(1)
    return out


def prepare_trial(trial: Trial, model: SubjectModel, settings: EstimatorSettings,
                  progress: bool = False) -> PreparedTrial:
    """Orientations, initialisation, pre-processing and leg geometry of a whole trial (``progress``: bars)."""
    source = str(trial.path or "trial")
    for sensor in SENSORS:
        if sensor not in trial.sensors:
            raise InputError(source, f"sensors.{sensor}", "missing; the estimator needs the pelvis, left_shank "
                             "and right_shank IMUs")
    if settings.algorithm == "ckf-3imu+d" and trial.distances_m is None:
        raise InputError(source, "distances",
                         "CKF-3IMU+D needs distances.csv; use --algorithm ckf-3imu for trials without distances")
    rate = trial.sampling_rate_hz
    r_wi = _sensor_to_world(trial, settings.orientation, progress)
    stated = {s: trial.sensors[s].segment_from_sensor for s in SENSORS}
    reference_start = None
    mount_notes: list[str] = []
    if settings.init == "reference":
        if trial.reference is None:
            raise InputError(source, "reference",
                             "--init reference needs reference.csv; use --init standing for trials without one")
        reference_start = ReferenceStart.from_reference(trial.reference)
        mountings = stated_or_model_mountings(model, stated)
        headings = reference_headings({s: r_wi[s][0] for s in SENSORS}, mountings, reference_start)
    else:
        n0 = max(2, int(STANDING_SECONDS * rate))
        check_standing({s: trial.sensors[s].acc[:n0] for s in SENSORS},
                       {s: trial.sensors[s].gyr[:n0] for s in SENSORS}, source)
        standing = {s: r_wi[s][:n0] for s in SENSORS}
        shank_gyr = ({s: trial.sensors[s].gyr for s in ("left_shank", "right_shank")}
                     if settings.shank_yaw_from_walking else None)
        mountings = standing_mountings(standing, model, stated, shank_gyr, mount_notes,
                                       shared_heading=headings_shared({s: trial.sensors[s] for s in SENSORS}))
        headings = standing_headings(standing, mountings)
    r_wi = {s: headings[s][None] @ r_wi[s] for s in SENSORS}
    start = _start_from(model, rate, {s: r_wi[s][0] for s in SENSORS}, mountings, headings, reference_start)
    arms, notes = lever_arms_segment(model, {s: trial.sensors[s].position_m for s in SENSORS},
                                     str(trial.path / "trial.toml") if trial.path else "trial")
    acc = {s: trial.sensors[s].acc for s in SENSORS}
    gyr = {s: trial.sensors[s].gyr for s in SENSORS}
    central = settings.angular_acceleration == "central"
    pre = preprocess(r_wi, acc, gyr, mountings, arms if settings.use_lever_arm else None, rate,
                     central=central, detection=settings.step_detection())
    unstated = [s for s in SENSORS[1:] if trial.sensors[s].position_m is None]
    if settings.use_lever_arm and settings.use_shank_positions_from_stance and unstated:
        from .lever_arm import place_unstated_shanks

        placed = place_unstated_shanks(unstated, pre, r_wi, acc, gyr, mountings, arms, model, rate, central, notes)
        if placed:  # only then do the accelerations at the ankles change
            pre = preprocess(r_wi, acc, gyr, mountings, arms, rate, central=central,
                             detection=settings.step_detection())
    geometry = model.leg_geometry(pre.rotations["pelvis"], pre.rotations["left_shank"], pre.rotations["right_shank"])
    distances = (np.ascontiguousarray(trial.distances_m, dtype=float) if settings.algorithm == "ckf-3imu+d"
                 and trial.distances_m is not None else np.full((trial.n_samples, 2), np.nan))
    sigma = settings.filter_settings(trial.distance_sigma_m).sigma_dist_m
    cutoff = settings.distance_cutoff_hz(sigma)
    if cutoff > 0 and settings.algorithm == "ckf-3imu+d":
        from .preprocessing import lowpass_distances

        distances = lowpass_distances(distances, rate, cutoff)
    return PreparedTrial(pre, geometry, distances, start, mount_notes + (notes if settings.use_lever_arm else []))


class Estimator:
    """CKF-3IMU / CKF-3IMU+D over a whole trial.

    Parameters
    ----------
    settings : EstimatorSettings
    progress : bool
        Show a progress bar on long trials.
    """

    def __init__(self, settings: EstimatorSettings = EstimatorSettings(), progress: bool = False) -> None:
        self.settings = settings
        self.progress = progress

    def estimate(self, trial: Trial, model: SubjectModel) -> EstimationResult:
        """Run the estimator over a whole trial (smoothed or causal: ``settings.mode``)."""
        prepared = prepare_trial(trial, model, self.settings, self.progress)
        kf = build_filter(self.settings, prepared.start, trial.sampling_rate_hz, trial.distance_sigma_m)
        geo = pack_geometry(prepared.geometry)
        pre = prepared.pre
        causal = None
        if self.settings.mode == "smoothed":
            from .smoother import smooth

            states, causal, pdiag, backward = smooth(kf, pre.free_acceleration, pre.foot_codes(),
                                                     prepared.distances_m, geo, window=self.settings.smoother_window,
                                                     progress=self.progress)
            if self.settings.use_touchdown_floor:
                from .preprocessing import touchdowns_at_ankle_minima

                # the first pass shows where each foot came down; the second holds it to the floor there
                ankle_z = [POS[side].start + 2 for side in SIDES]  # the state's ankle heights
                pre.foot_touchdown = touchdowns_at_ankle_minima(states[:, ankle_z], pre.foot_stationary,
                                                                trial.sampling_rate_hz)
                kf = build_filter(self.settings, prepared.start, trial.sampling_rate_hz, trial.distance_sigma_m)
                # causal_state stays the first pass's forward filter: the second's uses the smoothed touch-downs
                states, _, pdiag, backward = smooth(kf, pre.free_acceleration, pre.foot_codes(),
                                                    prepared.distances_m, geo,
                                                    window=self.settings.smoother_window, progress=self.progress)
            counters = kf.counters_dict()
            from .ckf import counters_dict

            counters.update({f"backward_{k}": v for k, v in counters_dict(backward).items()
                             if k in ("constraint_iterations", "constraint_failures", "rom_active")})
        else:
            states, pdiag = kf.run(pre.free_acceleration, pre.foot_stationary, prepared.distances_m, geo,
                                   progress=self.progress)
            counters = kf.counters_dict()
        pose = poses_from_states(states, pre.rotations, prepared.geometry, pre.foot_stationary,
                                 {s: model.knee_axis_thigh(s) for s in SIDES})
        scores = {}
        if trial.reference is not None and trial.reference.foot_stationary is not None:
            from .preprocessing import flag_scores
            scores = flag_scores(pre.foot_stationary, trial.reference.foot_stationary)
        return EstimationResult(trial.time_s, pose, joint_angles_rad(pose.rotations_world),
                                model.configuration_from_pose(pose.point("mid_pelvis"), pose.rotations_world),
                                states, pdiag, counters, self.settings, scores, prepared.notes, causal)


# --------------------------------------------------------------------------- a stream
@dataclass
class StreamSample:
    """One sample of the three IMUs (sensor frames), and optionally the two distances.

    Attributes
    ----------
    acc, gyr : dict
        Per sensor (``pelvis``, ``left_shank``, ``right_shank``): specific force (m/s²)
        and angular rate (rad/s), shape (3,).
    mag : dict or None
        Magnetometer per sensor (any unit): a north-referenced heading when no quaternion is given.
    quat_wxyz : dict or None
        Sensor-to-world orientation per sensor; None: computed causally with VQF.
    distances_m : ndarray or None, shape (2,)
        Mid-pelvis to left and right ankle, m (NaN or None: missing).
    """

    acc: dict[str, np.ndarray]
    gyr: dict[str, np.ndarray]
    mag: dict[str, np.ndarray] | None = None
    quat_wxyz: dict[str, np.ndarray] | None = None
    distances_m: np.ndarray | None = None

    @classmethod
    def from_trial(cls, trial: Trial, k: int) -> StreamSample:
        """Sample k of a recorded trial (for replaying a recording as a stream)."""
        recs = {s: trial.sensors[s] for s in SENSORS}
        mags = {s: r.mag for s, r in recs.items() if r.mag is not None}
        quats = {s: r.quat_wxyz for s, r in recs.items() if r.quat_wxyz is not None}
        mag = {s: m[k] for s, m in mags.items()} if len(mags) == len(SENSORS) else None
        quat = {s: q[k] for s, q in quats.items()} if len(quats) == len(SENSORS) else None
        return cls({s: r.acc[k] for s, r in recs.items()}, {s: r.gyr[k] for s, r in recs.items()}, mag, quat,
                   None if trial.distances_m is None else trial.distances_m[k])


@dataclass
class StreamEstimate:
    """The filter's estimate of one streamed sample.

    Attributes
    ----------
    index : int
        Sample number (0 = the first pushed).
    state : ndarray, shape (18,)
        Constrained state ``[p_MP, p_LA, p_RA, v_MP, v_LA, v_RA]`` (world, m and m/s).
    foot_stationary : ndarray, shape (2,) of bool
    segment_rotations : dict
        ``pelvis``, ``left_shank``, ``right_shank`` segment-to-world rotations.
    """

    index: int
    state: np.ndarray
    foot_stationary: np.ndarray
    segment_rotations: dict[str, np.ndarray]


class StreamingEstimator:
    """CKF-3IMU / CKF-3IMU+D on samples arriving one at a time, without knowledge of the future.

    Runs ``settings.causal()``: orientations by VQF's causal filter where a
    sample has no quaternion, no mounting yaw from later walking. Its estimates
    equal :class:`Estimator` with ``settings.causal()`` on the same recording.
    Latency: a standing start waits for its first second; after that each
    sample's estimate comes when the centred step-detection window and the
    shortest kept stationary run have passed, plus one sample for the central
    difference of the lever arm (0.18 s at 100 Hz with the default 6-sample run), and
    :meth:`finish` flushes the end.

    Parameters
    ----------
    settings : EstimatorSettings
    """

    def __init__(self, settings: EstimatorSettings = EstimatorSettings()) -> None:
        self.settings = settings

    def start(self, model: SubjectModel, sampling_rate_hz: float, *,
              segment_from_sensor: dict[str, np.ndarray | None] | None = None,
              position_m: dict[str, np.ndarray | None] | None = None,
              reference_start: ReferenceStart | None = None, distance_sigma_m: float | None = None) -> None:
        """Begin a stream.

        Parameters
        ----------
        model : SubjectModel
        sampling_rate_hz : float
        segment_from_sensor : dict, optional
            Stated mountings per sensor (None or missing: from the model, or, with a
            standing start, calibrated from it).
        position_m : dict, optional
            Stated sensor positions per sensor (segment frame, m; None or missing: the model's).
        reference_start : ReferenceStart, optional
            Needed for ``init="reference"``.
        distance_sigma_m : float, optional
            The ranging system's stated noise, m.
        """
        if not (isinstance(sampling_rate_hz, int | float) and np.isfinite(sampling_rate_hz) and sampling_rate_hz > 0):
            raise InputError("stream", "sampling_rate_hz", f"expected a positive number, got {sampling_rate_hz!r}")
        settings = self.settings.causal()
        if settings.init == "reference" and reference_start is None:
            raise InputError("stream", "reference_start", "init='reference' needs the reference's first frames "
                             "(ReferenceStart.from_reference); use init='standing' without a reference")
        self._settings = settings
        self._model = model
        self._rate = float(sampling_rate_hz)
        self._stated = {s: (segment_from_sensor or {}).get(s) for s in SENSORS}
        self._reference_start = reference_start
        self._sigma = distance_sigma_m
        self._orientation = {s: OnlineOrientation(self._rate) for s in SENSORS}
        arms, self.notes = lever_arms_segment(model, position_m, "stream")
        self._arms = arms if settings.use_lever_arm else None
        self._central = settings.angular_acceleration == "central"
        self._detectors = [StreamingStationaryDetector(self._rate, settings.step_detection()) for _ in SIDES]
        self._flags: list[list[bool]] = [[], []]
        self._raw: list[tuple[dict, dict, dict, np.ndarray]] = []  # samples waiting for initialisation
        self._pending: list[tuple[int, dict, np.ndarray, np.ndarray, np.ndarray]] = []
        self._kf: ConstrainedKalmanFilter | None = None
        self._start: Start | None = None
        self._previous_gyr: dict[str, np.ndarray] | None = None
        self._waiting: tuple[dict, dict, dict, np.ndarray] | None = None  # a sample waiting for its successor
        self._n_in = 0
        self._n_pre = 0

    # -------------------------------------------------------------- input
    def push(self, sample: StreamSample) -> list[StreamEstimate]:
        """Add one sample; returns the estimates it completed (oldest first, possibly none)."""
        if not hasattr(self, "_settings"):
            raise InputError("stream", "start", "call start() before push()")
        r_wi = {}
        for s in SENSORS:
            if sample.quat_wxyz is not None:
                r_wi[s] = quat_wxyz_to_matrix(np.asarray(sample.quat_wxyz[s], dtype=float))
            else:
                mag = None if sample.mag is None else sample.mag[s]
                r_wi[s] = quat_wxyz_to_matrix(self._orientation[s].update(sample.acc[s], sample.gyr[s], mag))
        dist = (np.full(2, np.nan) if sample.distances_m is None or self._settings.algorithm == "ckf-3imu"
                else np.asarray(sample.distances_m, dtype=float).reshape(2))
        acc = {s: np.asarray(sample.acc[s], dtype=float) for s in SENSORS}
        gyr = {s: np.asarray(sample.gyr[s], dtype=float) for s in SENSORS}
        self._raw.append((r_wi, acc, gyr, dist))
        self._n_in += 1
        out: list[StreamEstimate] = []
        if self._start is None and not self._try_initialise():
            return out
        for item in self._raw:
            self._advance(item)
        self._raw.clear()
        return self._emit(out, final=False)

    def finish(self) -> list[StreamEstimate]:
        """End of the stream: the estimates of the remaining samples."""
        if self._start is None:
            if not self._raw:
                return []
            raise InputError("stream", "samples", f"the stream ended after {len(self._raw)} samples, before the "
                             f"{STANDING_SECONDS:g} s of standing its initialisation needs")
        if self._waiting is not None:
            self._preprocess(*self._waiting, following_gyr=None)
            self._waiting = None
        for leg in range(2):
            self._flags[leg].extend(self._detectors[leg].finish())
        return self._emit([], final=True)

    def run(self, samples: Iterable[StreamSample]) -> Iterator[StreamEstimate]:
        """Push every sample of an iterable and finish; yields the estimates as they come."""
        for sample in samples:
            yield from self.push(sample)
        yield from self.finish()

    # -------------------------------------------------------------- internals
    def _try_initialise(self) -> bool:
        settings, rate = self._settings, self._rate
        first = self._raw[0][0]
        if settings.init == "reference":
            assert self._reference_start is not None
            mountings = stated_or_model_mountings(self._model, self._stated)
            headings = reference_headings(first, mountings, self._reference_start)
        else:
            n0 = max(2, int(STANDING_SECONDS * rate))
            if len(self._raw) < n0:
                return False
            check_standing({s: np.stack([r[1][s] for r in self._raw[:n0]]) for s in SENSORS},
                           {s: np.stack([r[2][s] for r in self._raw[:n0]]) for s in SENSORS}, "stream")
            standing = {s: np.stack([r[0][s] for r in self._raw[:n0]]) for s in SENSORS}
            mountings = standing_mountings(standing, self._model, self._stated, None, self.notes)
            headings = standing_headings(standing, mountings)
        corrected_first = {s: headings[s] @ first[s] for s in SENSORS}
        self._start = _start_from(self._model, rate, corrected_first, mountings, headings, self._reference_start)
        self._kf = build_filter(settings, self._start, rate, self._sigma)
        return True

    def _advance(self, item: tuple[dict, dict, dict, np.ndarray]) -> None:
        """Pre-process the sample before this one, now that its successor is known (central differences)."""
        if not (self._central and self._arms is not None):
            self._preprocess(*item, following_gyr=None)
            return
        if self._waiting is not None:
            assert self._start is not None
            following = {s: (item[2][s][None] @ self._start.segment_from_sensor[s].T)[0] for s in SENSORS}
            self._preprocess(*self._waiting, following_gyr=following)
        self._waiting = item

    def _preprocess(self, r_wi: dict, acc: dict, gyr: dict, dist: np.ndarray,
                    following_gyr: dict[str, np.ndarray] | None) -> None:
        start = self._start
        assert start is not None
        r_c = {s: (start.heading_correction[s] @ r_wi[s])[None] for s in SENSORS}
        rotations, u = segment_motion(r_c, {s: acc[s][None] for s in SENSORS}, {s: gyr[s][None] for s in SENSORS},
                                      start.segment_from_sensor, self._arms, self._rate, self._central,
                                      self._previous_gyr, following_gyr)
        self._previous_gyr = {s: (gyr[s][None] @ start.segment_from_sensor[s].T)[0] for s in SENSORS}
        geo = pack_geometry(self._model.leg_geometry(rotations["pelvis"], rotations["left_shank"],
                                                     rotations["right_shank"]))[0]
        for leg, shank in enumerate(("left_shank", "right_shank")):
            ankle = u[0, 3 + 3 * leg:6 + 3 * leg]
            self._flags[leg].extend(self._detectors[leg].push(float(np.linalg.norm(ankle)),
                                                              float(np.linalg.norm(gyr[shank])), ankle))
        self._pending.append((self._n_pre, {s: r[0] for s, r in rotations.items()}, u[0], dist, geo))
        self._n_pre += 1

    def _emit(self, out: list[StreamEstimate], final: bool) -> list[StreamEstimate]:
        kf = self._kf
        assert kf is not None
        ready = min(len(self._flags[0]), len(self._flags[1]), len(self._pending))
        for i in range(ready):
            k, rotations, u, dist, geo = self._pending[i]
            flags = np.array([self._flags[0][i], self._flags[1][i]])
            out.append(StreamEstimate(k, kf.step(u, flags, dist, geo), flags, rotations))
        del self._pending[:ready]
        for leg in range(2):
            del self._flags[leg][:ready]
        return out


# --------------------------------------------------------------------------- post-processing
def thigh_rotations(knee_to_hip_world: np.ndarray, knee_axis_world: np.ndarray,
                    knee_axis_thigh: np.ndarray) -> np.ndarray:
    """Thigh orientations from the thigh's line and the knee axis (both in the world frame).

    The thigh frame's z runs from the knee to the hip, and the knee axis has the constant direction
    ``knee_axis_thigh`` in it; the rotation maps the thigh-frame triad of (z, the axis's part
    normal to z) onto the world one.

    Parameters
    ----------
    knee_to_hip_world : ndarray, shape (N, 3)
        m (any length).
    knee_axis_world : ndarray, shape (N, 3)
        Unit.
    knee_axis_thigh : ndarray, shape (3,)
        Unit, not along the thigh's z.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        Thigh-to-world rotations.
    """
    z_w = normalize(knee_to_hip_world)
    y_w = normalize(knee_axis_world - np.sum(knee_axis_world * z_w, axis=-1, keepdims=True) * z_w)
    world = np.stack([np.cross(y_w, z_w), y_w, z_w], axis=-1)
    a = np.asarray(knee_axis_thigh, dtype=float)
    y_t = normalize(np.array([a[0], a[1], 0.0]))
    thigh = np.stack([np.cross(y_t, (0.0, 0.0, 1.0)), y_t, (0.0, 0.0, 1.0)], axis=-1)
    return world @ thigh.T


def poses_from_states(states: np.ndarray, rotations: dict[str, np.ndarray], geometry: dict[str, LegGeometry],
                      foot_stationary: np.ndarray, knee_axis_thigh: dict[str, np.ndarray]) -> Reference:
    """Post-processing (spec 6): joint centres and segment orientations from constrained states.

    Parameters
    ----------
    states : ndarray, shape (N, 18)
    rotations : dict
        ``pelvis``, ``left_shank``, ``right_shank`` segment-to-world rotations (N, 3, 3).
    geometry : dict
        Per side, the :class:`~ckf_pin.leg.LegGeometry` of the samples.
    foot_stationary : ndarray, shape (N, 2)
    knee_axis_thigh : dict
        Per side, the knee axis in the thigh frame (:meth:`SubjectModel.knee_axis_thigh`).
    """
    n = len(states)
    pts = np.empty((n, len(POINTS), 3))
    rots = np.empty((n, len(SEGMENTS), 3, 3))
    mp = states[:, POS["mid_pelvis"]]
    pts[:, POINTS.index("mid_pelvis")] = mp
    rots[:, SEGMENTS.index("pelvis")] = rotations["pelvis"]
    for side in SIDES:
        geo = geometry[side]
        ankle = states[:, POS[side]]
        hip = mp + geo.hip_from_mid_pelvis
        knee = ankle - geo.ankle_from_knee
        pts[:, POINTS.index(f"{side}_hip")] = hip
        pts[:, POINTS.index(f"{side}_knee")] = knee
        pts[:, POINTS.index(f"{side}_ankle")] = ankle
        rots[:, SEGMENTS.index(f"{side}_thigh")] = thigh_rotations(
            hip - knee, geo.knee_axis, knee_axis_thigh[side])
        rots[:, SEGMENTS.index(f"{side}_shank")] = rotations[f"{side}_shank"]
    return Reference(pts, rots, np.asarray(foot_stationary, dtype=bool).copy())


ESTIMATE_MODE_COLUMN = "estimate_smoothed"
"""Column of an estimate file: 1 where the estimate is smoothed, 0 where causal."""


def estimate_columns(time_s: np.ndarray, pose: Reference, joint_angles: dict[str, np.ndarray],
                     mode: str) -> dict[str, np.ndarray]:
    """The columns of an estimate file: the reference layout, joint angles (deg), step flags and the mode column.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        s.
    pose : Reference
        Joint centres (m) and segment orientations, with the detected stationary-foot flags.
    joint_angles : dict
        ``left_hip_flexion`` ... in rad, (N,) each.
    mode : {"smoothed", "causal"}
    """
    from .trial import reference_columns

    extra = {f"{k}_deg": np.rad2deg(v) for k, v in joint_angles.items()}
    extra[ESTIMATE_MODE_COLUMN] = np.full(len(time_s), 1.0 if mode == "smoothed" else 0.0)
    return reference_columns(time_s, pose.points_world, pose.rotations_world, extra, pose.foot_stationary)


def write_estimate(path: str | Path, result: EstimationResult, progress: bool = False) -> None:
    """Write an estimate (CSV, or Parquet by a ``.parquet`` suffix; atomically) in the reference layout.

    With joint angles (deg), step flags and the mode column (:func:`estimate_columns`);
    ``progress``: a bar on long trials.
    """
    from .progress import progress_bar
    from .tableio import DEFAULT_CHUNK_ROWS, TableWriter

    n = len(result.time_s)
    names = list(estimate_columns(result.time_s[:1], _pose_slice(result.pose, 0, 1),
                                  {k: v[:1] for k, v in result.joint_angles_rad.items()}, result.mode))
    with TableWriter(Path(path), names) as writer, progress_bar(progress, n, n, "write") as bar:
        for lo in range(0, max(n, 1), DEFAULT_CHUNK_ROWS):  # one slice of columns at a time: memory flat in length
            hi = min(n, lo + DEFAULT_CHUNK_ROWS)
            writer.write(estimate_columns(result.time_s[lo:hi], _pose_slice(result.pose, lo, hi),
                                          {k: v[lo:hi] for k, v in result.joint_angles_rad.items()}, result.mode))
            bar.update(hi - lo)


def _pose_slice(pose: Reference, lo: int, hi: int) -> Reference:
    flags = None if pose.foot_stationary is None else pose.foot_stationary[lo:hi]
    return Reference(pose.points_world[lo:hi], pose.rotations_world[lo:hi], flags)


def estimate_mode(path: str | Path) -> str:
    """"smoothed", "causal" or "unknown" (a file without the mode column, e.g. a reference) of an estimate file."""
    from .trial import read_csv

    header, data = read_csv(Path(path))
    if ESTIMATE_MODE_COLUMN not in header or len(data) == 0:
        return "unknown"
    values = data[:, header.index(ESTIMATE_MODE_COLUMN)]
    if np.all(values == 1.0):
        return "smoothed"
    if np.all(values == 0.0):
        return "causal"
    from .errors import InputError

    raise InputError(str(path), ESTIMATE_MODE_COLUMN, "expected 1 (smoothed) or 0 (causal) on every row")
