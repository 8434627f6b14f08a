"""Import optical motion capture (C3D, read with ezc3d) into the reference layout.

Segment frames come from Plug-in-Gait "bone" outputs (``PELO/PELA/PELL/PELP``,
``LFEO...``, ``LTIO...``: origin, anterior, left and proximal axis points),
which already use the spec's axes (x anterior, y left, z proximal on both
legs). Joint centres: knee = femur origin (``LFEO``), ankle = tibia origin
(``LTIO``); the hip joint centre, which Plug-in-Gait does not output as a point,
is the point fixed in the pelvis that lies on every frame's femur z axis
(linear least squares over all frames). Mid-pelvis is the midpoint of the hips.

Treadmill recordings are turned into the equivalent overground walk by adding
the belt's displacement (a constant-velocity, Galilean change of frame: the
accelerations that IMUs see are unchanged), so that stance feet are still.

Time keeps the file's clock: ``time_s`` starts at the first kept frame's time,
``(first frame - 1) / POINT:RATE`` with the 1-based first frame of
``TRIAL:ACTUAL_START_FIELD`` (two 16-bit words: low + 65536 high; else the
header's first frame), the clock on which Vicon Nexus states its events. The
``EVENT`` parameters (``CONTEXTS`` Left/Right, ``LABELS`` "Foot Strike"/"Foot Off",
``TIMES`` rows minutes and seconds; C3D User Guide, EVENT group) are returned as
:class:`~ckf_pin.trial.Events` on the same clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .conventions import POINTS, SEGMENTS, SIDES
from .errors import InputError
from .preprocessing import drop_short_runs
from .smoothing import lowpass, smooth_rotations
from .trial import Events, Reference

BONES = {"pelvis": "PEL", "left_thigh": "LFE", "left_shank": "LTI", "right_thigh": "RFE", "right_shank": "RTI"}
PIG_ANGLES = {"left_hip": "LHipAngles", "left_knee": "LKneeAngles",
              "right_hip": "RHipAngles", "right_knee": "RKneeAngles"}
STATIONARY_SPEED_M_S = 0.2
"""Ground-truth stationary foot: ankle joint centre slower than this (overground frame)."""
MIN_STATIONARY_SAMPLES = 6


@dataclass
class OpticalRecording:
    """A C3D recording converted to the spec's frames.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
    sampling_rate_hz : float
    reference : Reference
    pig_angles_deg : dict
        Plug-in-Gait's own joint angles (``"left_hip"`` -> (N, 3) flexion,
        adduction, internal rotation), when present.
    stature_m : float or None
        From the C3D's PROCESSING Height.
    belt_velocity_m_s : ndarray, shape (3,)
        The treadmill belt velocity that was removed (zeros for overground).
    events : Events or None
        The file's foot strikes and foot offs (None when it has no EVENT group or none of these events).
    first_frame_time_s : float
        Time of the file's first frame on the recording's clock, s (``time_s`` starts there, or at the first
        complete frame after it).
    """

    time_s: np.ndarray
    sampling_rate_hz: float
    reference: Reference
    pig_angles_deg: dict[str, np.ndarray]
    stature_m: float | None
    belt_velocity_m_s: np.ndarray
    events: Events | None = None
    first_frame_time_s: float = 0.0


def _orthonormal(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Closest rotations (SVD) to the frames with columns x, y, z."""
    m = np.stack([x, y, z], axis=-1)
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    det = np.linalg.det(r)
    u[det < 0, :, -1] *= -1
    return u @ vt


def _hip_centre_in_pelvis(pel_o, r_p, knee, z_femur) -> np.ndarray:
    """Least-squares point h (pelvis frame) with pel_o + R_p h on each femur z line."""
    proj = np.eye(3) - z_femur[:, :, None] * z_femur[:, None, :]
    a = proj @ r_p
    b = np.einsum("nij,nj->ni", proj, knee - pel_o)
    h, *_ = np.linalg.lstsq(a.reshape(-1, 3), b.reshape(-1), rcond=None)
    return h


