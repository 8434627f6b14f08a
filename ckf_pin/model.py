"""The subject model: a URDF loaded once into Pinocchio, serving every geometric query.

All subject geometry (segment lengths, pelvis width, knee axis, sensor frames)
is read from the Pinocchio model built from the URDF; nothing is hard-coded.
The design follows pink's cached configuration: load once, then serve many
queries (forward kinematics, configurations, per-sample leg geometry).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .checks import MAX_KNEE_AXIS_TILT_RAD
from .conventions import (
    POINTS,
    SEGMENTS,
    SENSORS,
    SIDES,
    hip_angles,
    matrix_to_quat_wxyz,
    quat_wxyz_to_pinocchio,
)
from .errors import ModelError
from .leg import LegGeometry

if TYPE_CHECKING:
    import pinocchio as pin


def _pin() -> Any:
    """Pinocchio, imported on first use (a model loaded from :mod:`ckf_pin.model_cache` may never need it)."""
    import pinocchio

    return pinocchio

JOINT_CENTRE_FRAMES = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
SENSOR_FRAMES = tuple(f"{s}_imu" for s in SENSORS)
REQUIRED_FRAMES = SEGMENTS + JOINT_CENTRE_FRAMES + SENSOR_FRAMES
HIP_DOFS = ("flexion", "adduction", "internal_rotation")
REQUIRED_JOINTS = tuple(
    f"{side}_hip_{dof}" for side in SIDES for dof in HIP_DOFS
) + tuple(f"{side}_knee_flexion" for side in SIDES)
# Expected world axes of the hip joints at the neutral pose (see calibration.urdf_writer).
EXPECTED_HIP_AXES = {
    "left": {"flexion": (0, -1, 0), "adduction": (-1, 0, 0), "internal_rotation": (0, 0, -1)},
    "right": {"flexion": (0, -1, 0), "adduction": (1, 0, 0), "internal_rotation": (0, 0, 1)},
}


@dataclass(frozen=True)
class BodyPose:
    """Joint centres and segment orientations of one or many samples.

    Attributes
    ----------
    points_world : ndarray, shape (..., 7, 3)
        Positions of :data:`ckf_pin.conventions.POINTS`, m, world frame.
    rotations_world : ndarray, shape (..., 5, 3, 3)
        Segment-to-world rotations of :data:`ckf_pin.conventions.SEGMENTS`.
    """

    points_world: np.ndarray
    rotations_world: np.ndarray

    def point(self, name: str) -> np.ndarray:
        """Position of one point, shape (..., 3)."""
        return self.points_world[..., POINTS.index(name), :]

    def rotation(self, segment: str) -> np.ndarray:
        """Rotation of one segment, shape (..., 3, 3)."""
        return self.rotations_world[..., SEGMENTS.index(segment), :, :]


class SubjectModel:
    """A subject's lower-body model in Pinocchio (free-flyer pelvis + 8 joints).

    Use :meth:`from_urdf` to build one. The model is validated on load: a URDF
    lacking any required frame or joint is refused with the missing names.

    Parameters
    ----------
    model : pinocchio.Model
        Built with a free-flyer root joint.
    source : str
        Where the model came from (for messages).
    """

    def __init__(self, model: pin.Model, source: str = "<model>") -> None:
        self._model: Any = model
        self._data: Any = model.createData()
        self._urdf_text: str | None = None  # set (with the key) on a model served from the cache
        self._cache_key: str | None = None
        self.source = str(source)
        self._nq = int(model.nq)
        self._validate_names()
        self._frame_ids = {name: model.getFrameId(name) for name in REQUIRED_FRAMES}
        self._joint_ids = {name: model.getJointId(name) for name in REQUIRED_JOINTS}
        self._q_index = {name: model.joints[jid].idx_q for name, jid in self._joint_ids.items()}
        self._read_geometry()
        from .checks import check_model_geometry

        check_model_geometry(self)  # as strict as calibration: a hand-edited URDF must still be a human

    @property
    def model(self) -> pin.Model:
        """The Pinocchio model (built from the URDF on first use when the load came from the cache)."""
        if self._model is None:
            from . import model_cache

            assert self._urdf_text is not None and self._cache_key is not None
            pin = _pin()
            built = pin.buildModelFromXML(self._urdf_text, pin.JointModelFreeFlyer())  # the bytes loaded
            fresh = SubjectModel(built, source=self.source)
            if json.dumps(fresh._constants(), sort_keys=True) != json.dumps(self._constants(), sort_keys=True):
                model_cache.discard(self._cache_key)
                raise ModelError(f"{self.source}: the cached geometry of this file differs from what Pinocchio "
                                 f"reads from it now (a library changed?); the entry is removed: load it again "
                                 f"(or set {model_cache.ENV_SWITCH}=0)")
            self._model, self._data = built, fresh._data
        return self._model

    @property
    def data(self) -> pin.Data:
        """The Pinocchio data of :attr:`model` (its work space for kinematics)."""
        if self._model is None:
            self.model  # noqa: B018 (builds both)
        return self._data

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(cls, path: str | Path) -> SubjectModel:
        """Load a subject URDF (a free-flyer is added at the pelvis).

        What Pinocchio reads from it is kept by :mod:`ckf_pin.model_cache`: a
        later load of the same bytes takes it from there, and builds the
        Pinocchio model only when a query needs it.
        """
        from . import model_cache

        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: " + ("is a directory; expected a subject URDF file" if Path(path).is_dir()
                                            else "model file not found"))
        from .tomlfile import decode_utf8

        data = path.read_bytes()
        text = decode_utf8(path, data)  # refuse non-UTF-8 text (Pinocchio would read it silently)
        key = model_cache.cache_key(data)
        constants = model_cache.load(key)
        if constants is not None:
            try:
                return cls._from_constants(constants, path, text, key)
            except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, ModelError):
                pass  # a damaged entry: read the URDF again (its own error, if any; and rewrite the entry)
        out = cls(_build_from_urdf(path), source=str(path))
        model_cache.store(key, out._constants())
        return out

    def _constants(self) -> dict[str, Any]:
        """What :meth:`_read_geometry` read from Pinocchio, as JSON values (floats round-trip exactly)."""
        def arr(v: np.ndarray) -> list:
            return np.asarray(v, dtype=float).tolist()

        return {
            "nq": self._nq,
            "frame_ids": self._frame_ids, "joint_ids": self._joint_ids, "q_index": self._q_index,
            "pelvis_width": self._pelvis_width, "thigh": self._thigh, "shank": self._shank,
            "joint_axis_world0": {k: arr(v) for k, v in self._joint_axis_world0.items()},
            "shank_in_thigh0": {k: arr(v) for k, v in self._shank_in_thigh0.items()},
            "knee_axis_shank": {k: arr(v) for k, v in self._knee_axis_shank.items()},
            "leg_in_segments": {k: [arr(x) for x in v] for k, v in self._leg_in_segments.items()},
            "sensor_placement": {k: [arr(x) for x in v] for k, v in self._sensor_placement.items()},
            "knee_limits": {k: list(v) for k, v in self._knee_limits.items()},
        }

    @classmethod
    def _from_constants(cls, c: dict[str, Any], path: Path, text: str, key: str) -> SubjectModel:
        """A model from the cache entry ``key`` of ``path`` (whose text is ``text``); Pinocchio's model is built
        from that text on first use."""
        from .checks import check_model_geometry

        out = cls.__new__(cls)
        out._model = out._data = None
        out._urdf_text, out._cache_key = text, key
        out.source = str(path)
        out._nq = int(c["nq"])
        out._frame_ids = {k: int(v) for k, v in c["frame_ids"].items()}
        out._joint_ids = {k: int(v) for k, v in c["joint_ids"].items()}
        out._q_index = {k: int(v) for k, v in c["q_index"].items()}
        out._pelvis_width = float(c["pelvis_width"])
        out._thigh = {s: float(c["thigh"][s]) for s in SIDES}
        out._shank = {s: float(c["shank"][s]) for s in SIDES}
        out._joint_axis_world0 = {k: np.array(v, dtype=float) for k, v in c["joint_axis_world0"].items()}
        out._shank_in_thigh0 = {s: np.array(c["shank_in_thigh0"][s], dtype=float) for s in SIDES}
        out._knee_axis_shank = {s: np.array(c["knee_axis_shank"][s], dtype=float) for s in SIDES}
        legs = {s: [np.array(x, dtype=float) for x in c["leg_in_segments"][s]] for s in SIDES}
        out._leg_in_segments = {s: (h, v0, v1, a) for s, (h, v0, v1, a) in legs.items()}
        out._sensor_placement = {k: (np.array(c["sensor_placement"][k][0], dtype=float),
                                     np.array(c["sensor_placement"][k][1], dtype=float)) for k in SENSORS}
        out._knee_limits = {s: (float(c["knee_limits"][s][0]), float(c["knee_limits"][s][1])) for s in SIDES}
        missing = [n for n in REQUIRED_FRAMES if n not in out._frame_ids] + [
            n for n in REQUIRED_JOINTS if n not in out._joint_ids or n not in out._q_index]
        if missing or set(out._joint_axis_world0) != set(REQUIRED_JOINTS):
            raise KeyError(f"cache entry lacks {missing}")
        check_model_geometry(out)
        return out

    @classmethod
    def from_urdf_string(cls, text: str, source: str = "<string>") -> SubjectModel:
        """Load a subject model from URDF text."""
        pin = _pin()
        try:
            model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{source}: not a loadable URDF: {exc}") from None
        return cls(model, source=source)

    def _validate_names(self) -> None:
        missing_frames = [f for f in REQUIRED_FRAMES if not self.model.existFrame(f)]
        missing_joints = [j for j in REQUIRED_JOINTS if not self.model.existJointName(j)]
        if missing_frames or missing_joints:
            parts = []
            if missing_frames:
                parts.append("frames " + ", ".join(missing_frames))
            if missing_joints:
                parts.append("joints " + ", ".join(missing_joints))
            raise ModelError(f"{self.source}: the model lacks required " + "; ".join(parts)
                             + " (generate a model with `ckf-pin calibrate`)")
        if self.model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError(f"{self.source}: the root joint must be a free-flyer")
        for name in REQUIRED_JOINTS:
            joint = self.model.joints[self.model.getJointId(name)]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(f"{self.source}: joint {name} must be a 1-DoF revolute joint")

    def _read_geometry(self) -> None:
        pin = _pin()
        q0 = pin.neutral(self.model)
        pin.framesForwardKinematics(self.model, self.data, q0)
        pin.computeJointJacobians(self.model, self.data, q0)
        pos = {name: self.data.oMf[fid].translation.copy() for name, fid in self._frame_ids.items()}
        rot = {name: self.data.oMf[fid].rotation.copy() for name, fid in self._frame_ids.items()}
        self._pelvis_width = float(np.linalg.norm(pos["left_hip"] - pos["right_hip"]))
        self._thigh = {s: float(np.linalg.norm(pos[f"{s}_hip"] - pos[f"{s}_knee"])) for s in SIDES}
        self._shank = {s: float(np.linalg.norm(pos[f"{s}_knee"] - pos[f"{s}_ankle"])) for s in SIDES}
        mid = 0.5 * (pos["left_hip"] + pos["right_hip"])
        if np.linalg.norm(mid - pos["pelvis"]) > 1e-9:
            raise ModelError(f"{self.source}: the pelvis frame's origin must be mid-pelvis "
                             "(midpoint of left_hip and right_hip)")
        self._joint_axis_world0 = {}
        for name, jid in self._joint_ids.items():
            jac = pin.getJointJacobian(self.model, self.data, jid, pin.ReferenceFrame.WORLD)
            self._joint_axis_world0[name] = jac[3:, self.model.joints[jid].idx_v].copy()
        for side in SIDES:
            for dof in HIP_DOFS:
                name = f"{side}_hip_{dof}"
                want = np.array(EXPECTED_HIP_AXES[side][dof], dtype=float)
                if np.linalg.norm(self._joint_axis_world0[name] - want) > 1e-6:
                    raise ModelError(
                        f"{self.source}: joint {name} has axis {self._joint_axis_world0[name].round(6).tolist()} "
                        f"at the neutral pose; expected {want.tolist()} so that joint values are clinical angles")
            axis = self._joint_axis_world0[f"{side}_knee_flexion"]
            shank_y = rot[f"{side}_shank"][:, 1]
            if np.arccos(np.clip(axis @ shank_y, -1, 1)) > MAX_KNEE_AXIS_TILT_RAD:
                raise ModelError(f"{self.source}: {side}_knee_flexion axis is more than "
                                 f"{np.degrees(MAX_KNEE_AXIS_TILT_RAD):.0f} deg from the shank's y axis "
                                 "(positive = flexion)")
        # Geometry in segment frames (neutral pose: the thighs share the pelvis orientation; a shank differs
        # from its thigh by the knee joint origin's rotation, the knee's frontal offset).
        self._shank_in_thigh0 = {s: rot[f"{s}_thigh"].T @ rot[f"{s}_shank"] for s in SIDES}
        self._knee_axis_shank = {
            s: rot[f"{s}_shank"].T @ self._joint_axis_world0[f"{s}_knee_flexion"] for s in SIDES}
        # Leg geometry in segment frames at the neutral pose (every segment frame is the world's there):
        # hip in the pelvis frame, straight-leg hip-to-knee, knee-to-ankle and knee axis in the shank frame.
        self._leg_in_segments = {
            s: (rot["pelvis"].T @ (pos[f"{s}_hip"] - pos["pelvis"]),
                rot[f"{s}_shank"].T @ (pos[f"{s}_knee"] - pos[f"{s}_hip"]),
                rot[f"{s}_shank"].T @ (pos[f"{s}_ankle"] - pos[f"{s}_knee"]),
                self._knee_axis_shank[s]) for s in SIDES}
        self._sensor_placement = {}
        for sensor in SENSORS:
            segment = sensor
            r_seg, p_seg = rot[segment], pos[segment]
            r_imu, p_imu = rot[f"{sensor}_imu"], pos[f"{sensor}_imu"]
            self._sensor_placement[sensor] = (r_seg.T @ r_imu, r_seg.T @ (p_imu - p_seg))
        lower, upper = self.model.lowerPositionLimit, self.model.upperPositionLimit
        self._knee_limits = {
            s: (float(lower[self._q_index[f"{s}_knee_flexion"]]),
                float(upper[self._q_index[f"{s}_knee_flexion"]])) for s in SIDES}

    # ------------------------------------------------------------------ geometry
    @property
    def pelvis_width_m(self) -> float:
        """Distance between the hip joint centres, m."""
        return self._pelvis_width

    def thigh_length_m(self, side: str) -> float:
        """Hip to knee joint centre distance, m."""
        return self._thigh[side]

    def shank_length_m(self, side: str) -> float:
        """Knee to ankle joint centre distance, m."""
        return self._shank[side]

    def knee_axis_shank(self, side: str) -> np.ndarray:
        """Knee hinge axis in the shank frame (unit; positive rotation = flexion)."""
        return self._knee_axis_shank[side].copy()

    def knee_axis_thigh(self, side: str) -> np.ndarray:
        """Knee hinge axis in the thigh frame (unit; fixed in the thigh as in the shank)."""
        return self._shank_in_thigh0[side] @ self._knee_axis_shank[side]

    @property
    def knees_are_plain_hinges(self) -> bool:
        """Whether both knees are plain hinges about the shank's y (thigh and shank frames coincide at 0)."""
        return (all(np.allclose(r, np.eye(3), atol=1e-12) for r in self._shank_in_thigh0.values())
                and all(np.allclose(a, (0.0, 1.0, 0.0), atol=1e-12) for a in self._knee_axis_shank.values()))

    def with_hinge_knees(self) -> SubjectModel:
        """This subject with plain hinge knees: no origin rotation, the axis the shank's y (frames coincide at 0)."""
        pin = _pin()
        model = pin.Model(self.model)
        for side in SIDES:
            jid = self._joint_ids[f"{side}_knee_flexion"]
            placement = model.jointPlacements[jid]
            model.jointPlacements[jid] = pin.SE3(np.eye(3), placement.translation.copy())
            old = model.joints[jid]
            plain = pin.JointModelRY()
            plain.setIndexes(jid, old.idx_q, old.idx_v)
            model.joints[jid] = plain
        return SubjectModel(model, source=f"{self.source} (knees as plain hinges)")

    def knee_limits_rad(self, side: str) -> tuple[float, float]:
        """Knee flexion range of motion from the URDF joint limits, rad."""
        return self._knee_limits[side]

    def sensor_placement(self, sensor: str) -> tuple[np.ndarray, np.ndarray]:
        """Sensor frame in its segment frame.

        Returns
        -------
        segment_from_sensor : ndarray, shape (3, 3)
            Rotation mapping sensor coordinates to segment coordinates.
        position_segment : ndarray, shape (3,)
            Sensor origin in the segment frame, m.
        """
        r, p = self._sensor_placement[sensor]
        return r.copy(), p.copy()

    @property
    def nq(self) -> int:
        """Size of a configuration q (7 free-flyer + 8 joints)."""
        return self._nq

    # ------------------------------------------------------------------ configurations
    def configuration(
        self,
        mid_pelvis_world: np.ndarray,
        pelvis_rotation: np.ndarray,
        hip_angles_rad: dict[str, np.ndarray],
        knee_flexion_rad: dict[str, float],
    ) -> np.ndarray:
        """Configuration q from pelvis pose and clinical joint angles (radians)."""
        q = np.zeros(self.nq)
        q[:3] = mid_pelvis_world
        q[3:7] = quat_wxyz_to_pinocchio(matrix_to_quat_wxyz(pelvis_rotation))
        for side in SIDES:
            for dof, value in zip(HIP_DOFS, hip_angles_rad[side], strict=True):
                q[self._q_index[f"{side}_hip_{dof}"]] = value
            q[self._q_index[f"{side}_knee_flexion"]] = knee_flexion_rad[side]
        return q

    def forward_kinematics(self, q: np.ndarray) -> BodyPose:
        """Joint centres and segment orientations of configurations.

        Parameters
        ----------
        q : ndarray, shape (nq,) or (N, nq)

        Returns
        -------
        BodyPose
        """
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        qs = q[None] if single else q
        points = np.empty((len(qs), len(POINTS), 3))
        rots = np.empty((len(qs), len(SEGMENTS), 3, 3))
        point_frames = ["pelvis", *JOINT_CENTRE_FRAMES[:3], *JOINT_CENTRE_FRAMES[3:]]
        pids = [self._frame_ids[f] for f in point_frames]
        sids = [self._frame_ids[f] for f in SEGMENTS]
        pin = _pin()
        for k, qk in enumerate(qs):
            pin.framesForwardKinematics(self.model, self.data, qk)
            for i, fid in enumerate(pids):
                points[k, i] = self.data.oMf[fid].translation
            for i, fid in enumerate(sids):
                rots[k, i] = self.data.oMf[fid].rotation
        if single:
            return BodyPose(points[0], rots[0])
        return BodyPose(points, rots)

    def frame_placement(self, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """World rotation and position of any model frame at configuration q."""
        pin = _pin()
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise ModelError(f"{self.source}: no frame named {frame}")
        m = self.data.oMf[fid]
        return m.rotation.copy(), m.translation.copy()

    def configuration_from_pose(
        self, mid_pelvis_world: np.ndarray, rotations_world: np.ndarray
    ) -> np.ndarray:
        """Configurations q from mid-pelvis positions and segment rotations.

        Parameters
        ----------
        mid_pelvis_world : ndarray, shape (..., 3)
        rotations_world : ndarray, shape (..., 5, 3, 3)
            In :data:`SEGMENTS` order. Thigh-to-shank rotations that are not a
            pure rotation about the knee axis are projected on it.

        Returns
        -------
        ndarray, shape (..., nq)
        """
        mp = np.asarray(mid_pelvis_world, dtype=float)
        rots = np.asarray(rotations_world, dtype=float)
        q = np.zeros(mp.shape[:-1] + (self.nq,))
        q[..., :3] = mp
        r_p = rots[..., 0, :, :]
        q[..., 3:7] = quat_wxyz_to_pinocchio(matrix_to_quat_wxyz(r_p))
        for side in SIDES:
            r_t = rots[..., SEGMENTS.index(f"{side}_thigh"), :, :]
            r_s = rots[..., SEGMENTS.index(f"{side}_shank"), :, :]
            hips = hip_angles(r_p, r_t, side)
            for i, dof in enumerate(HIP_DOFS):
                q[..., self._q_index[f"{side}_hip_{dof}"]] = hips[..., i]
            q[..., self._q_index[f"{side}_knee_flexion"]] = self.knee_flexion_from_rotations(r_t, r_s, side)
        return q

    def knee_flexion_from_rotations(self, r_thigh: np.ndarray, r_shank: np.ndarray, side: str) -> np.ndarray:
        """Knee flexion (rad): the rotation of the shank about the knee axis from the knee joint's zero.

        That is the URDF joint value (0 = the straightest leg of the hinge), not the clinical Y-X-Z angle.
        """
        rel = self._shank_in_thigh0[side].T @ np.swapaxes(r_thigh, -1, -2) @ r_shank
        axis = self._knee_axis_shank[side]
        vee = 0.5 * np.stack([rel[..., 2, 1] - rel[..., 1, 2],
                              rel[..., 0, 2] - rel[..., 2, 0],
                              rel[..., 1, 0] - rel[..., 0, 1]], axis=-1)
        sin_part = vee @ axis
        # cos of the angle about the axis, from the trace without the axis part
        trace_axis = np.einsum("...ij,i,j->...", rel, axis, axis)
        cos_part = (np.trace(rel, axis1=-2, axis2=-1) - trace_axis) / 2.0
        return np.arctan2(sin_part, cos_part)

    # ------------------------------------------------------------------ leg geometry
    def leg_geometry(
        self,
        pelvis_rotation: np.ndarray,
        left_shank_rotation: np.ndarray,
        right_shank_rotation: np.ndarray,
        method: str = "placements",
    ) -> dict[str, LegGeometry]:
        """Per-sample leg geometry in the world frame.

        For each sample, the model posed with the given pelvis orientation and
        each thigh aligned with its shank (knee at 0) gives, in world
        coordinates, the mid-pelvis-to-hip offset, the straight-leg
        hip-to-knee vector, the knee-to-ankle vector and the knee axis.
        :class:`~ckf_pin.leg.LegGeometry` serves tau(theta), the knee angle from
        a distance and the constraint functions from them.

        Parameters
        ----------
        pelvis_rotation, left_shank_rotation, right_shank_rotation : ndarray, shape (N, 3, 3) or (3, 3)
        method : {"placements", "forward_kinematics"}
            "placements" (default) rotates the segment-frame placements that
            Pinocchio gave once at load; "forward_kinematics" runs Pinocchio's
            forward kinematics for every sample. They agree to rounding (a test
            checks it); the first is about 100 times faster.

        Returns
        -------
        dict
            ``{"left": LegGeometry, "right": LegGeometry}`` with arrays of shape (N, 3) (or (3,)).
        """
        r_p = np.asarray(pelvis_rotation, dtype=float)
        single = r_p.ndim == 2
        r_p = r_p.reshape(-1, 3, 3)
        r_s = {"left": np.asarray(left_shank_rotation, float).reshape(-1, 3, 3),
               "right": np.asarray(right_shank_rotation, float).reshape(-1, 3, 3)}
        if method == "placements":
            result = {}
            for side in SIDES:
                h, v0, s_vec, a = self._leg_in_segments[side]
                geom = LegGeometry(hip_from_mid_pelvis=r_p @ h, knee_from_hip_straight=r_s[side] @ v0,
                                   ankle_from_knee=r_s[side] @ s_vec, knee_axis=r_s[side] @ a,
                                   shank_rotation=r_s[side], knee_limits_rad=self._knee_limits[side])
                result[side] = geom.sample(0) if single else geom
            return result
        if method != "forward_kinematics":
            raise ValueError(f"method must be 'placements' or 'forward_kinematics', got {method!r}")
        n = len(r_p)
        q = np.zeros((n, self.nq))
        q[:, 3:7] = quat_wxyz_to_pinocchio(matrix_to_quat_wxyz(r_p))
        for side in SIDES:
            # the thigh that puts this shank orientation at knee 0
            hips = hip_angles(r_p, r_s[side] @ self._shank_in_thigh0[side].T, side)
            for i, dof in enumerate(HIP_DOFS):
                q[:, self._q_index[f"{side}_hip_{dof}"]] = hips[:, i]
        out = {s: {k: np.empty((n, 3)) for k in ("hip", "knee", "ankle", "axis")} for s in SIDES}
        fids = {s: (self._frame_ids[f"{s}_hip"], self._frame_ids[f"{s}_knee"],
                    self._frame_ids[f"{s}_ankle"], self._frame_ids[f"{s}_shank"]) for s in SIDES}
        axis_shank = self._knee_axis_shank
        model, data = self.model, self.data
        pin = _pin()
        for k in range(n):
            pin.framesForwardKinematics(model, data, q[k])
            for side in SIDES:
                hip_id, knee_id, ankle_id, shank_id = fids[side]
                o = out[side]
                o["hip"][k] = data.oMf[hip_id].translation
                o["knee"][k] = data.oMf[knee_id].translation
                o["ankle"][k] = data.oMf[ankle_id].translation
                o["axis"][k] = data.oMf[shank_id].rotation @ axis_shank[side]
        result = {}
        for side in SIDES:
            o = out[side]
            geom = LegGeometry(
                hip_from_mid_pelvis=o["hip"],
                knee_from_hip_straight=o["knee"] - o["hip"],
                ankle_from_knee=o["ankle"] - o["knee"],
                knee_axis=o["axis"],
                shank_rotation=r_s[side],
                knee_limits_rad=self._knee_limits[side],
            )
            result[side] = geom.sample(0) if single else geom
        return result

    def pelvis_to_ankle_world(
        self, pelvis_rotation: np.ndarray, shank_rotation: np.ndarray, knee_flexion_rad: float, side: str
    ) -> np.ndarray:
        """tau(theta) of spec 4.1 by full Pinocchio forward kinematics.

        The model is posed with the given pelvis orientation, the thigh set so
        that the shank has the given orientation at this knee angle, and the
        ankle position relative to mid-pelvis is read from the ankle frame.
        """
        r_p = np.asarray(pelvis_rotation, dtype=float)
        r_s = np.asarray(shank_rotation, dtype=float)
        axis_w = r_s @ self._knee_axis_shank[side]
        r_t = _axis_angle_matrix(axis_w, -knee_flexion_rad) @ r_s @ self._shank_in_thigh0[side].T
        hips = {s: np.zeros(3) for s in SIDES}
        knees = {s: 0.0 for s in SIDES}
        hips[side] = hip_angles(r_p, r_t, side)
        knees[side] = knee_flexion_rad
        q = self.configuration(np.zeros(3), r_p, hips, knees)
        _, ankle = self.frame_placement(q, f"{side}_ankle")
        return ankle


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _build_from_urdf(path: Path) -> Any:
    """Pinocchio's model of a URDF file with a free-flyer root; ModelError if Pinocchio refuses it."""
    pin = _pin()
    try:
        return pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"{path}: not a loadable URDF: {exc}") from None
