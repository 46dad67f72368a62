"""``mvpose bench --suite``: accuracy over variants of the synthetic studio, not only the default.

Each case is a short synthetic sequence (:class:`mvpose.synth.sequence.SynthOptions`) rendered
to disk (not timed) and run from disk as ``mvpose run --data DIR`` would, with the default
(robust) fit. One thing changes per case where it can, from a small base -- 3 cameras on a
4 m circle at 1.7 m, 640x360, 30 frames of the shipped walk 07_06 at 25 fps, medium skin,
short sleeves, noise 2 -- so that a bad figure names its cause:

* rig: camera height 1.0, 2.3 and 2.8 m (looking down at the volume), radius 2.5 and 5 m,
  3 / 4 / 8 cameras, 4 cameras on a 120-degree arc (one side of the room), the 4-camera
  2.3 m-high 3.2 m-radius rig at 1280x720;
* image: portrait 360x640 and 720x1280, 640x360, 1920x1080 and 3840x2160 (4K, 10 frames);
* motion: a start in mid-stride (frames 31:61), the whole of 07_06 (87 frames) and of the
  other subject's 35_07 (75 frames), 07_06 at 50 and 100 fps;
* appearance: noise 6 and 10 with dark skin, light and dark skin, long sleeves.

The 35_07 cases need that BVH file, which the package does not ship: give its folder with
``--mocap DIR`` (e.g. the project's shared data); without it they are reported as skipped.

Per case: mean joint error (mm), the worst joint (its mean over the frames), the worst frame,
the first frame's error, the last-10 / first-10 frame ratio (drift), the self-check
(``fit_quality`` mean IoU), how well the self-check's score sees the bad frames (the Spearman
rank correlation of ``fit_quality.score_per_frame`` with the true per-frame error: negative is
good, the score drops where the error rises) and seconds per frame. The headline is the worst
case, and the rank correlation pooled over every frame of every case
(:func:`pooled_rank_correlation`).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class SuiteCase:
    """One variant: a name, what it varies, and the :class:`SynthOptions` fields it sets
    (``motion`` may be ``"35_07"``: that clip from ``--mocap``)."""

    name: str
    varies: str
    synth: dict = field(default_factory=dict)


BASE = dict(frames=(0, 30, 1), cameras=3, size=(640, 360), seed=31)


def suite_cases() -> list[SuiteCase]:
    """The suite's cases (see the module docstring)."""
    C = SuiteCase
    return [
        C("base", "the base: 3 cameras, 4 m, 1.7 m high, 640x360, 30 frames"),
        C("height_1.0", "camera height 1.0 m", dict(camera_height=1.0)),
        C("height_2.3", "camera height 2.3 m", dict(camera_height=2.3)),
        C("height_2.8", "camera height 2.8 m", dict(camera_height=2.8)),
        C("radius_2.5", "radius 2.5 m, 2.2 m high", dict(radius=2.5, camera_height=2.2)),
        C("radius_5", "radius 5 m, 2.5 m high", dict(radius=5.0, camera_height=2.5)),
        C("cams_4", "4 cameras", dict(cameras=4)),
        C("cams_8", "8 cameras", dict(cameras=8)),
        C("arc_120", "4 cameras on a 120-degree arc", dict(cameras=9, select=("cam1", "cam2", "cam3", "cam4"))),
        C("rig_4x2.3", "4 cameras, 3.2 m, 2.3 m high, 1280x720",
          dict(cameras=4, radius=3.2, camera_height=2.3, size=(1280, 720))),
        C("portrait_360", "portrait 360x640", dict(size=(360, 640))),
        C("portrait_720", "portrait 720x1280", dict(size=(720, 1280))),
        C("size_1080", "1920x1080", dict(size=(1920, 1080), frames=(0, 20, 1))),
        C("size_4k", "3840x2160, 10 frames", dict(size=(3840, 2160), frames=(0, 10, 1))),
        C("midstride", "start in mid-stride (frames 31:61)", dict(frames=(31, 61, 1))),
        C("walk_07_06_all", "all of 07_06 (87 frames)", dict(frames=(0, 87, 1))),
        C("subject_35_07_all", "all of 35_07, the other subject (75 frames)", dict(motion="35_07", frames=(0, 75, 1))),
        C("fps_50", "07_06 at 50 fps", dict(fps=50.0, frames=(0, 30, 1))),
        C("fps_100", "07_06 at 100 fps", dict(fps=100.0, frames=(0, 30, 1))),
        C("noise_6_dark", "noise 6, dark skin, 35_07, 60 frames",
          dict(motion="35_07", noise=6.0, skin_tone="dark", frames=(0, 60, 1))),
        C("noise_10", "noise 10", dict(noise=10.0)),
        C("skin_light", "light skin", dict(skin_tone="light")),
        C("skin_dark", "dark skin", dict(skin_tone="dark")),
        C("sleeves_long", "long sleeves", dict(sleeves="long")),
    ]