def declared_frames(path: str | Path) -> tuple[int, int] | None:
    """First and last frame (1-based) as the C3D file's own header declares them.

    ezc3d adjusts its header to the frames it could read, so a truncated file is only
    recognised from the raw header words 4 and 5 (byte order from the parameter section's
    processor type: 84 Intel, 85 DEC, 86 MIPS big-endian). None when the header does not state
    the count (a last frame of 65535 means "see the parameters") or cannot be read.
    """
    import struct

    try:
        with Path(path).open("rb") as fh:
            head = fh.read(512)
            if len(head) < 10 or head[1] != 0x50 or head[0] < 2:
                return None
            fh.seek((head[0] - 1) * 512)
            param = fh.read(4)
    except OSError:
        return None
    order = ">" if len(param) == 4 and param[3] == 86 else "<"
    first, last = struct.unpack(order + "HH", head[6:10])
    if last == 0xFFFF or last < first:
        return None
    return int(first), int(last)


MARKERS = ("LASI", "RASI", "LPSI", "RPSI", "LTHI", "LKNE", "LTIB", "LANK", "RTHI", "RKNE", "RTIB", "RANK")
"""The usual Plug-in-Gait lower-body markers used when the model outputs are absent."""
DEFAULT_MARKER_DIAMETER_MM = 14.0


MAX_C3D_GAP_S = 0.1
"""Gaps of a needed point inside a C3D recording up to this long are filled linearly (longer: refused), s."""


