"""The run summary (``--summary out.json``, docs/recording.md "The summary") and the run's description
document, built from the consumers that watched the frame results go by.

:class:`Timings` sums each stage's seconds over the frames, :class:`RunLog` keeps the failed
frames and the warnings; :func:`build_summary` puts them together with the feature quality
(:class:`mvpose.features.quality.FeatureQuality`) and the evaluation
(:class:`mvpose.evaluate.Evaluation`).
"""
from __future__ import annotations

import math

from collections import defaultdict

from .options import RunOptions

SUMMARY_SCHEMA_VERSION = 1

#: The stages of ``seconds_per_frame``, in this order; the rest go to ``seconds_per_frame_detail``.
MAIN_STAGES = ("render", "read", "features", "init", "height", "fit", "backward", "record")


class Timings:
    """Seconds per stage, summed over the frames (``result.seconds``) and added by hand
    (:meth:`add`: the recorder's CPU seconds, known at the end)."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.frames = 0

    def add(self, result) -> None:
        self.frames += 1
        for name, dt in result.seconds.items():
            self.seconds[name] += dt

    def add_seconds(self, name: str, dt: float) -> None:
        self.seconds[name] += dt

    def per_frame(self, total: float) -> tuple[dict, dict]:
        """(``seconds_per_frame``, ``seconds_per_frame_detail``), ``total`` the run's wall seconds."""
        n = max(self.frames, 1)
        per_stage = {k: round(float(v) / n, 4) for k, v in self.seconds.items()}
        main = {k: per_stage[k] for k in MAIN_STAGES if k in per_stage}
        main["total"] = round(total / n, 4)
        return main, {k: v for k, v in per_stage.items() if k not in main}


class RunLog:
    """The failed frames (``{frame, error}``) and every warning, the source's first."""

    def __init__(self, warnings=(), static_trial=None, static_trial_file=None):
        self.static_trial, self.static_trial_file = static_trial, static_trial_file  # --skeleton-from
        self.failed: list[dict] = []
        self.warnings: list[str] = list(warnings)
        self.skeletons: list = []  # (frame, Skeleton) where it changed
        self.profiles: list = []  # (frame, HeightProfile)
        self.floor = None  # (frame, FloorEstimate, the floor taken from it or None)
        self.crown = None  # the height read from the crown (Tracker.crown_reading), with --preset crown

    def add(self, result) -> None:
        if result.error is not None:
            self.failed.append({"frame": result.frame, "error": result.error})
        self.warnings.extend(f"frame {result.frame}: {w}" for w in result.warnings)
        sk = getattr(result, "skeleton", None)
        if sk is not None and (not self.skeletons or self.skeletons[-1][1].height != sk.height):
            self.skeletons.append((result.frame, sk))
        if getattr(result, "height_profile", None) is not None:
            self.profiles.append((result.frame, result.height_profile))
        if getattr(result, "crown", None) is not None:
            self.crown = result.crown
        if getattr(result, "floor_estimate", None) is not None:
            self.floor = (result.frame, result.floor_estimate, result.floor)

    def skeleton_figures(self) -> dict | None:
        """The summary's ``skeleton``: the height tracked with at the end (m) and its bone lengths,
        the heights it went through (``changes``: frame and height) and the height profiles
        (frame, the profile's height, its candidate heights and costs), the floor (``floor``: the
        first frame's estimate from the soles, per view, the floor tracked on and whether that is
        the estimate rather than z = 0), and the static trial's
        lengths (``--skeleton-from``: its file, frames, lengths, their spread over the frames and
        each side's median), the height read from the crown (``crown``, ``--preset crown``: the
        ratio, the frames it was read over, the height it was read at and the one the take was
        tracked again at, None if it stood; None without that preset); None without a fit."""
        if not self.skeletons:
            return None
        sk = self.skeletons[-1][1]
        trial = self.static_trial
        given = None if trial is None else {
            "file": str(self.static_trial_file), "frames": trial.frames,
            "lengths_m": {k: round(v, 4) for k, v in trial.lengths.items()},
            "spread_m": {k: round(v, 4) for k, v in trial.spread.items()},
            "sides_m": {k: [round(v, 4) if math.isfinite(v) else None for v in ab] for k, ab in trial.sides.items()}}
        return {"height_m": round(float(sk.height), 4),
                "lengths_m": {k: round(float(v), 4) for k, v in sk.lengths.items()},
                "changes": [{"frame": int(f), "height_m": round(float(s.height), 4)} for f, s in self.skeletons],
                "height_profiles": [{"frame": int(f), "height_m": round(p.height, 4),
                                     "heights_m": [round(h, 4) for h in p.heights], "costs": [round(c, 1) for c in p.costs]}
                                    for f, p in self.profiles],
                "floor": None if self.floor is None else self._floor_figures(*self.floor),
                "crown": self.crown,
                "static_trial": given}

    @staticmethod
    def _floor_figures(frame: int, est, taken: float | None) -> dict:
        """The summary's ``skeleton.floor``: the estimate at ``frame`` and the floor tracked on."""
        return {"frame": int(frame), "estimate_m": round(float(est.z), 4) if est.found else None,
                "views_m": {k: round(float(v), 4) for k, v in est.views.items()}, "agree": list(est.agree),
                "z_m": round(float(taken or 0.0), 4), "measured": taken is not None}


def build_summary(rig, source_description: str, timings: Timings, total: float, quality, evaluation,
                  log: RunLog, interrupted: bool, frame_rate: tuple[float, str] = (25.0, "default")) -> dict:
    """The ``--summary`` JSON (schema :data:`SUMMARY_SCHEMA_VERSION`); ``frame_rate``: the
    source's (fps, where it came from)."""
    main, detail = timings.per_frame(total)
    return {
        "schema": SUMMARY_SCHEMA_VERSION,
        "frames": timings.frames,
        "cameras": rig.names,
        "source": source_description,
        "frame_rate": float(frame_rate[0]),
        "frame_rate_source": frame_rate[1],
        "seconds_per_frame": main,
        "seconds_per_frame_detail": detail,
        "quality": quality.figures(),
        "error_mm": evaluation.figures(),
        "failed_frames": log.failed,
        "warnings": log.warnings[:200],
        "interrupted": interrupted,
        "skeleton": log.skeleton_figures(),
    }


def description_markdown(source, options: RunOptions) -> str:
    """The recording's ``description`` document: input, cameras and the options of the run."""
    rows = "\n".join(f"| `{k}` | `{v}` |" for k, v in options.describe().items() if v not in (None, False, ""))
    cams = "\n".join(
        f"| {c.name} | {c.size[0]}x{c.size[1]} | {c.K[0, 0]:.0f} | {', '.join(f'{x:.2f}' for x in c.center)} |" for c in source.rig
    )
    return (
        "# mvpose run\n\n"
        f"**Input:** {source.description()}\n\n"
        "Markerless pose estimation after Khademi & Ebrahimnezhad: silhouettes, skin ellipses, graph-labelled "
        "contours, a 15-joint / 29-DOF skeleton fitted bone by bone with Nelder-Mead.\n\n"
        "## Cameras\n\n| camera | size | focal (px) | centre (m) |\n|---|---|---|---|\n" + cams + "\n\n"
        "## Options\n\n| option | value |\n|---|---|\n" + rows + "\n"
    )
