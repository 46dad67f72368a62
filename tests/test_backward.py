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
