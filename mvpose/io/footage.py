"""Users' footage on disk: one image folder or one video per camera, plus a calibration.

Layout read by ``mvpose run --data DIR`` (the same that ``mvpose synth`` writes)::

    DIR/calibration.toml          anipose / Pose2Sim TOML (or intri.yml + extri.yml, EasyMocap)
    DIR/images/<cam>/*.png|jpg    one folder of frames per camera, names sorted = frame order
      or DIR/<cam>/*.png|jpg      (the same without the images/ level)
      or DIR/videos/<cam>.mp4     one video per camera (any extension OpenCV reads)
      or DIR/<cam>.mp4
    DIR/background/<cam>.png      optional empty-studio plate per camera
    DIR/masks/<cam>/<frame>.png   optional person masks (any non-zero pixel = person), used instead
                                  of background subtraction: for image folders the images' file
                                  names (as .png), for videos the frame index as 6 digits
    DIR/capture.json              optional: {"fps": 50} the frame rate of the capture (mvpose synth writes it)
    DIR/ground_truth/joints.csv   optional ground truth, long form frame,joint,x,y,z (metres)
    DIR/ground_truth/{silhouettes,parts,skin}/<cam>/<frame>.png   optional ground-truth maps

A Pose2Sim project works as it is: the calibration may be in a calibration folder
(``calibration/`` or any ``*Calibration/``, a ``*.toml`` or a Qualisys ``*.qca.txt``) of DIR, of
its parent or of their parent (a trial ``SESSION/PARTICIPANT/TRIAL`` finds its session's
``S00_Calibration/``). When the calibration's camera names are not the footage's but the counts
agree, they are paired in sorted order as Pose2Sim does (:func:`pair_cameras`). A video or image a few pixels smaller than the
calibration's sensor window (a 1080-wide video of a 1088-wide Qualisys sensor) gives its own size
to the camera, with a warning.

Camera names in the calibration map to the folder or file names (or are paired, above). Frame ids are taken from the
digits of the image file names (``000012.png`` is frame 12), or are 0.. for videos.

The frame rate (:attr:`Footage.fps`, frame ``f`` is at ``f / fps`` seconds): ``capture.json``'s
``fps`` when the file exists, else the videos' own rate (OpenCV's ``CAP_PROP_FPS``), else 25 (the
run's summary says so); ``mvpose run --fps`` overrides all three.
"""
from __future__ import annotations

import csv
import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..cameras import Rig
from .calibration import load_calibration
from .trc import read_trc_table
from ..errors import InputError
from .images import decode_rgb, decode_single
from ..skeleton import JOINT_INDEX, N_JOINTS

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")
CALIBRATION_NAMES = ("calibration.toml", "Calib.toml", "calib.toml", "camera_calibration.toml")
#: TOML files that are never a calibration (Pose2Sim's settings, in its session and trial folders)
NOT_CALIBRATION_NAMES = {"config.toml"}
#: the capture's metadata file (the frame rate), beside the calibration
CAPTURE_FILE = "capture.json"
#: the rate assumed for image folders that say nothing
DEFAULT_FPS = 25.0
#: Videos that the recording carries as they are (a video asset, see :meth:`Footage.videos`):
#: MP4 files (Rerun demuxes MP4 only) with a codec the Rerun viewer decodes (H.264, H.265, AV1,
#: VP9; OpenCV's FOURCC names). Any other video is logged one JPEG a frame, as image folders are.
RECORDABLE_VIDEO_EXTS = (".mp4", ".m4v")
RECORDABLE_VIDEO_CODECS = ("avc1", "h264", "H264", "hev1", "hvc1", "hevc", "av01", "AV01", "vp09", "VP90")


