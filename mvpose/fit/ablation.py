"""The ablation ladder (README "Ablation"): from the paper's exact objective to the default
``robust`` preset, one named addition at a time, so that the suite can say what each buys.

:func:`ablation_ladder` returns ``(name, what it adds, FitConfig)`` rungs; each rung is the one
before with one group of fields of :class:`~mvpose.fit.config.FitConfig`'s sections set to the
robust preset's values, and the last rung *is* the robust preset (a test holds it to that).
"""
from __future__ import annotations

from .config import FitConfig


def ablation_ladder() -> list[tuple[str, str, FitConfig]]:
    """The rungs, the paper's objective first and the default (``robust``) last."""
    robust = FitConfig.named("robust")

    def take(cfg: FitConfig, *names) -> FitConfig:
        """``cfg`` with the fields ``section.field`` of ``names`` set to the robust preset's."""
        changes: dict[str, dict] = {}
        for name in names:
            section, key = name.split(".")
            changes.setdefault(section, {})[key] = getattr(getattr(robust, section), key)
        return cfg.updated(**changes)

    paper = FitConfig.named("paper")
    # eq. 4 point by point (capped), with what a per-point cost needs to work at all: fewer,
    # evenly spread samples, the limbs below the torso as context, sides re-split by the
    # predicted pose, degenerate sides skipped, the distance-transform lookup, the robust
    # preset's search budget and stopping tests and the face-based first facing
    pointwise = take(paper, "objective.n_samples", "objective.pointwise", "objective.pointwise_cap",
                     "objective.context", "objective.min_side_ratio", "objective.resplit", "objective.lookup",
                     "search.xtol", "search.max_evals", "search.joint_tol", "init.face")
    anchors = take(pointwise, "objective.anchors", "objective.anchor_weights")
    silhouette = take(anchors, "objective.outline", "objective.outline_points", "objective.inside")
    limits = take(silhouette, "objective.limits", "objective.rest_prior", "objective.rest_weight", "init.rest_prior")
    temporal = take(limits, "objective.temporal", "track.velocity", "track.velocity_legs")
    swaps = take(temporal, "search.swap_legs", "search.swap_legs_within", "search.swap_legs_margin",
                 "track.facing_from_motion", "init.feet")
    reinit = take(swaps, "track.reinit", "track.reinit_window", "track.recheck_s", "init.limb_starts",
                  "track.arm_search_every_s", "track.limb_search_on_loss", "init.poses")
    planted = take(reinit, "objective.plant")
    height = take(planted, "track.height_profile")
    floor = take(height, "track.floor")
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
        ("+planted", "the arms planted in the torso stage (hands held, arms by IK)", planted),
        ("+height", "the skeleton's height from the objective's profile of the first frame (mvpose.fit.proportions)",
         height),
        ("+floor (default)", "the floor from the first frame's soles; the crown's height measured from it (mvpose.fit.proportions)",
         floor),
    ]