def synth_options(case: SuiteCase, mocap: Path | None):
    """The case's SynthOptions (None when it needs a clip that ``mocap`` does not hold)."""
    from .synth.sequence import SynthOptions

    kw = {**BASE, **case.synth}
    m = kw.pop("motion", None)
    if m is not None:
        path = Path(mocap) / f"{m}.bvh" if mocap is not None else None
        if path is None or not path.is_file():
            return None
        kw["motion"] = path
    return SynthOptions(**kw)


def score_error_pairs(summary: dict) -> list[tuple[float, float]]:
    """(self-check score, mean joint error mm) of each frame of a run summary that has both
    (``fit_quality.score_per_frame`` and ``error_mm.per_frame``, matched by frame number)."""
    fq, e = summary.get("fit_quality") or {}, summary.get("error_mm") or {}
    scores = dict(zip(fq.get("frames") or [], fq.get("score_per_frame") or []))
    errors = zip(e.get("frames") or [], e.get("per_frame") or [])
    return [(scores[f], x) for f, x in errors if scores.get(f) is not None and x is not None]


def rank_correlation(pairs) -> float | None:
    """Spearman's rank correlation (:func:`scipy.stats.spearmanr`) of (score, error) pairs;
    None for fewer than 3 pairs or a constant column."""
    import math
    import warnings

    from scipy.stats import spearmanr

    pairs = list(pairs)
    if len(pairs) < 3:
        return None
    with warnings.catch_warnings():  # a constant column: NaN, said as None
        warnings.simplefilter("ignore")
        rho = spearmanr([s for s, _ in pairs], [x for _, x in pairs])[0]
    return round(float(rho), 3) if math.isfinite(rho) else None


def pooled_rank_correlation(rows: list[dict]) -> tuple[float | None, int]:
    """The self-check's rank correlation with the error over every frame of every case's row
    (their ``score_error`` pairs), and how many frames that is."""
    pairs = [tuple(p) for r in rows for p in r.get("score_error") or ()]
    return rank_correlation(pairs), len(pairs)