def read_image(path: Path, expected_size: tuple[int, int] | None = None) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3); one-line InputError when it cannot be used."""
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        raise InputError(f"{path}: image file not found") from None
    except OSError as e:
        raise InputError(f"{path}: cannot be read ({e.strerror or e})") from None
    img = decode_rgb(data)
    if img is None:
        raise InputError(f"{path}: not a readable image (corrupt or unknown format)")
    if expected_size is not None and (img.shape[1], img.shape[0]) != tuple(expected_size):
        raise InputError(
            f"{path}: image is {img.shape[1]}x{img.shape[0]} but the calibration says {expected_size[0]}x{expected_size[1]}"
        )
    return img


def read_mask(path: Path) -> np.ndarray | None:
    """Read a single-channel PNG (mask or label map) as uint8, or None when absent/unreadable."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return decode_single(data)


_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def frame_id_of(path: Path) -> int | None:
    m = _DIGITS.search(path.stem)
    return int(m.group(1)) if m else None


def _calibration_in(folder: Path) -> Path | None:
    """The calibration file (or EasyMocap folder) directly in ``folder``, or None."""
    for n in CALIBRATION_NAMES:
        if (folder / n).is_file():
            return folder / n
    tomls = sorted(f for f in folder.glob("*.toml") if f.name.lower() not in NOT_CALIBRATION_NAMES)
    if tomls:
        return tomls[0]
    qcas = sorted(folder.glob("*.qca.txt")) + sorted(folder.glob("*.qca"))
    if qcas:
        return qcas[0]
    if (folder / "intri.yml").is_file() and (folder / "extri.yml").is_file():
        return folder
    return None


def _calibration_folders(folder: Path) -> list[Path]:
    """The sub-folders of ``folder`` named as Pose2Sim names its calibration folders:
    ``calibration/`` or any name ending in "calibration" (``S00_Calibration/``), in sorted order.
    (Pose2Sim itself takes any name holding "calib"; so loose a rule, applied above the data
    folder, would take a sibling's folder such as ``test_calib_check0/`` for one.)"""
    if not folder.is_dir():
        return []
    return sorted(d for d in folder.iterdir() if d.is_dir() and d.name.lower().endswith("calibration"))


#: how many folders above the data folder a calibration folder is looked for: a Pose2Sim trial
#: (SESSION/PARTICIPANT/TRIAL) has its calibration in its participant's or session's folder
CALIBRATION_LEVELS_UP = 2


def find_calibration(root: Path) -> Path:
    """The calibration of a data folder: a file in the folder itself, else in a calibration folder
    (``calibration/`` or ``*Calibration/``) of the folder, of its parent or of its parent's parent,
    the nearest first -- where Pose2Sim looks for a trial's (its session's ``S00_Calibration/``)."""
    found = _calibration_in(root)
    if found is not None:
        return found
    levels = [root] + list(root.resolve().parents)[:CALIBRATION_LEVELS_UP]
    for level in levels:
        for folder in _calibration_folders(level):
            found = _calibration_in(folder)
            if found is not None:
                return found
    raise InputError(f"{root}: no calibration found (expected calibration.toml, intri.yml and extri.yml, or a "
                     "*.toml / *.qca.txt in a calibration/ or *Calibration/ folder of the data folder, "
                     "its parent or their parent)")


