"""Accuracy and speed of the skeleton fitting on the default synthetic walking sequence.

synth (cam3/cam5/cam7, 1920x1080, the default 50 frames 0..49) -> oracle or real features ->
:class:`mvpose.fit.track.Tracker` (automatic initialisation in the first frame, then tracking,
exactly the pipeline's calls) -> per-joint error table (paper's Table 2 layout).

The renders and the prior-free features are cached per frame under ``--cache`` (default
``/tmp/mvpose_fit_cache/<hash of the feature/synth sources>``), so only the fitting (and, for real features, the prior-dependent
relabelling, :func:`mvpose.features.relabel`) runs on later calls.

Reported: mean joint error, worst joint, per joint, the start-of-frame error, wall and CPU
seconds per frame of ``Tracker.step`` (frames 1.., and the first frame's initialisation) and per
stage. The relabelling (:func:`mvpose.features.relabel`) runs from the working tree, so an
uncommitted edit of the feature code changes the figures; the cached prior-free features are
keyed by the committed feature/synth sources.

Examples::

    python benchmarks/fit_accuracy.py --quiet                   # robust preset, real features
    python benchmarks/fit_accuracy.py --quiet --preset paper    # eqs. 3-4 exactly

    python benchmarks/fit_accuracy.py --preset paper --features real
    python benchmarks/fit_accuracy.py --preset robust --features oracle
    python benchmarks/fit_accuracy.py --preset robust --objective anchors=0.5 --fit search.max_evals=300
"""
from __future__ import annotations

import argparse
import ast
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mvpose.evaluate import PAPER_TABLE2, format_table, joint_errors, table2  # noqa: E402
from mvpose.fit.oracle import oracle_features  # noqa: E402
from mvpose.fit.stages import FitConfig  # noqa: E402
from mvpose.fit.track import Tracker  # noqa: E402
from mvpose.skeleton import JOINTS  # noqa: E402

CACHE = Path(os.environ.get("MVPOSE_FIT_CACHE", "/tmp/mvpose_fit_cache"))
ROOT = Path(__file__).resolve().parent.parent


