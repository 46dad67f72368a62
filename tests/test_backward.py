"""The backward pass (mvpose.fit.backward, mvpose.take): the fusion rule on known poses, the
tracker read backwards, and a small run with ``backward=True`` end to end."""
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from mvpose.fit.backward import AGREE_M, fuse
from mvpose.fit.types import FrameFit
from mvpose.skeleton import JOINT_INDEX, PARAM_INDEX, Skeleton, forward_kinematics, standing_params

SK = Skeleton.default(1.75)


def _fit(params, score, frame=3):
    p = np.asarray(params, float)
    J = forward_kinematics(p, SK)
    return FrameFit(frame, p, J, p, J, (), quality=SimpleNamespace(score=score, mean=0.7))


def _lengths(J):
    from mvpose.skeleton import BONE_JOINT_PAIRS

    return np.array([np.linalg.norm(J[a] - J[b]) for a, b in BONE_JOINT_PAIRS])


def test_two_close_fits_fuse_to_their_mean_with_the_bone_lengths_kept():
    a = standing_params(SK)
    b = a.copy()
    b[PARAM_INDEX["left_thigh.rx"]] += 0.2  # the left leg 9 cm further forward in one pass
    b[PARAM_INDEX["torso.tx"]] += 0.03
    fa, fb = _fit(a, 0.5), _fit(b, 0.4)
    out = fuse(fa, fb, SK)
    assert out.source == "fused" and out.frame == 3
    mean = 0.5 * (fa.joints + fb.joints)
    assert np.linalg.norm(out.joints - mean, axis=1).max() < 0.005  # within 5 mm of the mean joints
    assert np.allclose(_lengths(out.joints), _lengths(fa.joints), atol=1e-9)  # a pose of the skeleton
    assert out.disagreement_m == pytest.approx(np.linalg.norm(fa.joints - fb.joints, axis=1).max())


def test_fits_that_disagree_keep_the_better_self_checked_one_as_it_is():
    a = standing_params(SK)
    b = a.copy()
    b[PARAM_INDEX["right_thigh.rx"]] += 1.2  # a leg somewhere else entirely
    assert np.linalg.norm(forward_kinematics(a, SK) - forward_kinematics(b, SK), axis=1).max() > AGREE_M
    out = fuse(_fit(a, 0.3), _fit(b, 0.6), SK)
    assert out.source == "backward" and np.array_equal(out.params, b)
    out = fuse(_fit(a, 0.6), _fit(b, 0.3), SK)
    assert out.source == "forward" and np.array_equal(out.params, a)
    out = fuse(_fit(a, float("nan")), _fit(b, float("nan")), SK)  # no self-check: the forward pass
    assert out.source == "forward"


def test_the_tracker_reads_the_walking_direction_backwards_when_reversed():
    from mvpose.cameras import Rig
    from mvpose.fit.track import Tracker

    rig = Rig([])
    fwd, back = Tracker(rig, fps=25.0), Tracker(rig, fps=25.0, reverse=True)
    for i in range(6):  # the pelvis arrives 0.1 m further along +y each frame
        p = np.array([0.0, 0.1 * i, 1.0])
        fwd._pelvis.append(p)
        back._pelvis.append(p)
    assert np.allclose(fwd.walking_direction(), [0.0, 1.0])
    assert np.allclose(back.walking_direction(), [0.0, -1.0])


def test_a_resumed_tracker_starts_from_the_given_fit():
    from mvpose.cameras import Rig
    from mvpose.fit.track import Tracker

    p = standing_params(SK)
    t = Tracker(Rig([]), skeleton=SK, fps=25.0, reverse=True)
    t.resume_from(_fit(p, 0.5))
    assert np.array_equal(t.predicted_params(), p) and len(t.recent) == 1
    assert np.allclose(t._pelvis[-1], forward_kinematics(p, SK)[JOINT_INDEX["pelvis"]])