@dataclass
class CameraStream:
    """Frames of one camera: an image folder or a video file."""

    name: str
    path: Path
    files: dict[int, Path] | None = None  # frame id -> image path (folders)
    video_frames: int = 0
    video_fps: float | None = None  # the video's own frame rate (CAP_PROP_FPS), when it has one
    video_codec: str = ""  # the video's FOURCC (``avc1`` for H.264), when OpenCV says
    _cap: object = None
    _next: int = 0

    @property
    def is_video(self) -> bool:
        return self.files is None

    @property
    def recordable(self) -> bool:
        """Whether the recording can carry this video as it is (see :data:`RECORDABLE_VIDEO_CODECS`)."""
        return (self.is_video and self.path.suffix.lower() in RECORDABLE_VIDEO_EXTS
                and self.video_codec in RECORDABLE_VIDEO_CODECS)

    def frame_ids(self) -> list[int]:
        return sorted(self.files) if self.files is not None else list(range(self.video_frames))

    def image_size(self) -> tuple[int, int] | None:
        """(width, height) of the frames (a video's header, or the first image), None if unknown."""
        if self.files is None:
            cap = cv2.VideoCapture(str(self.path))
            try:
                w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            finally:
                cap.release()
            return (w, h) if w > 0 and h > 0 else None
        for f in (self.files[k] for k in sorted(self.files)):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            return (img.shape[1], img.shape[0]) if img is not None else None
        return None

    def read(self, frame: int, size: tuple[int, int]) -> np.ndarray:
        if self.files is not None:
            if frame not in self.files:
                raise InputError(f"{self.path}: frame {frame} missing for camera {self.name}")
            return read_image(self.files[frame], size)
        if self._cap is None or frame < self._next:
            if self._cap is not None:
                self._cap.release()
            self._cap = cv2.VideoCapture(str(self.path))
            self._next = 0
        cap = self._cap
        while self._next < frame:  # sequential decoding; skip unwanted frames
            if not cap.grab():
                raise InputError(f"{self.path}: video ends before frame {frame}")
            self._next += 1
        ok, img = cap.read()
        self._next += 1
        if not ok or img is None:
            raise InputError(f"{self.path}: could not decode frame {frame}")
        if (img.shape[1], img.shape[0]) != tuple(size):
            raise InputError(f"{self.path}: video is {img.shape[1]}x{img.shape[0]} but the calibration says {size[0]}x{size[1]}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def close(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def _footage_path(root: Path, name: str) -> Path | None:
    """Where camera ``name``'s footage is in ``root`` (layout in the module docstring): its image
    folder or its video file, found without reading it; None when there is neither."""
    for folder in (root / "images" / name, root / name):
        if folder.is_dir():
            return folder
    for base in (root / "videos", root):
        for ext in VIDEO_EXTS:
            for cand in (base / f"{name}{ext}", base / f"{name}{ext.upper()}"):
                if cand.is_file():
                    return cand
    return None


def _open_stream(root: Path, name: str) -> CameraStream | None:
    """The stream of camera ``name`` in ``root`` (layout in the module docstring), or None."""
    path = _footage_path(root, name)
    if path is None:
        return None
    if path.is_dir():
        files: dict[int, Path] = {}
        for f in sorted(path.iterdir()):
            if f.suffix.lower() in IMAGE_EXTS:
                fid = frame_id_of(f)
                files[len(files) if fid is None else fid] = f
        if not files:
            raise InputError(f"{path}: no images in the folder of camera {name}")
        return CameraStream(name, path, files)
    cap = cv2.VideoCapture(str(path))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    fps = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)) if cap.isOpened() else 0
    cap.release()
    if n <= 0:
        raise InputError(f"{path}: not a readable video")
    codec = "".join(chr((fourcc >> (8 * k)) & 0xFF) for k in range(4)).strip("\0 ")
    return CameraStream(name, path, None, n, fps if 0.5 < fps < 10000 else None, codec)


#: folders of a data folder that are never a camera's image folder
NOT_CAMERA_FOLDERS = {"images", "videos", "masks", "background", "ground_truth", "reference"}


def _has_images(folder: Path) -> bool:
    return any(f.suffix.lower() in IMAGE_EXTS for f in folder.iterdir())


def camera_names(root: Path) -> list[str]:
    """The cameras the footage of a data folder names, without a calibration: its image folders
    (``images/<cam>/``, else ``<cam>/``) or its videos (``videos/<cam>.mp4``, else
    ``<cam>.mp4``), in natural order (cam2 before cam10)."""
    names: set[str] = set()
    if (root / "images").is_dir():
        names |= {d.name for d in (root / "images").iterdir() if d.is_dir() and _has_images(d)}
    if (root / "videos").is_dir():
        names |= {f.stem for f in (root / "videos").iterdir() if f.is_file() and f.suffix.lower() in VIDEO_EXTS}
    if not names:
        names |= {d.name for d in root.iterdir() if d.is_dir() and d.name not in NOT_CAMERA_FOLDERS
                  and "calib" not in d.name.lower() and _has_images(d)}
        names |= {f.stem for f in root.iterdir() if f.is_file() and f.suffix.lower() in VIDEO_EXTS}
    return sorted(names, key=natural_key)


