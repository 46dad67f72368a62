"""Person masks for real footage (``mvpose masks DATA``): a shell-side tool, not a stage.

The pipeline takes person masks as an input like the images (``DATA/masks/<cam>/<frame>.png``,
see :class:`mvpose.io.footage.MaskFolders`) and runs no learned model itself; this module makes
those masks from the footage for a user who has none. It is imported by the command line only.

The segmenter is MediaPipe's legacy Pose (``mediapipe==0.10.14``, Apache-2.0, the ``masks``
extra) with ``enable_segmentation=True`` and ``model_complexity=1``, the one model whose weights
ship inside the wheel (0 and 2 are downloaded at run time: never used here, and the model file is
checked before MediaPipe starts, so nothing is ever downloaded). Per camera one Pose instance
runs over the take in video mode: it detects one person, tracks them from frame to frame and
smooths the segmentation over time. Its soft mask is a per-pixel probability of "person";
:func:`person_mask` turns it into the mask the silhouette stage expects (:func:`mvpose.features.
silhouette.clean`'s clean-up: one person, small holes filled, split-off parts re-attached).
"""
from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from .errors import MvposeError
from .features.silhouette import clean
from .io.atomic import write_bytes
from .io.footage import camera_names, mask_file_name, open_streams

#: MediaPipe's decision boundary on its soft mask: a pixel is the person when MediaPipe gives it a
#: probability above one half (its own examples' threshold; not tuned on any footage)
PERSON_PROBABILITY = 0.5
#: how far around the previous frame's person (a fraction of its height) a blob of this frame may
#: lie and still be that person; a blob farther away is someone else (or noise). Walking moves a
#: person about 0.04 of their height per frame at 25 fps, running about 0.1; when no blob is that
#: near (the person left and came back) the largest blob starts the track again
TRACK_MARGIN = 0.15
#: the legacy Pose model whose weights are inside the MediaPipe wheel (0 and 2 download at run time)
MODEL_COMPLEXITY = 1
MODEL_FILE = ("modules", "pose_landmark", "pose_landmark_full.tflite")
INSTALL_HINT = "pip install 'mvpose[masks]' (MediaPipe 0.10.14; wheels for Python 3.10-3.12)"


class SegmenterMissing(MvposeError):
    """MediaPipe is not installed (or has no wheel for this Python): what to install, in one line."""