def code_key() -> str:
    """The committed versions (git tree hashes at HEAD) of the sources the cached features depend
    on -- mvpose/features, mvpose/synth, mvpose/fit/oracle.py: the cache lives in
    ``<cache>/<key>``, so a new commit of the feature extraction re-caches automatically
    (uncommitted edits do not; delete the cache for those). Without git: a hash of the files."""
    import hashlib
    import subprocess

    paths = ("mvpose/features", "mvpose/synth", "mvpose/fit/oracle.py")
    try:
        out = subprocess.run(["git", "rev-parse"] + [f"HEAD:{p}" for p in paths], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
        return hashlib.sha1(out.encode()).hexdigest()[:12]
    except (OSError, subprocess.CalledProcessError):
        h = hashlib.sha1()
        for p in paths:
            for f in sorted((ROOT / p).rglob("*.py")) if (ROOT / p).is_dir() else [ROOT / p]:
                h.update(f.read_bytes())
        return h.hexdigest()[:12]
CAMERAS = ("cam3", "cam5", "cam7")


def parse_kv(s: str) -> dict:
    """``"a=1,b={2: 0.1, 3: 0.2}"`` -> dict (values are Python literals; commas inside them are fine)."""
    import re

    out = {}
    for item in filter(None, re.split(r",(?=\s*[A-Za-z_][\w.]*\s*=)", s)):
        k, v = item.split("=", 1)
        out[k.strip()] = ast.literal_eval(v.strip())
    return out


def build_cache(cache: Path, n_frames: int | None = None):
    """Render the default sequence and cache per frame: ground truth, oracle features and the
    real features extracted without a prior. Returns (rig, gt (T,15,3), frame ids)."""
    from mvpose.features import extract_view
    from mvpose.features.skin import load_default
    from mvpose.synth.sequence import SynthOptions, SyntheticSequence

    seq = SyntheticSequence(SynthOptions(select=CAMERAS))
    rig = seq.rig
    cache.mkdir(parents=True, exist_ok=True)
    meta = cache / "meta.pkl"
    ids = list(seq.frame_ids)[: n_frames or None]
    if not meta.exists():
        with open(meta, "wb") as f:
            pickle.dump({"rig": rig, "gt": np.asarray(seq.joints), "ids": list(seq.frame_ids)}, f)
    skin_model = load_default()
    for i, fid in enumerate(ids):
        out = cache / f"frame_{fid:04d}.pkl"
        if out.exists():
            continue
        views = seq.render(i)
        real, orac = [], []
        for c in rig:
            v = views[c.name]
            real.append(extract_view(v.image, c.name, background=seq.backgrounds.get(c.name), skin_model=skin_model))
            orac.append(oracle_features(v.parts, v.skin, c.name, c.project(seq.joints[i])))
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump({"real": real, "oracle": orac}, f)
        tmp.rename(out)
        print(f"cached frame {fid}", flush=True)
    return rig, np.asarray(seq.joints)[: len(ids)], ids


def load_cache(cache: Path, n_frames: int):
    with open(cache / "meta.pkl", "rb") as f:
        meta = pickle.load(f)
    ids = meta["ids"][:n_frames]
    if not all((cache / f"frame_{fid:04d}.pkl").exists() for fid in ids):
        return build_cache(cache, n_frames)
    return meta["rig"], meta["gt"][: len(ids)], ids


def frame_features(cache: Path, fid: int, kind: str):
    with open(cache / f"frame_{fid:04d}.pkl", "rb") as f:
        return pickle.load(f)[kind]


def run(preset: str = "robust", features: str = "real", n_frames: int = 50, objective: str = "", fit: str = "",
        cache: Path = CACHE, quiet: bool = False):
    cache = Path(cache) / code_key()
    if not (cache / "meta.pkl").exists():
        build_cache(cache, n_frames)
    rig, gt, ids = load_cache(cache, n_frames)
    cfg = FitConfig.named(preset)
    if objective:
        cfg = cfg.updated(objective=parse_kv(objective))
    if fit:  # section.field=value, e.g. search.max_evals=300,track.velocity=0.5
        sections: dict = {}
        for k, v in parse_kv(fit).items():
            section, key = k.split(".")
            sections.setdefault(section, {})[key] = v
        cfg = cfg.updated(**sections)
    relabel = None
    if features == "real":
        from mvpose.features import relabel
    tracker = Tracker(rig, config=cfg, relabel=relabel)
    est, starts, times, cpu, stage_t = [], [], [], [], {}
    t_init = 0.0
    for k, fid in enumerate(ids):
        views = frame_features(cache, fid, features)
        if features == "real" and k > 0:
            pri = tracker.priors()
            views = [relabel(v, pri[v.camera]) for v in views]
        t0, c0 = time.perf_counter(), time.process_time()
        ff = tracker.step(views, frame=fid)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if k == 0:
            t_init, c_init = dt, dc
        else:
            times.append(dt)
            cpu.append(dc)
        for s in ff.stages:
            stage_t[s.name] = stage_t.get(s.name, 0.0) + s.seconds
        est.append(ff.joints)
        starts.append(ff.init_joints)
        if not quiet:
            e = joint_errors(ff.joints, gt[k])
            print(f"frame {fid:3d}  err {e.mean():6.1f} mm (worst {JOINTS[int(np.argmax(e))]} {e.max():5.0f})"
                  f"  start {joint_errors(ff.init_joints, gt[k]).mean():6.1f}  {dt:.3f} s", flush=True)
    est = np.asarray(est)
    err = joint_errors(est, gt)
    e_start = joint_errors(np.asarray(starts), gt)
    if not quiet:
        print()
        print(format_table(table2(est, gt)))
    pj = err.mean(0)
    print(f"\n[{preset} / {features}] mean {err.mean():.1f} mm; worst joint {JOINTS[int(np.argmax(pj))]} {pj.max():.1f} mm;"
          f" start-of-frame mean (pipeline's init_mean) {e_start.mean():.1f} mm")
    print("per joint: " + ", ".join(f"{j} {v:.0f}" for j, v in zip(JOINTS, pj)))
    if times:
        print(f"fit s/frame (frames 1..): mean {np.mean(times):.3f}, max {np.max(times):.3f}; first frame (init) {t_init:.2f} s;"
              f" CPU core-s/frame {np.mean(cpu):.3f} (first frame {c_init:.2f});"
              " per stage " + ", ".join(f"{k} {v / len(ids):.3f}" for k, v in stage_t.items()))
    print(f"paper: Table 2 average {PAPER_TABLE2['average']:.1f} mm, sequence ~{PAPER_TABLE2['sequence_mean']:.0f} mm")
    return err, times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--features", choices=("oracle", "real"), default="real")
    ap.add_argument("--preset", default="robust", help="FitConfig.named preset")
    ap.add_argument("--objective", default="", help="ObjectiveConfig overrides, e.g. pointwise=True,inside=1.0")
    ap.add_argument("--fit", default="", help="FitConfig section overrides, e.g. search.max_evals=300,search.xtol=0.003")
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--build-cache", action="store_true", help="only render and extract into the cache")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.build_cache:
        build_cache(Path(a.cache) / code_key(), a.frames)
        return
    run(a.preset, a.features, a.frames, a.objective, a.fit, a.cache, a.quiet)


if __name__ == "__main__":
    main()