def natural_key(name: str) -> list:
    """Sort key that orders the numbers in a name by value (cam2 before cam10)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def open_streams(root: Path, names: Sequence[str]) -> dict[str, CameraStream]:
    """The streams of the named cameras; InputError naming the first camera without footage."""
    streams = {}
    for name in names:
        s = _open_stream(root, name)
        if s is None:
            raise InputError(f"{root}: no image folder or video for camera {name} "
                             f"(looked for images/{name}/, {name}/, videos/{name}.mp4)")
        streams[name] = s
    return streams


def pair_cameras(rig: Rig, root: Path, warnings: list[str]) -> Rig:
    """The rig with its cameras named as the footage's when the calibration's names are not the
    footage's but the counts agree: both in sorted (natural) order, paired one to one, as
    Pose2Sim pairs its calibration with its videos (``cam_01`` of a Qualisys file with
    ``cam01.mp4``). A warning names each pair. Names that both sides have must pair with
    themselves; otherwise (or when the counts differ) the rig is returned as it is and opening
    the streams names the camera without footage."""
    from dataclasses import replace

    if all(_footage_path(root, n) is not None for n in rig.names):
        return rig
    footage = camera_names(root)
    calib = sorted(rig.names, key=natural_key)
    if len(footage) != len(calib) or any(a != b and (a in footage or b in calib) for a, b in zip(calib, footage)):
        return rig
    pairs = dict(zip(calib, footage))
    warnings.append("the calibration's camera names are not the footage's: paired in sorted order, as Pose2Sim does: "
                    + ", ".join(f"{a} -> {b}" for a, b in pairs.items()))
    return Rig(tuple(replace(c, name=pairs[c.name]) for c in rig), dict(rig.metadata))


def mask_file_name(stream: CameraStream, frame: int) -> str:
    """The name of a frame's person mask: an image's own name as .png, a video frame's index as
    6 digits (what ``mvpose masks`` writes and the run reads)."""
    if stream.files is not None and frame in stream.files:
        return f"{stream.files[frame].stem}.png"
    return f"{frame:06d}.png"


def read_joints_csv(path: Path) -> tuple[list[int], np.ndarray]:
    """Long-form joints CSV (frame,joint,x,y,z; metres) as frame ids and (T, 15, 3)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read joints CSV ({e})") from None
    need = {"frame", "joint", "x", "y", "z"}
    if not rows or not need <= set(rows[0]):
        raise InputError(f"{path}: joints CSV needs the header frame,joint,x,y,z")
    frames: dict[int, np.ndarray] = {}
    for r in rows:
        try:
            f = int(r["frame"])
            xyz = (float(r["x"]), float(r["y"]), float(r["z"]))
        except (TypeError, ValueError):
            raise InputError(f"{path}: non-numeric value in row {r}") from None
        j = JOINT_INDEX.get(r["joint"])
        if j is None:
            continue
        frames.setdefault(f, np.full((N_JOINTS, 3), np.nan))[j] = xyz
    ids = sorted(frames)
    return ids, np.stack([frames[i] for i in ids]) if ids else np.zeros((0, N_JOINTS, 3))


