"""The fit's self-check without ground truth (mvpose.fit.quality) and the tracker's multi-start."""
from __future__ import annotations


import numpy as np
import pytest

from mvpose.fit.quality import FitQuality, fit_quality, summarise
from mvpose.fit.stages import FitConfig, fit_frame, swap_leg_params
from mvpose.fit.track import POSE_HYPOTHESES, Tracker, pose_hypothesis, swap_arm_params, turned_params
from mvpose.skeleton import Skeleton, forward_kinematics

from capsule_world import oracle_views, ring_rig, walking_pose

W, H = 320, 240


@pytest.fixture(scope="module")
def world():
    rig = ring_rig(2.2, (W, H))  # above the head, looking down
    sk = Skeleton.default(1.75)
    p = walking_pose(sk)
    feats = oracle_views(forward_kinematics(p, sk), rig)
    return rig, sk, p, feats


def test_fit_quality_of_the_true_pose_is_high(world):
    rig, sk, p, feats = world
    q = fit_quality(feats, rig, sk, p, frame=7)
    assert isinstance(q, FitQuality) and q.frame == 7
    assert set(q.iou) == {c.name for c in rig}
    assert q.min > 0.75 and q.mean > 0.8, q.iou
    assert q.min <= q.mean <= max(q.iou.values())
    # joints given directly: the same figures
    q2 = fit_quality(feats, rig, sk, joints=forward_kinematics(p, sk))
    assert q2.iou == q.iou


@pytest.mark.parametrize("index,delta", [(19, 1.3), (6, -0.9), (5, 1.0), (0, 0.15)],
                         ids=["arm_swung", "leg_swung", "turned_1rad", "moved_15cm"])
def test_fit_quality_falls_when_the_pose_is_wrong(world, index, delta):
    rig, sk, p, feats = world
    good = fit_quality(feats, rig, sk, p).mean
    wrong = p.copy()
    wrong[index] += delta
    bad = fit_quality(feats, rig, sk, wrong).mean
    assert bad < good - 0.04, (good, bad)


def test_fit_quality_cost_per_sample_and_summary(world):
    rig, sk, p, feats = world
    cfg = FitConfig.named("robust")
    ff = fit_frame(feats, rig, sk, p, config=cfg)
    q = fit_quality(feats, rig, sk, ff.params, stages=ff.stages, n_samples=cfg.objective.n_samples, frame=3)
    assert set(q.cost_per_sample) == {"torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"}
    assert all(np.isfinite(v) and v >= 0 for v in q.cost_per_sample.values())
    wrong = p.copy()
    wrong[0] += 0.2
    s = summarise([q, fit_quality(feats, rig, sk, wrong, frame=4), None])
    assert s["frames"] == [3, 4] and len(s["per_frame"]) == 2
    assert s["per_frame"][1] < s["per_frame"][0]
    assert s["min"] <= s["mean"] and set(s["per_camera"]) == set(q.iou)
    assert summarise([]) is None


def test_limb_exchanges_are_involutions(world):
    _, sk, p, _ = world
    for f in (swap_arm_params, swap_leg_params):
        q = f(p)
        assert not np.allclose(q, p)
        np.testing.assert_allclose(f(q), p)
    t = turned_params(p)
    assert np.isclose(t[5] - p[5], np.pi)
    for name in POSE_HYPOTHESES:
        h = pose_hypothesis(p, name)
        np.testing.assert_allclose(h[:6], p[:6])


def test_tracker_recovers_a_lost_track(world):
    """A track knocked off (the prediction 1.5 rad off in yaw and 40 cm aside) is noticed by the
    self-check and refitted from several starts; the kept fit explains the views again."""
    rig, sk, p, feats = world
    tr = Tracker(rig, config=FitConfig.named("robust"), skeleton=sk)
    tr.history = [p.copy()]  # tracking already (the initialisation is tested elsewhere)
    for k in range(3):
        ff = tr.step(feats, frame=k)
        assert ff.quality is not None and ff.quality.frame == k
    good = ff.quality.mean
    wrong = p.copy()
    wrong[5] += 1.5
    wrong[0] += 0.4
    tr.history = [wrong.copy(), wrong.copy()]
    ff = tr.step(feats, frame=3)
    assert tr.restarts and tr.restarts[-1][0] == 3, tr.restarts
    assert ff.quality.mean > good - 0.03, (good, ff.quality.mean)
    assert np.linalg.norm(ff.joints - forward_kinematics(p, sk), axis=1).mean() < 0.06