@pytest.fixture(scope="module")
def backward_run(tmp_path_factory):
    from tests.conftest import SMALL_RUN

    from mvpose.options import RunOptions
    from mvpose.pipeline import run

    d = tmp_path_factory.mktemp("backward_run")
    summary = run(RunOptions(synth=SMALL_RUN, save=d / "run.rrd", csv=d / "joints.csv", backward=True))
    return summary, d


def test_the_run_fuses_records_and_exports_the_fused_take(backward_run):
    import csv

    from mvpose.export import trajectory_from_recording

    summary, d = backward_run
    b = summary["backward"]
    assert b["on"] and b["frames"] == 6 and sum(b["sources"].values()) == 6
    assert "fused" in b["holds"] and b["cpu_seconds"] > 0 and summary["seconds_per_frame"]["backward"] > 0
    forward = b["error_mm"]["forward"]["mean"]
    e = summary["error_mm"]  # the run's result is the fused take
    assert len(e["per_frame"]) == 6 and e["mean"] == pytest.approx(np.mean(e["per_frame"]), abs=0.02)
    assert b["error_mm"]["backward"]["mean"] > 0
    assert abs(summary["error_mm"]["mean"] - forward) < 15.0  # six frames of a walk: the passes nearly agree
    motion, _, holds = trajectory_from_recording(d / "run.rrd")
    assert "fused" in holds and len(motion) == 6
    fit, _, _ = trajectory_from_recording(d / "run.rrd", per_frame_fit=True)
    rows = list(csv.DictReader(open(d / "joints.csv")))
    J = {(int(r["frame"]), r["joint"]): [float(r[k]) for k in "xyz"] for r in rows}
    i = JOINT_INDEX["left_ankle"]
    assert np.allclose(J[(2, "left_ankle")], motion.joints[2, i], atol=1e-4)  # the CSV holds the fused joints
    assert not np.allclose(motion.joints, fit.joints, atol=1e-6)  # ... which are not the forward fit's


# -- the take's start repaired (the default) ---------------------------------------------------
def test_the_start_to_repair_ends_where_the_self_check_first_reaches_the_takes_median():
    from mvpose.fit.backward import start_to_repair

    # median 0.88, spread 0.02: first within it at frame 2
    assert start_to_repair([0.80, 0.81, 0.87, 0.88, 0.90, 0.89, 0.86]) == 2
    assert start_to_repair([0.90, 0.70, 0.85, 0.88]) == 0  # a first frame as good as the take: nothing
    assert start_to_repair([0.895, 0.90, 0.91, 0.92, 0.89]) == 0  # under the median (0.90), within the spread (0.01)
    assert start_to_repair([np.nan, 0.80, 0.90, 0.95, 0.90]) == 2  # unknown scores are neither counted nor reached
    assert start_to_repair([np.nan, np.nan]) == 0 and start_to_repair([]) == 0
    assert start_to_repair([0.8, 0.8, 0.9, 0.9, 0.9]) == 2  # no spread: the median itself


def test_kept_views_come_back_exactly():
    """The views the backward pass keeps (cropped, bit-packed, compressed) are the views again."""
    from mvpose.take import _compact, _expand

    from tests.capsule_world import oracle_views, ring_rig, walking_pose

    views = oracle_views(forward_kinematics(walking_pose(SK), SK), ring_rig(1.5, (320, 240)))
    assert all(v.silhouette.mask.any() and v.silhouette.mask.dtype == np.bool_ for v in views)
    back = _expand(_compact(views))
    for a, b in zip(views, back):
        for m, n in ((a.silhouette.mask, b.silhouette.mask), (a.skin.mask, b.skin.mask)):
            assert m.dtype == n.dtype and np.array_equal(m, n)
        assert np.array_equal(a.silhouette.contour, b.silhouette.contour)


def test_the_batched_jacobian_reaches_the_same_joints():
    from mvpose.fit.poses import params_from_joints

    rng = np.random.default_rng(3)
    for _ in range(3):
        target = forward_kinematics(standing_params(SK) + rng.normal(0, 0.25, 29), SK)
        start = standing_params(SK) + rng.normal(0, 0.05, 29)
        a = forward_kinematics(params_from_joints(target, SK, start=start), SK)
        b = forward_kinematics(params_from_joints(target, SK, start=start, batched=True), SK)
        assert np.abs(a - b).max() < 1e-6