@dataclass
class Footage:
    """A user's capture on disk (see the module docstring for the layout)."""

    root: Path
    rig: Rig
    streams: dict[str, CameraStream]
    frame_ids: list[int]
    backgrounds: dict[str, np.ndarray] | None
    gt_joints: dict[int, np.ndarray] | None
    calibration_path: Path
    warnings: list[str] = field(default_factory=list)
    masks: "MaskFolders | None" = None
    reference_path: Path | None = None
    plate_kind: str = "a background plate"  # where the plates came from, in words
    fps: float = DEFAULT_FPS  # frames per second (see the module docstring)
    fps_source: str = "default"  # "capture.json", "video" or "default"

    def read(self, frame: int, pool=None) -> dict[str, np.ndarray]:
        """RGB images of one frame, camera name -> (H, W, 3); decoded in parallel on ``pool``
        (a thread pool: image and video decoding release the GIL) when given."""
        if pool is None:
            return {c.name: self.streams[c.name].read(frame, c.size) for c in self.rig}
        futs = [(c.name, pool.submit(self.streams[c.name].read, frame, c.size)) for c in self.rig]
        return {n: f.result() for n, f in futs}

    def videos(self) -> dict[str, Path]:
        """The cameras whose video the recording can carry as it is (camera name -> file): an MP4
        with a codec the viewer decodes (:data:`RECORDABLE_VIDEO_CODECS`). Video frame ``f`` is
        the ``f``-th frame the video presents (as OpenCV decodes them), i.e. frame id ``f``."""
        return {c.name: self.streams[c.name].path for c in self.rig if self.streams[c.name].recordable}

    def read_masks(self, frame: int, images: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The person masks of one frame for the cameras that have a mask folder (bool, the
        images' size); see :class:`MaskFolders`."""
        return self.masks.read(frame, images) if self.masks is not None else {}

    def ground_truth_maps(self, frame: int) -> dict[str, dict[str, np.ndarray]] | None:
        gt_root = self.root / "ground_truth"
        if not gt_root.is_dir():
            return None
        out = {}
        for c in self.rig:
            d = {}
            for kind in ("silhouettes", "parts", "skin"):
                m = read_mask(gt_root / kind / c.name / f"{frame:06d}.png")
                if m is not None:
                    d[kind] = m
            if d:
                out[c.name] = d
        return out or None

    def close(self):
        for s in self.streams.values():
            s.close()


def _select(paired: Rig, calibrated: Rig, cameras: Sequence[str] | None) -> Rig:
    """The ``cameras`` of the paired rig, named as the footage's or as the calibration's."""
    if not cameras:
        return paired
    renamed = dict(zip(calibrated.names, paired.names))
    return paired.select([c if c in paired.names else renamed.get(c, c) for c in cameras])


def open_footage(
    root: str | Path,
    calibration: str | Path | None = None,
    cameras: Sequence[str] | None = None,
    frames: tuple[int, int, int] | None = None,
    background_frames: int = 0,
    masks: str | Path | None = None,
    reference: str | Path | None = None,
) -> Footage:
    """Open a capture folder; every problem that makes the run impossible raises InputError.

    ``masks``: a folder of person masks (``<cam>/<frame>.png``) instead of ``DIR/masks``;
    ``reference``: joints to score against (CSV ``frame,joint,x,y,z`` or a TRC) instead of
    ``DIR/ground_truth/joints.csv``.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: data folder not found")
    calib_path = Path(calibration) if calibration else find_calibration(root)
    rig = load_calibration(calib_path)
    warnings: list[str] = []
    rig = _select(pair_cameras(rig, root, warnings), rig, cameras)
    if len(rig) < 2:
        raise InputError(f"{calib_path}: at least 2 cameras are needed, got {len(rig)}")
    streams = open_streams(root, rig.names)
    rig = adopt_image_sizes(rig, streams, warnings)
    # frames: the union over cameras; a frame missing from one camera fails only that frame
    all_ids = sorted(set().union(*[set(s.frame_ids()) for s in streams.values()]))
    common = set.intersection(*[set(s.frame_ids()) for s in streams.values()])
    for fid in all_ids:
        if fid not in common:
            miss = [n for n, s in streams.items() if fid not in s.frame_ids()]
            warnings.append(f"frame {fid}: missing from camera(s) {', '.join(miss)}")
    backgrounds = None
    bg_dir = root / "background"
    if background_frames > 0:
        backgrounds = {}
        for c in rig:
            ims = [streams[c.name].read(f, c.size).astype(np.float32) for f in all_ids[:background_frames]]
            backgrounds[c.name] = np.median(np.stack(ims), axis=0).astype(np.uint8)
        all_ids = all_ids[background_frames:]
    elif bg_dir.is_dir():
        backgrounds = {}
        for c in rig:
            for ext in IMAGE_EXTS:
                p = bg_dir / f"{c.name}{ext}"
                if p.is_file():
                    backgrounds[c.name] = read_image(p, c.size)
                    break
        backgrounds = backgrounds or None
    if frames is not None:
        a, b, step = frames
        sel = [f for f in all_ids if f >= a and (b is None or b < 0 or f < b)]
        all_ids = sel[:: max(1, step)]
    if not all_ids:
        raise InputError(f"{root}: no frames to process (check --frames)")
    gt = None
    gt_csv = Path(reference) if reference is not None else root / "ground_truth" / "joints.csv"
    if reference is not None and not gt_csv.is_file():
        raise InputError(f"{gt_csv}: reference file not found")
    if gt_csv.is_file():
        ids, arr = read_reference(gt_csv)
        gt = {i: a for i, a in zip(ids, arr)}
    mask_root = Path(masks) if masks is not None else root / "masks"
    if masks is not None and not mask_root.is_dir():
        raise InputError(f"{mask_root}: masks folder not found")
    mask_folders = MaskFolders.find(mask_root, rig, streams) if mask_root.is_dir() else None
    if masks is not None and mask_folders is None:
        raise InputError(f"{mask_root}: no mask folder for any camera (expected {mask_root}/<cam>/)")
    plate_kind = "a background plate"
    if background_frames > 0:
        plate_kind = f"the median of the first {background_frames} frames"
    elif backgrounds is None:
        need = [c for c in rig if mask_folders is None or c.name not in mask_folders.folders]
        if need:
            backgrounds, n = plates_from_footage(need, streams, warnings)
            plate_kind = f"a plate from the footage (the temporal median of {n} frames)"
    fps, fps_source = capture_rate(root, streams, warnings)
    # the first frame must match the calibration's image size: checked on read per frame
    return Footage(root, rig, streams, all_ids, backgrounds, gt, calib_path, warnings, mask_folders,
                   gt_csv if gt is not None else None, plate_kind, fps, fps_source)


def read_capture_file(path: Path) -> dict:
    """``capture.json``: a JSON object; ``fps`` (when present) a positive number."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{path}: not a readable JSON file ({str(e).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object such as {{\"fps\": 50}}")
    fps = doc.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps < 10000):
        raise InputError(f"{path}: fps must be a positive number, got {fps!r}")
    return doc


