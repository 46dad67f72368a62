"""Operations on poses (29-vectors, :data:`mvpose.skeleton.PARAMS`), all in one place: the
limbs exchanged left for right, the body turned round or reflected front to back, the starts
of the first frame's hypotheses and of the limbs' wider searches, and the tests on a pose that
the tracker's recovery asks (legs close, facing, walking backwards).

Every parameter is named (``left_thigh.rx``); every table here is written by name and turned
into indices once, through the layout in :mod:`mvpose.skeleton`.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from ..skeleton import (DEFAULT_PROPORTIONS, HIP_DROP, JOINT_INDEX, JOINTS, MIRROR, MIRROR_SIGN, PARAM_INDEX,
                        YAW, Skeleton, by_name, forward_kinematics, forward_kinematics_batch, other_side, stage_params,
                        standing_params)

__all__ = ["CROWN", "POSE_HYPOTHESES", "LIMB_STARTS", "LIMB_STAGES", "limb_params", "exchanged", "swap_leg_params",
           "swap_arm_params", "turned_params", "reflected_params", "pose_hypothesis", "limb_start", "legs_apart",
           "facing", "other_side", "params_from_joints", "travel_direction", "walks_backwards",
           "yaw_of", "FACING_MIN_TRAVEL", "FACING_WINDOW_S", "FACING_COS"]

#: Height of the head joint (crown) in the default skeleton's rest pose, as a fraction of height.
CROWN = (DEFAULT_PROPORTIONS["left_shin"] + DEFAULT_PROPORTIONS["left_thigh"] + HIP_DROP + 0.04
         + DEFAULT_PROPORTIONS["torso"] + DEFAULT_PROPORTIONS["head"])

#: The four limb stages (each a two-bone chain, :data:`mvpose.skeleton.CHAINS`).
LIMB_STAGES = ("left_arm", "right_arm", "left_leg", "right_leg")
LEGS = ("left_leg", "right_leg")
ARMS = ("left_arm", "right_arm")


def limb_params(stages) -> list[int]:
    """Indices of the parameters of limb ``stages`` (no translation: a limb stage has none)."""
    return sorted({i for s in stages for i in stage_params(s)})


_LEG_PARAMS = limb_params(LEGS)
_ARM_PARAMS = limb_params(ARMS)


def exchanged(p, stages) -> np.ndarray:
    """The pose with the parameters of ``stages`` (pairs of sides, e.g. both legs) exchanged
    left for right, the y / z rotations mirrored (:data:`mvpose.skeleton.MIRROR`)."""
    p = np.asarray(p, float)
    q = p.copy()
    for i in limb_params(stages):
        q[i] = MIRROR_SIGN[i] * p[MIRROR[i]]
    return q


def swap_leg_params(p) -> np.ndarray:
    """The pose with the two legs' parameters exchanged (y / z rotations mirrored)."""
    return exchanged(p, LEGS)


def swap_arm_params(p) -> np.ndarray:
    """The pose with the two arms' parameters exchanged (y / z rotations mirrored)."""
    return exchanged(p, ARMS)


_TORSO_TILT = (PARAM_INDEX["torso.rx"], PARAM_INDEX["torso.ry"])


def turned_params(p) -> np.ndarray:
    """The pose turned round (yaw + 180 degrees, the torso's lean mirrored), the limbs'
    local angles kept: the front / back confusion of silhouettes."""
    q = np.asarray(p, float).copy()
    q[YAW] = q[YAW] + np.pi
    for i in _TORSO_TILT:
        q[i] = -q[i]
    return q


#: Pose hypotheses of the first frame (local limb angles, radians, set on the initialisation's
#: fitted torso and head), each fitted with the views relabelled for it: a start in mid-stride
#: either way, the legs apart. (Arms held out or forwards need no hypothesis of their own: the
#: initialisation already searches each arm from :data:`LIMB_STARTS`.)
POSE_HYPOTHESES: dict[str, dict[str, float]] = {
    "stride_left_forward": {"left_thigh.rx": 0.35, "left_shin.rx": -0.1, "right_thigh.rx": -0.3,
                            "right_shin.rx": -0.4, "left_upper_arm.rx": -0.3, "right_upper_arm.rx": 0.3},
    "stride_right_forward": {"left_thigh.rx": -0.3, "left_shin.rx": -0.4, "right_thigh.rx": 0.35,
                             "right_shin.rx": -0.1, "left_upper_arm.rx": 0.3, "right_upper_arm.rx": -0.3},
    "legs_apart": {"left_thigh.ry": 0.25, "right_thigh.ry": -0.25},
}


