"""Files other people's tools open: the fitted joints as CSV, TRC, C3D and BVH.

One module per format, each a pure function over a :class:`~mvpose.export.motion.Motion`
(frame ids, (T, 15, 3) world joints in metres, the capture's frame rate) that writes its file
atomically (:mod:`mvpose.io.atomic`):

=======  ==========================  =============================================================
format   module                      conventions
=======  ==========================  =============================================================
CSV      :mod:`mvpose.export.csv`    ``frame,joint,x,y,z``; metres; world frame, Z up
TRC      :mod:`mvpose.export.trc`    OpenSim / Pose2Sim markers; metres; Y up (X, Y, Z) = (y, z, x)
C3D      :mod:`mvpose.export.c3d`    points named as the joints; millimetres; Z up (ezc3d)
BVH      :mod:`mvpose.export.bvh`    animated hierarchy; metres; Y up (x, y, z) = (x, z, -y)
=======  ==========================  =============================================================

:func:`write_requested` writes the files a run asked for; :func:`trajectory_from_recording` reads the
joints (the filtered take when the run filtered it, as its exports did) and the rate back from a
saved ``.rrd`` (``mvpose export``).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import InputError
from ..skeleton import JOINTS, N_JOINTS
from .motion import DEFAULT_FPS, Motion

FORMATS = ("csv", "trc", "c3d", "bvh")
#: a BVH whose joints differ from the fit by more than this (metres) gets a warning
BVH_TOLERANCE = 1e-3


def check_writable(paths) -> None:
    """Raise a one-line InputError for an output path that cannot be written (before a run
    spends minutes on frames): its folder cannot be created, or is not writable, or the path is
    a folder."""
    for p in paths:
        if p is None:
            continue
        p = Path(p)
        if p.is_dir():
            raise InputError(f"{p}: is a folder, not a file")
        parent = p.parent
        existing = parent
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise InputError(f"{p}: cannot write there ({existing} is not a folder)")
        if not os.access(existing, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
            raise InputError(f"{p}: cannot write there (permission denied)")


def write(targets: Mapping[str, str | os.PathLike | None], motion: Motion) -> list[str]:
    """Write ``motion`` to each ``{format: path}`` given (formats of :data:`FORMATS`); returns
    notes for the run's warnings. A path that cannot be written raises a one-line InputError."""
    from . import bvh, c3d, csv, trc

    notes: list[str] = []
    for fmt, path in targets.items():
        if path is None:
            continue
        if fmt not in FORMATS:
            raise ValueError(f"unknown export format {fmt!r}")
        try:
            if fmt == "csv":
                csv.write_csv(path, motion.joints, motion.frames)
            elif fmt == "trc":
                trc.write_motion_trc(path, motion)
            elif not motion.valid().any():
                notes.append(f"{path}: not written (no fitted frames)")
            elif fmt == "c3d":
                c3d.write_c3d(path, motion)
            else:
                err = bvh.write_bvh(path, motion)
                if err > BVH_TOLERANCE:
                    notes.append(f"{path}: joint positions differ from the fit by up to {err * 1000:.1f} mm "
                                 "(the bone lengths changed during the run; the BVH has one skeleton)")
        except OSError as e:
            raise InputError(f"{path}: cannot write the {fmt.upper()} file ({e.strerror or e})") from None
    return notes


class JointsExport:
    """The joint files a run was asked for (``options.csv``, ``.trc``, ``.c3d``, ``.bvh``): a
    consumer of the frame results that keeps every fitted frame's joints (:meth:`add`) and writes
    the files at the end (:meth:`write`, which returns notes for the summary's warnings).
    ``fps``: the capture's frame rate. :meth:`use` puts another trajectory of the take (the
    filtered one) in the fitted frames' place; ``holds`` says which the files hold."""

    def __init__(self, options, fps: float):
        self.targets = {f: getattr(options, f, None) for f in FORMATS}
        self.fps = float(fps)
        self.estimates: list[tuple[int, np.ndarray]] = []
        self.holds = "the per-frame fit (no filter)"

    @property
    def wanted(self) -> bool:
        return any(self.targets.values())

    def add(self, result) -> None:
        if self.wanted and result.fit is not None:
            self.estimates.append((result.frame, result.fit.joints))

    def use(self, frames, joints, holds: str) -> None:
        """Export ``joints`` (T, 15, 3) of ``frames`` (T,) instead of the fitted frames'."""
        if self.wanted:
            self.estimates = [(int(f), np.asarray(j, float)) for f, j in zip(frames, joints)]
        self.holds = holds

    def write(self) -> list[str]:
        return write(self.targets, Motion.of(self.estimates, self.fps, self.holds)) if self.wanted else []


