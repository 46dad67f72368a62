"""BVH motion files (Blender, MotionBuilder, Maya, bvhio): the fitted skeleton as an animated
hierarchy.

Conventions: **Y up, metres**, as animation tools expect: BVH ``(x, y, z)`` = world ``(x, z, -y)``
(a rotation of the world frame about +X; the rest pose faces BVH -Z). ``Frame Time`` = 1 / frame
rate. Every joint has the channels ``Zrotation Yrotation Xrotation`` (intrinsic, so
``R = Rz @ Ry @ Rx``, degrees); the root also ``Xposition Yposition Zposition`` first, its OFFSET is
zero (readers that add the offset and readers that replace it agree).

Hierarchy (the joint names of :data:`mvpose.skeleton.JOINTS`; OFFSETs are the bone vectors of the
rest pose, lengths measured from the fitted joints)::

    pelvis                       root: position, and the torso's rotation
      left_hip > left_knee > left_ankle (End Site: the foot, forward)
      right_hip > right_knee > right_ankle (End Site)
      neck > head (End Site)     the neck's rotation turns the head
      left_clavicle > left_shoulder > left_elbow > left_hand (End Site)
      right_clavicle > right_shoulder > right_elbow > right_hand (End Site)

``left_clavicle`` / ``right_clavicle`` sit at the neck (their OFFSET from the pelvis is the torso's)
and turn the clavicles: the model's neck carries three independently turning bones (head and two
clavicles), and a BVH joint has one rotation, so each gets its own joint; rotating ``neck`` in an
editor moves the head only. A joint's rotation turns the bone that leaves it (``left_hip`` turns
the thigh, ``left_knee`` the shin); the end joints (ankles, hands, head) carry zero rotations.

Rotations are derived from the joint positions, which the 29 fitted parameters produced, so a
file from a run and one from its recording are the same: the torso's by a least-squares fit of
its three rigid vectors (hips, neck), every other bone's as the smallest turn from its parent's
frame onto its direction, except that a thigh or upper arm is twisted about itself so that its x
axis is the knee's or elbow's hinge (the model's 1-DOF knee and elbow bend about that axis), so a
knee or elbow rotation is a pure ``Xrotation``. With bone lengths that do not change between
frames, the joints' world positions reproduce the fit exactly (to the 6 decimals written);
:func:`bvh_text` reports the largest difference. A frame that was not fitted repeats the nearest
fitted frame (BVH has no gaps).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import MvposeError
from ..io.atomic import write_text
from ..skeleton import BONE_INDEX, BONES, JOINT_INDEX, JOINTS, Skeleton, skeleton_from_joints
from .motion import Motion

#: world (x, y, z) -> BVH (x, z, -y); rows are the BVH axes
WORLD_TO_BVH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class BvhJoint:
    """name; parent joint; the model bone whose rest vector is the OFFSET from the parent (None
    for the root); the bone this joint's rotation turns (None: rigid with the parent); the world
    joint whose position this joint has; the End Site (body frame, as a fraction of a bone's
    length) when it ends a chain."""

    name: str
    parent: str | None
    offset_bone: str | None
    turns: str | None
    at: str
    end_site: tuple[str, tuple[float, float, float]] | None = None


#: End Sites, body frame, in lengths of a bone: the foot forward (body +Y), 0.4 shin lengths; the
#: hand on along the forearm; a little above the crown
_FOOT = (0.0, 0.4, 0.0)
_HAND = (0.0, 0.0, -0.35)
_CROWN = ("head", (0.0, 0.0, 0.15))


def _side(s: str) -> tuple[tuple[BvhJoint, ...], tuple[BvhJoint, ...]]:
    """The leg and the arm chains of side ``s`` ("left" or "right")."""
    foot = (f"{s}_shin", _FOOT)
    hand = (f"{s}_forearm", _HAND)
    return (
        BvhJoint(f"{s}_hip", "pelvis", f"{s}_hip", f"{s}_thigh", f"{s}_hip"),
        BvhJoint(f"{s}_knee", f"{s}_hip", f"{s}_thigh", f"{s}_shin", f"{s}_knee"),
        BvhJoint(f"{s}_ankle", f"{s}_knee", f"{s}_shin", None, f"{s}_ankle", foot),
    ), (
        BvhJoint(f"{s}_clavicle", "pelvis", "torso", f"{s}_clavicle", "neck"),
        BvhJoint(f"{s}_shoulder", f"{s}_clavicle", f"{s}_clavicle", f"{s}_upper_arm", f"{s}_shoulder"),
        BvhJoint(f"{s}_elbow", f"{s}_shoulder", f"{s}_upper_arm", f"{s}_forearm", f"{s}_elbow"),
        BvhJoint(f"{s}_hand", f"{s}_elbow", f"{s}_forearm", None, f"{s}_hand", hand),
    )


_LL, _LA = _side("left")
_RL, _RA = _side("right")
#: The BVH joints, parents before children, in the file's order.
HIERARCHY: tuple[BvhJoint, ...] = (
    (BvhJoint("pelvis", None, None, "torso", "pelvis"),)
    + _LL + _RL
    + (BvhJoint("neck", "pelvis", "torso", "head", "neck"), BvhJoint("head", "neck", "head", None, "head", _CROWN))
    + _LA + _RA
)
_BY_NAME = {j.name: j for j in HIERARCHY}
#: limb bones whose frame is twisted onto the hinge of the next bone
_HINGE = {"left_thigh": "left_shin", "right_thigh": "right_shin",
          "left_upper_arm": "left_forearm", "right_upper_arm": "right_forearm"}
_HINGE_MIN_SIN = np.sin(np.radians(1.0))  # straighter than this: no hinge to read, smallest turn


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def _smallest_turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation matrix of the smallest turn taking unit vector ``a`` onto unit vector ``b``."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = np.linalg.norm(v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to a
        axis = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        return Rotation.from_rotvec(np.pi * axis).as_matrix()
    return Rotation.from_rotvec(v / s * np.arctan2(s, c)).as_matrix()


def _kabsch(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum |R a_i - b_i|^2 (rows of A, B)."""
    H = A.T @ B
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def skeleton_of(joints: np.ndarray) -> Skeleton:
    """Bone lengths (and the hips' drop) measured from fitted joints (T, 15, 3): the median over
    frames, so that a skeleton refined early in a run (the height grows) takes its final size."""
    J = np.asarray(joints, float).reshape(-1, len(JOINTS), 3)
    J = J[np.all(np.isfinite(J), axis=(1, 2))]
    if len(J) == 0:
        raise MvposeError("no fitted frame to measure the skeleton from")
    return skeleton_from_joints(J, average=np.median)