def test_the_fused_pose_keeps_what_the_joints_leave_free_where_the_fits_put_it():
    """The head's roll about itself moves no joint: without the anchor the solver left it up to
    0.3 rad from where both fits had it (a take's fused head then jumped between frames and the
    filter split the take there); with it, it stays, and the joints are reached as well."""
    from mvpose.fit.backward import ANCHOR, _mean_params
    from mvpose.fit.poses import params_from_joints

    rng = np.random.default_rng(3)
    head_roll = PARAM_INDEX["head.rz"]
    for _ in range(10):
        p = standing_params(SK) + rng.normal(0, 0.3, 29)
        d = rng.normal(0, 0.05, 29)
        mean = 0.5 * (forward_kinematics(p + d, SK) + forward_kinematics(p - d, SK))
        free = params_from_joints(mean, SK, start=p, batched=True)
        held = params_from_joints(mean, SK, start=p, batched=True, anchor=ANCHOR)
        assert abs(held[head_roll] - p[head_roll]) < 0.01
        reach = [np.abs(forward_kinematics(q, SK) - mean).max() for q in (free, held)]
        assert reach[1] < reach[0] + 1e-4  # within 0.1 mm of the free solution's reach
    a, b = np.zeros(29), np.zeros(29)
    a[head_roll], b[head_roll] = 3.1, -3.1  # the mean the nearer way round: pi, not 0
    assert abs(abs(_mean_params(a, b)[head_roll]) - np.pi) < 1e-9


@pytest.fixture(scope="module")
def start_run(tmp_path_factory):
    """A small run whose start is repaired over its first three frames (the criterion forced:
    six frames of a clean synthetic walk have nothing to repair)."""
    from tests.conftest import SMALL_RUN

    import mvpose.fit.backward as backward
    from mvpose.options import RunOptions
    from mvpose.pipeline import run

    d = tmp_path_factory.mktemp("start_run")
    mp = pytest.MonkeyPatch()
    mp.setattr(backward, "start_to_repair", lambda scores: 3)
    try:
        summary = run(RunOptions(synth=SMALL_RUN, save=d / "run.rrd", csv=d / "joints.csv"))
    finally:
        mp.undo()
    return summary, d


def test_the_repaired_start_is_the_runs_result_and_the_rest_is_the_forward_fit(start_run):
    import csv

    from mvpose.export import trajectory_from_recording

    summary, d = start_run
    b = summary["backward"]
    assert b["on"] and b["mode"] == "start" and b["frames"] == 3 and b["from_frame"] == 3
    assert "frames 0-2" in b["holds"] and sum(b["sources"].values()) == 3
    assert b["error_mm"]["backward"]["frames"] == [0, 1, 2]
    fused, _, holds = trajectory_from_recording(d / "run.rrd")
    fit, _, _ = trajectory_from_recording(d / "run.rrd", per_frame_fit=True)
    assert "fused" in holds and len(fused) == 6
    assert np.array_equal(fused.joints[3:], fit.joints[3:])  # from the anchor on: the forward pass
    assert not np.allclose(fused.joints[:3], fit.joints[:3], atol=1e-6)  # before it: tracked again
    rows = list(csv.DictReader(open(d / "joints.csv")))
    J = {(int(r["frame"]), r["joint"]): [float(r[k]) for k in "xyz"] for r in rows}
    i = JOINT_INDEX["left_knee"]
    assert np.allclose(J[(1, "left_knee")], fused.joints[1, i], atol=1e-4)  # the exports hold the result
    e = summary["error_mm"]
    assert e["per_frame"][3:] == b["error_mm"]["forward"]["per_frame"][3:]


def test_the_modes_of_the_option():
    from mvpose.take import backward_mode

    assert [backward_mode(v) for v in (True, False, "start", "full", "none")] == ["full", "none", "start", "full", "none"]
    with pytest.raises(ValueError, match="unknown backward pass"):
        backward_mode("both")


