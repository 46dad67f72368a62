"""Synthetic sequences: options, ground truth, rendering, and the on-disk data folder.

Layout written by :func:`write_sequence` (read by ``mvpose run --data DIR``)::

    OUT/calibration.toml                            anipose / Pose2Sim schema (mvpose.io.calibration.save_toml)
    OUT/capture.json                                {"fps": 25.0, ...}: the frame rate (mvpose.io.footage reads it)
    OUT/images/<cam>/000000.png ...                 RGB frames, 6-digit frame ids (25 fps clip frames)
    OUT/background/<cam>.png                        the empty studio plate of each camera
    OUT/ground_truth/joints.csv                     frame,joint,x,y,z (metres, world, Z up)
    OUT/ground_truth/silhouettes/<cam>/000000.png   0 / 255
    OUT/ground_truth/parts/<cam>/000000.png         uint8 part ids (mvpose.parts.PARTS)
    OUT/ground_truth/skin/<cam>/000000.png          0 / 255
    OUT/README.md                                   layout, options, licence of the motion
"""
from __future__ import annotations

import csv
import json
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ..cameras import Rig
from ..io.calibration import save_toml
from ..errors import InputError
from ..export.csv import csv_text
from ..io.atomic import write_bytes, write_text
from ..skeleton import JOINTS, N_JOINTS
from .bvh import load_bvh
from .mocap import default_motion_path, joints_from_bvh, retarget
from .render import Appearance, Rendered, background_plate, render_view
from .rig import DEFAULT_CAMERAS, studio_rig

#: Output frame rate of the synthetic sequences (the i3DPost rate).
FPS = 25.0
#: the studio's capture volume is centred on the first seconds of the clip (the default
#: sequence: 50 frames at 25 fps)
CENTRE_SECONDS = 2.0


@dataclass
class SynthOptions:
    """Everything that defines a synthetic sequence.

    motion: BVH clip (None = the shipped CMU walk 07_06). frames: (start, stop, step) in 25 fps
    frames of the clip (stop exclusive). cameras: number of cameras on the circle (cam1..camN).
    size: image (width, height) pixels. radius, camera_height: rig geometry, metres.
    skin_tone: "light", "medium", "dark" or an (R, G, B) triple. sleeves: "short" or "long".
    noise: sensor noise sigma, grey levels. seed: seeds the noise and the backdrop texture.
    select: names of the cameras to keep (None = all). distortion: lens distortion
    coefficients (k1, k2, p1, p2[, k3]) applied to every camera (empty = none).
    fps: frame rate the clip is resampled to (25 = i3DPost; higher gives longer sequences).
    proportions: "standard" retargets the clip onto the default skeleton's proportions at the
    subject's height (see :func:`mvpose.synth.mocap.retarget`); "clip" keeps the BVH's own.
    """

    motion: Path | None = None
    frames: tuple[int, int, int] = (0, 50, 1)
    cameras: int = 8
    size: tuple[int, int] = (1920, 1080)
    radius: float = 4.0
    camera_height: float = 1.7
    skin_tone: str | tuple[int, int, int] = "medium"
    sleeves: str = "short"
    noise: float = 2.0
    seed: int = 0
    select: tuple[str, ...] | None = None
    distortion: tuple[float, ...] = ()
    fps: float = FPS
    proportions: str = "standard"

    def appearance(self) -> Appearance:
        try:
            return Appearance(skin=self.skin_tone, sleeves=self.sleeves, noise=float(self.noise))
        except ValueError as e:
            raise InputError(str(e)) from None


def _cam_key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8")) & 0x7FFFFFFF


