"""The pose operations of mvpose.fit.poses, by name (known answers on a pose whose every entry differs)."""
import numpy as np

from mvpose.fit.poses import (LIMB_STARTS, POSE_HYPOTHESES, limb_start, pose_hypothesis, swap_arm_params,
                              swap_leg_params, turned_params)
from mvpose.fit.track import Candidate, recovery_candidates
from mvpose.skeleton import N_PARAMS, PARAM_INDEX, PARAMS

P = np.arange(1.0, N_PARAMS + 1) / 10  # entry i is (i + 1) / 10
v = lambda q, n: float(q[PARAM_INDEX[n]])  # noqa: E731


def test_exchanged_legs_mirror_the_y_and_z_rotations():
    q = swap_leg_params(P)
    assert v(q, "left_thigh.rx") == v(P, "right_thigh.rx") and v(q, "left_shin.rx") == v(P, "right_shin.rx")
    assert v(q, "left_thigh.ry") == -v(P, "right_thigh.ry") and v(q, "right_thigh.rz") == -v(P, "left_thigh.rz")
    legs = [i for i, n in enumerate(PARAMS) if n.split(".")[0] in ("left_thigh", "left_shin", "right_thigh", "right_shin")]
    rest = [i for i in range(N_PARAMS) if i not in legs]
    np.testing.assert_array_equal(q[rest], P[rest])


def test_exchanged_arms_and_the_turn():
    q = swap_arm_params(P)
    assert v(q, "left_clavicle.ry") == -v(P, "right_clavicle.ry") and v(q, "right_forearm.rx") == v(P, "left_forearm.rx")
    assert v(q, "left_upper_arm.rx") == v(P, "right_upper_arm.rx") and v(q, "head.rz") == v(P, "head.rz")
    t = turned_params(P)
    assert np.isclose(v(t, "torso.rz"), v(P, "torso.rz") + np.pi)
    assert v(t, "torso.rx") == -v(P, "torso.rx") and v(t, "torso.ry") == -v(P, "torso.ry")
    assert v(t, "left_thigh.rx") == v(P, "left_thigh.rx")


def test_hypotheses_and_limb_starts_set_their_limbs_by_name():
    h = pose_hypothesis(P, "legs_apart")
    assert v(h, "left_thigh.ry") == 0.25 and v(h, "right_thigh.ry") == -0.25 and v(h, "left_upper_arm.rx") == 0.0
    assert v(h, "head.rx") == v(P, "head.rx") and v(h, "torso.tz") == v(P, "torso.tz")
    assert set(POSE_HYPOTHESES) == {"stride_left_forward", "stride_right_forward", "legs_apart"}
    s = limb_start(P, "right_arm", LIMB_STARTS["right_arm"][0])
    assert v(s, "right_upper_arm.ry") == 0.9 and v(s, "right_forearm.rx") == 0.3 and v(s, "right_clavicle.ry") == 0.0
    assert v(s, "left_upper_arm.ry") == v(P, "left_upper_arm.ry")


def test_recovery_candidates_say_what_they_exchange():
    cands = recovery_candidates(P, P * 0.5, P * 2.0)
    assert [c.label for c in cands] == ["previous", "legs_exchanged", "arms_exchanged", "turned"]
    by = {c.label: c for c in cands}
    assert by["legs_exchanged"].exchanges == ("left_leg", "right_leg") == by["legs_exchanged"].stages
    np.testing.assert_array_equal(by["arms_exchanged"].reference, swap_arm_params(P * 2.0))
    assert by["previous"].exchanges == () and by["turned"].reference is None and by["turned"].stages is None
    assert isinstance(cands[0], Candidate) and not any(c.free_facing for c in cands)