def bone_frames(joints: np.ndarray, skeleton: Skeleton) -> dict[str, np.ndarray]:
    """World rotation (3x3, world frame) of every bone of one frame's joints (15, 3)."""
    J = np.asarray(joints, float)
    p = lambda n: J[JOINT_INDEX[n]]  # noqa: E731
    rest = np.array([skeleton.offset(BONES[BONE_INDEX[b]]) for b in ("left_hip", "right_hip", "torso")])
    seen = np.array([p("left_hip") - p("pelvis"), p("right_hip") - p("pelvis"), p("neck") - p("pelvis")])
    frames = {"torso": _kabsch(rest, seen)}
    for b in BONES:
        if b.parent_bone is None:
            continue
        Wp = frames[b.parent_bone]
        if not b.axes:  # rigid with its parent (the hips)
            frames[b.name] = Wp
            continue
        r = _unit(np.asarray(b.rest))
        u_world = _unit(p(b.child) - p(b.parent))
        W = Wp @ _smallest_turn(r, Wp.T @ u_world)
        nxt = _HINGE.get(b.name)
        if nxt is not None:
            nb = BONES[BONE_INDEX[nxt]]
            v_world = _unit(p(nb.child) - p(nb.parent))
            axis = np.cross(u_world, v_world)
            if np.linalg.norm(axis) > _HINGE_MIN_SIN:  # the bend's hinge is the bone frame's x axis
                ex = _unit(axis)
                if np.dot(ex, W[:, 0]) < 0:
                    ex = -ex
                ez = -u_world  # the rest direction of thighs and upper arms is body -Z
                W = np.column_stack([ex, np.cross(ez, ex), ez])
        frames[b.name] = W
    return frames