def case_row(case: SuiteCase, summary: dict, wall: float, true_height: float | None = None) -> dict:
    """The figures of one case from its run summary (``true_height``: the rendered subject's, m)."""
    e = summary["error_mm"]
    pf = e.get("per_frame") or []
    row = {"case": case.name, "varies": case.varies, "frames": summary["frames"],
           "cameras": len(summary["cameras"])}
    if e.get("mean") is None or not pf:
        return {**row, "error": "no ground truth or nothing fitted"}
    worst_joint = max(e["per_joint"], key=e["per_joint"].get)
    k = max(range(len(pf)), key=pf.__getitem__)
    n = min(10, len(pf) // 2)
    fq = summary.get("fit_quality") or {}
    ids = fq.get("frames") or []
    row.update({
        "mean_mm": e["mean"], "worst_joint": worst_joint, "worst_joint_mm": e["per_joint"][worst_joint],
        "worst_frame": ids[k] if len(ids) == len(pf) else k, "worst_frame_mm": pf[k], "first_frame_mm": pf[0],
        "drift": round((sum(pf[-n:]) / n) / max(sum(pf[:n]) / n, 1e-9), 2) if n else None,
        "fit_quality": fq.get("mean"), "s_per_frame": summary["seconds_per_frame"]["total"],
        "score_error": score_error_pairs(summary), "selfcheck_rho": rank_correlation(score_error_pairs(summary)),
        "filtered_mean_mm": ((summary.get("filter") or {}).get("error_mm") or {}).get("mean"),
        "failed_frames": len(summary["failed_frames"]), "wall_s": round(wall, 1),
        "height_m": (summary.get("skeleton") or {}).get("height_m"), "true_height_m": true_height,
    })
    return row


def true_height(joints_csv: Path) -> float | None:
    """The rendered subject's height (m): its shin over the default proportion of the shin (the
    suite's subjects are retargeted onto the default proportions); None without the file."""
    import numpy as np

    from .io.footage import read_joints_csv
    from .skeleton import DEFAULT_PROPORTIONS, JOINT_INDEX

    if not joints_csv.is_file():
        return None
    _, J = read_joints_csv(joints_csv)
    shins = np.linalg.norm(J[:, JOINT_INDEX["left_knee"]] - J[:, JOINT_INDEX["left_ankle"]], axis=1)
    shins = np.sort(shins[np.isfinite(shins)])
    return round(float(shins[len(shins) // 2]) / DEFAULT_PROPORTIONS["left_shin"], 4) if shins.size else None


def run_case(case: SuiteCase, workdir: Path, mocap: Path | None, fit_config=None) -> dict:
    """Render (once, kept in ``workdir``) and run one case (with ``fit_config``, a FitConfig,
    instead of the default preset when given)."""
    from .pipeline import RunOptions, run
    from .synth.sequence import SyntheticSequence, write_sequence

    opts = synth_options(case, mocap)
    if opts is None:
        return {"case": case.name, "varies": case.varies, "skipped": "needs --mocap DIR holding the BVH clip"}
    seq = workdir / case.name
    if not (seq / "calibration.toml").is_file():
        write_sequence(SyntheticSequence(opts), seq)
    t0 = time.perf_counter()
    try:
        s = run(RunOptions(data=seq, fit_config=fit_config, filter="butterworth"))  # both errors: per frame and filtered
    except Exception as e:  # noqa: BLE001 - a case that fails is reported, the suite goes on
        return {"case": case.name, "varies": case.varies, "error": f"{type(e).__name__}: {e}"}
    return case_row(case, s, time.perf_counter() - t0, true_height(seq / "ground_truth" / "joints.csv"))


def _height(row: dict) -> str:
    h, t = row.get("height_m"), row.get("true_height_m")
    return "" if h is None else (f"{h:.3f}" if t is None else f"{h:.3f} ({t:.3f})")


def markdown(rows: list[dict]) -> str:
    """The suite as Markdown, the worst case (by mean error) first as the headline."""
    ok = [r for r in rows if "mean_mm" in r]
    lines = []
    if ok:
        w = max(ok, key=lambda r: r["mean_mm"])
        lines.append(f"**Worst variant: {w['case']}** ({w['varies']}): mean {w['mean_mm']:.1f} mm, worst joint "
                     f"{w['worst_joint']} {w['worst_joint_mm']:.0f} mm. "
                     f"{sum(r['mean_mm'] <= 50 and r['worst_joint_mm'] <= 100 for r in ok)} of {len(ok)} cases "
                     "within mean <= 50 mm and worst joint <= 100 mm.\n")
        rho, n = pooled_rank_correlation(ok)
        lines.append(f"**Self-check**: rank correlation of the score with the per-frame error {rho} pooled over "
                     f"{n} frames (Spearman; negative: the score drops where the error rises).\n")
    lines.append("| case | varies | frames | mean mm | filtered mm | worst joint (mm) | worst frame (mm) | first frame mm | "
                 "last/first 10 | fit_quality IoU | self-check rho | height m (truth) | s/frame |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "mean_mm" not in r:
            lines.append(f"| {r['case']} | {r['varies']} | | {r.get('skipped') or 'failed: ' + r.get('error', '?')} |"
                         " | | | | | | | | |")
            continue
        filtered = r.get("filtered_mean_mm")
        lines.append(f"| {r['case']} | {r['varies']} | {r['frames']} | {r['mean_mm']:.1f} | "
                     f"{'' if filtered is None else f'{filtered:.1f}'} | {r['worst_joint']} "
                     f"({r['worst_joint_mm']:.0f}) | {r['worst_frame']} ({r['worst_frame_mm']:.0f}) | "
                     f"{r['first_frame_mm']:.0f} | {r['drift']} | {r['fit_quality']} | {r.get('selfcheck_rho')} | "
                     f"{_height(r)} | {r['s_per_frame']:.2f} |")
    return "\n".join(lines) + "\n"


def run_suite(out: Path, cases: list[SuiteCase], workdir: Path, mocap: Path | None = None, progress=None,
              fit_config=None) -> list[dict]:
    """Run the cases (``fit_config``: a FitConfig instead of the default preset), write
    suite.json and suite.md into ``out``; returns the rows."""
    from .io.atomic import write_text

    workdir.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, case in enumerate(cases):
        rows.append(run_case(case, workdir, mocap, fit_config=fit_config))
        if progress:
            progress(i + 1, len(cases))
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "suite.json", json.dumps({"rows": rows}, indent=2) + "\n")
    write_text(out / "suite.md", markdown(rows))
    return rows


#: The cases the ablation runs every rung on (30 frames each; the rig, image and start variants
#: where the additions differ most).
ABLATION_CASES = ("base", "height_2.8", "radius_2.5", "arc_120", "portrait_360", "midstride", "noise_10")


def run_ablation(out: Path, cases: list[SuiteCase], workdir: Path, mocap: Path | None = None, progress=None) -> list[dict]:
    """Every rung of :func:`mvpose.fit.ablation.ablation_ladder` on ``cases``; writes
    ablation.json and ablation.md into ``out``; returns one row per rung (the case rows inside)."""
    from .fit.ablation import ablation_ladder
    from .io.atomic import write_text

    workdir.mkdir(parents=True, exist_ok=True)
    ladder = ablation_ladder()
    rows, done = [], 0
    for name, adds, config in ladder:
        case_rows = []
        for case in cases:
            case_rows.append(run_case(case, workdir, mocap, fit_config=config))
            done += 1
            if progress:
                progress(done, len(ladder) * len(cases))
        rows.append(ablation_row(name, adds, case_rows))
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "ablation.json", json.dumps({"rows": rows}, indent=2) + "\n")
    write_text(out / "ablation.md", ablation_markdown(rows))
    return rows


def ablation_row(name: str, adds: str, case_rows: list[dict]) -> dict:
    """One rung's figures over its cases: the mean of the case means, the worst case, the
    mean first-frame error, how many cases are within the targets, seconds per frame."""
    ok = [r for r in case_rows if "mean_mm" in r]
    row = {"rung": name, "adds": adds, "cases": case_rows, "n_cases": len(case_rows), "n_run": len(ok)}
    if ok:
        w = max(ok, key=lambda r: r["mean_mm"])
        row.update({
            "mean_mm": round(sum(r["mean_mm"] for r in ok) / len(ok), 1),
            "worst_case": w["case"], "worst_case_mm": w["mean_mm"],
            "first_frame_mm": round(sum(r["first_frame_mm"] for r in ok) / len(ok), 1),
            "within": sum(r["mean_mm"] <= 50 and r["worst_joint_mm"] <= 100 for r in ok),
            "s_per_frame": round(sum(r["s_per_frame"] for r in ok) / len(ok), 2),
        })
    return row


def ablation_markdown(rows: list[dict]) -> str:
    """The ablation table, one line per rung; then each rung's per-case means."""
    lines = ["| rung | adds | mean of case means (mm) | worst case (mm) | first frame (mm) | within targets | s/frame |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "mean_mm" not in r:
            lines.append(f"| {r['rung']} | {r['adds']} | failed | | | 0 of {r['n_cases']} | |")
            continue
        lines.append(f"| {r['rung']} | {r['adds']} | {r['mean_mm']:.1f} | {r['worst_case']} ({r['worst_case_mm']:.1f}) | "
                     f"{r['first_frame_mm']:.0f} | {r['within']} of {r['n_cases']} | {r['s_per_frame']:.2f} |")
    if rows:
        names = [c["case"] for c in rows[0]["cases"]]
        lines += ["", "| rung | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for r in rows:
            cells = [f"{c['mean_mm']:.1f}" if "mean_mm" in c else "failed" for c in r["cases"]]
            lines.append(f"| {r['rung']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
