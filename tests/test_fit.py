"""Tests of mvpose.fit: Nelder-Mead, the objective, the six-stage fit, initialisation, export."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.optimize as so

from mvpose.cameras import Camera, Rig
from mvpose.evaluate import PAPER_TABLE2, frame_error, joint_errors, table2
from mvpose.features.silhouette import Silhouette, body_keypoints, cut_borders, near_border
from mvpose.features.types import LimbSides, ViewFeatures
from mvpose.fit.export import read_csv, read_trc, write_csv, write_trc
from mvpose.fit.init import params_from_joints, robust_triangulate
from mvpose.fit.neldermead import minimize
from mvpose.fit.objective import ObjectiveConfig, StageObjective, prepare_frame
from mvpose.fit.stages import FitConfig, SearchConfig, fit_frame, predicted_joints_2d, swap_leg_params
from mvpose.skeleton import JOINTS, Skeleton, forward_kinematics, skeleton_from_joints, stage_params

from capsule_world import oracle_views, ring_rig, walking_pose

# ------------------------------------------------------------------------------------------
# Nelder-Mead
# ------------------------------------------------------------------------------------------
FUNCS = {
    "rosenbrock": (lambda x: 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2, [-1.2, 1.0], [[1.0, 1.0]]),
    "bowl": (lambda x: float(np.sum((np.arange(1, 5) * (x - np.array([1.0, -2.0, 0.5, 3.0]))) ** 2)),
             [0.0, 0.0, 0.0, 0.0], [[1.0, -2.0, 0.5, 3.0]]),
    "himmelblau": (lambda x: (x[0] ** 2 + x[1] - 11) ** 2 + (x[0] + x[1] ** 2 - 7) ** 2, [0.0, 0.0],
                   [[3.0, 2.0], [-2.805118, 3.131312], [-3.779310, -3.283186], [3.584428, -1.848127]]),
    "beale": (lambda x: (1.5 - x[0] + x[0] * x[1]) ** 2 + (2.25 - x[0] + x[0] * x[1] ** 2) ** 2
              + (2.625 - x[0] + x[0] * x[1] ** 3) ** 2, [1.0, 1.0], [[3.0, 0.5]]),
}


@pytest.mark.parametrize("name", list(FUNCS))
def test_neldermead_reaches_known_minimum_like_scipy(name):
    f, x0, minima = FUNCS[name]
    r = minimize(f, x0, step=0.1, xtol=1e-8, max_iter=20000)
    assert r.converged
    assert min(np.linalg.norm(r.x - np.asarray(m)) for m in minima) < 1e-4
    sim = np.asarray(x0, float) + np.vstack([np.zeros(len(x0)), 0.1 * np.eye(len(x0))])
    s = so.minimize(f, x0, method="Nelder-Mead", options=dict(initial_simplex=sim, xatol=1e-9, fatol=1e-14, maxiter=20000))
    assert np.linalg.norm(r.x - s.x) < 1e-4
    assert r.cost <= s.fun + 1e-8
    # the trace: sorted simplices, initial first
    assert r.steps[0] == "init" and r.simplices.shape == (r.n_iterations, len(x0) + 1, len(x0))
    assert np.all(np.diff(r.costs, axis=1) >= 0)
    assert np.all(np.diff(r.costs[:, 0]) <= 1e-12)  # the best cost never increases
    assert set(r.steps[1:]) <= {"reflect", "expand", "contract_outside", "contract_inside", "shrink"}


def test_neldermead_same_path_as_scipy_on_rosenbrock():
    f, x0, _ = FUNCS["rosenbrock"]
    r = minimize(f, x0, step=0.1, xtol=1e-8)
    sim = np.asarray(x0, float) + np.vstack([np.zeros(2), 0.1 * np.eye(2)])
    s = so.minimize(f, x0, method="Nelder-Mead",
                    options=dict(initial_simplex=sim, xatol=1e-8, fatol=1e-300, return_all=True))
    # the same coefficients and rules: the best vertex follows scipy's for the first iterations
    k = 60
    np.testing.assert_allclose(r.simplices[1:k, 0], np.asarray(s.allvecs)[1:k], atol=1e-10)


def test_neldermead_stops_when_the_embedded_points_stop_moving():
    # x[1] moves nothing: without the embedding the simplex never shrinks along it to xtol
    f = lambda x: float((x[0] - 1.0) ** 2)  # noqa: E731
    plain = minimize(f, [0.0, 0.0], step=0.5, xtol=1e-6, max_evals=400)
    emb = minimize(f, [0.0, 0.0], step=0.5, xtol=1e-6, max_evals=400,
                   embed=lambda x: np.array([[x[0], 0.0]]), etol=1e-4)
    assert emb.converged and emb.n_evals < plain.n_evals
    assert abs(emb.x[0] - 1.0) < 1e-4
    # the embedded test only adds a way to stop: with etol 0 the search is the plain one
    same = minimize(f, [0.0, 0.0], step=0.5, xtol=1e-6, max_evals=400, embed=lambda x: x[None], etol=0.0)
    np.testing.assert_array_equal(same.simplices, plain.simplices)


def test_neldermead_limits_and_steps():
    r = minimize(lambda x: float(x @ x), np.ones(3), step=[0.5, 0.2, 0.1], xtol=1e-12, max_iter=5)
    assert not r.converged and r.n_iterations == 6
    with pytest.raises(ValueError):
        minimize(lambda x: 0.0, [0.0], step=0.0)


# ------------------------------------------------------------------------------------------
# a capsule world: known pose, 3 small views
# ------------------------------------------------------------------------------------------
W, H = 480, 270
GOOD = ObjectiveConfig(min_side_ratio=0.35, pointwise=True, inside=1.0, context=True, anchors=0.3, limits=1.0)


def _rig():
    return ring_rig(1.3, (W, H))


@pytest.fixture(scope="module")
def world():
    rig = _rig()
    sk = Skeleton.default(1.75)
    p = walking_pose(sk)
    J = forward_kinematics(p, sk)
    return rig, sk, p, J, oracle_views(J, rig)


def test_oracle_features(world):
    rig, sk, p, J, feats = world
    for vf in feats:
        assert isinstance(vf, ViewFeatures)
        assert vf.silhouette.mask.shape == (H, W) and vf.silhouette.area > 1000
        assert {"root", "head_top", "foot_a"} <= set(vf.silhouette.keypoints)
        assert set(vf.contour.sides) == {"head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"}
        for s in vf.contour.sides.values():
            assert s.side1.shape[1:] == (2,) and s.side2.shape[1:] == (2,)
        assert vf.contour.sides["head"].visible and vf.contour.sides["torso"].visible
    # root keypoint near the projected pelvis
    for c, vf in zip(rig, feats):
        assert np.linalg.norm(vf.silhouette.keypoints["root"] - c.project(J[0])) < 25


def test_objective_paper_definition(world):
    """F = sum over views of |sum d1 - sum d2| with d the nearest-side distances of 100 samples."""
    rig, sk, p, J, feats = world
    oc = ObjectiveConfig()
    prep = prepare_frame(feats, rig, oc)
    idx = stage_params("right_leg")
    obj = StageObjective(prep, sk, p, "right_leg", idx, oc)
    cost = obj(p[list(idx)])
    samples = obj.samples(p[list(idx)])
    assert samples and all(s.points.shape == (100, 2) for s in samples)
    manual = 0.0
    for s in samples:
        side = feats[[vf.camera for vf in feats].index(s.camera)].contour.sides["right_leg"]
        d1 = np.min(np.linalg.norm(s.points[:, None] - side.side1[None], axis=-1), axis=1)
        d2 = np.min(np.linalg.norm(s.points[:, None] - side.side2[None], axis=-1), axis=1)
        np.testing.assert_allclose(d1, s.d1, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(s.points - s.nearest1, axis=1), s.d1, atol=1e-9)
        manual += abs(d1.sum() - d2.sum())
    assert cost == pytest.approx(manual)
    # samples are the projected 3D samples (distortion-aware): endpoints = projected joints
    s0 = [s for s in samples if s.bone == "right_thigh"][0]
    cam = rig[s0.camera]
    np.testing.assert_allclose(s0.points[0], cam.project(J[JOINTS.index("right_hip")]), atol=1e-9)
    # moving the leg away raises the cost
    q = p.copy()
    q[10] += 0.4
    assert obj(q[list(idx)]) > cost


@pytest.mark.parametrize("stage", ["torso", "head", "left_arm", "right_leg"])
def test_distance_transform_lookup_matches_the_trees(world, stage):
    """lookup="dt" (eq. 4's sides by bilinear distance-transform lookups, batched over views)
    gives the KD-tree sides' values within 0.2 % at full resolution (measured: at most 0.1 %),
    with every term of the robust preset (the other terms go through the maps either way), near
    and far from the optimum; the recorded samples are the exact tree ones. (At the preset's
    dt_scale=0.5 the side rasterisation moves each side by up to 1 px: ~10 % of the small optimum
    cost in these 480x270 views, ~1 % at 1080p.)"""
    rig, sk, p, J, feats = world
    base = replace(FitConfig.named("robust").objective, anchors=0.3, dt_scale=1.0)
    tree, dt = replace(base, lookup="tree"), replace(base, lookup="dt")
    pose = {c.name: predicted_joints_2d(p, sk, c) for c in rig}
    pt, pd = prepare_frame(feats, rig, tree, pose_2d=pose), prepare_frame(feats, rig, dt, pose_2d=pose)
    assert pt.maps is not None and pd.maps is not None
    idx = stage_params(stage)
    ot = StageObjective(pt, sk, p, stage, idx, tree, reference=p)
    od = StageObjective(pd, sk, p, stage, idx, dt, reference=p)
    assert not ot._fast and od._fast  # the backend of the sides, chosen once
    rng = np.random.default_rng(1)
    x0 = p[list(idx)]
    for k in range(6):
        x = x0 + rng.normal(0, 0.04 * k, len(idx))
        a, b = ot(x), od(x)
        assert b == pytest.approx(a, rel=0.002, abs=0.0), (k, a, b)
    sd, st = od.samples(x0), ot.samples(x0)
    assert len(sd) == len(st) and all(np.array_equal(u.d1, v.d1) for u, v in zip(sd, st))


@pytest.mark.parametrize("stage", ["torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"])
def test_stage_kinematics_equal_full_forward_kinematics(world, stage):
    rig, sk, p, J, feats = world
    cfg = FitConfig.named("robust").objective
    prep = prepare_frame(feats, rig, cfg, pose_2d={c.name: predicted_joints_2d(p, sk, c) for c in rig})
    idx = list(stage_params(stage))
    obj = StageObjective(prep, sk, p, stage, idx, cfg)
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = p.copy()
        q[idx] += rng.normal(0, 0.3, len(idx))
        # (in the torso stage the planted arms' angles are the IK's: ObjectiveConfig.plant)
        np.testing.assert_allclose(obj.joints(q[idx]), forward_kinematics(obj.full_params(q[idx]), sk), atol=1e-6)
        if stage != "torso":
            np.testing.assert_allclose(obj.joints(q[idx]), forward_kinematics(q, sk), atol=1e-12)


def test_torso_stage_with_planted_arms_leaves_the_hands_unless_it_tilts(world):
    rig, sk, p, J, feats = world
    cfg = FitConfig.named("robust").objective
    assert cfg.plant == ("left_arm", "right_arm")
    idx = list(stage_params("torso"))
    p = p.copy()
    p[[22, 28]] = 0.8  # elbows bent: the hands within reach of a moved shoulder
    J = forward_kinematics(p, sk)
    obj = StageObjective(prepare_frame(feats, rig, cfg), sk, p, "torso", idx, cfg)
    hands = [JOINTS.index("left_hand"), JOINTS.index("right_hand")]
    x0 = p[idx].copy()
    np.testing.assert_allclose(obj.joints(x0), J, atol=1e-6)  # unmoved: the start pose
    q = x0 + [0.03, -0.02, -0.06, 0.0, 0.0, 0.0]  # the torso shifted and lowered 6 cm
    got = obj.joints(q)
    np.testing.assert_allclose(got[hands], J[hands], atol=1e-6)  # the hands stay
    assert np.isclose(got[JOINTS.index("neck"), 2] - J[JOINTS.index("neck"), 2], -0.06)
    q = x0 + [0.0, 0.0, 0.0, 0.0, 0.0, 0.3]  # turned about the vertical: the hands stay
    np.testing.assert_allclose(obj.joints(q)[hands], J[hands], atol=1e-6)
    q = x0 + [0.0, 0.0, 0.0, 0.15, 0.0, 0.0]  # tilted: the hands tilt with it about the pelvis
    rigid = forward_kinematics(np.r_[q, p[6:]], sk)
    np.testing.assert_allclose(obj.joints(q)[hands], rigid[hands], atol=1e-6)
    # the fitted parameters reproduce the planted joints
    x = x0 + [0.03, -0.02, 0.08, 0.1, -0.05, 0.2]
    np.testing.assert_allclose(forward_kinematics(obj.full_params(x), sk), obj.joints(x), atol=1e-6)


def test_torso_stage_without_context_moves_only_its_own_joints(world):
    # the paper's objective: the torso stage places the pelvis and the neck; the rest stays put
    rig, sk, p, J, feats = world
    cfg = FitConfig.named("paper").objective
    idx = list(stage_params("torso"))
    obj = StageObjective(prepare_frame(feats, rig, cfg), sk, p, "torso", idx, cfg)
    q = p.copy()
    q[idx] += [0.05, -0.02, 0.03, 0.2, -0.1, 0.4]
    got, full = obj.joints(q[idx]), forward_kinematics(q, sk)
    moved = obj.moved_joints()
    assert sorted(JOINTS[i] for i in moved) == ["neck", "pelvis"]
    np.testing.assert_allclose(got[moved], full[moved], atol=1e-12)
    rest = [i for i in range(len(JOINTS)) if i not in moved]
    np.testing.assert_array_equal(got[rest], J[rest])


def test_fit_recovers_pose_from_perturbed_start(world):
    rig, sk, p, J, feats = world
    rng = np.random.default_rng(3)
    start = p.copy()
    start[:3] += rng.normal(0, 0.01, 3)
    start[6:] += rng.normal(0, 0.05, 23)
    cfg = FitConfig(objective=GOOD)
    ff = fit_frame(feats, rig, sk, start, config=cfg)
    errors = joint_errors(ff.joints, J)
    start_errors = joint_errors(forward_kinematics(start, sk), J)
    assert errors.mean() < start_errors.mean()
    # the paper's exact objective cannot do this (the torso drifts along its own axis: ~100 mm);
    # these options recover all but the right clavicle (measured: mean 15.3 mm, the right
    # shoulder 60.8 mm, every joint listed here under 12 mm)
    legs = [JOINTS.index(n) for n in ("left_knee", "left_ankle", "right_knee", "right_ankle", "neck", "head",
                                      "left_shoulder", "left_elbow", "left_hand")]
    assert np.all(errors[legs] < 20.0), errors[legs]
    assert errors.mean() < 20.0, errors
    assert [s.name for s in ff.stages] == ["torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"]
    assert ff.params.shape == (29,) and ff.joints.shape == (15, 3)


def test_limb_hidden_in_one_view_is_fitted_from_the_others(world):
    rig, sk, p, J, feats = world
    hidden = []
    for vf in feats:
        sides = dict(vf.contour.sides)
        if vf.camera == "c0":
            s = sides["left_leg"]
            sides["left_leg"] = LimbSides("left_leg", s.side1, s.side2, visible=False)
        hidden.append(ViewFeatures(vf.camera, vf.silhouette, vf.skin,
                                   type(vf.contour)(vf.contour.points, vf.contour.labels, sides, vf.contour.keypoints)))
    start = p.copy()
    start[6:10] += np.array([0.08, -0.06, 0.05, 0.1])
    ff = fit_frame(hidden, rig, sk, start, config=FitConfig(objective=GOOD, search=SearchConfig(stages=("left_leg",))))
    st = ff.stages[0]
    assert "c0" not in st.views_used and len(st.views_used) == 2
    assert all(s.camera != "c0" for s in st.samples)
    errors = joint_errors(ff.joints, J)
    start_errors = joint_errors(forward_kinematics(start, sk), J)
    k, a = JOINTS.index("left_knee"), JOINTS.index("left_ankle")
    assert errors[k] + errors[a] < start_errors[k] + start_errors[a]
    # from two views the knee is only roughly recovered: measured knee 30.9 mm, ankle 4.3 mm
    # (from 37.7 / 117.5 mm at the start)
    assert errors[k] < HIDDEN_KNEE_BOUND_MM, errors[k]
    assert errors[a] < HIDDEN_ANKLE_BOUND_MM, errors[a]


HIDDEN_KNEE_BOUND_MM = 42.0  # measured 30.9 x 1.2 + 5
HIDDEN_ANKLE_BOUND_MM = 10.0  # measured 4.3 x 1.2 + 5


def test_facing_from_face_skin(world):
    """The face skin's size per view, largest where the face looks, gives the yaw (front and
    back are not confused); with the face in no view it cannot tell."""
    from mvpose.features.types import Ellipse
    from mvpose.fit.init import facing_from_face

    rig, sk, p, J, feats = world
    head = J[JOINTS.index("head")]
    for yaw in np.deg2rad([0.0, 100.0, 200.0, 290.0]):
        face = np.array([-np.sin(yaw), np.cos(yaw)])
        views = []
        for c, vf in zip(rig, feats):
            C = -c.R.T @ c.t
            d = (C[:2] - head[:2]) / np.linalg.norm(C[:2] - head[:2])
            z = float(c.depth(head[None])[0])
            area = max(0.0, 0.012 + 0.01 * float(face @ d)) * (c.K[0, 0] / z) ** 2  # metric area -> px
            ells = (Ellipse(np.zeros(2), np.ones(2), 0.0, np.zeros((2, 2)), int(area), "face"),) if area > 1 else ()
            views.append(replace(vf, skin=replace(vf.skin, ellipses=ells)))
        est = facing_from_face(views, rig, head)
        assert est is not None and abs(np.angle(np.exp(1j * (est - yaw)))) < np.deg2rad(5), (np.rad2deg(yaw), est)
    none = [replace(vf, skin=replace(vf.skin, ellipses=())) for vf in feats]
    assert facing_from_face(none, rig, head) is None


def test_tracker_initialises_then_tracks_a_moving_capsule_person(world):
    """The pipeline's calls: priors() is None per camera before the first frame and the
    predicted 2D joints after; step() initialises (facing found), then tracks a walk-like motion."""
    from mvpose.fit.track import Tracker

    rig, sk, p, J, feats = world
    tr = Tracker(rig, config=FitConfig.named("robust"), skeleton=sk)
    assert tr.priors() == {c.name: None for c in rig}
    errs = []
    for k in range(3):
        q = p.copy()
        q[0] += 0.03 * k
        q[6] += 0.05 * k
        q[10] -= 0.05 * k
        Jk = forward_kinematics(q, sk)
        views = oracle_views(Jk, rig)
        ff = tr.step(views, frame=k)
        errs.append(joint_errors(ff.joints, Jk).mean())
        pri = tr.priors()
        assert set(pri) == {c.name for c in rig} and set(pri[rig[0].name]) == set(JOINTS)
    assert tr.skeleton is sk and len(tr.history) == 3
    assert max(errs) < 35.0, errs  # ~28-30 mm (capsule world, real oracle-feature limits)


def test_predicted_joints_2d(world):
    rig, sk, p, J, feats = world
    d = predicted_joints_2d(p, sk, rig[0])
    assert set(d) == set(JOINTS)
    np.testing.assert_allclose(d["head"], rig[0].project(J[8]))


def test_robust_triangulation_rejects_a_bad_view():
    rig = Rig(tuple(Camera.look_at(f"c{k}", [4 * np.cos(a), 4 * np.sin(a), 1.5], [0, 0, 1], 600, (640, 480))
                    for k, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))))
    X = np.array([0.1, -0.2, 1.1])
    uv = rig.project(X[None])[:, 0]
    uv[2] += 80.0
    uv[3] = np.nan
    Y, inl = robust_triangulate(rig, uv)
    assert np.linalg.norm(Y - X) < 1e-6 and inl.tolist() == [True, True, False, False]


def test_ik_and_skeleton_from_joints(world):
    rig, sk, p, J, feats = world
    sk2 = skeleton_from_joints(J)
    for k, v in sk.lengths.items():
        assert sk2.lengths[k] == pytest.approx(v, abs=1e-6)
    assert sk2.hip_drop == pytest.approx(sk.hip_drop, abs=1e-6)
    q = params_from_joints(J, sk)
    assert np.max(joint_errors(forward_kinematics(q, sk), J)) < 1.0


# ------------------------------------------------------------------------------------------
# export and evaluation
# ------------------------------------------------------------------------------------------
def test_csv_and_trc_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    J = rng.normal(size=(4, 15, 3))
    write_csv(tmp_path / "j.csv", J, frames=[10, 11, 12, 13])
    fr, J2 = read_csv(tmp_path / "j.csv")
    assert fr.tolist() == [10, 11, 12, 13]
    np.testing.assert_allclose(J2, J, atol=1e-6)
    assert (tmp_path / "j.csv").read_text().splitlines()[1].startswith("10,pelvis,")
    write_trc(tmp_path / "j.trc", J, rate=25.0)
    names, fr, J3, rate = read_trc(tmp_path / "j.trc")
    assert names == list(JOINTS) and rate == 25.0 and fr.tolist() == [0, 1, 2, 3]  # Frame# = frame id
    np.testing.assert_allclose(J3, J, atol=1e-6)
    head = (tmp_path / "j.trc").read_text().splitlines()
    assert head[0].startswith("PathFileType\t4\t(X/Y/Z)")
    assert head[1].split("\t") == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                                   "OrigDataStartFrame", "OrigNumFrames"]
    assert head[2].split("\t")[4] == "m"
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_evaluation_table():
    gt = np.zeros((3, 15, 3))
    est = gt.copy()
    est[:, :, 0] = 0.01
    assert frame_error(est, gt).tolist() == pytest.approx([10.0] * 3)
    tab = table2(est, gt)
    assert tab["pelvis"]["label"] == "P1" and tab["pelvis"]["mean_dx"] == pytest.approx(10.0)
    assert tab["average"]["mean_d"] == pytest.approx(10.0)
    assert PAPER_TABLE2["per_joint"]["P9"] == 132.2 and PAPER_TABLE2["average"] == 44.4


# ------------------------------------------------------------------------------------------
# a view whose image cuts the legs off: the border is not the body's outline
# ------------------------------------------------------------------------------------------
def _cut_world():
    """Two ring cameras that see the whole capsule person, and a third (c2) aimed higher with
    a longer lens, whose image's bottom border cuts the legs at the shins."""
    sk = Skeleton.default(1.75)
    p = walking_pose(sk)
    J = forward_kinematics(p, sk)
    cams = [Camera.look_at(f"c{k}", [4 * np.sin(a), 4 * np.cos(a), 1.3], [0, 0, 0.9], f=500, size=(320, 240))
            for k, a in enumerate([0.0, 2.1])]
    cams.append(Camera.look_at("c2", [4 * np.sin(4.2), 4 * np.cos(4.2), 1.3], [0, 0, 1.5], f=700, size=(320, 240)))
    rig = Rig(tuple(cams))
    return rig, sk, p, J, oracle_views(J, rig)