def pose_hypothesis(p, name: str) -> np.ndarray:
    """``p`` with its limbs set to :data:`POSE_HYPOTHESES` ``[name]`` (the rest of the limbs at rest)."""
    q = np.asarray(p, float).copy()
    q[_LEG_PARAMS] = 0.0
    q[_ARM_PARAMS] = 0.0
    for i, v in by_name(POSE_HYPOTHESES[name]).items():
        q[i] = v
    return q


#: Alternative starts of the limb stages (at initialisation, and when a limb is searched
#: again): arms raised sideways either way or forwards, either leg forward with the knee bent.
LIMB_STARTS: dict[str, tuple[dict[str, float], ...]] = {
    "left_arm": ({"left_upper_arm.ry": 0.9, "left_forearm.rx": 0.3}, {"left_upper_arm.ry": -0.9, "left_forearm.rx": 0.3},
                 {"left_upper_arm.ry": 1.5}, {"left_upper_arm.ry": -1.5},
                 {"left_upper_arm.rx": 0.8, "left_forearm.rx": 0.5}),
    "right_arm": ({"right_upper_arm.ry": 0.9, "right_forearm.rx": 0.3}, {"right_upper_arm.ry": -0.9, "right_forearm.rx": 0.3},
                  {"right_upper_arm.ry": 1.5}, {"right_upper_arm.ry": -1.5},
                  {"right_upper_arm.rx": 0.8, "right_forearm.rx": 0.5}),
    "left_leg": ({"left_thigh.rx": 0.45, "left_shin.rx": -0.3}, {"left_thigh.rx": -0.35, "left_shin.rx": -0.5},
                 {"left_thigh.rx": 0.2, "left_shin.rx": -0.9}),
    "right_leg": ({"right_thigh.rx": 0.45, "right_shin.rx": -0.3}, {"right_thigh.rx": -0.35, "right_shin.rx": -0.5},
                  {"right_thigh.rx": 0.2, "right_shin.rx": -0.9}),
}


def limb_start(p, stage: str, start: dict[str, float]) -> np.ndarray:
    """``p`` with the limb ``stage``'s parameters at rest except those of ``start`` (by name)."""
    q = np.asarray(p, float).copy()
    for i in limb_params((stage,)):
        q[i] = 0.0
    for i, v in by_name(start).items():
        q[i] = v
    return q


def legs_apart(p, skeleton: Skeleton) -> float:
    """The smaller of the knees' and the ankles' distances (metres) in the pose ``p``."""
    J = forward_kinematics(p, skeleton)
    g = lambda n: J[JOINT_INDEX[n]]  # noqa: E731
    return float(min(np.linalg.norm(g("left_knee") - g("right_knee")), np.linalg.norm(g("left_ankle") - g("right_ankle"))))


def facing(joints: np.ndarray) -> np.ndarray:
    """The person's horizontal facing direction (unit (2,)) from 3D joints: the hips' and
    shoulders' left-to-right axis turned by 90 degrees (the rest pose faces +Y, its left is -X)."""
    J = np.asarray(joints, float)
    lat = (J[JOINT_INDEX["left_hip"]] - J[JOINT_INDEX["right_hip"]]
           + J[JOINT_INDEX["left_shoulder"]] - J[JOINT_INDEX["right_shoulder"]])[:2]
    f = np.array([lat[1], -lat[0]])
    n = float(np.linalg.norm(f))
    return f / n if n > 1e-9 else np.array([0.0, 1.0])