def read_c3d(path: str | Path, treadmill: bool | None = None, cutoff_hz: float = 10.0,
             source: str = "auto") -> OpticalRecording:
    """Read a C3D recording: Plug-in-Gait outputs or the lower-body markers.

    Parameters
    ----------
    path : path
    cutoff_hz : float
        Zero-phase low-pass applied to joint centres and segment orientations
        (standard for optical data before differentiation); 0 disables it.
    source : {"auto", "plug-in-gait", "markers"}
        Plug-in-Gait segment outputs (when present, for "auto"), or frames and
        joint centres built from the lower-body markers (:func:`frames_from_markers`).
    treadmill : bool or None
        Remove the belt motion; None decides from the data (stance feet moving
        at a common steady velocity while the pelvis stays in place).

    Raises
    ------
    InputError
        If the file is unreadable, or lacks the Plug-in-Gait segment outputs (or markers) ``source`` asks for.
    """
    import ezc3d

    path = Path(path)
    if not path.is_file():
        raise InputError(str(path), "file", "is a directory; expected a .c3d file" if path.is_dir() else "not found")
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError
        raise InputError(str(path), "file", f"not a readable C3D file: {exc}") from None
    params = c3d["parameters"]["POINT"]
    labels = [s.strip() for s in params["LABELS"]["value"]]
    try:
        rate = float(np.asarray(params["RATE"]["value"], dtype=float).ravel()[0])
    except (KeyError, IndexError, TypeError, ValueError):
        raise InputError(str(path), "POINT:RATE", "missing; expected the frame rate (Hz)") from None
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(str(path), "POINT:RATE", f"{rate:g}; expected a positive frame rate (Hz)")
    declared = declared_frames(path)
    n_read = int(c3d["data"]["points"].shape[2])
    if declared is not None and n_read != declared[1] - declared[0] + 1:
        raise InputError(str(path), "frames", f"{n_read} frames read, but the header declares "
                         f"{declared[1] - declared[0] + 1} (frames {declared[0]} to {declared[1]}); the file is "
                         "truncated or damaged: export it again")
    unit = str((list(params.get("UNITS", {}).get("value", [])) or ["mm"])[0]).strip().lower()
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(unit)
    if scale is None:
        raise InputError(str(path), "POINT:UNITS", f"unknown length unit {unit!r}; expected mm, cm or m")
    raw = c3d["data"]["points"][:3]

    def get(label: str, length: bool = True) -> np.ndarray:
        return raw[:, labels.index(label), :].T * (scale if length else 1.0)

    needed = [f"{b}{s}" for b in BONES.values() for s in "OALP"]
    have_bones = all(n in labels for n in needed)
    if source not in ("auto", "plug-in-gait", "markers"):
        raise InputError("command line", "source", f"expected auto, plug-in-gait or markers, got {source!r}")
    use_markers = source == "markers" or (source == "auto" and not have_bones)
    if use_markers:
        missing = [n for n in MARKERS if n not in labels]
        if missing:
            raise InputError(str(path), "POINT:LABELS", "lacks both the Plug-in-Gait segment outputs and the "
                             f"lower-body markers {', '.join(missing)}")
        needed = list(MARKERS)
    elif not have_bones:
        missing = [n for n in needed if n not in labels]
        raise InputError(str(path), "POINT:LABELS", "lacks the Plug-in-Gait segment outputs "
                         f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}; export the "
                         "lower-body Plug-in-Gait model's bones (origin, anterior, lateral, proximal)")
    present = {name: np.all(np.isfinite(get(name)), axis=1) & np.any(get(name) != 0, axis=1) for name in needed}
    valid = np.logical_and.reduce(list(present.values()))
    if valid.sum() < 10:
        empty = [name for name, p in present.items() if p.sum() < 10]
        raise InputError(str(path), "frames", "fewer than 10 frames with every needed point present"
                         + (f" ({', '.join(empty[:6])} missing in nearly every frame)" if empty else ""))
    # frames before the first and after the last complete frame are left out (markers appearing late or
    # leaving early); a gap inside is filled when short and refused when not (never silently cut)
    idx = np.flatnonzero(valid)
    sl = slice(idx[0], idx[-1] + 1)
    raw = raw.copy()
    for name in needed:
        k = labels.index(name)
        gaps = np.flatnonzero(~present[name][sl]) + idx[0]
        if gaps.size == 0:
            continue
        runs = np.split(gaps, np.flatnonzero(np.diff(gaps) > 1) + 1)
        longest = max(runs, key=len)
        if len(longest) / rate > MAX_C3D_GAP_S:
            raise InputError(str(path), f"POINT {name}", f"missing in frames {longest[0] + 1}-{longest[-1] + 1} "
                             f"({len(longest) / rate:.2f} s) inside the recording; gaps of at most "
                             f"{MAX_C3D_GAP_S:g} s are filled: fill it in the capture software or export the part "
                             "without it")
        good = np.flatnonzero(present[name])
        for axis in range(3):
            raw[axis, k, gaps] = np.interp(gaps, good, raw[axis, k, good])
    proc = c3d["parameters"].get("PROCESSING", {})
    if use_markers:
        widths = {}
        for key in ("LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth", "MarkerDiameter"):
            if key in proc:
                widths[key] = float(np.asarray(proc[key]["value"]).ravel()[0]) * 1e-3
        for key in ("LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth"):
            if key not in widths:
                raise InputError(str(path), f"PROCESSING:{key}", "needed to place the joint centres from markers "
                                 "(the subject's knee and ankle widths, mm)")
        points, rots = frames_from_markers({m: get(m)[sl] for m in MARKERS}, widths)
    else:
        points, rots = _frames_from_bones({k: get(k)[sl] for k in needed})
    pts = lowpass(np.stack([points[p] for p in POINTS], axis=1), rate, cutoff_hz)
    r_all = np.stack([smooth_rotations(rots[s], rate, cutoff_hz).as_matrix() for s in SEGMENTS], axis=1)
    elapsed_s = np.arange(len(pts)) / rate  # from the first kept frame
    first_frame_s = first_frame_time(c3d, rate)
    time_s = first_frame_s + (idx[0] + np.arange(len(pts))) / rate

    belt = _belt_velocity(pts, rate) if treadmill is not False else np.zeros(3)
    if treadmill is None and np.linalg.norm(belt) < 0.2:
        belt = np.zeros(3)
    pts = pts - belt[None, None, :] * elapsed_s[:, None, None]
    flags = stationary_flags(pts, rate)

    pig = {}
    for key, label in PIG_ANGLES.items():
        if label in labels:
            pig[key] = get(label, length=False)[sl]
    stature = None
    if "Height" in proc:
        stature = float(np.asarray(proc["Height"]["value"]).ravel()[0]) / 1000.0
    return OpticalRecording(time_s, rate, Reference(pts, r_all, flags), pig, stature, belt,
                            events=read_c3d_events(c3d, str(path)), first_frame_time_s=first_frame_s)


