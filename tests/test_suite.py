"""The variant suite of ``mvpose bench --suite`` (mvpose.suite): its cases and its report."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.suite import BASE, SuiteCase, case_row, markdown, suite_cases, synth_options
from mvpose.synth.rig import studio_rig

MOCAP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap"


def _opts(mocap=None):
    return {c.name: synth_options(c, mocap) for c in suite_cases()}


def test_the_suite_covers_the_variants():
    cases = suite_cases()
    assert len({c.name for c in cases}) == len(cases)
    o = [x for x in _opts(Path("/nonexistent")).values() if x is not None]
    heights = {x.camera_height for x in o}
    assert min(heights) <= 1.0 and max(heights) >= 2.8
    radii = {x.radius for x in o}
    assert min(radii) <= 2.5 and max(radii) >= 5.0
    assert {3, 4, 8} <= {x.cameras for x in o if x.select is None}
    sizes = {x.size for x in o}
    assert any(w < h for w, h in sizes) and (640, 360) in sizes and (3840, 2160) in sizes
    assert {25.0, 50.0, 100.0} <= {float(x.fps) for x in o}
    assert {"light", "dark"} <= {x.skin_tone for x in o} and "long" in {x.sleeves for x in o}
    assert max(x.noise for x in o) >= 6
    # the short cases stay short
    assert all(x.frames[1] - x.frames[0] <= 90 for x in o)


def test_the_arc_case_spans_120_degrees():
    arc = next(c for c in suite_cases() if c.name == "arc_120")
    rig = studio_rig(arc.synth["cameras"]).select(list(arc.synth["select"]))
    az = np.degrees([np.arctan2(c.center[1], c.center[0]) for c in rig])
    assert np.isclose(np.ptp(az), 120.0)


def test_the_other_clip_needs_mocap():
    without = _opts(None)
    assert without["subject_35_07_all"] is None and without["base"] is not None
    if (MOCAP / "35_07.bvh").is_file():
        assert _opts(MOCAP)["subject_35_07_all"].motion.name == "35_07.bvh"


def test_rows_and_report_put_the_worst_case_first():
    def summary(pf, joint_mm):
        return {"frames": len(pf), "cameras": ["a", "b", "c"], "failed_frames": [],
                "seconds_per_frame": {"total": 1.5},
                "error_mm": {"mean": float(np.mean(pf)), "per_frame": pf,
                             "per_joint": {"head": joint_mm, "left_knee": 10.0}},
                "fit_quality": {"mean": 0.8, "frames": list(range(5, 5 + len(pf)))}}

    good = case_row(SuiteCase("good", "nothing"), summary([20.0] * 20, 30.0), 1.0)
    bad = case_row(SuiteCase("bad", "everything"), summary([20.0] * 10 + [80.0] * 10, 120.0), 1.0)
    assert bad["drift"] == 4.0 and bad["worst_frame"] == 15 and bad["worst_joint"] == "head"
    assert good["first_frame_mm"] == 20.0 and good["drift"] == 1.0
    md = markdown([good, bad, {"case": "skip", "varies": "x", "skipped": "needs --mocap"}])
    assert md.startswith("**Worst variant: bad**") and "1 of 2 cases" in md and "needs --mocap" in md
    assert BASE["size"] == (640, 360)


def test_the_ablation_ladder_climbs_from_the_paper_to_the_default():
    """Each rung adds something (differs from the one below); the first is the paper's
    objective and the last is exactly the robust preset, so the table ends on the default."""
    from mvpose.fit.ablation import ablation_ladder
    from mvpose.fit.stages import FitConfig

    ladder = ablation_ladder()
    names = [n for n, _, _ in ladder]
    assert names[0] == "paper" and names[-1].endswith("(default)") and len(set(names)) == len(names)
    assert ladder[0][2] == FitConfig.named("paper") and ladder[-1][2] == FitConfig.named("robust")
    for (_, _, lower), (name, _, upper) in zip(ladder, ladder[1:]):
        assert lower != upper, name
    from mvpose.suite import ABLATION_CASES

    assert set(ABLATION_CASES) <= {c.name for c in suite_cases()}


def test_the_ablation_table_summarises_each_rung():
    from mvpose.suite import ablation_markdown, ablation_row

    def case(name, mean, worst, first):
        return {"case": name, "mean_mm": mean, "worst_joint_mm": worst, "first_frame_mm": first, "s_per_frame": 0.5}

    rows = [ablation_row("paper", "eqs. 3-4", [case("a", 120.0, 300.0, 90.0), case("b", 60.0, 90.0, 50.0)]),
            ablation_row("+anchors", "anchors", [case("a", 40.0, 80.0, 30.0), {"case": "b", "error": "boom"}])]
    assert rows[0]["mean_mm"] == 90.0 and rows[0]["worst_case"] == "a" and rows[0]["within"] == 0
    assert rows[1]["mean_mm"] == 40.0 and rows[1]["within"] == 1 and rows[1]["n_run"] == 1
    md = ablation_markdown(rows)
    assert "| paper | eqs. 3-4 | 90.0 | a (120.0) | 70 | 0 of 2 |" in md
    assert "| +anchors | 40.0 | failed |" in md


def test_a_fit_config_given_in_the_options_is_the_one_fitted(monkeypatch):
    """RunOptions.fit_config (the ablation's rungs) reaches the tracker instead of the preset."""

    import mvpose.fit.track as track
    from mvpose.fit.stages import FitConfig
    from mvpose.pipeline import RunOptions, frames

    seen = []

    class Spy(track.Tracker):
        def __init__(self, rig, config=FitConfig(), **kw):
            seen.append(config)
            raise RuntimeError("stop")

    monkeypatch.setattr(track, "Tracker", Spy)
    marked = FitConfig.named("paper").updated(search={"max_iter": 123})

    class NoFrames:
        rig, fps = None, 25.0

        def frames(self):
            return iter(())

    for cfg in (marked, None):
        try:
            next(frames(NoFrames(), RunOptions(fit_config=cfg)))
        except (RuntimeError, StopIteration):
            pass
    assert seen == [marked, FitConfig.named("robust")]


def test_the_self_check_rank_correlation_pairs_frames_by_number_and_pools_the_cases():
    from mvpose.suite import pooled_rank_correlation, rank_correlation, score_error_pairs

    def summary(frames, scores, errors):
        return {"error_mm": {"frames": frames, "per_frame": errors},
                "fit_quality": {"frames": frames[::-1], "score_per_frame": scores[::-1]}}

    s = summary([3, 4, 5, 6], [0.9, 0.8, None, 0.6], [10.0, 20.0, 99.0, 40.0])
    assert score_error_pairs(s) == [(0.9, 10.0), (0.8, 20.0), (0.6, 40.0)]  # frame 5 has no score
    assert rank_correlation(score_error_pairs(s)) == -1.0
    assert rank_correlation([(0.5, 1.0), (0.5, 2.0), (0.5, 3.0)]) is None  # a constant score says nothing
    rows = [{"score_error": [(0.9, 10.0), (0.8, 20.0)]}, {"score_error": [(0.7, 15.0), (0.6, 30.0)]}]
    rho, n = pooled_rank_correlation(rows)
    assert n == 4 and rho == -0.8  # pooled ranks: the second case's better frame is worse than the first's best
