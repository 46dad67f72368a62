"""Motion capture clips mapped onto mvpose's 15 joints.

The shipped clip is CMU subject 07 trial 06 ("walk"), BVH conversion by B. Hahne (cgspeed),
``mvpose/data/07_06.bvh``; see ``mvpose/data/MOCAP_LICENSE.md``. Its quirks: frame 0 is a T-pose
added by the converter, Y is up, the unit is CMU's (1/0.45) inch = 0.0564 m, 120 fps, the walk
goes along +Z.

Joint mapping (BVH joint -> mvpose joint)::

    pelvis          Hips
    left_hip        LeftUpLeg            right_hip       RightUpLeg
    left_knee       LeftLeg              right_knee      RightLeg
    left_ankle      LeftFoot             right_ankle     RightFoot
    neck            Neck (base of the neck, ~5 cm below and between the shoulder joints)
    head            Head's End Site: the crown (top of the head), ~0.25 m above the neck
    left_shoulder   LeftArm              right_shoulder  RightArm
    left_elbow      LeftForeArm          right_elbow     RightForeArm
    left_hand       midpoint of LeftHand (wrist) and LeftHandIndex1's End Site (finger end)
    right_hand      same on the right

World frame: BVH (x, y, z) -> world (x, -z, y) * 0.0564 (a proper rotation), so Z is up; the
shipped walk goes along world -Y (the person faces -Y, their left towards +X), ~4.3 m in 3.5 s.
Note that this conversion's skeleton has a short trunk: pelvis to neck is ~0.25 m and the crown
stands ~1.40 m above the floor in the T-pose (hip to ankle 0.81 m).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..skeleton import JOINTS
from .bvh import Motion, forward_kinematics, load_bvh

#: CMU's length unit, metres per BVH unit.
CMU_UNIT = 0.0564

#: mvpose joint -> BVH joint name (hands are handled separately as a midpoint).
JOINT_MAP: dict[str, str] = {
    "pelvis": "Hips",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
    "neck": "Neck",
    "head": "Head_End",
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
}
HAND_MAP: dict[str, tuple[str, str]] = {
    "left_hand": ("LeftHand", "LeftHandIndex1_End"),
    "right_hand": ("RightHand", "RightHandIndex1_End"),
}

#: BVH (Y up) to world (Z up): (x, y, z) -> (x, -z, y).
BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def default_motion_path() -> Path:
    """Path of the shipped walking clip ``mvpose/data/07_06.bvh``."""
    return Path(__file__).resolve().parent.parent / "data" / "07_06.bvh"


def joints_from_bvh(motion: Motion, fps: float = 25.0, drop_first: bool = True, unit: float = CMU_UNIT,
                    centre: bool = True) -> np.ndarray:
    """The clip's 15 mvpose joints per frame, world frame (Z up), metres.

    Parameters
    ----------
    motion : a CMU-skeleton BVH clip (joint names as in the cgspeed conversion).
    fps : output frame rate; positions are linearly interpolated in time.
    drop_first : drop frame 0 (the converter's T-pose) before resampling.
    unit : metres per BVH unit.
    centre : translate so that the mean pelvis (x, y) over the output frames is at the origin.

    Returns
    -------
    (T, 15, 3) float array, joints in :data:`mvpose.skeleton.JOINTS` order, metres.
    """
    needed = set(JOINT_MAP.values()) | {n for pair in HAND_MAP.values() for n in pair}
    missing = sorted(n for n in needed if n not in motion.names)
    if missing:
        raise InputError(f"BVH clip lacks the CMU joints {', '.join(missing[:4])}; only CMU-skeleton clips are supported")
    first = 1 if (drop_first and motion.n_frames > 1) else 0
    pos, _ = forward_kinematics(motion, slice(first, None))
    n_src = pos.shape[0]
    J = np.zeros((n_src, len(JOINTS), 3))
    for k, name in enumerate(JOINTS):
        if name in JOINT_MAP:
            J[:, k] = pos[:, motion.index(JOINT_MAP[name])]
        else:
            a, b = HAND_MAP[name]
            J[:, k] = 0.5 * (pos[:, motion.index(a)] + pos[:, motion.index(b)])
    J = J @ BVH_TO_WORLD.T * unit
    # resample in time
    duration = (n_src - 1) * motion.frame_time
    n_out = int(np.floor(duration * fps + 1e-6)) + 1
    src = np.arange(n_out) / fps / motion.frame_time
    i0 = np.clip(np.floor(src).astype(int), 0, n_src - 1)
    i1 = np.clip(i0 + 1, 0, n_src - 1)
    w = (src - i0)[:, None, None]
    out = (1 - w) * J[i0] + w * J[i1]
    if centre:
        c = out[:, 0, :2].mean(axis=0)
        out[..., 0] -= c[0]
        out[..., 1] -= c[1]
    return out


def clip_height(joints: np.ndarray) -> float:
    """Standing height (m) that makes the default skeleton's legs as long as the clip's.

    Uses the mean hip-to-ankle length over the clip and the default proportions of thigh and shin.
    """
    from ..skeleton import DEFAULT_PROPORTIONS, JOINT_INDEX as J

    legs = []
    for side in ("left", "right"):
        h, k, a = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
        legs.append(np.linalg.norm(joints[:, k] - joints[:, h], axis=-1) + np.linalg.norm(joints[:, a] - joints[:, k], axis=-1))
    leg = float(np.mean(legs))
    return leg / (DEFAULT_PROPORTIONS["left_thigh"] + DEFAULT_PROPORTIONS["left_shin"])


def retarget(joints: np.ndarray, height: float | None = None) -> np.ndarray:
    """Move the clip onto the default skeleton's proportions, keeping every bone's direction.

    The cgspeed conversion of the CMU clips has a trunk and neck about 60 % of anthropometric
    length (pelvis to lower neck 0.25 m for a 1.65 m subject) and a very short hand. Retargeting
    keeps the captured motion (root trajectory and every bone's direction per frame; the hips
    are placed rigidly in the torso frame, as the body model has them) and gives each bone the
    length of :meth:`mvpose.skeleton.Skeleton.default` at the subject's height
    (from the clip's leg length), so the rendered person has standard human proportions.

    joints: (T, 15, 3) metres. height: standing height (default: :func:`clip_height`).
    Returns (T, 15, 3).
    """
    from ..skeleton import BONES, JOINT_INDEX as J, Skeleton

    sk = Skeleton.default(clip_height(joints) if height is None else height)
    out = np.array(joints, float, copy=True)
    # the torso frame per frame: up = pelvis -> neck, lateral = the hips' axis made orthogonal
    up = joints[:, J["neck"]] - joints[:, J["pelvis"]]
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    right = joints[:, J["right_hip"]] - joints[:, J["left_hip"]]
    right -= np.sum(right * up, axis=-1, keepdims=True) * up
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    fwd = np.cross(up, right)
    R_torso = np.stack([right, fwd, up], axis=-1)  # columns: body x (right), y (forward), z (up)
    for b in BONES:
        p, c = J[b.parent], J[b.child]
        if b.name in ("left_hip", "right_hip"):  # rigid with the torso, as in the model
            out[:, c] = out[:, p] + R_torso @ sk.offset(b)
            continue
        d = joints[:, c] - joints[:, p]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, c] = out[:, p] + d * float(np.linalg.norm(sk.offset(b)))
    # keep the lowest ankle of the clip on the same height as before
    dz = joints[:, [J["left_ankle"], J["right_ankle"]], 2].min() - out[:, [J["left_ankle"], J["right_ankle"]], 2].min()
    out[..., 2] += dz
    return out


def load_walk(path: str | Path | None = None, fps: float = 25.0) -> np.ndarray:
    """Joints (T, 15, 3) of a BVH clip (the shipped walk by default), centred, metres."""
    return joints_from_bvh(load_bvh(path or default_motion_path()), fps=fps)