EVENT_LABELS = {"foot strike": "foot_strike", "foot off": "foot_off"}
"""C3D event labels (case-insensitive) and the trial's event names."""


def _param(c3d, group: str, name: str) -> np.ndarray | None:
    """A C3D parameter's value, or None when the group or parameter is missing."""
    entry = c3d["parameters"].get(group, {}).get(name)
    if not isinstance(entry, dict) or "value" not in entry:
        return None
    return np.asarray(entry["value"])


def first_frame_time(c3d, rate: float) -> float:
    """Time of the file's first frame, s: ``(first frame - 1) / rate`` (1-based frame numbers; ``rate``: the
    validated POINT:RATE, Hz).

    The first frame comes from ``TRIAL:ACTUAL_START_FIELD`` (low word + 65536 high word, so that frames beyond
    65535 are represented) when present, else from the header (ezc3d's ``first_frame``, already 0-based).
    """
    start = _param(c3d, "TRIAL", "ACTUAL_START_FIELD")
    if start is not None and start.size >= 1:
        words = [int(w) & 0xFFFF for w in start.ravel()[:2]]
        first = words[0] + (words[1] << 16 if len(words) > 1 else 0)
        return (first - 1) / rate
    return float(c3d["header"]["points"]["first_frame"]) / rate


def read_c3d_events(c3d, source: str = "c3d") -> Events | None:
    """Foot strikes and foot offs of the EVENT group, on the file's clock (s).

    ``TIMES`` has two rows, minutes and seconds (time = 60 minutes + seconds); ``USED`` events are read (all when
    missing). Events of other labels (e.g. "General") or contexts are skipped.

    Raises
    ------
    InputError
        When ``CONTEXTS``, ``LABELS`` and ``TIMES`` disagree in length.
    """
    labels, contexts, times = (_param(c3d, "EVENT", k) for k in ("LABELS", "CONTEXTS", "TIMES"))
    if labels is None or contexts is None or times is None or labels.size == 0:
        return None
    labels, contexts = labels.ravel(), contexts.ravel()
    times = times.reshape(2, -1) if times.ndim == 1 else times
    used = _param(c3d, "EVENT", "USED")
    n = int(used.ravel()[0]) if used is not None and used.size else len(labels)
    if len(labels) < n or len(contexts) < n or times.shape[0] != 2 or times.shape[1] < n:
        raise InputError(source, "EVENT", f"USED = {n}, but {len(labels)} LABELS, {len(contexts)} CONTEXTS and "
                         f"TIMES of shape {times.shape}; expected one label, context and (minutes, seconds) "
                         "per event")
    out_t, out_side, out_event = [], [], []
    for i in range(n):
        kind = EVENT_LABELS.get(str(labels[i]).strip().lower())
        context = str(contexts[i]).strip().lower()
        side = context if context in SIDES else None
        if kind is None or side is None:
            continue
        out_t.append(60.0 * float(times[0, i]) + float(times[1, i]))
        out_side.append(side)
        out_event.append(kind)
    if not out_t:
        return None
    return Events(np.asarray(out_t), tuple(out_side), tuple(out_event))


