"""What a run is asked to do: :class:`RunOptions`, and the parsers of option values.

The parsers raise :class:`OptionError`, which names the option; the command line turns it into
a usage error (``Invalid value for '--frames': ...``), the batch manifest reader into a one-line
error naming the manifest. Nothing here imports the rest of the package.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

from .errors import MvposeError


#: How much of the pipeline's intermediates a recording holds (``mvpose run --detail``); what
#: each level logs: :data:`DETAIL_LEVELS` (here, not in mvpose.record, because the fit's
#: process decides by it which frames' bone samples to compute, without importing rerun).
DETAIL_NAMES = ("full", "default", "light")
#: The trajectory filters of ``mvpose run --filter`` (:mod:`mvpose.fit.filtering`).
FILTER_NAMES = ("butterworth", "none")


@dataclass(frozen=True)
class Detail:
    """What a recording holds, per level of ``mvpose run --detail`` (:data:`DETAIL_LEVELS`).

    Every level logs the images (the video itself, for video input), the silhouettes' outlines,
    the skeletons (projected per view, the 3D estimate, the ground truth), the errors, the
    fit's self-check and the log. ``search_every``: the searches (the simplex and best bone of
    every Nelder-Mead iteration per view, the cost per iteration, the final samples with their
    lines to the boundary) of every n-th frame of the run, the first included, and of every
    frame whose fit carries a warning (the self-check flagged it, the tracker refitted it);
    1: every frame; 0: none. ``features``: the skin outlines, skin ellipses, contour labels and
    keypoints. ``optimizer``: each stage's statistics and final cost per frame.
    """

    name: str
    search_every: int
    features: bool
    optimizer: bool

    def searches(self, index: int, flagged: bool) -> bool:
        """Whether the ``index``-th frame of the run (0-based) gets its searches logged."""
        return self.search_every > 0 and (index % self.search_every == 0 or flagged)


#: The levels of detail, by name (:data:`DETAIL_NAMES`). ``default`` holds
#: about a tenth of ``full``'s searches; ``light`` what a user of the joints looks at.
DETAIL_LEVELS: dict[str, Detail] = {
    "full": Detail("full", search_every=1, features=True, optimizer=True),
    "default": Detail("default", search_every=10, features=True, optimizer=True),
    "light": Detail("light", search_every=0, features=False, optimizer=False),
}


class OptionError(MvposeError, ValueError):
    """A bad option value; ``option`` is its name as the user typed it (``--frames``)."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message


#: The fitting presets' names (:data:`mvpose.fit.config.FitConfig.NAMED`, which a test keeps
#: equal to this): here, so that checking a command line does not import the fit.
PRESETS = ("paper", "robust", "crown")


@dataclass
class RunOptions:
    """Everything ``mvpose run`` takes. ``data=None`` runs the embedded default sequence."""

    data: Path | None = None
    calibration: Path | None = None
    cameras: Sequence[str] | None = None
    frames: tuple[int, int, int] | None = None
    background_frames: int = 0
    save: Path | None = None
    connect: str | None = None
    spawn: bool = False
    summary: Path | None = None
    csv: Path | None = None
    trc: Path | None = None
    c3d: Path | None = None
    bvh: Path | None = None
    masks: Path | None = None  # person masks <cam>/<frame>.png instead of DIR/masks (io.footage.MaskFolders)
    reference: Path | None = None  # joints to score against instead of DIR/ground_truth/joints.csv (CSV or TRC)
    fps: float | None = None  # the capture's frame rate; None: the data's (capture.json, the videos, else 25)
    raw_images: bool = False
    fit: bool = True
    preset: str = "robust"  # the fitting preset, one of PRESETS
    fit_config: object = None  # a FitConfig instead of the named ``preset`` (the suite's ablation)
    threads: int = 2
    seed: int = 0
    recording_id: str = "mvpose"
    log_search: bool = True
    detail: str = "default"  # the recording's level of detail, one of DETAIL_NAMES
    synth: object = None  # SynthOptions for the embedded source (tests, benchmarks); None = the default
    parallel: bool = True  # False: the unoptimised sequential path (same results, slower)
    feature_process: bool = True  # with parallel: read and extract features in a child process
    height: float | None = None  # the subject's standing height (m); None: estimated from the first frames
    skeleton_from: Path | None = None  # a static trial's joints (CSV or TRC): the limbs' lengths (mvpose.fit.proportions)
    backward: str = "start"  # the backward pass (mvpose.take.BACKWARD_MODES): "start" (the take's start repaired), "full", "none"
    filter: str = "none"  # the trajectory filter after the take is fitted, one of FILTER_NAMES
    filter_hz: float = 6.0  # its cut-off frequency (Hz)

    #: Fields that say where results go or how the work is spread, not what is computed.
    SINKS = frozenset({"save", "connect", "spawn", "summary", "csv", "trc", "c3d", "bvh", "synth", "threads",
                       "parallel", "feature_process"})

    @property
    def recorded(self) -> bool:
        """Whether anything is recorded (a file, a viewer to connect to, or one to start)."""
        return self.save is not None or self.connect is not None or self.spawn

    def describe(self) -> dict:
        """The options that shape the result (not where it goes: sinks and output paths are left
        out, so that the same run saved under two names gives equal recordings)."""
        d = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items() if k not in self.SINKS}
        d["cameras"] = list(self.cameras) if self.cameras else None
        return d