def _joint_frames(frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for j in HIERARCHY:
        out[j.name] = frames[j.turns] if j.turns is not None else out[j.parent]
    return out


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """What a BVH file holds: offsets (BVH axes, metres) per joint, root positions (T, 3) and
    local rotations (T, joints, 3) as Z, Y, X degrees, the frame time."""

    offsets: dict[str, np.ndarray]
    end_sites: dict[str, np.ndarray]
    root_positions: np.ndarray
    rotations_zyx: np.ndarray
    frame_time: float
    filled_frames: int = 0


def bvh_motion(motion: Motion, skeleton: Skeleton | None = None) -> BvhMotion:
    """The BVH channels of the joints of ``motion`` (see the module docstring)."""
    m = motion.regular()
    ok = m.valid()
    if not ok.any():
        raise MvposeError("no fitted frames to write")
    sk = skeleton if skeleton is not None else skeleton_of(m.joints[ok])
    # a frame that was not fitted repeats the nearest fitted one
    idx = np.flatnonzero(ok)
    nearest = idx[np.abs(np.arange(len(m))[:, None] - idx[None, :]).argmin(axis=1)]
    J = m.joints[nearest]
    C = WORLD_TO_BVH
    offsets = {}
    for j in HIERARCHY:
        offsets[j.name] = np.zeros(3) if j.offset_bone is None else C @ sk.offset(BONES[BONE_INDEX[j.offset_bone]])
    end_sites = {}
    for j in HIERARCHY:
        if j.end_site is not None:
            bone, frac = j.end_site
            end_sites[j.name] = C @ (np.asarray(frac) * sk.lengths[bone])
    T, n = len(m), len(HIERARCHY)
    rot = np.zeros((T, n, 3))
    for t in range(T):
        W = _joint_frames(bone_frames(J[t], sk))
        for k, j in enumerate(HIERARCHY):
            local = W[j.name] if j.parent is None else W[j.parent].T @ W[j.name]
            rot[t, k] = Rotation.from_matrix(C @ local @ C.T).as_euler("ZYX", degrees=True)
    rot = np.unwrap(rot, period=360.0, axis=0)  # adding 360 to one Euler angle is the same rotation
    roots = J[:, JOINT_INDEX["pelvis"]] @ C.T
    return BvhMotion(offsets, end_sites, roots, rot, 1.0 / m.rate, int((~ok).sum()))


def bvh_positions(b: BvhMotion) -> dict[str, np.ndarray]:
    """World positions (T, 3), BVH axes, of every joint of a :class:`BvhMotion` (the forward
    kinematics a BVH reader does)."""
    T = b.root_positions.shape[0]
    R = Rotation.from_euler("ZYX", b.rotations_zyx.reshape(-1, 3), degrees=True).as_matrix().reshape(T, -1, 3, 3)
    pos, W = {}, {}
    for k, j in enumerate(HIERARCHY):
        if j.parent is None:
            pos[j.name] = b.root_positions
            W[j.name] = R[:, k]
        else:
            pos[j.name] = pos[j.parent] + np.einsum("tij,j->ti", W[j.parent], b.offsets[j.name])
            W[j.name] = W[j.parent] @ R[:, k]
    return pos


def _f(x: float) -> str:
    s = f"{x:.6f}"
    return "0.000000" if s == "-0.000000" else s


def bvh_text(motion: Motion, skeleton: Skeleton | None = None) -> tuple[str, float]:
    """The BVH file text of ``motion`` and the largest distance (metres) between a joint's
    position in it and the fitted joint, over frames that were fitted."""
    b = bvh_motion(motion, skeleton)
    lines = ["HIERARCHY"]
    children: dict[str | None, list[BvhJoint]] = {}
    for j in HIERARCHY:
        children.setdefault(j.parent, []).append(j)

    def write(j: BvhJoint, depth: int):
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if j.parent is None else 'JOINT'} {j.name}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {' '.join(_f(v) for v in b.offsets[j.name])}")
        ch = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if j.parent is None \
            else "CHANNELS 3 Zrotation Yrotation Xrotation"
        lines.append(f"{ind}  {ch}")
        for c in children.get(j.name, []):
            write(c, depth + 1)
        if j.name in b.end_sites:
            lines.extend([f"{ind}  End Site", f"{ind}  {{",
                          f"{ind}    OFFSET {' '.join(_f(v) for v in b.end_sites[j.name])}", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    write(HIERARCHY[0], 0)
    T = b.root_positions.shape[0]
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {b.frame_time:.8f}"]
    for t in range(T):
        vals = list(b.root_positions[t]) + list(b.rotations_zyx[t].ravel())
        lines.append(" ".join(_f(v) for v in vals))
    # what a reader will see, against the fit (positions as written, 6 decimals)
    m = motion.regular()
    ok = m.valid()
    written = BvhMotion(b.offsets, b.end_sites, np.round(b.root_positions, 6), np.round(b.rotations_zyx, 6), b.frame_time)
    pos = bvh_positions(written)
    err = 0.0
    for name in JOINTS:
        fitted = m.joints[ok, JOINT_INDEX[name]] @ WORLD_TO_BVH.T
        err = max(err, float(np.max(np.linalg.norm(pos[name][ok] - fitted, axis=1)))) if ok.any() else err
    return "\n".join(lines) + "\n", err


def write_bvh(path: str | os.PathLike, motion: Motion, skeleton: Skeleton | None = None) -> float:
    """Write the BVH of ``motion`` to ``path`` atomically; returns :func:`bvh_text`'s largest
    position difference (metres)."""
    if len(motion.regular()) == 0 or not motion.valid().any():
        raise MvposeError(f"{path}: no fitted frames to write")
    text, err = bvh_text(motion, skeleton)
    write_text(path, text)
    return err