def _frames_from_bones(bones: dict[str, np.ndarray]):
    """Joint centres and segment rotations from Plug-in-Gait bone outputs."""
    rots, origins = {}, {}
    for seg, bone in BONES.items():
        o = bones[bone + "O"]
        rots[seg] = _orthonormal(*(bones[bone + s] - o for s in "ALP"))
        origins[seg] = o
    points = {}
    for side in SIDES:
        knee = origins[f"{side}_thigh"]
        z_f = rots[f"{side}_thigh"][:, :, 2]
        h = _hip_centre_in_pelvis(origins["pelvis"], rots["pelvis"], knee, z_f)
        points[f"{side}_hip"] = origins["pelvis"] + np.einsum("nij,j->ni", rots["pelvis"], h)
        points[f"{side}_knee"] = knee
        points[f"{side}_ankle"] = origins[f"{side}_shank"]
    points["mid_pelvis"] = 0.5 * (points["left_hip"] + points["right_hip"])
    return points, rots


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _chord(proximal: np.ndarray, marker: np.ndarray, wand: np.ndarray, offset: float, medial: np.ndarray):
    """Joint centre at ``offset`` from ``marker``, in the plane of proximal, marker and wand, such that the
    proximal-centre-marker angle is 90 deg (Plug-in-Gait's chord function), on the medial side."""
    v = proximal - marker
    length = np.linalg.norm(v, axis=1, keepdims=True)
    u = v / length
    normal = _unit(np.cross(wand - marker, v))
    w = _unit(np.cross(normal, u))
    w *= np.where(np.sum(w * medial, axis=1, keepdims=True) < 0, -1.0, 1.0)
    cos_t = np.clip(offset / length, -1, 1)
    return marker + offset * (cos_t * u + np.sqrt(1 - cos_t ** 2) * w)


def frames_from_markers(markers: dict[str, np.ndarray], widths_m: dict[str, float]):
    """Joint centres and segment frames from the usual lower-body markers (m), Plug-in-Gait style.

    Pelvis from the ASIS and PSIS markers (origin mid-ASIS, y toward LASI, x forward); hip joint centres
    by Harrington et al. (2007): medio-lateral 0.33 PW + 7.3 mm, antero-posterior -0.24 PD - 9.9 mm,
    vertical -0.30 PW - 10.9 mm (PW inter-ASIS width, PD ASIS-PSIS depth); knee and ankle centres by the
    chord function at half the knee/ankle width plus the marker radius from KNE/ANK; thigh z from knee to
    hip with y toward the lateral knee marker (left leg; medial on the right), shank likewise with ANK.
    """
    lasi, rasi, lpsi, rpsi = (markers[k] for k in ("LASI", "RASI", "LPSI", "RPSI"))
    mid_asis, mid_psis = 0.5 * (lasi + rasi), 0.5 * (lpsi + rpsi)
    y_p = _unit(lasi - rasi)
    x_p = _unit((mid_asis - mid_psis) - np.sum((mid_asis - mid_psis) * y_p, axis=1, keepdims=True) * y_p)
    z_p = np.cross(x_p, y_p)
    r_p = np.stack([x_p, y_p, z_p], axis=-1)
    pw = np.linalg.norm(lasi - rasi, axis=1).mean() * 1000.0
    pd = np.linalg.norm(mid_asis - mid_psis, axis=1).mean() * 1000.0
    marker_r = widths_m.get("MarkerDiameter", DEFAULT_MARKER_DIAMETER_MM * 1e-3) / 2
    points, rots = {}, {"pelvis": r_p}
    for side, sign, p in (("left", 1.0, "L"), ("right", -1.0, "R")):
        hip_local = np.array([-0.24 * pd - 9.9, sign * (0.33 * pw + 7.3), -0.30 * pw - 10.9]) / 1000.0
        hip = mid_asis + np.einsum("nij,j->ni", r_p, hip_local)
        medial = -sign * y_p
        knee = _chord(hip, markers[f"{p}KNE"], markers[f"{p}THI"], widths_m[f"{p}KneeWidth"] / 2 + marker_r, medial)
        ankle = _chord(knee, markers[f"{p}ANK"], markers[f"{p}TIB"], widths_m[f"{p}AnkleWidth"] / 2 + marker_r,
                       medial)
        for seg, top, bottom, lateral_marker in (("thigh", hip, knee, markers[f"{p}KNE"]),
                                                 ("shank", knee, ankle, markers[f"{p}ANK"])):
            z = _unit(top - bottom)
            y = sign * _unit(lateral_marker - bottom)
            x = _unit(np.cross(y, z))
            rots[f"{side}_{seg}"] = np.stack([x, np.cross(z, x), z], axis=-1)
        points[f"{side}_hip"], points[f"{side}_knee"], points[f"{side}_ankle"] = hip, knee, ankle
    points["mid_pelvis"] = 0.5 * (points["left_hip"] + points["right_hip"])
    return points, rots


