"""Readers of skeleton motion-capture files: BVH and Acclaim ASF/AMC, with their forward kinematics.

Both readers return a :class:`SkeletonMotion`: every joint's position and its *global rotation*
(the rotation that takes the skeleton's rest pose, all channels zero, to the current frame), in the
file's own axes and length unit. :mod:`ckf_pin.mocap` turns that into the spec's frames.

**BVH** (Biovision Hierarchy; written by Xsens MVN, Rokoko, Mixamo, markerless tools and the CMU
conversions). ``HIERARCHY``: ``ROOT``/``JOINT name { OFFSET x y z  CHANNELS n ch... children }``
and ``End Site { OFFSET ... }``; ``MOTION``: ``Frames: N``, ``Frame Time: dt`` (s) and N lines of
one value per declared channel, in declaration order. A joint's local transform is the translation
``OFFSET`` (a ``*position`` channel replaces that axis of the offset, as Blender and three.js do;
normally only the root has them) followed by its rotation channels (degrees) applied *in the order
they are listed*: ``Zrotation Xrotation Yrotation`` gives ``Rz(a) @ Rx(b) @ Ry(c)`` (intrinsic).
Global: ``G_joint = G_parent @ L_joint``, ``p_joint = p_parent + G_parent @ t_joint``.

**ASF/AMC** (Acclaim skeleton and motion, written by Vicon BodyBuilder; the CMU database), after
the Acclaim ASF definition v1.10 (M. Schafer, 1994/95) and the CMU/Vicon notes on it:

* ``:units`` ``length`` is a multiplier between the file's numbers and the skeleton's local units
  (the definition's example: 2.54 = data in cm, local units in inches), so local length = file
  value / ``length``; the CMU database and Vicon BodyBuilder use ``length 0.45`` with inches as the
  local unit (CMU's FAQ: metres = value x (1/0.45) x 2.54/100). ``angle`` is ``deg`` or ``rad``;
  an AMC's ``:DEGREES``/``:RADIANS`` keyword, when present, wins for its values.
* ``:root`` ``order`` gives the order of the root's values in each AMC frame and the sequence of
  its rotations about the fixed (global) axes: ``RX RY RZ`` gives ``M = Rz @ Ry @ Rx``;
  ``position`` is added to the root translation. A non-zero ``orientation`` is refused: packages
  disagree on whether it applies to global or root axes (BodyBuilder always writes 0).
* Each bone has a unit ``direction`` and a ``length`` in the global frame of the rest pose, an
  ``axis ax ay az ORDER`` (the bone's local axes: ``C`` = the rotations about fixed axes in ORDER,
  ``XYZ`` giving ``Rz(az) @ Ry(ay) @ Rx(ax)``) and its ``dof`` (a subset of ``rx ry rz``).
  Its AMC values give ``M`` in the same ORDER (missing dofs are 0); the bone's global rotation is
  ``R = R_parent @ C @ M @ C^-1`` and the bone runs from its parent's end to
  ``end = start + length * R @ direction``. The root's end is its position.

A bone's *joint position* is its start (the parent's end): ``lfemur`` is the hip joint centre,
``ltibia`` the knee, ``lfoot`` the ankle.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .conventions import rot_x, rot_y, rot_z
from .errors import InputError

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
_ROT = (rot_x, rot_y, rot_z)


@dataclass
class SkeletonMotion:
    """Joint trajectories of a skeleton file, in the file's axes and (local) length unit.

    Attributes
    ----------
    source : str
        The motion file.
    format : str
        ``"bvh"`` or ``"asf/amc"``.
    joint_names : list of str
    parents : list of int
        Index of each joint's parent, -1 for a root.
    positions : ndarray, shape (N, J, 3)
        Joint positions per frame, file units.
    rotations : ndarray, shape (N, J, 3, 3)
        Global rotations: rest pose to frame, file axes.
    rest_positions : ndarray, shape (J, 3)
        Joint positions of the rest pose (every channel zero), file units.
    frame_s : ndarray, shape (N,)
        Frame times, s (regular for BVH; from the frame numbers for AMC).
    rate_hz : float
        Nominal frame rate, Hz.
    unit_candidates : tuple of str
        Length units the file's numbers may be in, for detection from the leg length.
    """

    source: str
    format: str
    joint_names: list[str]
    parents: list[int]
    positions: np.ndarray
    rotations: np.ndarray
    rest_positions: np.ndarray
    frame_s: np.ndarray
    rate_hz: float
    unit_candidates: tuple[str, ...]

    def is_descendant(self, child: int, ancestor: int) -> bool:
        """Whether joint ``child`` lies below joint ``ancestor`` in the hierarchy."""
        j = self.parents[child]
        while j >= 0:
            if j == ancestor:
                return True
            j = self.parents[j]
        return False


def fixed_axes_rotation(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """Rotations about fixed axes applied in ``order`` (``"XYZ"``: x first): ``Rz @ Ry @ Rx``.

    Parameters
    ----------
    angles_rad : ndarray, shape (..., 3)
        Angles about x, y and z, radians (indexed by axis, not by order).
    order : str
        A permutation of ``"XYZ"`` (case-insensitive).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    angles = np.asarray(angles_rad, dtype=float)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for letter in order.lower():
        k = AXIS_INDEX[letter]
        out = _ROT[k](angles[..., k]) @ out
    return out


