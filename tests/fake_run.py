"""Synthetic, deterministic inputs for the recorder tests: a rig, images, ViewFeatures, FrameFits.

Nothing here runs the real pipeline: the features are drawn from a projected stick figure and
the Nelder-Mead traces are a seeded random walk towards the true pose, so the recorder can be
tested (layout, size, speed, determinism, snapshots) independently of the other stages.
"""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from mvpose.cameras import Camera, Rig
from mvpose.features.types import ContourLabels, Ellipse, LimbSides, Silhouette, Skin, ViewFeatures
from mvpose.fit.quality import fit_quality
from mvpose.fit.types import BoneSamples, FrameFit, NelderMeadResult, StageFit
from mvpose.parts import BONE_LIMB, LIMB_ID
from mvpose.skeleton import (BONE_INDEX, BONES, JOINT_INDEX, STAGES, Skeleton, forward_kinematics, stage_params,
                             standing_params)


def make_rig(n: int = 3, size=(320, 240), f: float | None = None) -> Rig:
    w, h = size
    f = f if f is not None else 0.9 * w
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        pos = (4.0 * np.cos(a), 4.0 * np.sin(a), 1.6)
        cams.append(Camera.look_at(f"cam{i}", pos, (0.0, 0.0, 1.0), f, (w, h)))
    return Rig(tuple(cams))


def pose(frame: int, skeleton: Skeleton) -> np.ndarray:
    p = standing_params(skeleton)
    p[5] = 0.05 * frame
    p[19] = 0.4 + 0.3 * np.sin(0.3 * frame)   # left upper arm swings
    p[25] = -0.3 + 0.2 * np.cos(0.25 * frame)
    p[22] = 0.5
    p[6] = 0.2 * np.sin(0.2 * frame)
    p[9] = -0.3
    return p


def _bone_segments(joints: np.ndarray, cam: Camera):
    uv = cam.project(joints)
    return uv, [(b.name, uv[JOINT_INDEX[b.parent]], uv[JOINT_INDEX[b.child]]) for b in BONES]


