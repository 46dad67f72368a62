"""Accuracy and speed of the skeleton fitting on the default synthetic walking sequence.

synth (3 cameras cam3/cam5/cam7, 1920x1080, 50 frames) -> oracle or real features -> automatic
initialisation -> six-stage fit with tracking -> per-joint error table (paper's Table 2 layout).

Examples::

    python benchmarks/fit_accuracy.py                         # paper's exact objective, oracle features
    python benchmarks/fit_accuracy.py --objective pointwise=True,inside=1,context=True
    python benchmarks/fit_accuracy.py --skeleton gt           # ground-truth bone lengths (model mismatch test)
    python benchmarks/fit_accuracy.py --features real         # mvpose.features.extract_view
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mvpose.evaluate import PAPER_TABLE2, format_table, joint_errors, table2  # noqa: E402
from mvpose.fit.init import initialise, params_from_joints, skeleton_from_joints  # noqa: E402
from mvpose.fit.objective import ObjectiveConfig  # noqa: E402
from mvpose.fit.oracle import oracle_features  # noqa: E402
from mvpose.fit.stages import FitConfig, fit_frame  # noqa: E402
from mvpose.skeleton import Skeleton, forward_kinematics  # noqa: E402

CACHE = Path(os.environ.get("MVPOSE_BENCH_CACHE", "/tmp/mvpose_fit_bench"))


def load_sequence(n_frames: int, cameras=("cam3", "cam5", "cam7")):
    """(rig, joints (T,15,3), renders[t][cam] -> (parts, skin, image or None))."""
    try:
        from mvpose.synth import SyntheticSequence, SynthOptions  # type: ignore

        seq = SyntheticSequence(SynthOptions(n_frames=n_frames))
        rig, joints = seq.rig, np.asarray(seq.joints)[:n_frames]

        def render(t):
            r = seq.render(t)
            return {c: (v.parts, v.skin, v.image) for c, v in r.items()}
        return rig, joints, render, "SyntheticSequence"
    except (ImportError, TypeError, AttributeError):
        pass
    from mvpose.synth import load_walk, render_view, studio_rig

    rig = studio_rig().select(list(cameras))
    joints = load_walk()[:n_frames]
    zeros = {c.name: np.zeros((c.height, c.width, 3), np.uint8) for c in rig}
    CACHE.mkdir(parents=True, exist_ok=True)

    def render(t):
        out = {}
        for c in rig:
            key = hashlib.md5(joints[t].tobytes() + c.K.tobytes() + c.R.tobytes()).hexdigest()[:12]
            f = CACHE / f"{c.name}_{t:03d}_{key}.npz"
            if f.exists():
                d = np.load(f)
                out[c.name] = (d["parts"], d["skin"], None)
                continue
            r = render_view(joints[t], c, background=zeros[c.name])
            np.savez_compressed(f, parts=r.parts, skin=r.skin)
            out[c.name] = (r.parts, r.skin, None)
        return out
    return rig, joints, render, "render_view (fallback)"


def parse_kv(s: str) -> dict:
    out = {}
    for item in filter(None, s.split(",")):
        k, v = item.split("=", 1)
        out[k.strip()] = ast.literal_eval(v.strip())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--features", choices=("oracle", "real"), default="oracle")
    ap.add_argument("--objective", default="", help="ObjectiveConfig fields, e.g. pointwise=True,inside=1.0")
    ap.add_argument("--fit", default="", help="FitConfig fields, e.g. max_iter=300,xtol=0.003")
    ap.add_argument("--skeleton", choices=("auto", "gt"), default="auto", help="auto: height-scaled default; gt: lengths measured from the ground truth")
    ap.add_argument("--init", choices=("auto", "gt"), default="auto", help="auto: initialise(); gt: start frame 0 at the ground truth pose (IK)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)

    rig, gt, render, src = load_sequence(a.frames)
    oc = ObjectiveConfig(**parse_kv(a.objective))
    fc = FitConfig(objective=oc, **parse_kv(a.fit))
    print(f"source: {src}; cameras {rig.names}; {gt.shape[0]} frames; features={a.features}; skeleton={a.skeleton}; init={a.init}")
    print(f"objective: {oc}")
    print(f"fit: step_t={fc.step_translation} step_a={fc.step_angle} xtol={fc.xtol} max_iter={fc.max_iter} max_evals={fc.max_evals} passes={fc.passes}")

    extract = None
    if a.features == "real":
        from mvpose.features import extract_view, relabel  # noqa: F401

        extract = extract_view

    def features_at(t, prior_params=None, sk=None):
        r = render(t)
        feats = []
        for c in rig:
            parts, skin, image = r[c.name]
            if extract is None:
                feats.append(oracle_features(parts, skin, c.name, c.project(gt[t])))
            else:
                prior = None
                if prior_params is not None:
                    from mvpose.fit.stages import predicted_joints_2d

                    prior = predicted_joints_2d(prior_params, sk, c)
                feats.append(extract(image, c.name, prior=prior))
        return feats

    sk_gt = skeleton_from_joints(gt)
    est, init_joints, times, costs = [], [], [], []
    t_feat = 0.0
    t0 = time.perf_counter()
    f0 = features_at(0)
    t_feat += time.perf_counter() - t0
    if a.init == "gt":
        sk = sk_gt if a.skeleton == "gt" else Skeleton.default(1.40 / 0.994)
        p = params_from_joints(gt[0], sk)
        ti = time.perf_counter()
        ff = fit_frame(f0, rig, sk, p, config=fc, frame=0, want_samples=False)
        t_init = time.perf_counter() - ti
        init_p = p
    else:
        ti = time.perf_counter()
        ini = initialise(f0, rig, config=fc, skeleton=sk_gt if a.skeleton == "gt" else None)
        t_init = time.perf_counter() - ti
        sk = ini.skeleton
        ff = ini.info["fit"]
        init_p = ini.info["start_params"]
        print(f"init: height {ini.info['height']:.3f} m -> skeleton height {sk.height:.3f}; yaw {np.rad2deg(ini.info['yaw']):.0f} deg;"
              f" hypotheses {[(round(y), round(c)) for y, c in ini.info['hypotheses']]}; {t_init:.2f} s")
    init_joints.append(forward_kinematics(init_p, sk))
    est.append(ff.joints)
    costs.append(ff.cost)
    p = ff.params
    for t in range(1, gt.shape[0]):
        tf = time.perf_counter()
        feats = features_at(t, p, sk)
        t_feat += time.perf_counter() - tf
        ff = fit_frame(feats, rig, sk, p, config=fc, frame=t, want_samples=False)
        times.append(ff.seconds["total"])
        est.append(ff.joints)
        costs.append(ff.cost)
        p = ff.params
        if not a.quiet:
            e = joint_errors(ff.joints, gt[t]).mean()
            print(f"frame {t:3d}  err {e:6.1f} mm  cost {ff.cost:9.1f}  {ff.seconds['total']:.3f} s", flush=True)
    est = np.asarray(est)
    err = joint_errors(est, gt)
    print()
    print(format_table(table2(est, gt)))
    # initialisation only: the frame-0 start pose held for the whole sequence
    e_init0 = joint_errors(init_joints[0], gt[0]).mean()
    e_hold = joint_errors(np.repeat(init_joints[0][None], gt.shape[0], 0), gt).mean()
    print(f"\nsequence mean error {err.mean():.1f} mm (frame 0 {err[0].mean():.1f}); worst joint mean {err.mean(0).max():.1f} mm"
          f" ({int(np.argmax(err.mean(0))) + 1}); frames 1.. mean {err[1:].mean():.1f} mm")
    print(f"initialisation only: frame-0 start pose {e_init0:.1f} mm; held over the sequence {e_hold:.1f} mm")
    print(f"paper: Table 2 average {PAPER_TABLE2['average']:.1f} mm, sequence ~{PAPER_TABLE2['sequence_mean']:.0f} mm")
    if times:
        print(f"fit time per frame (frames 1..): mean {np.mean(times):.3f} s, max {np.max(times):.3f} s; init {t_init:.2f} s;"
              f" features {t_feat / gt.shape[0]:.3f} s/frame")
    return err


if __name__ == "__main__":
    main()