def write_requested(options, estimates, fps: float) -> list[str]:
    """The exports a run's options ask for, of its ``(frame, joints)`` estimates at ``fps``."""
    e = JointsExport(options, fps)
    e.estimates = list(estimates)
    return e.write()


# ------------------------------------------------------------------------------------------
# From a saved recording
# ------------------------------------------------------------------------------------------
#: the recording's per-frame fit, its filtered take (``mvpose run --filter``) and its fused passes
#: (``mvpose run --backward``)
ESTIMATE_ENTITY = "world/skeleton/estimate"
FILTERED_ENTITY = "world/skeleton/filtered"
FUSED_ENTITY = "world/skeleton/fused"


def motion_from_recording(path: str | os.PathLike, fps: float | None = None) -> tuple[Motion, str]:
    """:func:`trajectory_from_recording`'s (motion, where the rate came from)."""
    motion, rate_from, _ = trajectory_from_recording(path, fps)
    return motion, rate_from


def trajectory_from_recording(path: str | os.PathLike, fps: float | None = None,
                              per_frame_fit: bool = False) -> tuple[Motion, str, str]:
    """The joints of a recording, per ``frame`` -- the filtered take (``world/skeleton/filtered``)
    when the run filtered it, else the fused passes (``world/skeleton/fused``) when it ran the
    backward pass, as its own exports did, else (or with ``per_frame_fit``) the per-frame fit
    (``world/skeleton/estimate``) -- and its frame rate: ``fps`` if given, else the
    summary's ``frame_rate``, else the ``time`` timeline, else 25. Returns (motion, where the
    rate came from, which joints it holds)."""
    from ..record import RecordingReadError, entity_arrays, entity_rows, read_recording

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: recording not found")
    try:
        _, chunks = read_recording(p)
    except RecordingReadError as e:
        raise InputError(f"{p}: {e}") from None
    entity = ESTIMATE_ENTITY
    if not per_frame_fit:  # what the run's own exports held: the filtered, else the fused take
        entity = next((e for e in (FILTERED_ENTITY, FUSED_ENTITY) if entity_arrays(chunks, e, "Points3D:positions")),
                      ESTIMATE_ENTITY)
    pos = entity_arrays(chunks, entity, "Points3D:positions")
    ids = {t: v for t, v in entity_arrays(chunks, entity, "Points3D:keypoint_ids")}
    frames, joints = [], []
    for f, v in pos:
        if f is None:
            continue
        xyz = np.asarray(v, float).reshape(-1, 3)
        J = np.full((N_JOINTS, 3), np.nan)
        k = np.asarray(ids.get(f, np.arange(len(xyz))), int)
        if len(k) != len(xyz):
            k = np.arange(len(xyz))
        J[k[k < N_JOINTS]] = xyz[k < N_JOINTS]
        frames.append(int(f))
        joints.append(J)
    if not frames:
        raise InputError(f"{p}: the recording holds no fitted joints (world/skeleton/estimate; was it run with --no-fit?)")
    source = "--fps"
    if fps is None:
        fps, source = _recorded_rate(chunks, entity_rows)
    holds = {FILTERED_ENTITY: "the filtered joints", FUSED_ENTITY: "the fused joints"}.get(entity, "the per-frame fit")
    return Motion(np.array(frames), np.stack(joints), float(fps), holds), source, f"{holds} ({entity})"


def _recorded_rate(chunks, entity_rows) -> tuple[float, str]:
    for _, text in entity_rows(chunks, "summary", "TextDocument:text"):
        if isinstance(text, list):  # one text per row
            text = text[0] if text else ""
        try:
            rate = json.loads(str(text)).get("frame_rate")
        except (ValueError, AttributeError):
            rate = None
        if isinstance(rate, (int, float)) and rate > 0:
            return float(rate), "the recording's summary"
    # the time timeline: seconds = frame / fps
    for ch in chunks:
        f, t = ch.times.get("frame"), ch.times.get("time")
        if f is None or t is None:
            continue
        ok = f > 0
        if ok.any():
            return float(np.median(f[ok] / (t[ok] * 1e-9))), "the recording's time timeline"
    return DEFAULT_FPS, f"no rate in the recording: assumed {DEFAULT_FPS:g} fps"


__all__ = ["FORMATS", "JointsExport", "Motion", "check_writable", "motion_from_recording", "trajectory_from_recording",
           "write", "write_requested",
           "JOINTS"]