def person_mask(soft: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """The person mask (bool, the image's size) of a soft segmentation ``soft`` (float in 0..1).

    Pixels above :data:`PERSON_PROBABILITY`; of the blobs, only those near the previous frame's
    person (within :data:`TRACK_MARGIN` of its height around its box) when ``previous`` has one
    and some blob is near it, so that a second person or a stray blob never takes the track over;
    then the silhouette stage's clean-up (:func:`mvpose.features.silhouette.clean`): the largest
    blob, parts split off by a thin break re-attached, small holes filled."""
    fg = (np.asarray(soft) > PERSON_PROBABILITY).astype(np.uint8)
    if previous is not None and previous.any() and fg.any():
        rows, cols = np.flatnonzero(previous.any(axis=1)), np.flatnonzero(previous.any(axis=0))
        r = int(round(TRACK_MARGIN * (rows[-1] - rows[0] + 1)))
        y0, y1 = max(0, rows[0] - r), min(fg.shape[0], rows[-1] + 1 + r)
        x0, x1 = max(0, cols[0] - r), min(fg.shape[1], cols[-1] + 1 + r)
        n, lab = cv2.connectedComponents(fg, connectivity=8)
        near = np.unique(lab[y0:y1, x0:x1][fg[y0:y1, x0:x1] > 0])
        if near.size:
            fg = np.isin(lab, near).astype(np.uint8)
    return clean(fg).astype(bool)


def _mediapipe():
    """MediaPipe's legacy Pose solution, imported on first use; one line of what to install if absent."""
    if sys.version_info >= (3, 13):
        raise SegmenterMissing(f"mvpose masks needs MediaPipe 0.10.14, which has no wheel for Python "
                               f"{sys.version_info.major}.{sys.version_info.minor}: use Python 3.10-3.12 and {INSTALL_HINT}")
    try:
        import mediapipe as mp
        from mediapipe.python.solutions import pose as mp_pose
    except ImportError as e:
        raise SegmenterMissing(f"mvpose masks needs MediaPipe ({e.name or 'mediapipe'} is not installed): {INSTALL_HINT}") from None
    model = Path(mp.__file__).parent.joinpath(*MODEL_FILE)
    if not model.is_file():  # MediaPipe would download it: we never do
        raise SegmenterMissing(f"{model}: MediaPipe's Pose model is not inside this MediaPipe ({mp.__version__}): {INSTALL_HINT}")
    return mp, mp_pose


#: the OpenCV wheels that install the same ``cv2`` package: mvpose's and the one MediaPipe pulls in
OPENCV_DISTRIBUTIONS = ("opencv-python-headless", "opencv-contrib-python", "opencv-python", "opencv-contrib-python-headless")


def opencv_mix() -> str | None:
    """A one-line warning when several OpenCV wheels of different versions share the one ``cv2``
    folder (the last one installed wrote over the others' files), else None."""
    from importlib import metadata

    found = {}
    for dist in OPENCV_DISTRIBUTIONS:
        try:
            found[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    if len(set(found.values())) <= 1:
        return None
    have = ", ".join(f"{d} {v}" for d, v in found.items())
    return (f"several OpenCV versions share one cv2 package ({have}); if cv2 misbehaves: "
            f"pip install --force-reinstall --no-deps opencv-python-headless=={found.get('opencv-contrib-python', '')}".rstrip("="))


def segmenter_name() -> str:
    mp, _ = _mediapipe()
    return f"MediaPipe Pose {mp.__version__} (model_complexity={MODEL_COMPLEXITY}, enable_segmentation)"


@contextlib.contextmanager
def native_stderr_silenced():
    """Silence what MediaPipe's C++ side (absl, TensorFlow Lite) writes straight to file descriptor
    2 -- a dozen start-up lines per camera, from its graph threads -- while Python's own
    ``sys.stderr`` (the progress bar, warnings, errors) goes on to the real stderr."""
    sys.stderr.flush()
    saved = os.dup(2)
    python_stderr = sys.stderr
    try:
        with open(os.devnull, "w") as null, open(os.dup(saved), "w", closefd=True) as real:
            os.dup2(null.fileno(), 2)
            sys.stderr = real
            try:
                yield
            finally:
                sys.stderr.flush()
                sys.stderr = python_stderr
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class PersonSegmenter:
    """One person's soft mask frame after frame (MediaPipe Pose in video mode, tracking one person)."""

    def __init__(self):
        _, mp_pose = _mediapipe()
        self._pose = mp_pose.Pose(static_image_mode=False, model_complexity=MODEL_COMPLEXITY, smooth_landmarks=True,
                                  enable_segmentation=True, smooth_segmentation=True)

    def soft_mask(self, rgb: np.ndarray) -> np.ndarray:
        """Per-pixel probability of the tracked person, float32 (H, W); zeros when no one is found."""
        res = self._pose.process(np.ascontiguousarray(rgb))
        if res.segmentation_mask is None:
            return np.zeros(rgb.shape[:2], np.float32)
        return np.asarray(res.segmentation_mask, np.float32)

    def close(self):
        self._pose.close()


@dataclass(frozen=True)
class MasksReport:
    """What :func:`write_masks` did: the cameras, masks written, seconds per image, empty masks."""

    root: Path
    cameras: tuple[str, ...]
    written: int
    frames: int  # distinct frames segmented (over the cameras)
    seconds_per_image: float  # segmentation and clean-up of one image (reading and writing not included)
    wall_seconds: float  # the whole command, reading, segmenting and writing
    empty: tuple[str, ...]  # "<cam> frame <f>" of masks where no person was found
    segmenter: str


def write_masks(root: str | Path, frames: tuple[int, int, int] | None = None, cameras: Sequence[str] | None = None,
                progress: Callable[[int, int], None] | None = None, out: str | Path | None = None) -> MasksReport:
    """Write ``out/<cam>/<frame>.png`` (default ``root/masks``; 0 / 255, 1 bit) for the cameras of
    the data folder ``root`` (all its image folders or videos, or ``cameras``) over ``frames``
    ``(a, b, step)`` (``b`` -1: to the end). Raises :class:`SegmenterMissing` before reading
    anything when MediaPipe is not there."""
    root = Path(root)
    if not root.is_dir():
        raise MvposeError(f"{root}: data folder not found")
    name = segmenter_name()
    names = camera_names(root)
    if cameras:
        unknown = [c for c in cameras if c not in names]
        if unknown:
            raise MvposeError(f"{root}: no image folder or video for camera(s) {', '.join(unknown)} (have {', '.join(names) or 'none'})")
        names = list(cameras)
    if not names:
        raise MvposeError(f"{root}: no image folders or videos (expected images/<cam>/, videos/<cam>.mp4, <cam>/ or <cam>.mp4)")
    streams = open_streams(root, names)
    a, b, step = frames or (0, -1, 1)
    todo = {c: [f for f in s.frame_ids() if f >= a and (b < 0 or f < b)][:: max(1, step)] for c, s in streams.items()}
    total = sum(len(v) for v in todo.values())
    if total == 0:
        raise MvposeError(f"{root}: no frames to segment (check --frames)")
    out = Path(out) if out is not None else root / "masks"
    done, empty, seconds, start = 0, [], 0.0, time.perf_counter()
    with native_stderr_silenced(), warnings.catch_warnings():
        # protobuf's deprecation notice about a call inside MediaPipe 0.10.14: not the user's to act on
        warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype\(\) is deprecated")
        for cam, ids in todo.items():
            done, seconds = _segment_camera(streams[cam], ids, out / cam, done, total, seconds, empty, progress)
    n_frames = len(set().union(*map(set, todo.values())))
    return MasksReport(out, tuple(names), done, n_frames, seconds / done, time.perf_counter() - start, tuple(empty), name)


def _segment_camera(s, ids, folder: Path, done: int, total: int, seconds: float, empty: list, progress):
    """One camera's masks over ``ids`` into ``folder``; returns the running (done, seconds)."""
    size = s.image_size()
    seg = PersonSegmenter()
    previous = None
    try:
        for f in ids:
            rgb = s.read(f, size)
            t0 = time.perf_counter()
            mask = person_mask(seg.soft_mask(rgb), previous)
            seconds += time.perf_counter() - t0
            if mask.any():
                previous = mask
            else:
                empty.append(f"{s.name} frame {f}")
            ok, png = cv2.imencode(".png", mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_BILEVEL, 1])
            if not ok:  # pragma: no cover - cv2 failure
                raise MvposeError(f"{folder}: PNG encoding failed")
            write_bytes(folder / mask_file_name(s, f), png.tobytes())
            done += 1
            if progress is not None:
                progress(done, total)
    finally:
        seg.close()
        s.close()
    return done, seconds