def test_a_cost_jump_after_a_vain_restart_waits_a_search_gap(world, monkeypatch):
    """A stage's cost that jumps (the legs crossing keep it high for some frames) restarts the
    track once; after a restart that kept the tracked fit (here: the true pose), not again
    until LIMB_SEARCH_GAP_S has passed; an IoU drop restarts it whenever it comes. The
    self-check's verdict is scripted per frame here."""
    from mvpose.fit import track as T

    rig, sk, p, feats = world
    cfg = FitConfig.named("robust").updated(track={"recheck_s": (), "arm_search_every_s": None,
                                                    "limb_search_on_loss": False})
    tr = Tracker(rig, config=cfg, skeleton=sk, fps=25.0)
    tr.history = [p.copy()]
    verdict = {3: "jump", 4: "jump", 5: "drop", 6: "jump", 9: "jump", 10: "jump", 11: "jump"}
    frame = {"now": 0}
    monkeypatch.setattr(T.Tracker, "_lost", lambda self, q: verdict.get(frame["now"]) if self._steps == frame["now"] else None)
    for k in range(1, 12):
        frame["now"] = k
        tr.step(feats, frame=k)
    gap = round(T.LIMB_SEARCH_GAP_S * 25.0)
    assert gap == 5
    assert [f for f, _ in tr.restarts] == [3, 5, 10], tr.restarts
    assert all(label == "prediction" for _, label in tr.restarts)
    # after a restart that changed the fit, the next jump is searched
    tr = Tracker(rig, config=cfg, skeleton=sk, fps=25.0)
    tr.history = [p.copy()]
    verdict = {3: "jump", 4: "jump", 5: "jump"}
    real = T.Tracker._multi_start

    def changed_at_3(self, views, ff, q, frame):
        out = real(self, views, ff, q, frame)
        return (out[0], out[1], "previous") if frame == 3 else out
    monkeypatch.setattr(T.Tracker, "_multi_start", changed_at_3)
    for k in range(1, 6):
        frame["now"] = k
        tr.step(feats, frame=k)
    assert [f for f, _ in tr.restarts] == [3, 4], tr.restarts


def test_a_turn_round_is_kept_only_when_the_walking_says_so(world):
    """Silhouettes hardly tell front from back: a start that ends facing the other way from the
    last tracked frame is refused while the person stands, or walks the way the track faces, and
    allowed when the track has been walking backwards (subject 35 was turned round by a
    re-initialisation at its third frame, 261 mm, before this rule)."""
    from dataclasses import replace

    from mvpose.fit.init import facing

    rig, sk, p, feats = world
    tr = Tracker(rig, config=FitConfig.named("robust"), skeleton=sk)
    tr.history = [p.copy()]
    ff = tr.step(feats, frame=0)
    turned = replace(ff, joints=forward_kinematics(turned_params(ff.params), sk))
    assert tr._turn_allowed(ff, ff)
    tr._pelvis.clear()
    assert tr.walking_direction() is None and not tr._turn_allowed(turned, ff)
    f = np.append(facing(ff.joints), 0.0)
    for sign, allowed in ((1.0, False), (-1.0, True)):
        tr._pelvis.clear()
        for k in range(6):
            tr._pelvis.append(ff.joints[0] + sign * 0.04 * k * f)
        np.testing.assert_allclose(tr.walking_direction(), sign * f[:2], atol=1e-9)
        assert tr._turn_allowed(turned, ff) is allowed


def test_a_limb_is_searched_again_when_it_looks_lost(world):
    """Tracker._limbs_to_search: a limb its stage saw in no view, or whose cost per sample is
    far over the other side's, is searched again, then not again within limb_search_gap_s."""
    from dataclasses import replace

    rig, sk, p, feats = world
    cfg = FitConfig.named("robust").updated(track={"arm_search_every_s": None, "limb_search_on_loss": True})
    tr = Tracker(rig, config=cfg, skeleton=sk, fps=25.0)
    tr.history = [p.copy()]
    ff = tr.step(feats, frame=0)
    q = ff.quality
    assert tr._limbs_to_search(ff, q) == ()
    hidden = replace(ff, stages=tuple(replace(st, views_used=()) if st.name == "left_arm" else st for st in ff.stages))
    assert tr._limbs_to_search(hidden, q) == ("left_arm",)
    costly = replace(q, cost_per_sample={**q.cost_per_sample, "right_leg": 3.0 * q.cost_per_sample["left_leg"]})
    assert tr._limbs_to_search(ff, costly) == ("right_leg",)
    tr._searched["left_arm"] = tr._steps  # just searched: not again for 0.2 s (5 frames at 25 fps)
    assert tr._limbs_to_search(hidden, q) == ()
    tr._steps += 5
    assert tr._limbs_to_search(hidden, q) == ("left_arm",)


