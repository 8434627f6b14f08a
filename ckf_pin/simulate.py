"""Simulate the three IMUs and the pelvis-ankle distances from a reference motion.

Differentiation: positions are differentiated with a quintic interpolating
spline and orientations with scipy's RotationSpline, both through every
reference sample, so the simulated IMUs integrate back to the reference as
written (synthetic references from :mod:`ckf_pin.movements` are C²). A
zero-phase 4th-order Butterworth low-pass before differentiating is available
(``cutoff_hz``, e.g. 12 Hz for raw optical data) but off by default: imported
C3D references are already low-passed at 10 Hz on import.

Noise model (``imu_noise="bmi160"``): Bosch Sensortec BMI160 datasheet
(BST-BMI160-DS000, rev. 1.0): accelerometer noise density 180 µg/√Hz,
gyroscope noise density 0.007 °/s/√Hz; white noise at the output is the
density times √(fs/2). Biases (our choice, stated here): a constant residual
bias per sensor and axis after the usual at-rest offset calibration, with
standard deviation 4 mg (accelerometer) and 0.1 °/s (gyroscope), a tenth of
the datasheet's typical zero-g and zero-rate offsets (±40 mg, ±3 °/s); plus a
random-walk drift of 0.01 mg/√s and 0.001 °/s/√s. ``gyro_bias_dps`` replaces
the gyroscope's constant-bias standard deviation (also with ``imu_noise="none"``).

Realistic sensors (all off by default, drawn from a generator of their own so
that turning them on does not change the other signals of a seed):

* ``orientation_error_deg``: the vendor's orientation output (the quaternion
  columns) carries a slowly varying error, an Ornstein-Uhlenbeck (first-order
  low-pass) rotation vector in the world frame with time constant
  ``orientation_error_tau_s`` (20 s), smoothed by a 2-s low-pass, 80 % of its variance in heading and 10 %
  in each tilt axis, scaled so that its RMS angle over the trial is the value
  asked for. The acc/gyr/mag signals are unaffected.
* ``sensor_offsets``: each sensor sits on the segment surface away from the
  joint centre: pelvis on the sacrum, 0.08-0.12 m behind mid-pelvis and
  0-0.08 m above it; shank 5-10 cm from the shank axis at an azimuth between
  anterior and lateral, 40-70 % of the shank length below the knee. Mountings
  are random and not the identity: pelvis ±45° about the vertical and ±20° of
  tilt; shank facing out of the surface (the azimuth) ±30°, ±10° of tilt. The
  trial states both (``position_m``, ``segment_from_sensor``), and the signals
  are simulated at that position and orientation (lever arms included).
* ``shank_wobble_m_s2``: the shank sensors' accelerometers also read a band-limited
  random acceleration (2-20 Hz, the upper edge at most 0.4 x the rate; zero-phase
  2nd-order Butterworth band-pass of white noise, each axis scaled to this standard
  deviation), all the time: the wobble of a strap on the shank's soft tissue and the
  muscle under it, which real shank IMUs show even with the foot flat. With 0.45 m/s²
  the median of the detector's 0.25-s window mean of |u_ankle| over the true stance is
  0.72-0.76 m/s² on the suite's standing and stepping movements (0.09-0.13 without) and
  0.9 in walking (0.2 without; docs/results/hard.txt, "Stance level"), near the real
  iSen shanks' 0.70-0.73 over their flagged samples (docs/results/isen.txt, "Detector";
  those are capped by the detector's ceiling). Drawn from a generator of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial.transform import Rotation, RotationSpline

from .conventions import (
    GRAVITY_WORLD,
    POINTS,
    SEGMENTS,
    SENSORS,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    rot_y,
    rot_z,
)
from .errors import InputError
from .model import SubjectModel
from .smoothing import lowpass, smooth_rotations
from .trial import Reference, SensorRecording, Trial

G0 = 9.80665
SEGMENT_ORIGIN = {"pelvis": "mid_pelvis", "left_shank": "left_knee", "right_shank": "right_knee"}
"""The body point at each instrumented segment frame's origin."""
ERROR_SMOOTHING_S = 2.0
"""Time constant of the low-pass that smooths the orientation error's random walk, s."""
MAG_FIELD_WORLD = 50.0 * np.array([np.cos(np.deg2rad(60)), 0.0, -np.sin(np.deg2rad(60))])
"""Earth's field used for magnetometers: 50 µT, dip 60° (north = world +x), µT."""