def view_features(cam: Camera, joints: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, ViewFeatures]:
    """An image and the features of a stick figure (thick lines) seen by ``cam``."""
    w, h = cam.size
    uv, segs = _bone_segments(joints, cam)
    thick = max(2, int(round(0.02 * w)))
    mask = np.zeros((h, w), np.uint8)
    for _, a, b in segs:
        cv2.line(mask, tuple(int(v) for v in a), tuple(int(v) for v in b), 1, thick)
    head = uv[JOINT_INDEX["head"]]
    cv2.circle(mask, tuple(int(v) for v in head), thick, 1, -1)
    img = np.full((h, w, 3), 90, np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    img[..., 0] = (60 + 80 * xx / w).astype(np.uint8)
    img[..., 2] = (60 + 80 * yy / h).astype(np.uint8)
    img[mask > 0] = (200, 140, 110)
    skin_mask = np.zeros((h, w), np.uint8)
    cv2.circle(skin_mask, tuple(int(v) for v in head), max(2, thick // 1), 1, -1)
    skin_mask &= mask
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=len).reshape(-1, 2) if contours else np.zeros((0, 2), int)
    # label each contour pixel by its nearest bone's limb
    labels = np.zeros(len(contour), np.uint8)
    if len(contour):
        best = np.full(len(contour), np.inf)
        for name, a, b in segs:
            limb = BONE_LIMB.get(name)
            if limb is None:
                continue
            ab = b - a
            t = np.clip(((contour - a) @ ab) / max(ab @ ab, 1e-9), 0, 1)
            d = np.linalg.norm(contour - (a + t[:, None] * ab), axis=1)
            closer = d < best
            best[closer] = d[closer]
            labels[closer] = LIMB_ID[limb]
    sides = {}
    for limb, lid in LIMB_ID.items():
        sel = contour[labels == lid].astype(float)
        if len(sel) >= 2:
            half = len(sel) // 2
            sides[limb] = LimbSides(limb, sel[:half], sel[half:])
    e_axes = np.array([2.0 * thick, 1.4 * thick])
    ell = Ellipse(center=head.copy(), axes=e_axes, angle_deg=80.0,
                  ends=np.array([head + [0, -thick], head + [0, thick]]), area=int(skin_mask.sum()), role="face")
    kp = {"root": uv[JOINT_INDEX["pelvis"]], "head_top": head + [0, -thick], "foot_a": uv[JOINT_INDEX["left_ankle"]],
          "foot_b": uv[JOINT_INDEX["right_ankle"]]}
    like = np.where(cv2.resize(skin_mask, (w // 2, h // 2), interpolation=cv2.INTER_NEAREST) > 0, 3.0, -3.0).astype(np.float32)
    vf = ViewFeatures(
        camera=cam.name,
        silhouette=Silhouette(mask=mask.astype(bool), keypoints=kp, contour=contour, area=int(mask.sum())),
        skin=Skin(likelihood=like, scale=0.5, mask=skin_mask.astype(bool), ellipses=(ell,), joints={"head": head.copy()},
                  hand_visible={}),
        contour=ContourLabels(points=contour, labels=labels, sides=sides, keypoints={"crotch": uv[JOINT_INDEX["pelvis"]] + [0, 5]}),
    )
    return img, vf


def frame_fit(frame: int, rig: Rig, skeleton: Skeleton, truth: np.ndarray, start: np.ndarray,
              iterations: int = 40, seed: int = 0) -> FrameFit:
    """A FrameFit whose stages walk from ``start`` towards ``truth`` (a seeded fake NM trace)."""
    rng = np.random.default_rng(seed + 1000 * frame)
    current = start.copy()
    stages = []
    for name, bones in STAGES:
        idx = list(stage_params(name))
        n = len(idx)
        target = truth[idx]
        x = current[idx].copy()
        simplices = np.empty((iterations, n + 1, n))
        costs = np.empty((iterations, n + 1))
        for i in range(iterations):
            x = x + 0.25 * (target - x) + rng.normal(0, 0.002, n)
            verts = x[None] + rng.normal(0, 0.05 * (1 - i / iterations) + 0.002, (n + 1, n))
            verts[0] = x
            c = np.linalg.norm(verts - target, axis=1)
            order = np.argsort(c, kind="stable")
            simplices[i] = verts[order]
            costs[i] = c[order]
        search = NelderMeadResult(x=simplices[-1, 0].copy(), cost=float(costs[-1, 0]), simplices=simplices, costs=costs,
                                  steps=("reflect",) * iterations, n_evals=2 * iterations + n + 1, converged=True)
        current[idx] = search.x
        joints = forward_kinematics(current, skeleton)
        samples = []
        for cam in rig:
            for b in bones:
                if b not in BONE_LIMB:
                    continue
                bone = BONES[BONE_INDEX[b]]
                a, c = cam.project(joints[JOINT_INDEX[bone.parent]]), cam.project(joints[JOINT_INDEX[bone.child]])
                t = np.linspace(0.1, 0.9, 8)[:, None]
                pts = a + t * (c - a)
                nrm = np.array([-(c - a)[1], (c - a)[0]])
                nrm = nrm / max(np.linalg.norm(nrm), 1e-9)
                n1, n2 = pts + 4 * nrm, pts - 4 * nrm
                samples.append(BoneSamples(cam.name, b, pts, np.full(8, 4.0), np.full(8, 4.0), n1, n2))
        stages.append(StageFit(name=name, bones=tuple(bones), param_index=tuple(idx), search=search, samples=tuple(samples),
                               views_used=tuple(rig.names), seconds=0.01))
    return FrameFit(frame=frame, params=current, joints=forward_kinematics(current, skeleton), init_params=start,
                    init_joints=forward_kinematics(start, skeleton), stages=tuple(stages), seconds={"fit": 0.1})


def run_fake(recorder, rig: Rig, frames: int = 3, iterations: int = 40, perturb=None, with_fit: bool = True,
             flagged: tuple = ()):
    """Drive a Recorder over ``frames`` synthetic frames. ``perturb(frame, cam, vf) -> vf`` may
    alter the features before logging (to prove the snapshots catch it); the fits of the frames
    in ``flagged`` carry a warning (as the tracker's refits do). Returns the per-frame seconds
    spent in ``log_frame``."""
    import time

    skel = Skeleton.default(1.75)
    recorder.log_setup(rig, {c.name: np.full((c.height, c.width, 3), 80, np.uint8) for c in rig})
    prev = pose(0, skel) + 0.05
    times = []
    errors_all = []
    fitted = []
    for f in range(frames):
        p = pose(f, skel)
        truth = forward_kinematics(p, skel)
        images, feats = {}, {}
        for cam in rig:
            img, vf = view_features(cam, truth)
            if perturb is not None:
                vf = perturb(f, cam.name, vf)
            images[cam.name], feats[cam.name] = img, vf
        fit = frame_fit(f, rig, skel, p, prev, iterations=iterations) if with_fit else None
        if fit is not None:  # the self-check, as the tracker attaches it
            fit = replace(fit, quality=fit_quality(list(feats.values()), rig, skel, fit.params, stages=fit.stages,
                                                   frame=f))
        if fit is not None and f in flagged:
            fit = replace(fit, warnings=("self-check dropped: refitted",))
        err = np.linalg.norm(fit.joints - truth, axis=1) * 1000 if fit is not None else None
        if err is not None:
            errors_all.append(err)
        t0 = time.perf_counter()
        recorder.log_frame(f, images, features=feats, fit=fit, skeleton=skel, gt_joints=truth, errors_mm=err,
                           seconds={"features": 0.123, "fit": 0.456}, warnings=("synthetic warning",) if f == 1 else ())
        times.append(time.perf_counter() - t0)
        if fit is not None:
            prev = fit.params
            fitted.append((f, fit.joints, float(np.mean(err))))
    if fitted:  # the fused and the filtered take, logged at the end as the pipeline does (here: the fits themselves)
        for kind in ("fused", "filtered"):
            recorder.log_take_skeleton(kind, [f for f, _, _ in fitted], [j for _, j, _ in fitted], {f: e for f, _, e in fitted})
    summary = {"frames": frames, "cameras": rig.names, "seconds_per_frame": {"total": 1.234},
               "error_mm": {"mean": float(np.mean(errors_all)) if errors_all else None}, "failed_frames": []}
    recorder.log_summary(summary, "| joint | error |\n|---|---|\n| all | 1 |")
    return times
