"""What is done with the whole take once every frame is fitted: the trajectory filter
(``mvpose run --filter``, :mod:`mvpose.fit.filtering`) run over the fitted frames, its result
scored against the ground truth or reference, logged in the recording beside the per-frame fit,
and handed to the exports in its place.

:class:`TakeFilter` is a consumer of the frame results like the others (:meth:`TakeFilter.add`);
:meth:`TakeFilter.finish` gives the summary's ``filter`` key.
"""
from __future__ import annotations

from .fit.filtering import FilterSpec, TrajectoryFilter

#: what the exports hold without a filter
PER_FRAME_FIT = FilterSpec("none").describe()


class TakeFilter:
    """The run's trajectory filter: ``options.filter`` at ``options.filter_hz``, over frames
    captured at ``fps``."""

    def __init__(self, options, fps: float):
        self.filter = TrajectoryFilter(FilterSpec(options.filter, float(options.filter_hz)), fps)

    def add(self, result) -> None:
        self.filter.add(result)

    def finish(self, evaluation, recording, exports) -> dict:
        """Filter the take; score it (``evaluation``: :class:`mvpose.evaluate.Evaluation`), log
        it (``recording``: :class:`mvpose.workers.Recording`) and give it to ``exports``
        (:class:`mvpose.export.JointsExport`). Returns the summary's ``filter``: ``method``,
        ``cutoff_hz``, ``order``, ``holds`` (what the exports hold), ``frames``, ``segments``,
        ``notes`` and ``error_mm`` (the filtered joints' errors as ``error_mm``'s ``mean``,
        ``limb_mean``, ``per_joint``, ``per_frame``, ``frames``; None without ground truth)."""
        track = self.filter.result()
        if track is None:
            return {"method": "none", "holds": PER_FRAME_FIT, "error_mm": None}
        figures = evaluation.track_figures(track.frames, track.joints)
        per_frame = dict(zip(figures["frames"], figures["per_frame"])) if figures else {}
        recording.filtered(track, per_frame)
        exports.use(track.frames, track.joints, track.spec.describe())
        return {**track.figures(), "error_mm": figures}