class SyntheticSequence:
    """A rendered-on-demand synthetic capture.

    Attributes
    ----------
    options : the :class:`SynthOptions`.
    rig : Rig of the selected cameras.
    frame_ids : list of int, the clip frame number (25 fps) of each sequence position.
    joints : (T, 15, 3) ground-truth joints, metres, world frame.
    backgrounds : dict camera name -> (H, W, 3) uint8 RGB empty-studio plate.
    """

    def __init__(self, options: SynthOptions | None = None):
        o = options or SynthOptions()
        self.options = o
        self.motion_path = Path(o.motion) if o.motion is not None else default_motion_path()
        if o.proportions not in ("standard", "clip"):
            raise InputError(f"proportions must be 'standard' or 'clip', got {o.proportions!r}")
        if not 1.0 <= float(o.fps) <= 120.0:
            raise InputError(f"fps must lie in 1..120, got {o.fps!r}")
        clip = joints_from_bvh(load_bvh(self.motion_path), fps=float(o.fps))
        if o.proportions == "standard":
            clip = retarget(clip)
        # the capture volume is centred on the first CENTRE_SECONDS of the walk (the default
        # sequence), whatever frames are selected, so ground truth coordinates agree across runs
        c = clip[: max(1, int(round(CENTRE_SECONDS * float(o.fps)))), 0, :2].mean(axis=0)
        clip[..., 0] -= c[0]
        clip[..., 1] -= c[1]
        T = clip.shape[0]
        try:
            start, stop, step = (int(v) for v in o.frames)
        except (TypeError, ValueError):
            raise InputError(f"frames must be (start, stop, step) integers, got {o.frames!r}") from None
        if stop == -1:  # "A:" = to the end of the clip
            stop = T
        if step < 1 or start < 0 or stop > T or start >= stop:
            raise InputError(
                f"{self.motion_path.name}: frames {start}:{stop}:{step} out of range; the clip has {T} frames "
                f"at {float(o.fps):g} fps (0..{T - 1})"
            )
        self.frame_ids: list[int] = list(range(start, stop, step))
        self.joints: np.ndarray = clip[self.frame_ids]
        self.clip_length = T
        try:
            full = studio_rig(int(o.cameras), radius=float(o.radius), height=float(o.camera_height),
                              size=(int(o.size[0]), int(o.size[1])), dist=tuple(o.distortion))
        except ValueError as e:
            raise InputError(f"cannot build the synthetic rig: {e}") from None
        if o.select is not None:
            missing = [n for n in o.select if n not in full.names]
            if missing:
                raise InputError(f"unknown camera(s) {', '.join(missing)}; the synthetic rig has {', '.join(full.names)}")
            full = full.select(list(o.select))
        self.rig: Rig = full
        self.appearance = o.appearance()
        self.backgrounds: dict[str, np.ndarray] = {
            c.name: background_plate(c, self.appearance, np.random.default_rng([int(o.seed), _cam_key(c.name), 1]))
            for c in self.rig
        }

    def __len__(self) -> int:
        return len(self.frame_ids)

    def render_camera(self, i: int, name: str) -> Rendered:
        """Render sequence position ``i`` in camera ``name``; deterministic per (seed, frame, camera)."""
        cam = self.rig[name]
        rng = np.random.default_rng([int(self.options.seed), int(self.frame_ids[i]), _cam_key(name), 2])
        return render_view(self.joints[i], cam, self.appearance, rng, self.backgrounds[name])

    def render(self, i: int) -> dict[str, Rendered]:
        """All selected views of sequence position ``i`` (0 <= i < len(self)), by camera name."""
        if not 0 <= i < len(self.frame_ids):
            raise IndexError(f"sequence position {i} out of range 0..{len(self.frame_ids) - 1}")
        return {c.name: self.render_camera(i, c.name) for c in self.rig}


def default_sequence() -> SyntheticSequence:
    """The default benchmark: the shipped walk, frames 0..49, cameras cam3, cam5, cam7, 1920x1080."""
    return SyntheticSequence(SynthOptions(cameras=8, select=DEFAULT_CAMERAS))


# ------------------------------------------------------------------------------------------
# writing and reading
# ------------------------------------------------------------------------------------------
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def _write_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img, _PNG)
    if not ok:  # pragma: no cover
        raise OSError(f"cannot encode {path}")
    write_bytes(path, buf.tobytes())


