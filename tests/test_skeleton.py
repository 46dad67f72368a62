"""The body model of Table 1."""
import numpy as np

from mvpose.skeleton import (BONE_JOINT_PAIRS, BONES, JOINTS, N_PARAMS, STAGES, Skeleton, euler_xyz,
                             forward_kinematics, rotation_xyz, stage_params, standing_params)


def test_counts():
    assert len(JOINTS) == 15 and len(BONES) == 14 and N_PARAMS == 29
    dof = {b.name: len(b.axes) + (3 if b.name == "torso" else 0) for b in BONES}
    assert dof == {"torso": 6, "left_hip": 0, "left_thigh": 3, "left_shin": 1, "right_hip": 0, "right_thigh": 3,
                   "right_shin": 1, "head": 3, "left_clavicle": 2, "left_upper_arm": 3, "left_forearm": 1,
                   "right_clavicle": 2, "right_upper_arm": 3, "right_forearm": 1}
    idx = sorted(i for s, _ in STAGES for i in stage_params(s))
    assert idx == list(range(29))  # the six stages partition the 29 parameters


def test_fk_keeps_bone_lengths_for_any_parameters():
    sk = Skeleton.default(1.8)
    rest = forward_kinematics(standing_params(sk), sk)
    L0 = np.array([np.linalg.norm(rest[c] - rest[p]) for p, c in BONE_JOINT_PAIRS])
    rng = np.random.default_rng(0)
    for _ in range(50):
        J = forward_kinematics(rng.normal(0, 2, 29), sk)
        L = np.array([np.linalg.norm(J[c] - J[p]) for p, c in BONE_JOINT_PAIRS])
        assert np.allclose(L, L0, atol=1e-9)


def test_rest_pose_geometry():
    sk = Skeleton.default(1.75)
    J = dict(zip(JOINTS, forward_kinematics(standing_params(sk), sk)))
    assert J["head"][2] > J["neck"][2] > J["pelvis"][2] > J["left_knee"][2] > J["left_ankle"][2] > 0
    assert J["left_shoulder"][0] < 0 < J["right_shoulder"][0]  # the person's left is -X when facing +Y
    assert 1.6 < J["head"][2] < 1.8


def test_knee_bends_backwards_with_negative_angle():
    sk = Skeleton.default(1.75)
    p = standing_params(sk)
    p[9] = -1.0
    J = dict(zip(JOINTS, forward_kinematics(p, sk)))
    assert J["left_ankle"][1] < J["left_knee"][1]  # behind (facing +Y)


def test_euler_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        assert np.allclose(rotation_xyz(*euler_xyz(rotation_xyz(*a))), rotation_xyz(*a))


def test_height_scaling():
    a, b = Skeleton.default(1.5), Skeleton.default(1.9)
    assert np.isclose(b.lengths["left_thigh"] / a.lengths["left_thigh"], 1.9 / 1.5)
