"""The body model of the paper's Table 1: 15 joints, 14 bones, 29 parameters.

World frame: right-handed, metres, **Z up**, floor at z = 0. In the rest pose (all rotations
zero) the person stands upright facing **+Y**, with their right hand side towards **+X** (so the
person's left is -X). Arms hang down, legs are straight.

Parameters (Table 1 order), named ``bone.axis`` (:data:`PARAMS`, :data:`PARAM_INDEX`) and
derived from :data:`BONES` in that order::

    torso.tx, torso.ty, torso.tz      world position of the pelvis, P1
    torso.rx, torso.ry, torso.rz
    left_thigh.rx, .ry, .rz
    left_shin.rx                      knee flexion
    right_thigh.rx, .ry, .rz
    right_shin.rx
    head.rx, .ry, .rz
    left_clavicle.ry, .rz
    left_upper_arm.rx, .ry, .rz
    left_forearm.rx                   elbow flexion
    right_clavicle.ry, .rz
    right_upper_arm.rx, .ry, .rz
    right_forearm.rx

Code outside this module indexes a pose vector by these names only (:func:`param_index`,
:data:`TRANSLATION`, :data:`TORSO_ROTATION`, :func:`stage_params`), and the joints by
:data:`JOINT_INDEX`; the left / right mirror of a parameter is :data:`MIRROR` (the y and z
rotations change sign, :data:`MIRROR_SIGN`).

Rotations are Euler angles (radians) about the axes of the parent bone's frame, which for the
torso is the world frame: ``R_local = Rz(rz) @ Ry(ry) @ Rx(rx)``, and a bone's world rotation is
its parent's world rotation times its local rotation. A 1-DOF shin or forearm therefore bends
about the lateral axis of its thigh or upper arm, whatever way the person faces. The hips are
rigid with the torso.

:data:`CHAINS` names the four two-bone limbs; :func:`two_bone_ik` and :func:`planted_params`
place a limb's end by inverse kinematics (the torso stage's planted arms,
:class:`mvpose.fit.objective.ObjectiveConfig`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

#: The 15 joints, in the paper's order P1..P15.
JOINTS: tuple[str, ...] = (
    "pelvis",  # P1 root
    "left_hip",  # P2
    "left_knee",  # P3
    "left_ankle",  # P4
    "right_hip",  # P5
    "right_knee",  # P6
    "right_ankle",  # P7
    "neck",  # P8 lower neck
    "head",  # P9
    "left_shoulder",  # P10
    "left_elbow",  # P11
    "left_hand",  # P12
    "right_shoulder",  # P13
    "right_elbow",  # P14
    "right_hand",  # P15
)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINTS)}
N_JOINTS = len(JOINTS)

_LEFT = np.array([-1.0, 0.0, 0.0])
_UP = np.array([0.0, 0.0, 1.0])
_DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Bone:
    """One rigid bone from ``parent`` joint to ``child`` joint.

    ``axes`` are the rotation axes it owns ("x", "y", "z"; the torso also owns the translation),
    ``params`` the indices of those parameters in the 29-vector, ``rest`` the unit direction in
    the rest pose (body frame), ``parent_bone`` the bone whose frame it rotates in.
    """

    name: str
    parent: str
    child: str
    axes: tuple[str, ...]
    params: tuple[int, ...]
    rest: tuple[float, float, float]
    parent_bone: str | None


#: The root bone's translation (the pelvis's world position), the first entries of the pose vector.
TRANSLATION_NAMES: tuple[str, ...] = ("torso.tx", "torso.ty", "torso.tz")

def other_side(name: str) -> str:
    """``left_x`` <-> ``right_x`` (a joint, bone, stage or parameter name); a name of neither
    side as it is."""
    return name.replace("left_", "right_") if name.startswith("left_") else name.replace("right_", "left_")


def _mirror_bones(rows):
    """The right side's bones from the left side's: names exchanged, the rest direction
    mirrored through the sagittal plane (x negated)."""
    flip = lambda v: (-v[0] if v[0] else 0.0, v[1], v[2])  # noqa: E731 (no -0.0)
    return tuple((other_side(n), other_side(a), other_side(c), axes, flip(rest), parent and other_side(parent))
                 for n, a, c, axes, rest, parent in rows)


#: The bones of Table 1, parents before children: (name, parent joint, child joint, rotation
#: axes, rest direction, parent bone); the right limbs mirror the left ones. Their parameters
#: follow in this order.
_LEFT_LEG = (("left_hip", "pelvis", "left_hip", "", _LEFT, "torso"),
             ("left_thigh", "left_hip", "left_knee", "xyz", _DOWN, "torso"),
             ("left_shin", "left_knee", "left_ankle", "x", _DOWN, "left_thigh"))
_LEFT_ARM = (("left_clavicle", "neck", "left_shoulder", "yz", _LEFT, "torso"),
             ("left_upper_arm", "left_shoulder", "left_elbow", "xyz", _DOWN, "left_clavicle"),
             ("left_forearm", "left_elbow", "left_hand", "x", _DOWN, "left_upper_arm"))
_BONE_TABLE = (("torso", "pelvis", "neck", "xyz", _UP, None), *_LEFT_LEG, *_mirror_bones(_LEFT_LEG),
               ("head", "neck", "head", "xyz", _UP, "torso"), *_LEFT_ARM, *_mirror_bones(_LEFT_ARM))


def _layout():
    names = list(TRANSLATION_NAMES)
    bones = []
    for name, parent, child, axes, rest, parent_bone in _BONE_TABLE:
        first = len(names)
        names.extend(f"{name}.r{a}" for a in axes)
        bones.append(Bone(name, parent, child, tuple(axes), tuple(range(first, len(names))),
                          tuple(float(v) for v in rest), parent_bone))
    return tuple(names), tuple(bones)


#: PARAMS: the names of the pose vector's entries, in order; BONES: the bones, each with the
#: indices of its own parameters.
PARAMS, BONES = _layout()
PARAM_INDEX: dict[str, int] = {n: i for i, n in enumerate(PARAMS)}
N_PARAMS = len(PARAMS)
BONE_INDEX: dict[str, int] = {b.name: i for i, b in enumerate(BONES)}
BONE_NAMES: tuple[str, ...] = tuple(b.name for b in BONES)
#: (parent joint index, child joint index) per bone: the keypoint connections of the skeleton.
BONE_JOINT_PAIRS: tuple[tuple[int, int], ...] = tuple((JOINT_INDEX[b.parent], JOINT_INDEX[b.child]) for b in BONES)
TRANSLATION_PARAMS: tuple[int, ...] = tuple(PARAM_INDEX[n] for n in TRANSLATION_NAMES)
#: Slices of the pose vector: the pelvis's position and the torso's rotation (rx, ry, rz).
TRANSLATION = slice(TRANSLATION_PARAMS[0], TRANSLATION_PARAMS[-1] + 1)
TORSO_ROTATION = slice(PARAM_INDEX["torso.rx"], PARAM_INDEX["torso.rz"] + 1)
#: The pose vector's angles: every entry but the pelvis's position.
ANGLE_PARAMS: tuple[int, ...] = tuple(k for k in range(N_PARAMS) if k not in TRANSLATION_PARAMS)
#: The torso's yaw (its turn about the world's vertical).
YAW = PARAM_INDEX["torso.rz"]


def param_index(names) -> tuple[int, ...]:
    """Indices into the pose vector of parameters named ``bone.axis`` (:data:`PARAMS`)."""
    return tuple(PARAM_INDEX[n] for n in names)


def by_name(values: dict[str, float]) -> dict[int, float]:
    """A table keyed by parameter name, keyed by index into the pose vector (order kept)."""
    return {PARAM_INDEX[n]: v for n, v in values.items()}


#: The left / right mirror of every parameter (itself for the torso and head) and the sign its
#: value takes in the mirror image: the y and z rotations change sign (the person's mirror
#: through their sagittal plane), the x rotations (flexion) and the translation do not.
MIRROR: tuple[int, ...] = tuple(PARAM_INDEX[other_side(n)] for n in PARAMS)
MIRROR_SIGN: tuple[float, ...] = tuple(-1.0 if n.endswith((".ry", ".rz")) and n.startswith(("left_", "right_")) else 1.0
                                       for n in PARAMS)

#: The six stages of the hierarchical search (Fig. 7), in the paper's order: bones fitted
#: together and the parameters each stage owns.
STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("torso", ("torso",)),
    ("head", ("head",)),
    ("left_arm", ("left_clavicle", "left_upper_arm", "left_forearm")),
    ("right_arm", ("right_clavicle", "right_upper_arm", "right_forearm")),
    ("left_leg", ("left_thigh", "left_shin")),
    ("right_leg", ("right_thigh", "right_shin")),
)


def stage_bones(stage: str) -> tuple[str, ...]:
    """The bones a stage of the hierarchical search fits."""
    return dict(STAGES)[stage]


def stage_params(stage: str) -> tuple[int, ...]:
    """Indices into the 29-vector that a stage of the hierarchical search optimises."""
    bones = dict(STAGES)[stage]
    idx: list[int] = list(TRANSLATION_PARAMS) if "torso" in bones else []
    for b in bones:
        idx.extend(BONES[BONE_INDEX[b]].params)
    return tuple(sorted(idx))


#: Bone lengths of the default skeleton as fractions of body height (after Drillis and
#: Contini's segment proportions; hip and clavicle offsets are half widths).
DEFAULT_PROPORTIONS: dict[str, float] = {
    "torso": 0.288,
    "left_hip": 0.055,
    "right_hip": 0.055,
    "left_thigh": 0.245,
    "right_thigh": 0.245,
    "left_shin": 0.246,
    "right_shin": 0.246,
    "head": 0.130,
    "left_clavicle": 0.100,
    "right_clavicle": 0.100,
    "left_upper_arm": 0.172,
    "right_upper_arm": 0.172,
    "left_forearm": 0.180,
    "right_forearm": 0.180,
}
#: Rest offsets that are not along the bone's rest direction alone: the hip joints sit lower
#: than the pelvis (fraction of height, along -Z).
HIP_DROP = 0.045


@dataclass(frozen=True)
class Skeleton:
    """Bone lengths (metres) of one person, plus the hip drop below the pelvis."""

    lengths: dict[str, float]
    hip_drop: float = 0.0
    height: float = float("nan")

    @staticmethod
    def default(height: float = 1.75) -> "Skeleton":
        """The default skeleton scaled to a standing height in metres."""
        if not np.isfinite(height) or not 0.5 < height < 2.8:
            raise ValueError(f"implausible body height {height!r} m")
        return Skeleton({k: v * height for k, v in DEFAULT_PROPORTIONS.items()}, HIP_DROP * height, height)

    def with_lengths(self, lengths: "dict[str, float] | None") -> "Skeleton":
        """This skeleton with the bones named in ``lengths`` (metres) that long, the rest as
        they are (the subject's own limbs on the crown's torso: ``mvpose run --skeleton-from``)."""
        if not lengths:
            return self
        unknown = sorted(set(lengths) - set(self.lengths))
        if unknown:
            raise KeyError(f"no bone named {', '.join(unknown)}")
        return Skeleton({**self.lengths, **{k: float(v) for k, v in lengths.items()}}, self.hip_drop, self.height)

    def offset(self, bone: Bone) -> np.ndarray:
        """Rest-pose vector from the bone's parent joint to its child joint (body frame)."""
        v = np.asarray(bone.rest) * self.lengths[bone.name]
        if bone.name in ("left_hip", "right_hip"):
            v = v + _DOWN * self.hip_drop
        return v


