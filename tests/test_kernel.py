"""The compiled objective (mvpose.fit.kernel) against the plain-numpy path that defines it."""
from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from mvpose.cameras import Rig
from mvpose.fit import kernel
from mvpose.fit.config import FitConfig
from mvpose.fit.objective import StageObjective, prepare_frame
from mvpose.fit.stages import fit_frame, predicted_joints_2d
from mvpose.skeleton import STAGES, Skeleton, forward_kinematics, stage_params

from capsule_world import oracle_views, ring_rig, walking_pose

pytestmark = pytest.mark.skipif(os.environ.get("MVPOSE_KERNEL", "").lower() == "numpy", reason="MVPOSE_KERNEL=numpy")

ROBUST = FitConfig.named("robust").objective


@pytest.fixture(scope="module")
def world():
    rig = ring_rig(1.3, (480, 270))
    sk = Skeleton.default(1.75)
    p = walking_pose(sk)
    feats = oracle_views(forward_kinematics(p, sk), rig)
    return rig, sk, p, feats


def _distorted(rig: Rig) -> Rig:
    """The same rig with lens distortion (the kernel's own camera model, not the pinhole product)."""
    return Rig(tuple(replace(c, dist=np.array([-0.12, 0.03, 0.001, -0.002, 0.004])) for c in rig))


def _pair(prep, sk, p, stage, cfg, reference):
    idx = stage_params(stage)
    compiled = StageObjective(prep, sk, p, stage, idx, cfg, reference=reference)
    plain = StageObjective(prep, sk, p, stage, idx, cfg, reference=reference)
    plain.compiled = None  # the numpy path
    assert compiled.compiled is not None
    return idx, compiled, plain


@pytest.mark.parametrize("distorted", [False, True])
@pytest.mark.parametrize("stage", [name for name, _ in STAGES])
def test_kernel_equals_the_numpy_path(world, stage, distorted):
    rig, sk, p, feats = world
    if distorted:
        rig = _distorted(rig)
    pose = {c.name: predicted_joints_2d(p, sk, c) for c in rig}
    prep = prepare_frame(feats, rig, ROBUST, pose_2d=pose)
    rng = np.random.default_rng(7)
    ref = p + rng.normal(0, 0.05, p.shape)
    idx, compiled, plain = _pair(prep, sk, p, stage, ROBUST, ref)
    x0 = p[list(idx)]
    for k in range(25):
        x = x0 + rng.normal(0, 0.15 if k % 2 else 0.03, x0.shape)
        np.testing.assert_allclose(compiled.joints(x), plain._joints(x), rtol=0, atol=1e-12)
        a, b = compiled(x), plain(x)
        assert np.isfinite(a) and a > 0
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9)


def test_kernel_terms_switched_off_and_on(world):
    """Each term's weight reaches the kernel: the pointwise cap, the sum per bone, no prior."""
    rig, sk, p, feats = world
    variants = [replace(ROBUST, pointwise=False), replace(ROBUST, pointwise_cap=0.0), replace(ROBUST, inside=0.0),
                replace(ROBUST, anchors=0.0), replace(ROBUST, outline=0.0), replace(ROBUST, rest_weight=0.0),
                replace(ROBUST, context=False, plant=())]
    rng = np.random.default_rng(3)
    for cfg in variants:
        prep = prepare_frame(feats, rig, cfg, pose_2d={c.name: predicted_joints_2d(p, sk, c) for c in rig})
        for stage in ("torso", "left_leg"):
            idx, compiled, plain = _pair(prep, sk, p, stage, cfg, None)
            x = p[list(idx)] + rng.normal(0, 0.05, len(idx))
            assert compiled(x) == pytest.approx(plain(x), rel=1e-9)


def test_behind_a_camera_goes_the_numpy_way(world):
    rig, sk, p, feats = world
    prep = prepare_frame(feats, rig, ROBUST)
    idx, compiled, plain = _pair(prep, sk, p, "torso", ROBUST, None)
    x = p[list(idx)].copy()
    x[:3] = rig[0].center if hasattr(rig[0], "center") else -rig[0].R.T @ rig[0].t  # the pelvis in a camera
    assert np.isnan(compiled.compiled.evaluate(x)[0])
    assert compiled(x) == plain(x)


