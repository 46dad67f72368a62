"""The height from the fit's own objective (mvpose.fit.proportions, TrackConfig.height_profile):
known heights recovered on a rendered frame, and the tracker taking it over the crown's."""
import numpy as np
import pytest

from mvpose.fit.config import FitConfig
from mvpose.fit.poses import params_from_joints
from mvpose.fit.proportions import HEIGHT_MARGIN, height_profile, rescaled
from mvpose.skeleton import DEFAULT_PROPORTIONS, JOINT_INDEX, PARAM_INDEX, Skeleton, forward_kinematics, standing_params


def test_rescaled_keeps_the_angles_and_scales_the_pelvis_height():
    p = standing_params(Skeleton.default(1.6), xy=(0.3, -0.2), yaw=0.4)
    q = rescaled(p, 1.6, 1.8)
    tz = PARAM_INDEX["torso.tz"]
    assert q[tz] == pytest.approx(p[tz] * 1.8 / 1.6)
    assert np.array_equal(np.delete(q, tz), np.delete(p, tz))
    # the standing pose stays standing on the same floor: the ankles keep their height's share
    a = forward_kinematics(p, Skeleton.default(1.6))[JOINT_INDEX["left_ankle"], 2] / 1.6
    b = forward_kinematics(q, Skeleton.default(1.8))[JOINT_INDEX["left_ankle"], 2] / 1.8
    assert a == pytest.approx(b, abs=1e-9)


@pytest.fixture(scope="module")
def first_frame():
    """The small run's first frame: its rig, prior-free views, the true joints and height."""
    from mvpose.options import RunOptions
    from mvpose.workers import LocalSource
    from tests.conftest import SMALL_RUN

    src = LocalSource(RunOptions(synth=SMALL_RUN, fit=False), prefetch=False)
    try:
        fr = next(iter(src.frames()))
    finally:
        src.close()
    gt = np.asarray(fr.gt_joints, float)
    shin = np.linalg.norm(gt[JOINT_INDEX["left_knee"]] - gt[JOINT_INDEX["left_ankle"]])
    return src.rig, fr.views, gt, float(shin / DEFAULT_PROPORTIONS["left_shin"])


@pytest.mark.parametrize("start", [0.93, 1.06])
def test_the_profile_finds_a_rendered_subjects_height(first_frame, start):
    """The true pose placed on a skeleton 7 % too short or 6 % too tall: the profile comes back
    towards the true height, to within 4 % (measured at 640x360: 0.968 and 1.002 of it; from 0.96
    it gives 0.972, from 1.04 0.996; the full-size default sequence's first frame 0.989)."""
    rig, views, gt, truth = first_frame
    h0 = truth * start
    pose = params_from_joints(gt, Skeleton.default(h0))
    prof = height_profile([(views, pose)], rig, h0, FitConfig.named("robust"))
    assert abs(prof.height / truth - 1.0) < 0.04, (prof.height, truth)
    assert abs(prof.height - truth) < 0.6 * abs(h0 - truth)
    assert len(prof.heights) == len(prof.costs) == 5 and min(prof.costs) == prof.costs[int(np.argmin(prof.costs))]


def test_the_tracker_takes_the_profiles_height_over_a_short_crown(first_frame):
    from mvpose.features import relabel
    from mvpose.fit.track import Tracker

    rig, views, gt, truth = first_frame
    on = Tracker(rig, config=FitConfig.named("robust"), relabel=relabel)
    off = Tracker(rig, config=FitConfig.named("robust").updated(track={"height_profile": False}), relabel=relabel)
    on.step(views, frame=0)
    off.step(views, frame=0)
    (frame, prof), = on.height_profiles
    assert frame == 0 and on.height_seconds > 0 and off.height_profiles == []
    # the crown of a walking first frame is short; the profile is nearer the truth
    assert abs(on.skeleton.height - truth) < abs(off.skeleton.height - truth)
    assert on.skeleton.height == pytest.approx(prof.height) and prof.height > off.skeleton.height * (1 + HEIGHT_MARGIN)
