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


# -- a static trial (mvpose run --skeleton-from) -----------------------------------------------
def _trial_joints(skeleton, n=12, seed=3):
    """Joints of ``skeleton`` in ``n`` random poses (the limbs moved, the clavicles at rest)."""
    from mvpose.skeleton import PARAMS

    rng = np.random.default_rng(seed)
    moved = [PARAM_INDEX[p] for p in PARAMS if p.split(".")[0].endswith(("upper_arm", "forearm", "thigh", "shin"))]
    out = []
    for _ in range(n):
        q = standing_params(skeleton, xy=rng.normal(size=2), yaw=float(rng.uniform(-3, 3)))
        q[moved] += rng.uniform(-0.6, 0.6, len(moved))
        out.append(forward_kinematics(q, skeleton))
    return np.stack(out)


def test_a_static_trial_gives_the_limbs_left_and_right_alike():
    from mvpose.fit.proportions import limb_lengths

    sk = Skeleton.default(1.7).with_lengths({"left_shin": 0.40, "right_shin": 0.44, "left_forearm": 0.26})
    J = _trial_joints(sk)
    J[2, JOINT_INDEX["left_knee"]] = np.nan  # a joint missing in one frame: that frame left out of two bones
    t = limb_lengths(J)
    assert t.lengths["left_shin"] == t.lengths["right_shin"] == pytest.approx(0.42)
    assert t.sides["shin"] == pytest.approx((0.40, 0.44))
    assert t.lengths["left_forearm"] == pytest.approx((0.26 + 0.180 * 1.7) / 2)
    assert t.lengths["right_thigh"] == pytest.approx(0.245 * 1.7)
    assert t.lengths["left_upper_arm"] == pytest.approx(0.172 * 1.7)
    assert t.lengths["left_clavicle"] == pytest.approx(0.100 * 1.7)  # half the shoulders' span
    assert t.lengths["right_hip"] == pytest.approx(0.055 * 1.7)  # half the hips' span
    assert set(t.lengths) == {f"{s}_{b}" for s in ("left", "right")
                              for b in ("upper_arm", "forearm", "thigh", "shin", "clavicle", "hip")}
    assert t.frames == 12 and t.spread["shin"] == pytest.approx(0.0, abs=1e-9)


def test_a_static_trial_that_cannot_be_used_says_why():
    from mvpose.fit.proportions import limb_lengths

    J = _trial_joints(Skeleton.default(1.7))
    with pytest.raises(ValueError, match="trial.csv: .* not a person's .*metres"):
        limb_lengths(J * 1000.0, where="trial.csv")  # millimetres
    only_heads = np.full_like(J, np.nan)
    only_heads[:, JOINT_INDEX["head"]] = J[:, JOINT_INDEX["head"]]
    with pytest.raises(ValueError, match="no frame has both joints of any limb"):
        limb_lengths(only_heads)
    with pytest.raises(ValueError, match=r"must be \(frames, 15, 3\)"):
        limb_lengths(J[:, :14])
    with pytest.raises(KeyError, match="left_toe"):
        Skeleton.default(1.7).with_lengths({"left_toe": 0.1})


def test_the_tracker_keeps_a_static_trials_limbs_whatever_the_height(first_frame):
    """The limbs are the trial's from the first frame's initialisation on; the crown's height
    (here grown by hand) changes the torso and head only, and no height profile is made."""
    from mvpose.features import relabel
    from mvpose.fit.track import Tracker

    rig, views, gt, truth = first_frame
    given = {"left_shin": 0.41, "right_shin": 0.41, "left_forearm": 0.27, "right_forearm": 0.27}
    tr = Tracker(rig, config=FitConfig.named("robust"), relabel=relabel, lengths=given)
    ff = tr.step(views, frame=0)
    assert tr.height_profiles == [] and {k: tr.skeleton.lengths[k] for k in given} == given
    J = np.asarray(ff.joints)
    assert np.linalg.norm(J[JOINT_INDEX["left_knee"]] - J[JOINT_INDEX["left_ankle"]]) == pytest.approx(0.41)
    h = tr.skeleton.height
    tz = tr.history[-1][PARAM_INDEX["torso.tz"]]
    tr._set_height(h * 1.05)
    assert {k: tr.skeleton.lengths[k] for k in given} == given
    assert tr.skeleton.lengths["torso"] == pytest.approx(DEFAULT_PROPORTIONS["torso"] * h * 1.05)
    # the pelvis stays on the same legs: scaled by the legs' change (thighs only), not the height's
    legs = lambda sk: sk.hip_drop + sk.lengths["left_thigh"] + sk.lengths["left_shin"]  # noqa: E731
    assert tr.history[-1][PARAM_INDEX["torso.tz"]] == pytest.approx(
        tz * legs(tr.skeleton) / legs(Skeleton.default(h).with_lengths(given)))


