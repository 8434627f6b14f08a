"""Write a subject-scaled lower-body URDF with yourdfpy.

Kinematic tree (spec conventions: z up; segment frames x anterior, y left, z up
along the segment; the pelvis frame's origin is mid-pelvis):

``pelvis`` (root; a free-flyer is added when Pinocchio loads the model)
  per side: ``<side>_hip_flexion`` -> ``<side>_hip_adduction`` ->
  ``<side>_hip_internal_rotation`` (revolute, Y-X-Z order) -> ``<side>_thigh``
  -> ``<side>_knee_flexion`` (revolute, 0..160 deg; about the shank y axis, or the fitted
  hinge of :attr:`SubjectDimensions.knee_hinge_deg`) -> ``<side>_shank``;
  fixed frames ``<side>_hip``, ``<side>_knee``, ``<side>_ankle`` at the joint centres and
  ``pelvis_imu``, ``<side>_shank_imu`` at the sensors.

Three revolute joints are used for each hip instead of a spherical joint so
that the joint values *are* the clinical hip angles (flexion, adduction,
internal rotation, positive on both legs): the axes are signed per side to
match the intrinsic Y-X-Z convention of spec 6. Pinocchio's spherical joint
would store a quaternion, which is neither what clinicians read nor what the
viewer's sliders should show. The Y-X-Z gimbal lock sits at 90 deg hip
adduction, far outside human range.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import yourdfpy

from .knee_alignment import hinge_rotations
from .subject import SubjectDimensions

KNEE_RANGE_DEG = (0.0, 160.0)
HIP_RANGES_DEG = {
    "flexion": (-45.0, 150.0),
    "adduction": (-60.0, 45.0),
    "internal_rotation": (-70.0, 70.0),
}
# Axis of each hip joint in its parent frame, per side, so that positive joint
# values are flexion, adduction and internal rotation (spec 6 signs).
HIP_AXES = {
    "left": {"flexion": (0, -1, 0), "adduction": (-1, 0, 0), "internal_rotation": (0, 0, -1)},
    "right": {"flexion": (0, -1, 0), "adduction": (1, 0, 0), "internal_rotation": (0, 0, 1)},
}
KNEE_AXIS = (0.0, 1.0, 0.0)

_BONE = yourdfpy.Material(name="bone", color=yourdfpy.Color(rgba=np.array([0.90, 0.87, 0.80, 1.0])))
_JOINT = yourdfpy.Material(name="joint", color=yourdfpy.Color(rgba=np.array([0.30, 0.45, 0.80, 1.0])))
_SENSOR = yourdfpy.Material(name="sensor", color=yourdfpy.Color(rgba=np.array([0.95, 0.50, 0.10, 1.0])))


def _translation(xyz) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = xyz
    return t


def _visual(name: str, geometry: yourdfpy.Geometry, xyz=(0, 0, 0), material=_BONE) -> yourdfpy.Visual:
    return yourdfpy.Visual(name=name, origin=_translation(xyz), geometry=geometry,
                           material=yourdfpy.Material(name=material.name))


def _sphere(r: float) -> yourdfpy.Geometry:
    return yourdfpy.Geometry(sphere=yourdfpy.Sphere(radius=r))


def _cylinder(r: float, length: float) -> yourdfpy.Geometry:
    return yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=r, length=length))


def _box(size) -> yourdfpy.Geometry:
    return yourdfpy.Geometry(box=yourdfpy.Box(size=np.asarray(size, dtype=float)))


def _fixed(name: str, parent: str, xyz) -> tuple[yourdfpy.Link, yourdfpy.Joint]:
    return (yourdfpy.Link(name=name),
            yourdfpy.Joint(name=f"{name}_fixed", type="fixed", parent=parent, child=name,
                           origin=_translation(xyz)))


def build_robot(dims: SubjectDimensions) -> yourdfpy.Robot:
    """Build the yourdfpy robot description of a subject (no file written)."""
    dims = dims.with_default_sensors()
    half = dims.pelvis_width_m / 2.0
    links = [yourdfpy.Link(name="pelvis", visuals=[
        _visual("pelvis_bar", _box((0.06, dims.pelvis_width_m, 0.06))),
        _visual("sacrum", _box((0.08, 0.10, 0.12)), xyz=(-0.05, 0.0, 0.06)),
        _visual("mid_pelvis", _sphere(0.025), material=_JOINT),
    ])]
    joints: list[yourdfpy.Joint] = []
    link, joint = _fixed("pelvis_imu", "pelvis", dims.sensor_position_m["pelvis"])
    link.visuals.append(_visual("pelvis_imu_box", _box((0.015, 0.05, 0.04)), material=_SENSOR))
    links.append(link)
    joints.append(joint)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        thigh = dims.thigh_m[side]
        shank = dims.shank_m[side]
        parent = "pelvis"
        names = ("flexion", "adduction", "internal_rotation")
        for i, dof in enumerate(names):
            child = f"{side}_thigh" if dof == "internal_rotation" else f"{side}_hip_{dof}_link"
            lo, hi = HIP_RANGES_DEG[dof]
            joints.append(yourdfpy.Joint(
                name=f"{side}_hip_{dof}", type="revolute", parent=parent, child=child,
                origin=_translation((0.0, sign * half, 0.0) if i == 0 else (0, 0, 0)),
                axis=np.array(HIP_AXES[side][dof], dtype=float),
                limit=yourdfpy.Limit(effort=300.0, velocity=20.0,
                                     lower=math.radians(lo), upper=math.radians(hi))))
            if child != f"{side}_thigh":
                links.append(yourdfpy.Link(name=child))
            parent = child
        links.append(yourdfpy.Link(name=f"{side}_thigh", visuals=[
            _visual(f"{side}_femur", _cylinder(0.035, thigh), xyz=(0, 0, -thigh / 2)),
        ]))
        link, joint = _fixed(f"{side}_hip", "pelvis", (0.0, sign * half, 0.0))
        link.visuals.append(_visual(f"{side}_hip_ball", _sphere(0.045), material=_JOINT))
        links.append(link)
        joints.append(joint)
        lo, hi = KNEE_RANGE_DEG
        knee_origin = _translation((0.0, 0.0, -thigh))
        # the knee's hinge `before Ry(theta) after`, written as origin rotation `before after` and axis
        # `after^T y` (the same rotation); a frontal offset alone is before = Rx(offset), after = I
        before, after = hinge_rotations(dims.knee_hinge_of(side))
        knee_origin[:3, :3] = before @ after
        knee_axis = after.T @ np.array(KNEE_AXIS, dtype=float)
        joints.append(yourdfpy.Joint(
            name=f"{side}_knee_flexion", type="revolute", parent=f"{side}_thigh",
            child=f"{side}_shank", origin=knee_origin,
            axis=knee_axis, limit=yourdfpy.Limit(
                effort=300.0, velocity=20.0, lower=math.radians(lo), upper=math.radians(hi))))
        links.append(yourdfpy.Link(name=f"{side}_shank", visuals=[
            _visual(f"{side}_tibia", _cylinder(0.03, shank), xyz=(0, 0, -shank / 2)),
            _visual(f"{side}_foot", _box((0.22, 0.08, 0.05)), xyz=(0.06, 0.0, -shank - 0.04)),
        ]))
        for frame, xyz, radius in ((f"{side}_knee", (0, 0, 0), 0.04),
                                   (f"{side}_ankle", (0, 0, -shank), 0.035)):
            link, joint = _fixed(frame, f"{side}_shank", xyz)
            link.visuals.append(_visual(f"{frame}_ball", _sphere(radius), material=_JOINT))
            links.append(link)
            joints.append(joint)
        link, joint = _fixed(f"{side}_shank_imu", f"{side}_shank", dims.sensor_position_m[f"{side}_shank"])
        link.visuals.append(_visual(f"{side}_shank_imu_box", _box((0.015, 0.04, 0.05)), material=_SENSOR))
        links.append(link)
        joints.append(joint)
    return yourdfpy.Robot(name=dims.name, links=links, joints=joints,
                          materials=[_BONE, _JOINT, _SENSOR])


def urdf_string(dims: SubjectDimensions) -> str:
    """The URDF text of a subject."""
    urdf = yourdfpy.URDF(robot=build_robot(dims), build_scene_graph=False, load_meshes=False)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "subject.urdf"
        urdf.write_xml_file(path)
        text = path.read_text()
    comment = (f"<!-- ckf-pin subject model; pelvis_width_m={dims.pelvis_width_m:.6g} "
               f"thigh_m(left,right)=({dims.thigh_m['left']:.6g},{dims.thigh_m['right']:.6g}) "
               f"shank_m(left,right)=({dims.shank_m['left']:.6g},{dims.shank_m['right']:.6g})"
               + (f" stature_m={dims.stature_m:.6g}" if dims.stature_m else "")
               + (f" sex={dims.sex}" if dims.sex else "")
               + (" knee_frontal_offset_deg(left,right)=({:.4g},{:.4g})".format(
                   *(dims.knee_frontal_offset_deg.get(s, 0.0) for s in ("left", "right")))
                  if any(dims.knee_frontal_offset_deg.values()) else "")
               + "".join(f" knee_hinge_deg.{side}=({','.join(f'{v:.4g}' for v in hinge)})"
                         for side, hinge in sorted(dims.knee_hinge_deg.items())) + " -->\n")
    head, sep, tail = text.partition("?>\n")
    return head + sep + comment + tail if sep else comment + text


def plain_hinge_urdf(path: str | Path) -> str:
    """The URDF text of ``path`` with both knees made plain hinges about the shank's y.

    The knee joints' origin rotations are removed and their axes set to y; everything else (lengths,
    sensor frames, visuals) is kept. It is the URDF of :meth:`ckf_pin.SubjectModel.with_hinge_knees`,
    the model the movement library synthesises with.
    """
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                              build_collision_scene_graph=False, load_collision_meshes=False)
    for side in ("left", "right"):
        joint = urdf.robot.joints[[j.name for j in urdf.robot.joints].index(f"{side}_knee_flexion")]
        joint.origin[:3, :3] = np.eye(3)
        joint.axis = np.array(KNEE_AXIS, dtype=float)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "subject.urdf"
        urdf.write_xml_file(out)
        return out.read_text()


def write_subject_urdf(dims: SubjectDimensions, output: str | Path) -> Path:
    """Validate ``dims``, build the URDF, check it loads into Pinocchio, then save it.

    Nothing is written when any check fails.

    Returns
    -------
    Path
        The written file.
    """
    from ckf_pin.model import SubjectModel

    dims = dims.validate(str(output))
    text = urdf_string(dims)
    model = SubjectModel.from_urdf_string(text, source=str(output))
    for side in ("left", "right"):
        for got, want, what in ((model.thigh_length_m(side), dims.thigh_m[side], "thigh"),
                                (model.shank_length_m(side), dims.shank_m[side], "shank")):
            if abs(got - want) > 1e-9:
                raise RuntimeError(f"URDF check failed: {side} {what} {got} != {want}")
    from ckf_pin.safeio import write_text_atomic

    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(output, text)