def read_joints_csv(path) -> tuple[list[int], np.ndarray]:
    """Read ``ground_truth/joints.csv``.

    Returns
    -------
    frame_ids : list of int, in file order.
    joints : (T, 15, 3) float, metres.

    Raises
    ------
    InputError
        On a missing file, a wrong header, unknown joints, non-numeric values or incomplete frames.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: joints CSV not found")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read ({e.__class__.__name__})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0]] != ["frame", "joint", "x", "y", "z"]:
        raise InputError(f"{p}: not a joints CSV (expected header frame,joint,x,y,z)")
    data: dict[int, dict[str, np.ndarray]] = {}
    order: list[int] = []
    for k, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 5:
            raise InputError(f"{p}: line {k}: expected 5 fields, got {len(row)}")
        try:
            f = int(row[0])
            xyz = np.array([float(v) for v in row[2:]])
        except ValueError:
            raise InputError(f"{p}: line {k}: non-numeric value") from None
        name = row[1].strip()
        if name not in JOINTS:
            raise InputError(f"{p}: line {k}: unknown joint {name!r}")
        if not np.all(np.isfinite(xyz)):
            raise InputError(f"{p}: line {k}: non-finite coordinate")
        if f not in data:
            data[f] = {}
            order.append(f)
        if name in data[f]:
            raise InputError(f"{p}: line {k}: joint {name} of frame {f} given twice")
        data[f][name] = xyz
    if not order:
        raise InputError(f"{p}: no joint rows")
    out = np.zeros((len(order), N_JOINTS, 3))
    for i, f in enumerate(order):
        missing = [n for n in JOINTS if n not in data[f]]
        if missing:
            raise InputError(f"{p}: frame {f} lacks joint(s) {', '.join(missing[:3])}")
        out[i] = [data[f][n] for n in JOINTS]
    return order, out


def _readme(seq: SyntheticSequence) -> str:
    o = seq.options
    opts = asdict(o)
    opts["motion"] = str(seq.motion_path.name) if o.motion is None else str(o.motion)
    lines = [
        "# mvpose synthetic sequence",
        "",
        "Rendered by `mvpose.synth` (analytic ray casting of a volumetric body driven by motion capture).",
        "",
        "## Layout",
        "",
        "```",
        "calibration.toml                         cameras (anipose / Pose2Sim TOML; metres, OpenCV conventions)",
        f"capture.json                             the frame rate ({float(o.fps):g} fps) as {{\"fps\": ...}}",
        f"images/<cam>/NNNNNN.png                  RGB frames; NNNNNN = frame number of the clip at {float(o.fps):g} fps",
        "background/<cam>.png                     the empty studio of each camera",
        "ground_truth/joints.csv                  frame,joint,x,y,z  (metres, world frame, Z up, floor z = 0)",
        "ground_truth/silhouettes/<cam>/NNNNNN.png  0/255 exact silhouette",
        "ground_truth/parts/<cam>/NNNNNN.png      uint8 body-part ids (mvpose.parts.PARTS)",
        "ground_truth/skin/<cam>/NNNNNN.png       0/255 skin pixels",
        "```",
        "",
        "Joints follow mvpose.skeleton.JOINTS; `head` is the crown (top of the head), `neck` the base",
        "of the neck, `*_hand` the centre of the hand.",
        "",
        "## Options",
        "",
        f"- cameras: {', '.join(seq.rig.names)}",
        f"- frames: {seq.frame_ids[0]}..{seq.frame_ids[-1]} ({len(seq.frame_ids)} frames, step {o.frames[2]}) of {seq.clip_length}",
    ]
    for k, v in opts.items():
        lines.append(f"- {k}: {v}")
    lines += [
        "",
        "## Motion licence",
        "",
        "The default motion is CMU Graphics Lab Motion Capture Database subject 07 trial 06 (walk),",
        "BVH conversion by B. Hahne (cgspeed.com). Free to use, including in research and commercial",
        "products; the data itself may not be resold, even in converted form. Acknowledgement:",
        '"The data used in this project was obtained from mocap.cs.cmu.edu. The database was created',
        'with funding from NSF EIA-0196217."',
        "",
    ]
    return "\n".join(lines)


def capture_metadata(seq: SyntheticSequence) -> dict:
    """What ``capture.json`` holds: the frame rate (``fps``, read back by
    :mod:`mvpose.io.footage`), and for information the frames and cameras."""
    return {"fps": float(seq.options.fps), "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1]) + 1,
                                                      int(seq.options.frames[2])],
            "cameras": list(seq.rig.names), "source": "mvpose synth"}


def write_sequence(seq: SyntheticSequence, out_dir, progress: Callable[[int, int], None] | None = None,
                   workers: int = 2) -> Path:
    """Render every frame of ``seq`` and write the data folder ``out_dir`` (layout in the module doc).

    Parameters
    ----------
    seq : the sequence.
    out_dir : output folder (created; existing files are overwritten atomically).
    progress : called as ``progress(done, total)`` after each frame.
    workers : threads encoding and writing PNGs while the next frame renders.

    Returns
    -------
    The output folder as a Path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_toml(seq.rig, out / "calibration.toml")
    write_text(out / "capture.json", json.dumps(capture_metadata(seq), indent=2) + "\n")
    for name, plate in seq.backgrounds.items():
        _write_png(out / "background" / f"{name}.png", cv2.cvtColor(plate, cv2.COLOR_RGB2BGR))
    write_text(out / "ground_truth" / "joints.csv", csv_text(seq.joints, seq.frame_ids))
    total = len(seq.frame_ids)
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as pool:
        pending = []
        for i, fid in enumerate(seq.frame_ids):
            views = seq.render(i)
            stem = f"{fid:06d}.png"
            for name, r in views.items():
                jobs = (
                    (out / "images" / name / stem, cv2.cvtColor(r.image, cv2.COLOR_RGB2BGR)),
                    (out / "ground_truth" / "silhouettes" / name / stem, r.silhouette.astype(np.uint8) * 255),
                    (out / "ground_truth" / "parts" / name / stem, r.parts),
                    (out / "ground_truth" / "skin" / name / stem, r.skin.astype(np.uint8) * 255),
                )
                pending += [pool.submit(_write_png, path, img) for path, img in jobs]
            # keep memory bounded and surface write errors early
            while len(pending) > 8 * len(views) * 2:
                pending.pop(0).result()
            if progress is not None:
                progress(i + 1, total)
        for fut in pending:
            fut.result()
    write_text(out / "README.md", _readme(seq))
    return out
