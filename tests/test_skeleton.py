"""The body model of Table 1."""
import numpy as np

from mvpose.skeleton import (BONE_JOINT_PAIRS, BONES, JOINT_INDEX, JOINTS, N_PARAMS, STAGES, Skeleton,
                             chain_hinges, euler_xyz, forward_kinematics, planted_params, rotation_xyz,
                             stage_params, standing_params, two_bone_ik)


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


def test_two_bone_ik_reaches_the_end_with_both_lengths():
    root, end = np.array([0.0, 0.0, 1.4]), np.array([0.2, 0.3, 1.0])
    mid, got = two_bone_ik(root, end, np.array([1.0, 0.0, 0.0]), 1.0, 0.3, 0.28)
    assert np.allclose(got, end)
    assert np.isclose(np.linalg.norm(mid - root), 0.3) and np.isclose(np.linalg.norm(got - mid), 0.28)
    # the other side bends the other way: the middle joint mirrored about the root-end line
    mid2, _ = two_bone_ik(root, end, np.array([1.0, 0.0, 0.0]), -1.0, 0.3, 0.28)
    e = (end - root) / np.linalg.norm(end - root)
    foot = root + ((mid - root) @ e) * e
    assert np.allclose(mid2 - foot, -(mid - foot))
    # out of reach: straight, pointing at the end
    mid, got = two_bone_ik(root, root + np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), 1.0, 0.3, 0.28)
    assert np.allclose(mid, root + [0, 0, -0.3]) and np.allclose(got, root + [0, 0, -0.58])


def test_planted_params_put_the_hands_where_asked_and_bend_the_elbows_within_limits():
    sk = Skeleton.default(1.75)
    p = standing_params(sk)
    p[[19, 22, 25, 28]] = [0.4, 0.6, -0.3, 0.8]  # arms swung, elbows bent
    J = forward_kinematics(p, sk)
    hands = J[[JOINT_INDEX["left_hand"], JOINT_INDEX["right_hand"]]]
    chains = ("left_arm", "right_arm")
    hinges = chain_hinges(p, sk, chains)
    moved = p.copy()
    moved[2] -= 0.05  # the torso 5 cm lower, the hands to stay put
    q = planted_params(moved, sk, chains, hands, hinges)
    Jq = forward_kinematics(q, sk)
    assert np.allclose(Jq[[JOINT_INDEX["left_hand"], JOINT_INDEX["right_hand"]]], hands, atol=1e-6)
    assert 0.0 < q[22] < 2.6 and 0.0 < q[28] < 2.6  # elbows flexed the anatomical way
    # the shoulders came 5 cm nearer the hands: the elbows bend more, the arms stay on their side
    assert q[22] > p[22] + 0.1 and q[28] > p[28] + 0.1
    assert np.allclose(q[[19, 25]], p[[19, 25]], atol=0.2)
    # unmoved, the planted pose is the start pose
    assert np.allclose(planted_params(p, sk, chains, hands, hinges), p, atol=1e-6)


def test_euler_near_keeps_the_free_angle_at_the_gimbal_lock():
    from mvpose.skeleton import _euler_near
    a = np.array([-0.3, -np.pi / 2 + 0.01, 0.5])  # near the lock only rx - rz is well determined
    R = rotation_xyz(*a)
    got = _euler_near(R, a + [0.02, 0.0, 0.02])
    assert np.allclose(rotation_xyz(*got), R, atol=1e-5)
    assert np.abs(got - a).max() < 0.05  # not euler_xyz's split (rx = 0 or a jump of pi)


def test_the_pose_layout_is_named_from_the_bones():
    """skeleton.PARAMS: Table 1's order, each entry named ``bone.axis``, each bone's indices its
    own axes' names; the mirror tables exchange left for right and flip the y / z rotations."""
    from mvpose.skeleton import (MIRROR, MIRROR_SIGN, PARAM_INDEX, PARAMS, TORSO_ROTATION, TRANSLATION, YAW,
                                 JOINT_LIMITS, JOINT_LIMITS_BY_NAME, by_name, param_index)

    assert PARAMS[:6] == ("torso.tx", "torso.ty", "torso.tz", "torso.rx", "torso.ry", "torso.rz")
    assert PARAMS[9] == "left_shin.rx" and PARAMS[22] == "left_forearm.rx" and PARAMS[-1] == "right_forearm.rx"
    for b in BONES:
        assert [PARAMS[i] for i in b.params] == [f"{b.name}.r{a}" for a in b.axes]
    assert list(range(N_PARAMS))[TRANSLATION] == [0, 1, 2] and list(range(N_PARAMS))[TORSO_ROTATION] == [3, 4, 5]
    assert YAW == 5 and param_index(["left_clavicle.ry", "right_thigh.rz"]) == (17, 12)
    assert [PARAMS[MIRROR[PARAM_INDEX[n]]] for n in ("left_thigh.rx", "right_upper_arm.rz", "head.ry")] == \
        ["right_thigh.rx", "left_upper_arm.rz", "head.ry"]
    assert all(MIRROR[MIRROR[i]] == i for i in range(N_PARAMS))
    flipped = {PARAMS[i] for i in range(N_PARAMS) if MIRROR_SIGN[i] < 0}
    assert "left_thigh.ry" in flipped and "right_clavicle.rz" in flipped
    assert not flipped & {"left_thigh.rx", "left_shin.rx", "torso.rz", "head.rz"}
    assert JOINT_LIMITS == by_name(JOINT_LIMITS_BY_NAME) and JOINT_LIMITS[PARAM_INDEX["left_shin.rx"]] == (-2.4, 0.05)


def test_batched_kinematics_and_rotation_equal_the_single_ones():
    from mvpose.skeleton import forward_kinematics_batch

    sk = Skeleton.default(1.7)
    P = np.random.default_rng(3).normal(0, 1, (5, N_PARAMS))
    np.testing.assert_array_equal(forward_kinematics_batch(P, sk), np.stack([forward_kinematics(p, sk) for p in P]))
    a = np.random.default_rng(4).normal(0, 2, (3, 7))
    np.testing.assert_array_equal(rotation_xyz(*a), np.stack([rotation_xyz(*a[:, k]) for k in range(7)]))