def _check_file(path: Path) -> list[str]:
    """The lines of a text motion file (UTF-8; a leading byte-order mark is dropped)."""
    if not path.is_file():
        raise InputError(str(path), "file", "not found")
    try:
        return path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(str(path), "file", f"not readable: {exc}") from None


def _floats(path: Path, field_name: str, tokens: list[str], count: int | None = None) -> np.ndarray:
    if count is not None and len(tokens) != count:
        raise InputError(str(path), field_name, f"expected {count} numbers, got {len(tokens)}: {' '.join(tokens)!r}")
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise InputError(str(path), field_name, f"expected numbers, got {' '.join(tokens)!r}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(str(path), field_name, f"expected finite numbers, got {' '.join(tokens)!r}")
    return values


# =========================================================================== BVH
BVH_CHANNELS = {f"{a}{kind}": (a.lower(), kind) for a in "XYZ" for kind in ("position", "rotation")}


@dataclass
class BvhJoint:
    """One BVH joint: name, parent index, OFFSET and CHANNELS (canonical names, in file order)."""

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    first_channel: int = 0


@dataclass
class BvhFile:
    """A parsed BVH file: joints in file order, frame time (s) and motion (N frames x channels)."""

    path: Path
    joints: list[BvhJoint]
    frame_time_s: float
    motion: np.ndarray


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their line numbers."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.items = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
        self.pos = 0

    def line(self) -> int:
        return self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise InputError(str(self.path), "HIERARCHY", f"ends early; expected {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, want: str) -> None:
        line = self.line()
        tok = self.next(want)
        if tok.upper() != want.upper():
            raise InputError(str(self.path), f"HIERARCHY line {line}", f"expected {want!r}, got {tok!r}")

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None


def _parse_bvh_joint(tok: _Tokens, name: str, parent: int, joints: list[BvhJoint], n_channels: int) -> int:
    """Parse ``{ OFFSET ... CHANNELS ... children }`` of one joint; returns the channel count so far."""
    tok.expect("{")
    line = tok.line()
    tok.expect("OFFSET")
    offset = _floats(tok.path, f"OFFSET of {name} (line {line})", [tok.next("3 numbers") for _ in range(3)])
    joint = BvhJoint(name, parent, offset, first_channel=n_channels)
    index = len(joints)
    joints.append(joint)
    while True:
        line = tok.line()
        word = tok.next("'}' closing joint " + name)
        key = word.upper()
        if key == "}":
            return n_channels
        if key == "CHANNELS":
            field_name = f"CHANNELS of {name} (line {line})"
            count_tok = tok.next("a channel count")
            if not count_tok.isdigit():
                raise InputError(str(tok.path), field_name, f"expected a channel count, got {count_tok!r}")
            names: list[str] = []
            for _ in range(int(count_tok)):
                ch = tok.peek()
                canonical = next((c for c in BVH_CHANNELS if ch is not None and c.lower() == ch.lower()), None)
                if canonical is None:
                    raise InputError(str(tok.path), field_name,
                                     f"declares {count_tok} channels but channel {len(names) + 1} is {ch!r}; "
                                     f"expected one of {', '.join(BVH_CHANNELS)}")
                tok.next("a channel name")
                names.append(canonical)
            if len(set(names)) != len(names):
                raise InputError(str(tok.path), field_name, f"repeats a channel: {' '.join(names)}")
            joint.channels = names
            n_channels += len(names)
        elif key == "JOINT":
            n_channels = _parse_bvh_joint(tok, tok.next("a joint name"), index, joints, n_channels)
        elif key == "END":
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            _floats(tok.path, f"End Site OFFSET under {name}", [tok.next("3 numbers") for _ in range(3)])
            tok.expect("}")
        else:
            raise InputError(str(tok.path), f"HIERARCHY line {line}",
                             f"unexpected {word!r} in joint {name}; expected CHANNELS, JOINT, End Site or '}}'")


def read_bvh(path: str | Path) -> BvhFile:
    """Parse a BVH file.

    Raises
    ------
    InputError
        Naming the line or field: a malformed hierarchy, a CHANNELS list that does not match its
        count, a MOTION section with fewer or more frames than ``Frames:`` says, a frame line whose
        number of values is not the number of channels declared, a non-positive ``Frame Time``.
    """
    path = Path(path)
    lines = _check_file(path)
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if not lines or lines[0].strip().upper() != "HIERARCHY":
        raise InputError(str(path), "line 1", "expected 'HIERARCHY' (not a BVH file)")
    if motion_at is None:
        raise InputError(str(path), "MOTION", "no MOTION section (truncated file?)")
    tok = _Tokens(path, lines[:motion_at])
    tok.expect("HIERARCHY")
    joints: list[BvhJoint] = []
    n_channels = 0
    while tok.peek() is not None:
        tok.expect("ROOT")
        n_channels = _parse_bvh_joint(tok, tok.next("a root name"), -1, joints, n_channels)
    if not joints:
        raise InputError(str(path), "HIERARCHY", "no ROOT joint")
    frame_time, motion = _read_bvh_motion(path, lines, motion_at, n_channels)
    return BvhFile(path, joints, frame_time, motion)


def _bvh_header_value(path: Path, lines: list[str], i: int, key: str) -> str:
    if i >= len(lines) or not lines[i].strip().lower().startswith(key.lower()):
        raise InputError(str(path), key, f"expected '{key} ...' on line {i + 1} (after MOTION)")
    return lines[i].strip()[len(key):].strip()


def _read_bvh_motion(path: Path, lines: list[str], motion_at: int, n_channels: int) -> tuple[float, np.ndarray]:
    frames_text = _bvh_header_value(path, lines, motion_at + 1, "Frames:")
    time_text = _bvh_header_value(path, lines, motion_at + 2, "Frame Time:")
    if not frames_text.isdigit() or int(frames_text) < 1:
        raise InputError(str(path), "Frames", f"expected a positive whole number, got {frames_text!r}")
    frame_time = float(_floats(path, "Frame Time", [time_text], 1)[0])
    if frame_time <= 0:
        raise InputError(str(path), "Frame Time", f"expected a positive number of seconds, got {time_text!r}")
    n_frames = int(frames_text)
    rows = [(n + 1, line) for n, line in enumerate(lines[motion_at + 3:], start=motion_at + 3) if line.strip()]
    if len(rows) != n_frames:
        raise InputError(str(path), "Frames", f"declares {n_frames} frames, but the MOTION section has "
                         f"{len(rows)} frame lines" + (" (truncated file?)" if len(rows) < n_frames else ""))
    motion = np.empty((n_frames, n_channels))
    for k, (lineno, line) in enumerate(rows):
        parts = line.split()
        if len(parts) != n_channels:
            raise InputError(str(path), f"MOTION line {lineno}", f"{len(parts)} values, expected {n_channels} "
                             "(one per channel declared in the HIERARCHY)")
        motion[k] = _floats(path, f"MOTION line {lineno}", parts)
    return frame_time, motion


def bvh_motion(bvh: BvhFile) -> SkeletonMotion:
    """Forward kinematics of every BVH joint over all frames (file axes and units)."""
    n = len(bvh.motion)
    positions, rotations, rest = [], [], []
    for joint in bvh.joints:
        translation = np.broadcast_to(joint.offset, (n, 3)).copy()
        local = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for k, channel in enumerate(joint.channels):
            axis, kind = BVH_CHANNELS[channel]
            values = bvh.motion[:, joint.first_channel + k]
            if kind == "position":
                translation[:, AXIS_INDEX[axis]] = values
            else:
                local = local @ _ROT[AXIS_INDEX[axis]](np.deg2rad(values))
        if joint.parent < 0:
            positions.append(translation)
            rotations.append(local)
            rest.append(joint.offset.copy())
        else:
            g_parent = rotations[joint.parent]
            positions.append(positions[joint.parent] + np.einsum("nij,nj->ni", g_parent, translation))
            rotations.append(g_parent @ local)
            rest.append(rest[joint.parent] + joint.offset)
    return SkeletonMotion(
        source=str(bvh.path), format="bvh", joint_names=[j.name for j in bvh.joints],
        parents=[j.parent for j in bvh.joints], positions=np.stack(positions, axis=1),
        rotations=np.stack(rotations, axis=1), rest_positions=np.stack(rest),
        frame_s=np.arange(n) * bvh.frame_time_s, rate_hz=1.0 / bvh.frame_time_s,
        unit_candidates=("m", "cm", "mm"))


# =========================================================================== ASF
ROTATION_DOFS = ("rx", "ry", "rz")
ROOT_TOKENS = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass
class AsfBone:
    """One ASF bone: unit direction and length (local units) in the rest pose, axis matrix C, dofs."""

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    dofs: list[str]
    order: str


@dataclass
class AsfSkeleton:
    """A parsed ASF file.

    Attributes
    ----------
    length_multiplier : float
        ``:units length``; local units = file value / multiplier.
    angle_unit : str
        ``"deg"`` or ``"rad"``.
    root_order : list of str
        Root AMC value order, lower case (``tx ty tz rx ry rz``).
    root_position : ndarray, shape (3,)
        Pre-set root position, local units.
    bones : dict
        Name -> :class:`AsfBone`.
    parent : dict
        Bone name -> parent name (``"root"`` for the root's children).
    order : list of str
        Bones, every parent before its children.
    """

    path: Path
    length_multiplier: float
    angle_unit: str
    root_order: list[str]
    root_position: np.ndarray
    bones: dict[str, AsfBone]
    parent: dict[str, str]
    order: list[str]


def _asf_sections(path: Path, lines: list[str]) -> dict[str, list[tuple[int, list[str]]]]:
    """Lines of each ``:keyword`` section (comments removed; commas and parentheses are whitespace)."""
    sections: dict[str, list[tuple[int, list[str]]]] = {}
    current = None
    for n, raw in enumerate(lines, start=1):
        text = re.sub(r"[,()]", " ", raw.split("#", 1)[0])
        parts = text.split()
        if not parts:
            continue
        if parts[0].startswith(":"):
            current = parts[0].lower()
            sections.setdefault(current, []).append((n, parts[1:]))
        elif current is not None:
            sections[current].append((n, parts))
    for needed in (":root", ":bonedata", ":hierarchy"):
        if needed not in sections:
            raise InputError(str(path), needed, "missing section (not an ASF skeleton, or truncated)")
    return sections


def _asf_units(path: Path, rows: list[tuple[int, list[str]]]) -> tuple[float, str]:
    length, angle = 1.0, "deg"
    for _, parts in rows:
        if not parts:
            continue
        key = parts[0].lower()
        if key == "length":
            value = _floats(path, ":units length", parts[1:], 1)[0]
            if value <= 0:
                raise InputError(str(path), ":units length", f"expected a positive multiplier, got {parts[1]!r}")
            length = float(value)
        elif key == "angle":
            angle = parts[1].lower() if len(parts) > 1 else ""
            if angle not in ("deg", "rad"):
                raise InputError(str(path), ":units angle", f"unknown angle unit {angle!r}; expected deg or rad")
        elif key not in ("mass",):
            raise InputError(str(path), f":units {parts[0]}", "unknown unit; expected mass, length or angle")
    return length, angle


def _axis_order(path: Path, field_name: str, token: str) -> str:
    if sorted(token.lower()) != ["x", "y", "z"]:
        raise InputError(str(path), field_name, f"expected a rotation order such as XYZ, got {token!r}")
    return token.upper()


def _asf_root(path: Path, rows: list[tuple[int, list[str]]], angle: float,
              length: float) -> tuple[list[str], np.ndarray]:
    order: list[str] | None = None
    position = np.zeros(3)
    for _, parts in rows:
        if not parts:
            continue
        key = parts[0].lower()
        if key == "order":
            order = [p.lower() for p in parts[1:]]
            if any(p not in ROOT_TOKENS for p in order) or len(set(order)) != len(order):
                raise InputError(str(path), ":root order", f"expected tokens among TX TY TZ RX RY RZ, got "
                                 f"{' '.join(parts[1:])!r}")
        elif key == "position":
            position = _floats(path, ":root position", parts[1:], 3) / length
        elif key == "orientation":
            if np.any(_floats(path, ":root orientation", parts[1:], 3) * angle != 0):
                raise InputError(str(path), ":root orientation", "a non-zero pre-set orientation is not supported "
                                 "(packages disagree on its axes; VICON BodyBuilder writes 0 0 0)")
        elif key == "axis":
            _axis_order(path, ":root axis", parts[1] if len(parts) > 1 else "")
    if order is None:
        raise InputError(str(path), ":root order", "missing (e.g. 'order TX TY TZ RX RY RZ')")
    return order, position


def _asf_bone(path: Path, start: int, rows: list[list[str]], angle: float, length_mult: float) -> AsfBone:
    values: dict[str, list[str]] = {}
    for parts in rows:
        key = parts[0].lower()
        if key in ("id", "name", "direction", "length", "axis", "dof"):
            values[key] = parts[1:]
    where = f"bone at line {start}"
    if not values.get("name"):
        raise InputError(str(path), where, "has no name")
    name = values["name"][0]
    for key in ("direction", "length", "axis"):
        if key not in values:
            raise InputError(str(path), f"bone {name} {key}", "missing")
    direction = _floats(path, f"bone {name} direction", values["direction"], 3)
    norm = float(np.linalg.norm(direction))
    bone_length = float(_floats(path, f"bone {name} length", values["length"], 1)[0])
    if bone_length < 0 or (bone_length > 0 and norm == 0):
        raise InputError(str(path), f"bone {name} length", "expected a length >= 0 along a non-zero direction")
    axis_parts = values["axis"]
    if len(axis_parts) != 4:
        raise InputError(str(path), f"bone {name} axis", f"expected three angles and an order, got {axis_parts}")
    order = _axis_order(path, f"bone {name} axis", axis_parts[3])
    axis_angles = _floats(path, f"bone {name} axis", axis_parts[:3], 3) * angle
    dofs = [d.lower() for d in values.get("dof", [])]
    bad = [d for d in dofs if d not in ROTATION_DOFS]
    if bad:
        raise InputError(str(path), f"bone {name} dof", f"{' '.join(bad)} not supported; expected rx, ry, rz "
                         "(translation and length dofs are not read)")
    return AsfBone(name, direction / norm if norm > 0 else direction, bone_length / length_mult,
                   fixed_axes_rotation(axis_angles, order), dofs, order)


def _asf_bones(path: Path, rows: list[tuple[int, list[str]]], angle: float, length: float) -> dict[str, AsfBone]:
    bones: dict[str, AsfBone] = {}
    block: list[list[str]] | None = None
    start = 0
    for n, parts in rows:
        if not parts:
            continue
        key = parts[0].lower()
        if key == "begin":
            block, start = [], n
        elif key == "end":
            if block is None:
                raise InputError(str(path), f":bonedata line {n}", "'end' without 'begin'")
            bone = _asf_bone(path, start, block, angle, length)
            if bone.name in bones or bone.name.lower() == "root":
                raise InputError(str(path), f"bone {bone.name}", "defined twice (or named root)")
            bones[bone.name] = bone
            block = None
        elif block is not None:
            block.append(parts)
    if block is not None:
        raise InputError(str(path), f"bone at line {start}", "no 'end' (truncated file?)")
    if not bones:
        raise InputError(str(path), ":bonedata", "no bones")
    return bones


def _asf_hierarchy(path: Path, rows: list[tuple[int, list[str]]],
                   bones: dict[str, AsfBone]) -> tuple[dict[str, str], list[str]]:
    parent: dict[str, str] = {}
    for n, parts in rows:
        if not parts or parts[0].lower() in ("begin", "end"):
            continue
        for child in parts[1:]:
            if child not in bones:
                raise InputError(str(path), f":hierarchy line {n}", f"unknown bone {child!r}")
            if child in parent:
                raise InputError(str(path), f":hierarchy line {n}", f"bone {child!r} has two parents")
            if parts[0] != "root" and parts[0] not in bones:
                raise InputError(str(path), f":hierarchy line {n}", f"unknown bone {parts[0]!r}")
            parent[child] = parts[0]
    order: list[str] = []
    frontier = ["root"]
    while frontier:
        children = [b for b in parent if parent[b] in frontier]
        order.extend(children)
        frontier = children
    return parent, order


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an Acclaim skeleton file (see the module docstring for the conventions).

    Raises
    ------
    InputError
        Naming the section or bone: missing sections, an unknown ``:units`` angle, a non-positive
        length multiplier, a bone without direction/length/axis, translation dofs, an unknown bone
        in ``:hierarchy``.
    """
    path = Path(path)
    sections = _asf_sections(path, _check_file(path))
    length, angle_unit = _asf_units(path, sections.get(":units", []))
    angle = np.pi / 180.0 if angle_unit == "deg" else 1.0
    root_order, root_position = _asf_root(path, sections[":root"], angle, length)
    bones = _asf_bones(path, sections[":bonedata"], angle, length)
    parent, order = _asf_hierarchy(path, sections[":hierarchy"], bones)
    return AsfSkeleton(path, length, angle_unit, root_order, root_position, bones, parent, order)


# =========================================================================== AMC
@dataclass
class AmcMotion:
    """A parsed AMC file: frame numbers and each bone's values (angles in radians, lengths local)."""

    path: Path
    frames: np.ndarray
    values: dict[str, np.ndarray]


def _amc_angle_scale(path: Path, lines: list[str], asf: AsfSkeleton) -> float:
    unit = asf.angle_unit
    for line in lines:
        key = line.strip().upper()
        if key in (":DEGREES", ":RADIANS"):
            unit = "deg" if key == ":DEGREES" else "rad"
        elif key and not key.startswith((":", "#")):
            break
    return np.pi / 180.0 if unit == "deg" else 1.0


def read_amc(path: str | Path, asf: AsfSkeleton) -> AmcMotion:
    """Parse an AMC file against its skeleton.

    Raises
    ------
    InputError
        Naming the line or frame: a bone not in the skeleton, a wrong number of values for a bone's
        dofs, a frame lacking a bone that has dofs (e.g. a truncated last frame), frame numbers
        that do not increase, no frames.
    """
    path = Path(path)
    lines = _check_file(path)
    angle = _amc_angle_scale(path, lines, asf)
    expected = {name: len(b.dofs) for name, b in asf.bones.items() if b.dofs}
    expected["root"] = len(asf.root_order)
    frames: list[int] = []
    rows: list[dict[str, np.ndarray]] = []
    for n, line in enumerate(lines, start=1):
        parts = line.split()
        if not parts or parts[0].startswith((":", "#")):
            continue
        if len(parts) == 1 and parts[0].lstrip("-").isdigit():
            _close_amc_frame(path, frames, rows, expected)
            frames.append(int(parts[0]))
            rows.append({})
            continue
        name = parts[0]
        if not frames:
            raise InputError(str(path), f"line {n}", f"bone values before the first frame number: {line.strip()!r}")
        if name not in expected:
            known = name in asf.bones
            raise InputError(str(path), f"line {n}", f"bone {name!r} " + (
                "has no dof in the ASF" if known else "is not in the ASF skeleton"))
        if len(parts) - 1 != expected[name]:
            raise InputError(str(path), f"line {n}", f"bone {name}: {len(parts) - 1} values, expected "
                             f"{expected[name]} (its dofs in the ASF)")
        rows[-1][name] = _floats(path, f"line {n}", parts[1:])
    _close_amc_frame(path, frames, rows, expected)
    if not frames:
        raise InputError(str(path), "frames", "no frames")
    if np.any(np.diff(frames) <= 0):
        bad = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
        raise InputError(str(path), f"frame {frames[bad]}", "frame numbers must increase")
    values = {name: np.stack([r[name] for r in rows]) for name in expected}
    root = values["root"].copy()
    for k, token in enumerate(asf.root_order):
        root[:, k] = root[:, k] * angle if token.startswith("r") else root[:, k] / asf.length_multiplier
    values = {name: (v * angle if name != "root" else root) for name, v in values.items()}
    return AmcMotion(path, np.asarray(frames), values)


def _close_amc_frame(path: Path, frames: list[int], rows: list[dict[str, np.ndarray]],
                     expected: dict[str, int]) -> None:
    if rows:
        missing = [b for b in expected if b not in rows[-1]]
        if missing:
            raise InputError(str(path), f"frame {frames[-1]}", f"lacks bone(s) {', '.join(missing)} "
                             "(truncated file?)")


def asf_motion(asf: AsfSkeleton, amc: AmcMotion, rate_hz: float) -> SkeletonMotion:
    """Forward kinematics of the root and every bone start over all AMC frames.

    Parameters
    ----------
    rate_hz : float
        Frame rate, Hz (AMC files do not state it); frame k is at ``(frame_k - frame_0) / rate_hz``.
    """
    n = len(amc.frames)
    root = amc.values["root"]
    angles = np.zeros((n, 3))
    translation = np.broadcast_to(asf.root_position, (n, 3)).copy()
    rot_order = ""
    for k, token in enumerate(asf.root_order):
        if token.startswith("r"):
            angles[:, AXIS_INDEX[token[1]]] = root[:, k]
            rot_order += token[1]
        else:
            translation[:, AXIS_INDEX[token[1]]] += root[:, k]
    rot_order += "".join(a for a in "xyz" if a not in rot_order)
    names = ["root"] + asf.order
    index = {name: i for i, name in enumerate(names)}
    rotations = {"root": fixed_axes_rotation(angles, rot_order)}
    ends = {"root": translation}
    rest_ends = {"root": np.zeros(3)}
    starts, rest_starts = {"root": translation}, {"root": np.zeros(3)}
    for name in asf.order:
        bone, parent = asf.bones[name], asf.parent[name]
        dof_angles = np.zeros((n, 3))
        for k, dof in enumerate(bone.dofs):
            dof_angles[:, AXIS_INDEX[dof[1]]] = amc.values[name][:, k]
        m = fixed_axes_rotation(dof_angles, bone.order)
        rotations[name] = rotations[parent] @ bone.axis @ m @ bone.axis.T
        starts[name], rest_starts[name] = ends[parent], rest_ends[parent]
        ends[name] = starts[name] + bone.length * np.einsum("nij,j->ni", rotations[name], bone.direction)
        rest_ends[name] = rest_starts[name] + bone.length * bone.direction
    frame_s = (amc.frames - amc.frames[0]) / rate_hz
    return SkeletonMotion(
        source=str(amc.path), format="asf/amc", joint_names=names,
        parents=[-1] + [index[asf.parent[b]] for b in asf.order],
        positions=np.stack([starts[b] for b in names], axis=1),
        rotations=np.stack([rotations[b] for b in names], axis=1),
        rest_positions=np.stack([rest_starts[b] for b in names]),
        frame_s=frame_s, rate_hz=rate_hz, unit_candidates=("inch", "m", "mm"))