def test_a_fitted_frame_is_the_same_with_and_without_the_kernel(world, monkeypatch):
    """The whole six-stage fit: the same joints within a millimetre (the searches may part by the
    last bit of a sum, never by more than the tolerance)."""
    rig, sk, p, feats = world
    cfg = FitConfig.named("robust")
    start = p + np.random.default_rng(1).normal(0, 0.03, p.shape)
    fast = fit_frame(feats, rig, sk, start, config=cfg, reference=start)
    monkeypatch.setattr(kernel, "AVAILABLE", False)
    slow = fit_frame(feats, rig, sk, start, config=cfg, reference=start)
    assert np.max(np.linalg.norm(fast.joints - slow.joints, axis=1)) < 1e-3
    assert fast.cost == pytest.approx(slow.cost, rel=1e-3)


@pytest.mark.parametrize("stage,embedded", [("torso", False), ("left_arm", True), ("right_leg", False), ("head", True)])
def test_compiled_search_is_the_python_search(world, stage, embedded):
    """The compiled Nelder-Mead takes the Python search's steps on the same (compiled) objective:
    the same simplex after every iteration, the same kinds of step, evaluations and stop."""
    from mvpose.fit.neldermead import minimize
    from mvpose.fit.stages import _steps

    rig, sk, p, feats = world
    prep = prepare_frame(feats, rig, ROBUST, pose_2d={c.name: predicted_joints_2d(p, sk, c) for c in rig})
    idx = stage_params(stage)
    start = p + np.random.default_rng(5).normal(0, 0.08, p.shape)
    obj = StageObjective(prep, sk, start, stage, idx, ROBUST, reference=start)
    moved = obj.moved_joints() if embedded else ()
    x0 = start[list(idx)]
    fast = obj.compiled.minimize(x0, _steps(idx), 5e-3, 400, 200, moved, 0.005)
    slow = minimize(obj, x0, step=_steps(idx), xtol=5e-3, max_iter=400, max_evals=200,
                    embed=(lambda x: obj.joints(x)[moved]) if embedded else None, etol=0.005)
    assert fast.steps == slow.steps and fast.n_evals == slow.n_evals and fast.converged == slow.converged
    np.testing.assert_array_equal(fast.simplices, slow.simplices)
    np.testing.assert_array_equal(fast.costs, slow.costs)
    assert fast.n_iterations > 10


def test_the_compiled_kernel_is_built_and_used():
    """An install with a C compiler builds the extension (setup.py); without it every test here
    would be skipped and the fit would silently run the numpy path, some ten times slower."""
    assert kernel.ckernel is not None, "mvpose.fit.ckernel was not built: see setup.py (Cython, a C compiler)"
    assert kernel.AVAILABLE


def test_the_pixel_caps_scale_alike_in_both_paths(world):
    """A frame above 1080 rows scales the pixel caps (objective.cap_scale): the kernel and the
    numpy path take the same scaled caps, and a pose far off costs at least as much under the
    wider caps (fewer distances are cut)."""
    from mvpose.fit.objective import cap_scale

    rig, sk, p, feats = world
    assert cap_scale(rig, rig.names) == 1.0  # 480x270: the caps as tuned
    for size, k in (((3840, 2160), 2.0), ((1920, 1088), 1.0), ((1088, 1920), 1.0), ((2560, 1440), 1.5)):
        assert cap_scale(Rig(tuple(replace(c, size=size) for c in rig)), rig.names) == k, size
    prep = prepare_frame(feats, rig, ROBUST, pose_2d={c.name: predicted_joints_2d(p, sk, c) for c in rig})
    wide = replace(prep, cap_scale=2.0)
    rng = np.random.default_rng(5)
    for stage in ("torso", "left_leg"):
        idx, compiled, plain = _pair(wide, sk, p, stage, ROBUST, None)
        assert compiled.side_cap == 2 * ROBUST.pointwise_cap
        x = p[list(idx)] + rng.normal(0, 0.3, len(idx))  # far off: some distances reach the caps
        assert compiled(x) == pytest.approx(plain(x), rel=1e-9)
        _, tight, _ = _pair(prep, sk, p, stage, ROBUST, None)
        assert compiled(x) >= tight(x)
