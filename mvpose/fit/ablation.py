"""The ablation ladder (README "Ablation"): from the paper's exact objective to the default
``robust`` preset, one named addition at a time, so that the suite can say what each buys.

:func:`ablation_ladder` returns ``(name, what it adds, FitConfig)`` rungs; each rung is the one
before with one group of :class:`~mvpose.fit.stages.FitConfig` / ``ObjectiveConfig`` fields set to
the robust preset's values, and the last rung *is* the robust preset (a test holds it to that).
"""
from __future__ import annotations

from dataclasses import replace

from .stages import FitConfig


def ablation_ladder() -> list[tuple[str, str, FitConfig]]:
    """The rungs, the paper's objective first and the default (``robust``) last."""
    robust = FitConfig.named("robust")
    o = robust.objective

    def objective(cfg: FitConfig, *names) -> FitConfig:
        return replace(cfg, objective=replace(cfg.objective, **{k: getattr(o, k) for k in names}))

    def fit(cfg: FitConfig, *names) -> FitConfig:
        return replace(cfg, **{k: getattr(robust, k) for k in names})

    paper = FitConfig.named("paper")
    # eq. 4 point by point (capped), with what a per-point cost needs to work at all: fewer,
    # evenly spread samples, the limbs below the torso as context, sides re-split by the
    # predicted pose, degenerate sides skipped, the distance-transform lookup, the robust
    # preset's search budget and stopping tests and the face-based first facing
    pointwise = objective(paper, "n_samples", "pointwise", "pointwise_cap",
                          "context", "min_side_ratio", "resplit", "lookup")
    pointwise = fit(pointwise, "xtol", "max_evals", "joint_tol", "init_face")
    anchors = objective(pointwise, "anchors", "anchor_weights")
    silhouette = objective(anchors, "outline", "outline_points", "inside")
    limits = fit(objective(silhouette, "limits", "rest_prior", "rest_weight"), "init_rest_prior")
    temporal = fit(objective(limits, "temporal"), "velocity", "velocity_legs")
    swaps = fit(temporal, "swap_legs", "swap_legs_within", "swap_legs_margin", "facing_from_motion", "init_feet")
    reinit = fit(swaps, "reinit", "reinit_window", "recheck_s", "init_limb_starts", "arm_search_every_s", "limb_search_on_loss",
                 "research_stages", "limb_search_ratio", "limb_search_gap_s", "init_poses")
    planted = objective(reinit, "plant")
    return [
        ("paper", "the paper's eqs. 3-4 exactly (summed distances per bone and view)", paper),
        ("+pointwise", "eq. 4 point by point, capped; context limbs, re-split sides, 30 samples", pointwise),
        ("+anchors", "keypoint anchors (crown, neck, hands, elbows, feet, centroid)", anchors),
        ("+silhouette", "outline and inside terms (the model's outline on the silhouette's, its bones inside)", silhouette),
        ("+limits", "joint limits and the rest prior (clavicles; the thighs' Rz while tracking)", limits),
        ("+temporal", "temporal prior and a damped constant-velocity prediction", temporal),
        ("+swaps", "leg swap tests, front/back from the walking and the feet", swaps),
        ("+reinit", "self-check re-initialisation (multi-start, also at early rechecks) and the limbs searched again",
         reinit),
        ("+planted (default)", "the arms planted in the torso stage (hands held, arms by IK)", planted),
    ]