def test_border_helpers():
    assert near_border([[0.5, 50], [10, 10], [99, 10], [50, 48.5], [50, 120]], (50, 100)).tolist() == \
        [True, False, True, True, True]
    m = np.zeros((50, 100), bool)
    assert cut_borders(m) == {"left": False, "right": False, "top": False, "bottom": False}
    m[20:, 40:60] = True  # legs through the bottom row
    assert cut_borders(m) == {"left": False, "right": False, "top": False, "bottom": True}
    kp = {"root": np.array([50.0, 35.0]), "head_top": np.array([50.0, 20.0]), "bottom": np.array([50.0, 49.0]),
          "foot_a": np.array([45.0, 46.0]), "knee_a": np.array([45.0, 40.0]), "crotch": np.array([50.0, 38.0])}
    sil = Silhouette(mask=m, keypoints=kp, contour=np.zeros((0, 2), np.int32), area=int(m.sum()))
    # the feet, knees and lowest row are the border's; the centroid is of what is left of the person
    assert sorted(body_keypoints(sil)) == ["crotch", "head_top"]
    m2 = np.zeros_like(m)
    m2[20:45, 40:60] = True  # the same person inside the image: all are kept but a point on the border
    kp2 = {**kp, "bottom": np.array([50.0, 44.0]), "hand_a": np.array([99.0, 30.0])}
    assert sorted(body_keypoints(Silhouette(m2, kp2, sil.contour, int(m2.sum())))) == sorted(kp)