def test_a_stage_that_saw_no_view_has_no_cost_per_sample(world):
    """A limb found in no view keeps its start and costs only its priors: that is no cost per
    sample, and must not read as a jump that sets off the re-initialisation."""
    from dataclasses import replace

    rig, sk, p, feats = world
    ff = fit_frame(feats, rig, sk, p, config=FitConfig.named("robust"))
    stages = tuple(replace(st, views_used=()) if st.name == "right_leg" else st for st in ff.stages)
    q = fit_quality(feats, rig, sk, ff.params, stages=stages, n_samples=30)
    assert "right_leg" not in q.cost_per_sample and "left_leg" in q.cost_per_sample


@pytest.mark.parametrize("start,margin,kept", [("reflected", 0.01, "truth"), ("truth", 0.01, "truth"),
                                               ("reflected", 0.9, "reflected")])
def test_the_first_frame_keeps_the_better_explained_of_the_initialisation_and_its_reflection(
        world, monkeypatch, start, margin, kept):
    """With ``init_poses`` the first frame is also fitted from the initialisation reflected
    (turned round, left and right exchanged), kept only if its fit explains the views better by
    ``reinit_margin``. Here the initialisation is the truth or its reflection."""
    import mvpose.fit.init as init_mod
    from mvpose.fit.init import Initialisation, reflected_params

    rig, sk, p, feats = world
    poses = {"truth": p, "reflected": reflected_params(p, sk)}
    assert abs(poses["reflected"][5] - p[5]) > 2.0

    def fake_initialise(views, rig_, *, config, skeleton=None, **kw):
        q = poses[start]
        return Initialisation(q.copy(), sk, forward_kinematics(q, sk), {})

    monkeypatch.setattr(init_mod, "initialise", fake_initialise)
    cfg = FitConfig.named("robust").updated(init={"poses": True}, track={"facing_from_motion": False, "reinit_margin": margin},
                                            search={"stages": ("head",), "swap_legs": False})  # the torso stays as started
    tr = Tracker(rig, config=cfg, skeleton=sk)
    ff = tr.step(feats, frame=0)
    assert [t[1] for t in tr.tried[:2]] == ["initialisation", "initialisation reflected"]
    ious = {t[1]: t[2] for t in tr.tried[:2]}
    assert abs(ious["initialisation"] - ious["initialisation reflected"]) > 0.1, ious
    assert abs(float(ff.params[5]) - poses[kept][5]) < 0.05, (start, margin, ff.params[5], tr.tried[:2])


def test_an_exchanged_start_refits_only_the_exchanged_limbs(world):
    """The multi-start's limbs-exchanged starts refit those limbs alone: the rest of the pose,
    its stage results and costs stay as tracked, and the cost adds up."""
    from mvpose.skeleton import stage_params

    rig, sk, p, feats = world
    tr = Tracker(rig, config=FitConfig.named("robust"), skeleton=sk)
    tr.history = [p.copy()]
    ff = tr.step(feats, frame=0)
    legs = ("left_leg", "right_leg")
    alt = tr._refit_stages(feats, ff, swap_leg_params(ff.params), legs, 0, None)
    idx = sorted(set(stage_params("left_leg")) | set(stage_params("right_leg")))
    rest = [i for i in range(len(p)) if i not in idx]
    np.testing.assert_array_equal(alt.params[rest], ff.params[rest])
    assert [s.name for s in alt.stages][-2:] == list(legs)
    kept = [s for s in alt.stages if s.name not in legs]
    assert kept == [s for s in ff.stages if s.name not in legs]
    assert alt.cost == pytest.approx(sum(s.search.cost for s in alt.stages))


def test_a_recheck_refits_from_the_other_starts_a_track_wrong_from_its_start(world):
    """FitConfig.recheck_s: a track wrong from its first frame is as wrong in the recent past the
    self-check compares with, so the early steps named there are refitted from the multi-start's
    starts whatever the self-check says. Here the track starts with the legs exchanged: without
    the recheck nothing notices and it stays so; with it the exchange is undone at that step."""
    rig, sk, p, feats = world
    true_joints = forward_kinematics(p, sk)
    out = {}
    for recheck in ((), (0.12,)):
        cfg = FitConfig.named("robust").updated(track={"recheck_s": recheck})
        tr = Tracker(rig, config=cfg, skeleton=sk, fps=25.0)
        tr.history = [swap_leg_params(p), swap_leg_params(p)]  # tracking from a wrong start
        for k in range(4):
            ff = tr.step(feats, frame=k)
        out[recheck] = (list(tr.restarts), np.linalg.norm(ff.joints - true_joints, axis=1).mean())
    assert out[()][0] == [] and out[()][1] > 0.08, out
    # 0.12 s at 25 fps is the third tracked step (here frame 2: frame 0 is tracked too)
    assert out[(0.12,)][0] == [(2, "legs_exchanged")], out
    assert out[(0.12,)][1] < 0.03, out