def parse_frames(text: Optional[str], option: str = "--frames") -> Optional[tuple[int, int, int]]:
    """``A:B`` or ``A:B:STEP`` (B exclusive; empty B = to the end; ``A`` alone = one frame) into
    ``(a, b, step)``, with ``b = -1`` for "to the end"."""
    if text is None:
        return None
    parts = str(text).split(":")
    try:
        if len(parts) == 1:
            a = int(parts[0])
            if a < 0:
                raise OptionError(option, f"{text!r}: need 0 <= A")
            return (a, a + 1, 1)
        if len(parts) not in (2, 3):
            raise ValueError
        a = int(parts[0]) if parts[0] else 0
        b = int(parts[1]) if parts[1] else -1
        step = int(parts[2]) if len(parts) == 3 and parts[2] else 1
    except OptionError:
        raise
    except ValueError:
        raise OptionError(option, f"{text!r}: expected A:B or A:B:STEP with whole numbers") from None
    if a < 0 or step < 1 or (b != -1 and b <= a):
        raise OptionError(option, f"{text!r}: need 0 <= A < B and STEP >= 1")
    return (a, b, step)


def parse_detail(text: Optional[str], option: str = "--detail") -> Optional[str]:
    """One of :data:`DETAIL_NAMES` (case-insensitive)."""
    if text is None:
        return None
    name = str(text).strip().lower()
    if name not in DETAIL_NAMES:
        raise OptionError(option, f"{text!r}: choose one of {', '.join(DETAIL_NAMES)}")
    return name


def parse_filter(text: Optional[str], option: str = "--filter") -> Optional[str]:
    """One of :data:`FILTER_NAMES` (case-insensitive)."""
    if text is None:
        return None
    name = str(text).strip().lower()
    if name not in FILTER_NAMES:
        raise OptionError(option, f"{text!r}: choose one of {', '.join(FILTER_NAMES)}")
    return name


def parse_cameras(text: Optional[str], option: str = "--cameras") -> Optional[list[str]]:
    """``cam3,cam5,cam7`` into a list of at least two distinct names."""
    if text is None:
        return None
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if len(names) < 2:
        raise OptionError(option, f"{text!r}: name at least 2 cameras, separated by commas")
    if len(set(names)) != len(names):
        raise OptionError(option, f"{text!r}: a camera is named twice")
    return names


def parse_size(text: str, option: str = "--size") -> tuple[int, int]:
    """``WIDTHxHEIGHT`` into ``(w, h)``, each in 32..8192."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise OptionError(option, f"{text!r}: expected WIDTHxHEIGHT, e.g. 1920x1080") from None
    if not (32 <= w <= 8192 and 32 <= h <= 8192):
        raise OptionError(option, f"{text!r}: width and height must lie in 32..8192")
    return w, h