def test_a_repaired_frame_keeps_its_forward_fit_unless_the_backward_one_explains_it_better():
    from mvpose.fit.backward import repair

    a = standing_params(SK)
    b = a.copy()
    b[PARAM_INDEX["left_thigh.rx"]] += 0.2
    out = repair(_fit(a, 0.6), _fit(b, 0.5), SK)
    assert out.source == "forward" and np.array_equal(out.params, a) and out.disagreement_m > 0.05
    out = repair(_fit(a, 0.5), _fit(b, 0.6), SK)
    assert out.source == "fused"  # better explained and close: the two passes' mean, as fuse gives
    assert np.allclose(out.joints, fuse(_fit(a, 0.5), _fit(b, 0.6), SK).joints)
    c = a.copy()
    c[PARAM_INDEX["right_thigh.rx"]] += 1.2  # the backward pass lost a leg: however it scores,
    out = repair(_fit(a, 0.5), _fit(c, 0.9), SK)  # the forward fit stands
    assert out.source == "forward" and np.array_equal(out.params, a) and out.disagreement_m > AGREE_M


def test_a_start_longer_than_the_repair_keeps_is_left_as_fitted(monkeypatch, tmp_path):
    """The start repair keeps the views of the take's first START_REPAIR_MAX_S only (memory);
    a bad start longer than that is not repaired, and the summary says why."""
    from tests.conftest import SMALL_RUN

    import mvpose.fit.backward as backward
    import mvpose.take as take
    from mvpose.options import RunOptions
    from mvpose.pipeline import run

    monkeypatch.setattr(backward, "start_to_repair", lambda scores: 4)
    monkeypatch.setattr(take, "START_REPAIR_MAX_S", 2.5 / 25)  # the views of two frames at 25 fps
    summary = run(RunOptions(synth=SMALL_RUN, save=tmp_path / "run.rrd"))
    b = summary["backward"]
    assert not b["on"] and b["mode"] == "start" and "longer than the repair keeps" in b["note"]
    from mvpose.export import trajectory_from_recording

    _, _, holds = trajectory_from_recording(tmp_path / "run.rrd")
    assert "fused" not in holds  # nothing tracked again: the recording holds the forward pass only


def _walk(n, swing=0.35):
    """n poses of a standing skeleton whose thighs swing in opposition (0.08 rad a frame)."""
    base = standing_params(SK)
    out = []
    for t in range(n):
        p = base.copy()
        p[PARAM_INDEX["left_thigh.rx"]] = swing * np.sin(0.4 * t)
        p[PARAM_INDEX["right_thigh.rx"]] = -swing * np.sin(0.4 * t)
        out.append(p)
    return out


def test_a_jump_is_where_a_limb_joint_moves_faster_than_walking_and_the_splice_removes_it():
    from mvpose.fit.backward import JUMP_SPEED, jumps, limb_speed, splice
    from mvpose.fit.poses import swap_leg_params

    poses = _walk(12)
    truth = [_fit(p, 0.9, frame=t) for t, p in enumerate(poses)]
    assert jumps([f.joints for f in truth], 25.0) == []  # a walk's swing is under the jump speed
    # the legs exchanged where they cross (frame 8: the swing's zero), put back three frames later
    wrong = [_fit(swap_leg_params(p), 0.9, frame=t) if 8 <= t <= 10 else f for t, (p, f) in enumerate(zip(poses, truth))]
    speeds = [limb_speed(a.joints, b.joints, 25.0) for a, b in zip(wrong[:-1], wrong[1:])]
    assert max(speeds) > JUMP_SPEED
    assert jumps([f.joints for f in wrong], 25.0) == [11]  # the legs put back at frame 11, not taken off
    # the frames before the jump, nearest first: forward (legs exchanged over 8-10), backward (right)
    fw = wrong[10::-1]
    bw = truth[10::-1]
    m, worst = splice(fw, bw, truth[11].joints, 25.0)
    assert worst < JUMP_SPEED and m >= 3  # at least the three exchanged frames handed to the backward track