def test_a_view_cut_by_the_image_border_gives_no_anchors_or_penalties_there():
    rig, sk, p, J, feats = _cut_world()
    assert [cut_borders(vf.silhouette.mask)["bottom"] for vf in feats] == [False, False, True]
    cfg = FitConfig.NAMED["robust"].objective
    pf = prepare_frame(feats, rig, cfg)
    whole, cut = pf.views[0], pf.views[2]
    assert {"left_ankle", "right_ankle", "pelvis"} <= set(whole.anchors)
    assert not {"left_ankle", "right_ankle", "pelvis"} & set(cut.anchors)  # the feet and centroid are the border's
    assert "head" in cut.anchors and "neck" in cut.anchors
    assert cut.outline is not None and not near_border(cut.outline, (240, 320)).any()
    assert not cut.visible["left_leg"] and not cut.visible["right_leg"]  # shins cut: too few side points off the border
    # beyond the bottom border the silhouette distance and limb channels are free in c2 only
    mp = pf.maps
    for k, free in ((0, False), (2, True)):
        gy = mp.origin[k, 1] + (np.arange(mp.size[k, 1]) + 0.5) / mp.scale
        rows = np.flatnonzero(gy >= 240)
        assert rows.size
        block = mp.maps[k][:, rows][:, :, : mp.size[k, 0]]
        if free:  # channel 0 and each limb channel built (a limb seen in the view)
            built = [c for c in range(block.shape[0]) if c == 0 or np.any(mp.maps[k, c] < 1e4)]
            assert len(built) > 1 and np.all(block[built] == 0)
        else:
            assert np.all(block[0] > 0)


def test_leg_swap_margin(world):
    """The exchanged legs are kept only if they lower the legs' cost by the margin: with the
    legs started exchanged, margin 0 swaps them back, a margin of 100 % never does."""
    rig, sk, p, J, feats = world

    start = swap_leg_params(p)
    base = FitConfig(objective=GOOD, search=SearchConfig(stages=("left_leg", "right_leg")))
    no_swap = fit_frame(feats, rig, sk, start, config=base)
    swapped = fit_frame(feats, rig, sk, start, config=base.updated(search={"swap_legs": True, "swap_legs_margin": 0.0}))
    held = fit_frame(feats, rig, sk, start, config=base.updated(search={"swap_legs": True, "swap_legs_margin": 1.0}))
    cost = lambda ff: sum(s.search.cost for s in ff.stages if s.name.endswith("_leg"))  # noqa: E731
    assert cost(swapped) < cost(no_swap)
    assert joint_errors(swapped.joints, J).mean() < joint_errors(no_swap.joints, J).mean()
    np.testing.assert_allclose(held.params, no_swap.params)