def params_from_joints(joints: np.ndarray, skeleton: Skeleton, start: np.ndarray | None = None,
                       batched: bool = False, anchor: float = 0.0) -> np.ndarray:
    """Inverse kinematics: the 29 parameters whose FK best matches joints (15, 3) (least squares).

    NaN joints are ignored. Returns (29,). ``batched``: the Jacobian from one batched forward
    kinematics (:func:`_fk_jacobian`) instead of scipy's 29 calls, about 4x faster. It reaches the
    same joints (to ~1e-12 m) but the entries the joints do not fix (a bone's roll about itself)
    may settle elsewhere, so the tracker, whose next frames start from these parameters, keeps
    scipy's; the fusion of finished fits (:func:`mvpose.fit.backward.fuse`) uses it.

    ``anchor`` > 0 adds ``anchor * (p - start)`` to the residuals (metres per radian): a pull
    toward ``start`` too weak to move the joints measurably (1 mm per radian at 1e-3) that pins
    the entries the joints leave free (a terminal bone's roll, the gimbal's spare combination of
    a 3-axis joint) where they started. Without it the solver may wander along them by numerical
    noise, a machine's floating point away from another's: a fused take's head roll jumped 0.65
    rad between two frames here and past the filter's :data:`mvpose.fit.filtering.JUMP_RAD` on
    another machine, which split the take.
    """
    J = np.asarray(joints, float)
    ok = np.all(np.isfinite(J), axis=1)
    if start is None:
        lat = J[JOINT_INDEX["left_hip"]] - J[JOINT_INDEX["right_hip"]]
        if not np.all(np.isfinite(lat)):
            lat = np.array([-1.0, 0.0, 0.0])
        # rest: the person's left is -X, so lateral(left) = -X rotated by yaw
        yaw = float(np.arctan2(-lat[1], -lat[0]))
        pelvis = JOINT_INDEX["pelvis"]
        root = J[pelvis] if ok[pelvis] else np.nanmean(J, axis=0)
        start = standing_params(skeleton, xy=root[:2], yaw=yaw)
        start[PARAM_INDEX["torso.tz"]] = root[2]

    start = np.asarray(start, float)

    def res(p):
        r = (forward_kinematics(p, skeleton) - J)[ok].ravel()
        return np.concatenate([r, anchor * (p - start)]) if anchor > 0 else r

    jac = _fk_jacobian(skeleton, ok) if batched else "2-point"
    if batched and anchor > 0:
        joints_jac, pull = jac, anchor * np.eye(len(start))
        jac = lambda p: np.vstack([joints_jac(p), pull])  # noqa: E731
    return least_squares(res, start, jac=jac, method="lm", max_nfev=4000).x


def _fk_jacobian(skeleton: Skeleton, ok: np.ndarray):
    """The Jacobian of the joints ``ok`` (flattened) by the pose's 29 entries, by forward
    differences as scipy takes them (its step: sqrt(eps) * max(1, |p|), signed as p), all 29
    perturbed poses through one :func:`mvpose.skeleton.forward_kinematics_batch` call."""
    rel = np.sqrt(np.finfo(float).eps)

    def jac(p):
        h = rel * np.where(p >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(p))
        h = (p + h) - p
        moved = forward_kinematics_batch(p[None, :] + np.diag(h), skeleton)[:, ok].reshape(len(p), -1)
        return ((moved - forward_kinematics(p, skeleton)[ok].ravel()[None]) / h[:, None]).T

    return jac


#: each joint's left / right counterpart (itself on the midline), in joint order
_MIRROR_JOINTS = [JOINT_INDEX[other_side(n)] for n in JOINTS]


def reflected_params(params: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """The pose turned to face the other way with its silhouettes kept as far as can be: the
    joints mirrored through the person's coronal plane (front <-> back, through the pelvis),
    left and right exchanged so that the mirror image is a body again, then inverse kinematics.
    The front / back ambiguity of silhouettes: both explain nearly the same outlines."""
    J = forward_kinematics(np.asarray(params, float), skeleton)
    f = np.append(facing(J), 0.0)
    c = J[JOINT_INDEX["pelvis"]]
    M = J - 2.0 * ((J - c) @ f)[:, None] * f[None]
    R = np.stack([M[k] for k in _MIRROR_JOINTS])
    return params_from_joints(R, skeleton)


#: the walking-direction test: decided once the pelvis has moved this far (m) within
#: ``FACING_WINDOW_S`` seconds of the first frame; backwards means the dot product of the
#: displacement's direction and the facing is below ``-FACING_COS``
FACING_MIN_TRAVEL = 0.1
FACING_WINDOW_S = 1.0
FACING_COS = 0.5


def travel_direction(start, end) -> np.ndarray | None:
    """The horizontal direction (unit (2,)) from pelvis position ``start`` to ``end`` (each (3,)),
    or None while they are less than :data:`FACING_MIN_TRAVEL` apart."""
    d = (np.asarray(end, float) - np.asarray(start, float))[:2]
    n = float(np.linalg.norm(d))
    return d / n if n >= FACING_MIN_TRAVEL else None


def walks_backwards(first: np.ndarray, now: np.ndarray) -> bool | None:
    """True when the person went from ``first`` to ``now`` (joints (15, 3)) backwards, False
    forwards or sideways, None while they have not moved :data:`FACING_MIN_TRAVEL`. People walk
    forwards: a fit that walks backwards has front and back exchanged."""
    pelvis = JOINT_INDEX["pelvis"]
    d = travel_direction(np.asarray(first, float)[pelvis], np.asarray(now, float)[pelvis])
    if d is None:
        return None
    return bool(np.dot(d, 0.5 * (facing(first) + facing(now))) < -FACING_COS)


def yaw_of(p) -> float:
    """The torso's yaw (radians) of the pose ``p``."""
    return float(np.asarray(p, float)[YAW])