def _belt_velocity(points: np.ndarray, rate: float) -> np.ndarray:
    """Treadmill belt velocity: the steady horizontal velocity of feet on the ground."""
    vel = np.gradient(points, 1.0 / rate, axis=0)
    samples = []
    for side in SIDES:
        ankle = points[:, POINTS.index(f"{side}_ankle")]
        v = vel[:, POINTS.index(f"{side}_ankle")]
        low = ankle[:, 2] < np.percentile(ankle[:, 2], 30)
        samples.append(v[low & (np.abs(v[:, 2]) < 0.1)])
    pelvis_drift = np.abs(np.mean(vel[:, 0, :2], axis=0))
    stance = np.concatenate(samples)
    belt = np.zeros(3)
    if len(stance):
        belt[:2] = np.median(stance[:, :2], axis=0)
    if np.linalg.norm(belt[:2]) < 3 * np.linalg.norm(pelvis_drift):
        return np.zeros(3)
    return belt


def stationary_flags(points: np.ndarray, rate: float) -> np.ndarray:
    """Ground-truth stationary-foot flags (N, 2): ankle speed below 0.2 m/s for >= 6 samples."""
    out = np.zeros((len(points), 2), dtype=bool)
    for j, side in enumerate(SIDES):
        ankle = points[:, POINTS.index(f"{side}_ankle")]
        speed = np.linalg.norm(np.gradient(ankle, 1.0 / rate, axis=0), axis=1)
        out[:, j] = drop_short_runs(speed < STATIONARY_SPEED_M_S, MIN_STATIONARY_SAMPLES)
    return out


def calibrate_from_c3d(path: str | Path, name: str = "subject", **read_options):
    """Subject dimensions from an optical recording file (see :func:`dimensions_from_recording`)."""
    return dimensions_from_recording(read_c3d(path, **read_options), name=name, source=str(path))


def dimensions_from_recording(rec: OpticalRecording, name: str = "subject", source: str = "recording"):
    """Subject dimensions from an imported recording (segment lengths averaged over frames).

    The analogue of OpenSim's scale tool for this model: pelvis width = mean
    hip-hip distance, thigh = mean hip-knee, shank = mean knee-ankle distance,
    and each knee's hinge (:func:`ckf_pin.calibration.fit_knee_hinges`).
    """
    from .calibration import SubjectDimensions, fit_knee_hinge_deg

    pts = rec.reference.points_world

    def mean_dist(a: str, b: str) -> float:
        return float(np.mean(np.linalg.norm(pts[:, POINTS.index(a)] - pts[:, POINTS.index(b)], axis=1)))

    dims = SubjectDimensions(
        pelvis_width_m=mean_dist("left_hip", "right_hip"),
        thigh_m={s: mean_dist(f"{s}_hip", f"{s}_knee") for s in SIDES},
        shank_m={s: mean_dist(f"{s}_knee", f"{s}_ankle") for s in SIDES},
        stature_m=rec.stature_m, name=name,
        knee_hinge_deg=fit_knee_hinge_deg(pts, rec.reference.rotations_world, source))
    return dims.validate(source).with_default_sensors()