def test_a_run_with_a_static_trial_tracks_with_its_limbs_and_says_so(tmp_path):
    """The pipeline end to end (2 frames of the small run): the trial's lengths in the tracked
    skeleton and in the summary's ``skeleton.static_trial``, which is valid JSON (a side no
    frame gives is null, not NaN)."""
    import json

    from mvpose.options import RunOptions
    from mvpose.pipeline import run
    from mvpose.skeleton import JOINTS
    from tests.conftest import SMALL_RUN
    from dataclasses import replace

    J = _trial_joints(Skeleton.default(1.6).with_lengths({"left_shin": 0.40, "right_shin": 0.40}), n=5)
    J[:, JOINT_INDEX["right_hand"]] = np.nan  # the right forearm in no frame
    trial = tmp_path / "trial.csv"
    trial.write_text("frame,joint,x,y,z\n" + "".join(
        f"{f},{j},{x},{y},{z}\n" for f in range(len(J)) for j, (x, y, z) in zip(JOINTS, J[f]) if np.isfinite(x)))
    s = run(RunOptions(synth=replace(SMALL_RUN, frames=(0, 2, 1)), skeleton_from=trial, summary=tmp_path / "s.json"))
    got = json.loads((tmp_path / "s.json").read_text())["skeleton"]
    assert got == json.loads(json.dumps(s["skeleton"]))
    st = got["static_trial"]
    assert st["file"] == str(trial) and st["frames"] == 5
    assert st["lengths_m"]["left_shin"] == got["lengths_m"]["left_shin"] == pytest.approx(0.40, abs=1e-4)
    assert st["sides_m"]["forearm"][1] is None
    assert got["lengths_m"]["right_forearm"] == pytest.approx(0.180 * 1.6, abs=1e-4)  # the left side's
    assert got["height_profiles"] == []
    # the floor is estimated at the first frame, and the studio's z = 0 kept
    fl = got["floor"]
    assert fl["frame"] == 0 and fl["measured"] is False and fl["z_m"] == 0.0 and abs(fl["estimate_m"]) < 0.04
    assert len(fl["views_m"]) >= 2 and set(fl["agree"]) <= set(fl["views_m"])


# -- the floor (TrackConfig.floor) ------------------------------------------------------------
def _raised(rig, h):
    """The same cameras in a world whose z = 0 lies ``h`` m below the studio's floor (a person on
    a platform ``h`` high): every point's z is ``h`` more, the images the same."""
    from dataclasses import replace

    from mvpose.cameras import Rig

    up = np.array([0.0, 0.0, h])
    return Rig(tuple(replace(c, t=np.asarray(c.t, float) - np.asarray(c.R, float) @ up) for c in rig), dict(rig.metadata))


def _soles(views, edit):
    """``views`` with each one's sole keypoints (``sole_a`` / ``sole_b``) replaced by
    ``edit(camera, point)`` (dropped where it returns None), the other keypoints as they are."""
    from dataclasses import replace

    def kept(v):
        kp = {k: (edit(v.camera, q) if k.startswith("sole") else q) for k, q in v.silhouette.keypoints.items()}
        return replace(v, silhouette=replace(v.silhouette, keypoints={k: q for k, q in kp.items() if q is not None}))

    return [kept(v) for v in views]