@dataclass(frozen=True)
class ImuNoiseModel:
    """White noise density, residual bias and bias random walk of an IMU.

    Attributes
    ----------
    acc_noise_density : float
        m/s²/√Hz.
    gyr_noise_density : float
        rad/s/√Hz.
    acc_bias_sigma, gyr_bias_sigma : float
        Standard deviation of the constant residual bias, m/s² and rad/s.
    acc_bias_walk, gyr_bias_walk : float
        Bias random walk, m/s²/√s and rad/s/√s.
    mag_noise : float
        White noise of the magnetometer, µT.
    """

    acc_noise_density: float
    gyr_noise_density: float
    acc_bias_sigma: float
    gyr_bias_sigma: float
    acc_bias_walk: float
    gyr_bias_walk: float
    mag_noise: float = 0.3


NOISE_MODELS = {
    "none": ImuNoiseModel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "bmi160": ImuNoiseModel(
        acc_noise_density=180e-6 * G0,
        gyr_noise_density=np.deg2rad(0.007),
        acc_bias_sigma=4e-3 * G0,
        gyr_bias_sigma=np.deg2rad(0.1),
        acc_bias_walk=0.01e-3 * G0,
        gyr_bias_walk=np.deg2rad(0.001),
    ),
}


@dataclass(frozen=True)
class SimulationSettings:
    """What :func:`simulate_trial` produces.

    Attributes
    ----------
    sigma_dist_m : float
        Gaussian noise of the distances, m.
    imu_noise : str
        Key of :data:`NOISE_MODELS`.
    orientation : {"true", "vqf", "none"}
        Quaternion columns: the true sensor orientation, VQF run on the
        simulated (noisy) acc/gyr/mag as an IMU vendor would, or none.
    misalignment_deg : float
        Standard deviation of a random sensor-to-segment misalignment per sensor.
        The trial then does not state the mounting (it has to be calibrated).
    distance_between : {"joints", "sensors"}
        Mid-pelvis to ankle joint centres (the paper's choice) or sensor origins
        (the real sensor positions, with ``sensor_offsets`` too).
    dropout_fraction, outlier_fraction, outlier_factor : float
        Distance samples set to NaN; distance samples replaced by ``factor`` x the truth.
    cutoff_hz : float
        Low-pass cut-off before differentiation, Hz; 0 (default): none, the
        spline passes through every reference sample.
    orientation_error_deg : float
        RMS angle of the slowly varying error of the stated orientation (deg); 0: none.
        Needs ``orientation="true"``.
    orientation_error_tau_s : float
        Time constant of that error, s.
    gyro_bias_dps : float or None
        Standard deviation of the constant gyroscope bias per axis, °/s; None: the
        noise model's (0.1 °/s for BMI160, 0 for none).
    sensor_offsets : bool
        Random sensor positions on the segment surfaces and random mountings,
        stated in the trial (see the module docstring); False: the model's sensor frames.
    shank_wobble_m_s2 : float
        Standard deviation per axis of a 2-20 Hz random acceleration that the shank
        sensors read (soft-tissue wobble, see the module docstring), m/s²; 0: none.
    seed : int
    """

    sigma_dist_m: float = 0.0
    imu_noise: str = "bmi160"
    orientation: str = "true"
    misalignment_deg: float = 0.0
    distance_between: str = "joints"
    dropout_fraction: float = 0.0
    outlier_fraction: float = 0.0
    outlier_factor: float = 3.0
    cutoff_hz: float = 0.0
    orientation_error_deg: float = 0.0
    orientation_error_tau_s: float = 20.0
    gyro_bias_dps: float | None = None
    sensor_offsets: bool = False
    shank_wobble_m_s2: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("sigma_dist_m", "misalignment_deg", "cutoff_hz", "orientation_error_deg", "shank_wobble_m_s2"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.orientation_error_tau_s > 0:
            raise ValueError(f"orientation_error_tau_s must be > 0, got {self.orientation_error_tau_s!r}")
        if self.gyro_bias_dps is not None and not self.gyro_bias_dps >= 0:
            raise ValueError(f"gyro_bias_dps must be >= 0, got {self.gyro_bias_dps!r}")
        for name in ("dropout_fraction", "outlier_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be within [0, 1], got {getattr(self, name)!r}")
        if self.imu_noise not in NOISE_MODELS:
            raise ValueError(f"imu_noise must be one of {', '.join(NOISE_MODELS)}, got {self.imu_noise!r}")
        if self.orientation not in ("true", "vqf", "none"):
            raise ValueError(f"orientation must be true, vqf or none, got {self.orientation!r}")
        if self.distance_between not in ("joints", "sensors"):
            raise ValueError(f"distance_between must be joints or sensors, got {self.distance_between!r}")
        if self.orientation_error_deg > 0 and self.orientation != "true":
            raise ValueError("orientation_error_deg applies to the stated orientation: it needs orientation='true'")


def sensor_kinematics(time_s: np.ndarray, positions: np.ndarray, rotations: np.ndarray,
                      rate_hz: float, cutoff_hz: float):
    """Position, world acceleration, orientation and body angular velocity (low-passed first if cutoff_hz > 0).

    Returns
    -------
    position, velocity, acceleration : ndarray, shape (N, 3)
        m, m/s and m/s², world frame.
    rotation : ndarray, shape (N, 3, 3)
    angular_velocity_body : ndarray, shape (N, 3)
        rad/s, in the moving frame.
    """
    pos = lowpass(positions, rate_hz, cutoff_hz)
    spline = make_interp_spline(time_s, pos, k=5)
    acc = spline.derivative(2)(time_s)
    rot = smooth_rotations(rotations, rate_hz, cutoff_hz)
    omega_body = RotationSpline(time_s, rot)(time_s, 1)  # scipy gives the body-frame rate
    return spline(time_s), spline.derivative(1)(time_s), acc, rot.as_matrix(), omega_body


def random_sensor_placement(rng: np.random.Generator, sensor: str, model: SubjectModel
                            ) -> tuple[np.ndarray, np.ndarray]:
    """A random sensor mounting on the segment surface (see the module docstring).

    Returns
    -------
    segment_from_sensor : ndarray, shape (3, 3)
    position_m : ndarray, shape (3,)
        In the segment frame (origin mid-pelvis or the knee joint centre), m.
    """
    if sensor == "pelvis":
        position = np.array([-rng.uniform(0.08, 0.12), rng.uniform(-0.02, 0.02), rng.uniform(0.0, 0.08)])
        mount = rot_z(np.deg2rad(rng.uniform(-45, 45))) @ rot_y(np.deg2rad(rng.uniform(-20, 20)))
        return mount, position
    side = sensor.split("_")[0]
    lateral = 1.0 if side == "left" else -1.0  # +y is left: the lateral side of the left shank
    azimuth = lateral * np.deg2rad(rng.uniform(0.0, 90.0))  # between anterior (0) and lateral
    radius = rng.uniform(0.05, 0.10)
    depth = rng.uniform(0.4, 0.7) * model.shank_length_m(side)
    position = np.array([radius * np.cos(azimuth), radius * np.sin(azimuth), -depth])
    mount = rot_z(azimuth + np.deg2rad(rng.uniform(-30, 30))) @ rot_y(np.deg2rad(rng.uniform(-10, 10)))
    return mount, position


def orientation_error(rng: np.random.Generator, n: int, rate_hz: float, rms_deg: float, tau_s: float) -> np.ndarray:
    """Slowly varying world-frame rotation errors (N, 3, 3) with an RMS angle of ``rms_deg`` over the N samples.

    An Ornstein-Uhlenbeck rotation vector (time constant ``tau_s``, stationary
    start) smoothed by a first-order low-pass of :data:`ERROR_SMOOTHING_S`, 80 % of the
    variance about the vertical (heading) and 10 % about
    each horizontal axis, rescaled to the RMS asked for.
    """
    from scipy.signal import lfilter, lfilter_zi

    a = np.exp(-1.0 / (rate_hz * tau_s))
    white = rng.normal(size=(n, 3))
    white[0] /= np.sqrt(1 - a * a)  # the stationary distribution at the first sample
    ou = lfilter([np.sqrt(1 - a * a)], [1.0, -a], white, axis=0)
    # a 2-s first-order low-pass on top, so the error changes smoothly (no white increments)
    a2 = np.exp(-1.0 / (rate_hz * ERROR_SMOOTHING_S))
    zi = lfilter_zi([1 - a2], [1.0, -a2])[:, None] * ou[:1]
    ou, _ = lfilter([1 - a2], [1.0, -a2], ou, axis=0, zi=zi)
    ou *= np.sqrt([0.1, 0.1, 0.8])
    ou *= np.deg2rad(rms_deg) / np.sqrt(np.mean(np.sum(ou ** 2, axis=1)))
    return Rotation.from_rotvec(ou).as_matrix()


def _random_rotations(rng: np.random.Generator, n: int, sigma_deg: float) -> np.ndarray:
    if sigma_deg <= 0:
        return np.tile(np.eye(3), (n, 1, 1))
    return Rotation.from_rotvec(rng.normal(scale=np.deg2rad(sigma_deg), size=(n, 3))).as_matrix()


WOBBLE_BAND_HZ = (2.0, 20.0)
"""Band of the shank sensors' soft-tissue wobble (``shank_wobble_m_s2``), Hz."""


def wobble_band_hz(n: int, rate_hz: float) -> tuple[float, float]:
    """The wobble's band for a trial of ``n`` samples at ``rate_hz`` (Hz): :data:`WOBBLE_BAND_HZ`, its upper edge at
    most 0.4 x the rate. Raises ValueError when the trial is too short (under 16 samples, sosfiltfilt's padding) or
    too slow (5 Hz or less) for the band-pass."""
    low, high = WOBBLE_BAND_HZ[0], min(WOBBLE_BAND_HZ[1], 0.4 * rate_hz)
    if n < 16 or not high > low:
        raise ValueError(f"shank_wobble_m_s2 needs a trial of at least 16 samples at more than {low / 0.4:g} Hz; "
                         f"got {n} samples at {rate_hz:g} Hz")
    return low, high


def shank_wobble(rng: np.random.Generator, n: int, rate_hz: float) -> np.ndarray:
    """Band-limited random acceleration of unit standard deviation per axis, shape (n, 3).

    White noise through a zero-phase 2nd-order Butterworth band-pass over :func:`wobble_band_hz`, each axis scaled
    to a standard deviation of 1.
    """
    from scipy.signal import butter, sosfiltfilt

    sos = butter(2, wobble_band_hz(n, rate_hz), btype="band", fs=rate_hz, output="sos")
    wobble = sosfiltfilt(sos, rng.normal(size=(n, 3)), axis=0)
    return wobble / wobble.std(axis=0)


def simulate_trial(time_s: np.ndarray, rate_hz: float, reference: Reference, model: SubjectModel,
                   settings: SimulationSettings = SimulationSettings(), name: str = "",
                   movement: str = "") -> Trial:
    """Simulate IMUs and distances for a reference motion.

    The sensor frames and their positions on the segments come from the model
    (``pelvis_imu`` etc.); the segment frames' origins are mid-pelvis for the
    pelvis and the knee joint centre for the shanks.
    """
    rng = np.random.default_rng(settings.seed)
    extra = np.random.default_rng([settings.seed, 1])  # the realistic-sensor options draw from here only
    wobble_rng = np.random.default_rng([settings.seed, 2])  # and the shank wobble from here
    noise = NOISE_MODELS[settings.imu_noise]
    gyr_bias_sigma = noise.gyr_bias_sigma if settings.gyro_bias_dps is None else np.deg2rad(settings.gyro_bias_dps)
    misalign = _random_rotations(rng, 3, settings.misalignment_deg)
    sensors: dict[str, SensorRecording] = {}
    sensor_pos_world = {}
    dt = 1.0 / rate_hz
    n = len(time_s)
    for i, sensor in enumerate(SENSORS):
        if settings.sensor_offsets:
            mount, offset = random_sensor_placement(extra, sensor, model)
        else:
            mount, offset = model.sensor_placement(sensor)
        mount_true = mount @ misalign[i]
        r_seg = reference.rotations_world[:, SEGMENTS.index(sensor)]
        p_seg = reference.points_world[:, POINTS.index(SEGMENT_ORIGIN[sensor])]
        p_imu = p_seg + np.einsum("nij,j->ni", r_seg, offset)
        r_imu = r_seg @ mount_true
        pos, _, acc_w, r_s, omega = sensor_kinematics(time_s, p_imu, r_imu, rate_hz, settings.cutoff_hz)
        sensor_pos_world[sensor] = pos
        specific = np.einsum("nji,nj->ni", r_s, acc_w - GRAVITY_WORLD)
        mag = np.einsum("nji,j->ni", r_s, MAG_FIELD_WORLD)
        white_acc = noise.acc_noise_density * np.sqrt(rate_hz / 2)
        white_gyr = noise.gyr_noise_density * np.sqrt(rate_hz / 2)
        acc_bias = rng.normal(scale=noise.acc_bias_sigma, size=3) + np.cumsum(
            rng.normal(scale=noise.acc_bias_walk * np.sqrt(dt), size=(n, 3)), axis=0)
        gyr_bias = rng.normal(scale=gyr_bias_sigma, size=3) + np.cumsum(
            rng.normal(scale=noise.gyr_bias_walk * np.sqrt(dt), size=(n, 3)), axis=0)
        acc = specific + acc_bias + rng.normal(scale=white_acc, size=(n, 3))
        gyr = omega + gyr_bias + rng.normal(scale=white_gyr, size=(n, 3))
        mag = mag + rng.normal(scale=noise.mag_noise, size=(n, 3))
        if settings.shank_wobble_m_s2 > 0 and sensor != "pelvis":
            acc = acc + settings.shank_wobble_m_s2 * shank_wobble(wobble_rng, n, rate_hz)
        quat = None
        if settings.orientation == "true":
            if settings.orientation_error_deg > 0:
                r_err = orientation_error(extra, n, rate_hz, settings.orientation_error_deg,
                                          settings.orientation_error_tau_s)
                quat = matrix_to_quat_wxyz(r_err @ r_s)
            else:
                quat = matrix_to_quat_wxyz(r_s)
        elif settings.orientation == "vqf":
            from .orientation import orientation_from_imu
            quat = orientation_from_imu(acc, gyr, mag, rate_hz, initial_rotation=r_s[0])
        stated_mount = mount if settings.misalignment_deg <= 0 else None
        sensors[sensor] = SensorRecording(acc=acc, gyr=gyr, mag=mag, quat_wxyz=quat,
                                          segment_from_sensor=stated_mount, position_m=offset)
    if settings.distance_between == "joints":
        mp = reference.points_world[:, POINTS.index("mid_pelvis")]
        ends = [reference.points_world[:, POINTS.index(f"{s}_ankle")] for s in ("left", "right")]
    else:
        mp = sensor_pos_world["pelvis"]
        ends = [sensor_pos_world["left_shank"], sensor_pos_world["right_shank"]]
    true_d = np.stack([np.linalg.norm(e - mp, axis=1) for e in ends], axis=1)
    dist = true_d + rng.normal(scale=settings.sigma_dist_m, size=true_d.shape) if settings.sigma_dist_m > 0 \
        else true_d.copy()
    if settings.outlier_fraction > 0:
        mask = rng.random(true_d.shape) < settings.outlier_fraction
        dist[mask] = settings.outlier_factor * true_d[mask]
    if settings.dropout_fraction > 0:
        dist[rng.random(true_d.shape) < settings.dropout_fraction] = np.nan
    dist = np.abs(dist)
    return Trial(time_s=np.asarray(time_s, float), sampling_rate_hz=rate_hz, sensors=sensors,
                 distances_m=dist, distance_sigma_m=settings.sigma_dist_m, reference=reference,
                 name=name, movement=movement)


def dead_reckoning_errors(time_s: np.ndarray, reference: Reference, model: SubjectModel, simulated: Trial,
                          sensor: str, window_s: float = 1.0, step_s: float = 0.25,
                          cutoff_hz: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Consistency of simulated IMUs with their reference: dead reckoning over windows.

    From the reference state at each window start, integrates the simulated
    free acceleration twice (trapezoidal) and the gyroscope once, and compares
    with the reference sensor position and orientation at the window end. The
    sensor path is the reference's segment pose carried to the placement the
    trial states (``position_m``, ``segment_from_sensor``; the model's sensor
    frame where it states none), unfiltered; the start velocity comes from a
    quintic spline through it (low-passed first only if ``cutoff_hz`` > 0).

    Returns
    -------
    position_error_m, orientation_error_deg : ndarray
        One value per window.
    """
    fs = simulated.sampling_rate_hz
    dt = 1.0 / fs
    n_win = int(round(window_s * fs))
    rec = simulated.sensors[sensor]
    if rec.quat_wxyz is None:
        raise InputError(str(simulated.path or simulated.name), f"sensors.{sensor}",
                         "no orientation (quat_w..quat_z); expected a simulated trial, which has them")
    mount, offset = model.sensor_placement(sensor)
    if rec.segment_from_sensor is not None:
        mount = rec.segment_from_sensor
    if rec.position_m is not None:
        offset = rec.position_m
    r_seg = reference.rotations_world[:, SEGMENTS.index(sensor)]
    r_true = r_seg @ mount
    p_true = reference.points_world[:, POINTS.index(SEGMENT_ORIGIN[sensor])] + np.einsum("nij,j->ni", r_seg, offset)
    _, vel, _, _, _ = sensor_kinematics(time_s, p_true, r_true, fs, cutoff_hz)
    free = np.einsum("nij,nj->ni", quat_wxyz_to_matrix(rec.quat_wxyz), rec.acc) + GRAVITY_WORLD
    pos_err, rot_err = [], []
    for start in range(0, len(free) - n_win - 1, max(1, int(round(step_s * fs)))):
        p, v, r = p_true[start].copy(), vel[start].copy(), r_true[start].copy()
        for k in range(start + 1, start + n_win + 1):
            p = p + v * dt + (free[k - 1] / 3 + free[k] / 6) * dt * dt
            v = v + 0.5 * (free[k - 1] + free[k]) * dt
            r = r @ Rotation.from_rotvec(0.5 * (rec.gyr[k - 1] + rec.gyr[k]) * dt).as_matrix()
        pos_err.append(np.linalg.norm(p - p_true[start + n_win]))
        rot_err.append(np.rad2deg(np.linalg.norm(Rotation.from_matrix(r.T @ r_true[start + n_win]).as_rotvec())))
    return np.array(pos_err), np.array(rot_err)