def capture_rate(root: Path, streams: dict[str, CameraStream], warnings: list[str]) -> tuple[float, str]:
    """The frame rate of a capture folder and where it came from (module docstring)."""
    meta = root / CAPTURE_FILE
    if meta.is_file():
        fps = read_capture_file(meta).get("fps")
        if fps is not None:
            return float(fps), CAPTURE_FILE
    rates = {n: s.video_fps for n, s in streams.items() if s.video_fps}
    if rates:
        vals = sorted(rates.values())
        fps = vals[len(vals) // 2]
        odd = [n for n, r in rates.items() if abs(r - fps) > 0.01 * fps]
        if odd:
            warnings.append(f"the videos' frame rates differ ({', '.join(f'{n} {rates[n]:g}' for n in sorted(rates))} fps); using {fps:g}")
        return float(fps), "video"
    return DEFAULT_FPS, "default"  # (the run's summary notes the assumption)


#: a plate from the footage needs at least this many frames to sample (fewer: the border model)
PLATE_MIN_FRAMES = 12
PLATE_SAMPLES = 19


def plates_from_footage(cameras, streams: dict[str, CameraStream], warnings: list[str], threads: int = 2):
    """Per camera, the temporal median of :data:`PLATE_SAMPLES` frames spread over its whole
    footage (:func:`mvpose.features.silhouette.temporal_median_plate`), with a warning naming
    the image region where something stayed too long for the plate to hold. Cameras with fewer
    than :data:`PLATE_MIN_FRAMES` frames get none. Returns (plates or None, frames sampled).

    The cameras are done side by side on ``threads`` threads (decoding, the median and the
    agreement test run in OpenCV and numpy, which release the interpreter lock): this is all of
    a run's start-up on footage without masks or plates, before its first frame can be read."""
    from concurrent.futures import ThreadPoolExecutor

    from ..features.silhouette import region_words, temporal_median_plate

    def plate(c):
        s = streams[c.name]
        ids = s.frame_ids()
        if len(ids) < PLATE_MIN_FRAMES:
            return None
        pick = sorted(set(ids[int(round(i))] for i in np.linspace(0, len(ids) - 1, min(PLATE_SAMPLES, len(ids)))))
        frames = [s.read(f, c.size) for f in pick]
        s.close()  # rewind for the run
        return (*temporal_median_plate(frames), len(pick))

    with ThreadPoolExecutor(max(1, min(threads, len(cameras)))) as pool:
        results = list(pool.map(plate, cameras))
    plates, used = {}, 0
    for c, r in zip(cameras, results):  # in camera order, as the warnings were
        if r is None:
            continue
        plates[c.name], lingering, n = r
        used = max(used, n)
        where = region_words(lingering)
        if where is not None:
            warnings.append(f"{c.name}: the plate made from the footage may hold the person where they stay long: {where}; "
                            "give masks (DIR/masks) or an empty-scene plate (DIR/background) if the silhouettes are poor there")
    return (plates or None), used


#: how much smaller than the calibration's sensor window a video may be and still be that camera
#: (a sensor window rounded up to a multiple of 16 or 32 pixels, or a few cropped columns)
SENSOR_WINDOW_SLACK_PX = 32


def adopt_image_sizes(rig: Rig, streams: dict[str, CameraStream], warnings: list[str]) -> Rig:
    """The rig with each camera's size taken from its footage when the footage is at most
    :data:`SENSOR_WINDOW_SLACK_PX` pixels smaller than the calibration says in each direction
    (the calibration gave its sensor window; the principal point, counted from the window's top
    left corner, is unchanged). Larger differences are left for the size check to report."""
    from dataclasses import replace

    cams = []
    for c in rig:
        size = streams[c.name].image_size()
        if size is not None and size != tuple(c.size) and all(0 <= a - b <= SENSOR_WINDOW_SLACK_PX for a, b in zip(c.size, size)):
            warnings.append(f"{c.name}: the footage is {size[0]}x{size[1]}, the calibration's sensor window "
                            f"{c.size[0]}x{c.size[1]}: using the footage's size")
            c = replace(c, size=size)
        cams.append(c)
    return Rig(tuple(cams), dict(rig.metadata))


class MaskFolders:
    """Person masks given with the footage: ``ROOT/<cam>/<frame>.png`` per camera that has a folder.

    File names: for an image folder, the image's file name (its own extension, else ``.png``);
    for a video, the frame index as 6 digits (``000042.png``). Any non-zero pixel is the person.
    A missing or unreadable mask fails its frame (InputError from :meth:`read`, which the source
    turns into a failed frame); a mask whose size differs from its image is a
    :class:`MaskSizeError`, which ends the run with one line naming the file.
    """

    def __init__(self, root: Path, folders: dict[str, Path], streams: dict[str, CameraStream]):
        self.root = root
        self.folders = folders
        self.streams = streams

    @classmethod
    def find(cls, root: Path, rig: Rig, streams: dict[str, CameraStream]) -> "MaskFolders | None":
        folders = {c.name: root / c.name for c in rig if (root / c.name).is_dir()}
        return cls(root, folders, streams) if folders else None

    @property
    def cameras(self) -> list[str]:
        return list(self.folders)

    def path(self, cam: str, frame: int) -> Path:
        folder, s = self.folders[cam], self.streams[cam]
        if s.files is not None and frame in s.files and (folder / s.files[frame].name).is_file():
            return folder / s.files[frame].name
        return folder / mask_file_name(s, frame)

    def read(self, frame: int, images: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for cam in self.folders:
            p = self.path(cam, frame)
            if not p.is_file():
                raise InputError(f"{p}: mask missing for camera {cam}, frame {frame}")
            m = read_mask(p)
            if m is None:
                raise InputError(f"{p}: not a readable mask image")
            img = images.get(cam)
            if img is not None and m.shape[:2] != img.shape[:2]:
                raise MaskSizeError(f"{p}: mask is {m.shape[1]}x{m.shape[0]} but the image is {img.shape[1]}x{img.shape[0]}")
            out[cam] = m > 0
        return out


def silhouette_source(footage: "Footage") -> str:
    """Where the silhouettes of a run come from, in words (for the run's description)."""
    cams = footage.rig.names
    given = footage.masks.cameras if footage.masks is not None else []
    rest = [c for c in cams if c not in given]
    parts = []
    if given:
        parts.append(f"masks from {footage.masks.root} ({', '.join(given)})")
    if rest:
        bg = footage.backgrounds or {}
        plated = [c for c in rest if c in bg]
        kind = getattr(footage, "plate_kind", "a background plate")
        if plated:
            parts.append(f"background subtraction against {kind} ({', '.join(plated)})")
        bare = [c for c in rest if c not in bg]
        if bare:
            parts.append(f"background subtraction against a chroma model of the image border ({', '.join(bare)})")
    return "; ".join(parts)


class MaskSizeError(InputError):
    """A mask whose size differs from its image: the run cannot use that camera's masks."""


#: joint names of other systems (OpenPose / Pose2Sim markers) read as ours in a reference TRC
_MARKER_ALIASES = {
    "RHip": "right_hip", "RKnee": "right_knee", "RAnkle": "right_ankle", "LHip": "left_hip", "LKnee": "left_knee",
    "LAnkle": "left_ankle", "Neck": "neck", "Head": "head", "RShoulder": "right_shoulder", "RElbow": "right_elbow",
    "RWrist": "right_hand", "LShoulder": "left_shoulder", "LElbow": "left_elbow", "LWrist": "left_hand",
    "Hip": "pelvis", "MidHip": "pelvis",
}


def read_reference(path: Path) -> tuple[list[int], np.ndarray]:
    """Reference joints as frame ids and (T, 15, 3) metres: a long CSV (:func:`read_joints_csv`)
    or a TRC (marker names ours or OpenPose-style; a Y-up TRC such as OpenSim's / Pose2Sim's,
    whose (X, Y, Z) are the world's (y, z, x), is turned back to Z up). TRC ``Frame#`` k is
    frame k."""
    if path.suffix.lower() != ".trc":
        return read_joints_csv(path)
    names, frames, data, _ = read_trc_table(path)
    cols = {}
    for k, n in enumerate(names):
        j = JOINT_INDEX.get(n, JOINT_INDEX.get(_MARKER_ALIASES.get(n, ""), None))
        if j is not None and j not in cols:
            cols[j] = k
    if not cols:
        raise InputError(f"{path}: no marker of the TRC names a joint")
    J = np.full((len(frames), N_JOINTS, 3), np.nan)
    for j, k in cols.items():
        J[:, j] = data[:, k]
    # the up axis: along which the head (or neck) lies farthest from the ankles
    top = [JOINT_INDEX[n] for n in ("head", "neck") if JOINT_INDEX[n] in cols]
    low = [JOINT_INDEX[n] for n in ("left_ankle", "right_ankle") if JOINT_INDEX[n] in cols]
    if top and low:
        with warnings.catch_warnings():  # frames without the head or the ankles are NaN and left out
            warnings.simplefilter("ignore", RuntimeWarning)
            d = np.nanmean(np.abs(np.nanmean(J[:, top], 1) - np.nanmean(J[:, low], 1)), 0)
        # (no frame with both: the file's axes are kept)
        if np.isfinite(d).any() and int(np.nanargmax(d)) == 1:  # Y up: (X, Y, Z) = world (y, z, x)
            J = J[..., [2, 0, 1]]
    return [int(f) for f in frames], J