def test_the_floor_is_found_under_the_feet(first_frame):
    """The studio's floor is z = 0: the soles give it to within the margin (measured 0.7-3.5 cm
    on the synthetic first frames); on a world 0.12 m lower they give it 0.12 m higher, exactly
    as much (the same images, the same geometry)."""
    from mvpose.fit.proportions import FLOOR_MARGIN, floor_height

    rig, views, gt, truth = first_frame
    est = floor_height(views, rig, gt, truth)
    assert est is not None and abs(est.z) < FLOOR_MARGIN and set(est.views) <= {c.name for c in rig}
    assert est.found and len(est.agree) >= max(2, (len(est.views) + 1) // 2)
    assert est.z == pytest.approx(float(np.median([est.views[n] for n in est.agree])))
    up = floor_height(views, _raised(rig, 0.12), gt + [0.0, 0.0, 0.12], truth)
    assert up.z == pytest.approx(est.z + 0.12, abs=1e-6)
    # one view's soles 60 px higher (on the wrong foot, or at the image's edge): the others
    # agree without it, and the floor stays theirs
    from mvpose.fit.proportions import FLOOR_AGREE

    odd = views[0].camera
    moved = _soles(views, lambda cam, q: q - [0.0, 60.0] if cam == odd else q)
    got = floor_height(moved, rig, gt, truth)
    assert got.views[odd] > est.views[odd] + FLOOR_AGREE and odd not in got.agree
    assert abs(got.z - est.z) < FLOOR_AGREE
    # no sole in any view (the feet cut off): no estimate
    assert floor_height(_soles(views, lambda cam, q: None), rig, gt, truth) is None
    # three views that all disagree (one's soles 60 px higher, one's 60 px lower): no floor
    assert len(views) == 3
    shift = {views[0].camera: -60.0, views[1].camera: 60.0}
    none = floor_height(_soles(views, lambda cam, q: q + [0.0, shift.get(cam, 0.0)]), rig, gt, truth)
    assert len(none.views) == 3 and not none.found and none.agree == ()


def test_the_tracker_measures_the_height_from_a_raised_floor(first_frame):
    """A person on a 0.10 m platform: without the floor the crown reads him 0.10 m taller; with
    it the floor is measured (within the margin of 0.10) and the height is the crown's above it,
    as on the studio's own floor (the height profile is then not made)."""
    from mvpose.features import relabel
    from mvpose.fit.proportions import FLOOR_MARGIN
    from mvpose.fit.track import Tracker

    rig, views, gt, truth = first_frame
    plain = FitConfig.named("robust").updated(track={"height_profile": False})
    level = Tracker(rig, config=plain, relabel=relabel)
    level.step(views, frame=0)
    assert not level.floor_measured and level.floor == 0.0 and abs(level.floor_estimate.z) < FLOOR_MARGIN
    raised = _raised(rig, 0.10)
    naive = Tracker(raised, config=plain.updated(track={"floor": False}), relabel=relabel)
    naive.step(views, frame=0)
    from mvpose.fit.poses import CROWN

    assert naive.skeleton.height == pytest.approx(level.skeleton.height + 0.10 / CROWN, abs=0.01)
    on = Tracker(raised, config=FitConfig.named("robust"), relabel=relabel)
    ff = on.step(views, frame=0)
    assert on.floor_measured and abs(on.floor - 0.10) < FLOOR_MARGIN and on.height_profiles == []
    assert abs(on.skeleton.height - level.skeleton.height) < 0.03, (on.skeleton.height, level.skeleton.height)
    # the fit stands on the raised floor: its joints are the level fit's, 0.10 m up, to within a few cm
    assert np.median(np.linalg.norm(ff.joints - gt - [0.0, 0.0, 0.10], axis=1)) < 0.06


def test_the_crown_preset_reads_the_height_from_the_crown_and_tracks_the_start_again():
    """``--preset crown`` (TrackConfig.crown_growth): the first 0.4 s read the crown against the
    fitted crown; the variant suite's base case (its subject with the clip's own proportions,
    1.643 m; the first frame's crown puts it at 1.571) asks for a skeleton some 3 % taller
    (measured: the ratio 1.036 -> 1.627 m, well clear of the 1 % margin), and the take is
    tracked from its first frame at it, in frame order. The robust preset's height stays the
    first frame's."""
    from dataclasses import replace

    from mvpose.options import RunOptions
    from mvpose.pipeline import run
    from mvpose.suite import suite_cases, synth_options

    base = next(c for c in suite_cases() if c.name == "base")
    synth = replace(synth_options(base, None), frames=(0, 12, 1))
    synth = replace(synth, select=tuple(f"cam{i + 1}" for i in range(synth.cameras)))  # all of its 3 cameras
    robust = run(RunOptions(synth=synth, backward="none"))["skeleton"]
    crown = run(RunOptions(synth=synth, backward="none", preset="crown"))
    changes = crown["skeleton"]["changes"]
    assert changes[0]["frame"] == 0 and len(changes) == 1  # tracked again from the first frame, at one height
    assert crown["skeleton"]["height_m"] > robust["height_m"] * 1.02
    assert abs(crown["skeleton"]["height_m"] - 1.643) < abs(robust["height_m"] - 1.643)
    assert crown["error_mm"]["per_frame"] and len(crown["error_mm"]["per_frame"]) == 12
    reading = crown["skeleton"]["crown"]
    assert reading["ratio"] > 1.02 and reading["frames"] == 10 and reading["to_m"] == pytest.approx(crown["skeleton"]["height_m"], abs=1e-4)
    assert robust["crown"] is None