def rotation_xyz(rx, ry, rz) -> np.ndarray:
    """``Rz(rz) @ Ry(ry) @ Rx(rx)``: rotations about fixed x, then y, then z (radians).

    Three scalars give a (3, 3) matrix; three arrays of one shape (B,) give (B, 3, 3) (the same
    arithmetic, element by element)."""
    if np.ndim(rx) == 0:
        # scalars: plain float arithmetic, a flat tuple reshaped (the objective's inner loop)
        cx, sx = math.cos(rx), math.sin(rx)
        cy, sy = math.cos(ry), math.sin(ry)
        cz, sz = math.cos(rz), math.sin(rz)
        return np.array((cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
                         sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
                         -sy, cy * sx, cy * cx)).reshape(3, 3)
    cx, sx = np.cos(rx), np.sin(rx)
    cy, sy = np.cos(ry), np.sin(ry)
    cz, sz = np.cos(rz), np.sin(rz)
    R = np.empty(np.shape(rx) + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_xyz`: (rx, ry, rz) with ry in [-pi/2, pi/2]."""
    ry = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    if abs(R[2, 0]) < 1 - 1e-9:
        rx = np.arctan2(R[2, 1], R[2, 2])
        rz = np.arctan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in rz
        rx = 0.0
        rz = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([rx, ry, rz])


_AXIS = {"x": 0, "y": 1, "z": 2}


class KinematicPlan:
    """Forward kinematics over some bones (parents before children), set up once: per bone its
    joints, parent bone, rest offset and the pose-vector entries of its rotation axes.

    :meth:`apply` places those bones' joints and frames from a pose, in place, starting from
    joints and frames that already hold every other bone's (a stage of the search recomputes
    only the bones it moves). :func:`forward_kinematics_with_frames` is the plan over all bones.
    """

    def __init__(self, bones, skeleton: Skeleton):
        names = set(bones)
        self.steps = [(b.name, JOINT_INDEX[b.parent], JOINT_INDEX[b.child], b.parent_bone, skeleton.offset(b),
                       tuple((_AXIS[a], i) for a, i in zip(b.axes, b.params)))
                      for b in BONES if b.name in names]

    def apply(self, p: np.ndarray, joints: np.ndarray, frames: dict[str, np.ndarray]) -> None:
        """Place the plan's bones for the pose ``p`` into ``joints`` (15, 3) and ``frames``."""
        for name, ja, jb, parent, off, axes in self.steps:
            if axes:
                a = [0.0, 0.0, 0.0]
                for k, i in axes:
                    a[k] = p[i]
                R = rotation_xyz(a[0], a[1], a[2])
                if parent is not None:
                    R = frames[parent] @ R
            else:
                R = frames[parent] if parent is not None else np.eye(3)
            frames[name] = R
            joints[jb] = joints[ja] + R @ off


def forward_kinematics_with_frames(params: np.ndarray, skeleton: Skeleton) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Joint positions (15, 3) and each bone's world rotation (3x3) for a 29-vector."""
    p = np.asarray(params, float)
    if p.shape != (N_PARAMS,):
        raise ValueError(f"expected {N_PARAMS} parameters, got shape {p.shape}")
    joints = np.zeros((N_JOINTS, 3))
    joints[JOINT_INDEX["pelvis"]] = p[TRANSLATION]
    frames: dict[str, np.ndarray] = {}
    _full_plan(skeleton).apply(p, joints, frames)
    return joints, frames


_PLANS: dict[int, tuple["Skeleton", KinematicPlan]] = {}


def _full_plan(skeleton: Skeleton) -> KinematicPlan:
    """The plan over all bones of ``skeleton``, set up once per skeleton (the fit asks for it
    at every stage of every start); an entry keeps its skeleton, so its ``id`` is not reused."""
    e = _PLANS.get(id(skeleton))
    if e is None or e[0] is not skeleton:
        if len(_PLANS) > 16:
            _PLANS.clear()
        e = _PLANS[id(skeleton)] = (skeleton, KinematicPlan(BONE_NAMES, skeleton))
    return e[1]


def bones_with_ancestors(bones) -> set[str]:
    """The bones and all their ancestors (what forward kinematics must compute to place them)."""
    need: set[str] = set()
    for name in bones:
        while name is not None and name not in need:
            need.add(name)
            name = BONES[BONE_INDEX[name]].parent_bone
    return need


def forward_kinematics_batch(params: np.ndarray, skeleton: Skeleton, bones=None) -> np.ndarray:
    """:func:`forward_kinematics` for a batch of poses: (B, 29) -> (B, 15, 3).

    With ``bones``, only those bones and their ancestors are computed (other joints stay 0).
    """
    P = np.asarray(params, float)
    B = P.shape[0]
    need = bones_with_ancestors(bones) if bones is not None else None
    joints = np.zeros((B, N_JOINTS, 3))
    joints[:, JOINT_INDEX["pelvis"]] = P[:, TRANSLATION]
    frames: dict[str, np.ndarray] = {}
    zero = np.zeros(B)
    for b in BONES:
        if need is not None and b.name not in need:
            continue
        ang = {"x": zero, "y": zero, "z": zero}
        for axis, i in zip(b.axes, b.params):
            ang[axis] = P[:, i]
        R_local = rotation_xyz(ang["x"], ang["y"], ang["z"])
        R = R_local if b.parent_bone is None else frames[b.parent_bone] @ R_local
        frames[b.name] = R
        joints[:, JOINT_INDEX[b.child]] = joints[:, JOINT_INDEX[b.parent]] + R @ skeleton.offset(b)
    return joints


def forward_kinematics(params: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Joint positions (15, 3), metres, world frame, for a 29-vector of parameters."""
    return forward_kinematics_with_frames(params, skeleton)[0]


def rest_params(position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """Parameters of the rest pose at a pelvis position, turned by ``yaw`` about world Z."""
    p = np.zeros(N_PARAMS)
    p[TRANSLATION] = position
    p[YAW] = yaw
    return p


def standing_params(skeleton: Skeleton, floor_z: float = 0.0, xy=(0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """The rest pose standing on the floor: the pelvis at leg-length height."""
    leg = skeleton.hip_drop + skeleton.lengths["left_thigh"] + skeleton.lengths["left_shin"]
    return rest_params((xy[0], xy[1], floor_z + leg + 0.04 * (skeleton.height if np.isfinite(skeleton.height) else 1.75)), yaw)


#: Sensible human joint limits (radians) per parameter, by name.
JOINT_LIMITS_BY_NAME: dict[str, tuple[float, float]] = {
    "torso.rx": (-0.6, 0.6), "torso.ry": (-0.6, 0.6),
    "left_thigh.rx": (-0.6, 2.2), "left_thigh.ry": (-0.8, 0.8), "left_thigh.rz": (-1.0, 1.0),
    "left_shin.rx": (-2.4, 0.05),
    "right_thigh.rx": (-0.6, 2.2), "right_thigh.ry": (-0.8, 0.8), "right_thigh.rz": (-1.0, 1.0),
    "right_shin.rx": (-2.4, 0.05),
    "head.rx": (-0.8, 0.8), "head.ry": (-0.6, 0.6), "head.rz": (-1.3, 1.3),
    "left_clavicle.ry": (-0.5, 0.5), "left_clavicle.rz": (-0.5, 0.5),
    "left_upper_arm.rx": (-1.2, 3.0), "left_upper_arm.ry": (-3.0, 3.0), "left_upper_arm.rz": (-1.6, 1.6),
    "left_forearm.rx": (0.0, 2.6),
    "right_clavicle.ry": (-0.5, 0.5), "right_clavicle.rz": (-0.5, 0.5),
    "right_upper_arm.rx": (-1.2, 3.0), "right_upper_arm.ry": (-3.0, 3.0), "right_upper_arm.rz": (-1.6, 1.6),
    "right_forearm.rx": (0.0, 2.6),
}
#: The same limits keyed by index into the pose vector.
JOINT_LIMITS: dict[int, tuple[float, float]] = by_name(JOINT_LIMITS_BY_NAME)


def limit_violation(params: np.ndarray) -> float:
    """Sum of how far (radians) the parameters lie outside :data:`JOINT_LIMITS`."""
    v = 0.0
    for i, (lo, hi) in JOINT_LIMITS.items():
        x = params[i]
        v += max(0.0, lo - x) + max(0.0, x - hi)
    return v


def skeleton_from_joints(joints: np.ndarray, average=np.mean) -> Skeleton:
    """Bone lengths measured from 3D joints (15, 3) or a sequence (T, 15, 3), ``average`` over
    frames (the mean; the BVH export takes the median).

    The hips' lateral length and drop are measured in the torso frame (pelvis -> neck up,
    hip-to-hip lateral). Height = crown height above the lowest ankle + 0.1 m (approximate).
    """
    J = np.asarray(joints, float).reshape(-1, len(JOINTS), 3)
    g = lambda n: J[:, JOINT_INDEX[n]]  # noqa: E731
    lengths = {b.name: float(average(np.linalg.norm(g(b.child) - g(b.parent), axis=1)))
               for b in BONES if b.name not in ("left_hip", "right_hip")}
    up = g("neck") - g("pelvis")
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    lat, drop = [], []
    for side in ("left_hip", "right_hip"):
        v = g(side) - g("pelvis")
        d = -np.sum(v * up, axis=1)
        lat.append(np.linalg.norm(v + d[:, None] * up, axis=1))
        drop.append(d)
    lengths["left_hip"] = lengths["right_hip"] = float(average(np.concatenate(lat)))
    top = g("head")[:, 2] - np.minimum(g("left_ankle")[:, 2], g("right_ankle")[:, 2])
    return Skeleton(lengths, float(average(np.concatenate(drop))), float(average(top)) + 0.1)


class Chain(NamedTuple):
    """A limb's two-bone chain, as :data:`BONES` and :data:`STAGES` define it: its stage's last
    two bones, the lower hinged to the upper about the upper's x axis (knees and elbows alike)."""

    upper: str  # bone
    lower: str  # bone
    root: str  # joint
    mid: str  # joint
    end: str  # joint
    upper_params: tuple[int, ...]  # the upper bone's parameters
    hinge: int  # the lower bone's one parameter


def _chain(stage: str) -> Chain:
    upper, lower = (BONES[BONE_INDEX[b]] for b in dict(STAGES)[stage][-2:])
    assert lower.parent_bone == upper.name and len(lower.params) == 1, stage
    return Chain(upper.name, lower.name, upper.parent, upper.child, lower.child, upper.params, lower.params[0])


#: The two-bone chain of each limb stage (arms and legs).
CHAINS: dict[str, Chain] = {name: _chain(name) for name, _ in STAGES if name not in ("torso", "head")}


def chain_hinges(params: np.ndarray, skeleton: Skeleton, chains) -> list[tuple[np.ndarray, float]]:
    """Per chain of ``chains`` (names of :data:`CHAINS`) in the pose ``params``: its hinge axis
    in the world (the upper bone's x axis) and the side (+1 / -1) its middle joint bends to. The
    side is the anatomical one (the knees flex to negative angles, the elbows to positive:
    :data:`JOINT_LIMITS`), not the pose's: a straight limb's own side is noise."""
    _, frames = forward_kinematics_with_frames(params, skeleton)
    out = []
    for name in chains:
        upper, hinge = CHAINS[name].upper, CHAINS[name].hinge
        lo, hi = JOINT_LIMITS[hinge]
        out.append((frames[upper][:, 0].copy(), 1.0 if abs(lo) > abs(hi) else -1.0))
    return out


def _bend_normal(axis: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Unit normal of a two-bone chain's bending plane through the root-to-end direction ``e``:
    ``axis`` made perpendicular to ``e`` (any horizontal perpendicular if ``axis`` is along it)."""
    n = axis - (axis @ e) * e
    nn = math.sqrt(float(n @ n))
    if nn < 1e-9:
        n = np.cross(e, np.array([0.0, 0.0, 1.0]))
        nn = max(math.sqrt(float(n @ n)), 1e-12)
    return n / nn


def two_bone_ik(root: np.ndarray, end: np.ndarray, axis: np.ndarray, side: float, l1: float, l2: float):
    """``(middle, end)`` world positions of a two-bone chain from ``root`` reaching for ``end``,
    bent about a hinge as near ``axis`` as the new root-to-end direction allows, the middle joint
    on ``side`` of that line. Out of reach: the straight chain pointing at ``end``.

    (Scalar arithmetic: the torso stage calls it twice per evaluation, where numpy's per-call
    overhead on 3-vectors would dominate.)"""
    rx, ry, rz = root.tolist()
    ex, ey, ez = end.tolist()
    ax, ay, az = axis.tolist()
    dx, dy, dz = ex - rx, ey - ry, ez - rz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d < 1e-9:
        dx, dy, dz, d = 0.0, 0.0, -1.0, 1.0
    dx, dy, dz = dx / d, dy / d, dz / d
    k = ax * dx + ay * dy + az * dz  # _bend_normal, inlined
    nx, ny, nz = ax - k * dx, ay - k * dy, az - k * dz
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn < 1e-9:
        nx, ny, nz = dy, -dx, 0.0
        nn = max(math.sqrt(nx * nx + ny * ny), 1e-12)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    fx, fy, fz = side * (ny * dz - nz * dy), side * (nz * dx - nx * dz), side * (nx * dy - ny * dx)
    d_c = min(max(d, abs(l1 - l2) + 1e-9), l1 + l2)
    ca = min(1.0, max(-1.0, (l1 * l1 + d_c * d_c - l2 * l2) / (2.0 * l1 * d_c)))
    sa = math.sqrt(1.0 - ca * ca)
    mid = np.array([rx + l1 * (ca * dx + sa * fx), ry + l1 * (ca * dy + sa * fy), rz + l1 * (ca * dz + sa * fz)])
    return mid, np.array([rx + d_c * dx, ry + d_c * dy, rz + d_c * dz])


def planted_params(params: np.ndarray, skeleton: Skeleton, chains, ends: np.ndarray, hinges) -> np.ndarray:
    """The 29-vector with each chain's two bones set so that its end joint lands on ``ends[k]``
    from where the rest of the pose puts its root (:func:`two_bone_ik`, ``hinges`` from
    :func:`chain_hinges`)."""
    p = np.asarray(params, float).copy()
    J, frames = forward_kinematics_with_frames(p, skeleton)
    for k, name in enumerate(chains):
        c = CHAINS[name]
        upper, lower, a, up_idx, lo_idx = c.upper, c.lower, c.root, c.upper_params, c.hinge
        axis, side = hinges[k]
        l1, l2 = skeleton.lengths[upper], skeleton.lengths[lower]
        A = J[JOINT_INDEX[a]]
        M, E = two_bone_ik(A, np.asarray(ends[k], float), axis, side, l1, l2)
        u = (M - A) / l1
        d = E - A
        x = _bend_normal(axis, d / max(np.linalg.norm(d), 1e-12))  # the hinge: the bending plane's normal
        z = -u
        R_world = np.column_stack([x, np.cross(z, x), z])
        parent = BONES[BONE_INDEX[upper]].parent_bone
        p[list(up_idx)] = _euler_near(frames[parent].T @ R_world, p[list(up_idx)])
        sl = R_world.T @ ((E - M) / l2)
        p[lo_idx] = math.atan2(sl[1], -sl[2])
    return p


def _euler_near(R: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The x-y-z Euler angles of ``R`` nearest ``near``: :func:`_nearest_euler`'s branch, then,
    near the gimbal lock (ry close to +-pi/2, where only rx -+ rz is fixed), the split of the
    free combination nearest ``near`` (a least-squares refinement)."""
    from scipy.optimize import least_squares

    e = _nearest_euler(euler_xyz(R), near)
    if abs(math.cos(e[1])) > 0.5:
        return e
    res = least_squares(lambda a: np.concatenate([(rotation_xyz(*a) - R).ravel(), 1e-3 * (a - near)]), e)
    return res.x


def _nearest_euler(angles: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Of the two x-y-z Euler triples of one rotation (``angles`` and ``(rx + pi, pi - ry, rz + pi)``),
    each angle wrapped to within pi of ``near``, the one closer to ``near``: a rotation's angles
    must not jump to the other branch between frames (the temporal prior is on the angles)."""
    a = np.asarray(angles, float)
    near = np.asarray(near, float)
    alt = np.array([a[0] + np.pi, np.pi - a[1], a[2] + np.pi])
    wrap = lambda v: near + (v - near + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    a, alt = wrap(a), wrap(alt)
    return a if np.sum((a - near) ** 2) <= np.sum((alt - near) ** 2) else alt
