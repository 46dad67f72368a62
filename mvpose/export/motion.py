"""The fitted joints of a run as the exporters take them: frame ids, joints, frame rate.

A frame id ``f`` of a capture at ``fps`` frames per second is at time ``f / fps`` seconds (frame 0
at 0 s), in every format and in the recording's ``time`` timeline. The formats with a fixed
sample rate (TRC, C3D, BVH) need evenly spaced rows: :meth:`Motion.regular` puts the frames on
the grid ``first, first + step, ..., last`` (``step`` the greatest common divisor of the gaps,
so ``--frames 0:50:2`` gives a rate of ``fps / 2``), with NaN rows where a frame was not fitted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce

import numpy as np

from ..errors import MvposeError
from ..skeleton import JOINTS, N_JOINTS

#: The rate assumed when nothing says otherwise (image folders without ``capture.json``).
DEFAULT_FPS = 25.0


@dataclass(frozen=True, eq=False)
class Motion:
    """frames: (T,) increasing frame ids; joints: (T, 15, 3) metres, world frame (Z up), NaN
    where unknown; fps: the capture's frame rate (frame ``f`` is at ``f / fps`` seconds);
    holds: which joints these are, in words ("" unknown: the formats that can say it, C3D's
    point descriptions, then say nothing)."""

    frames: np.ndarray
    joints: np.ndarray
    fps: float
    holds: str = ""

    def __post_init__(self):
        f = np.asarray(self.frames, np.int64).reshape(-1)
        J = np.asarray(self.joints, float)
        if J.ndim == 2 and J.shape[0] == N_JOINTS:
            J = J[None]
        if J.ndim != 3 or J.shape[1:] != (N_JOINTS, 3) or J.shape[0] != f.shape[0]:
            raise ValueError(f"expected {f.shape[0]} frames of ({N_JOINTS}, 3) joints, got {J.shape}")
        if f.size > 1 and np.any(np.diff(f) <= 0):
            order = np.argsort(f, kind="stable")
            f, J = f[order], J[order]
            if np.any(np.diff(f) == 0):
                raise ValueError("a frame id occurs twice")
        fps = float(self.fps)
        if not math.isfinite(fps) or fps <= 0:
            raise MvposeError(f"the frame rate must be a positive number, got {self.fps!r}")
        object.__setattr__(self, "frames", f)
        object.__setattr__(self, "joints", J)
        object.__setattr__(self, "fps", fps)

    @staticmethod
    def of(estimates, fps: float, holds: str = "") -> "Motion":
        """From ``(frame, (15, 3) joints)`` pairs, as the pipeline collects them."""
        pairs = list(estimates)
        frames = np.array([int(f) for f, _ in pairs], np.int64)
        joints = np.stack([np.asarray(j, float) for _, j in pairs]) if pairs else np.zeros((0, N_JOINTS, 3))
        return Motion(frames, joints, fps, holds)

    def __len__(self) -> int:
        return int(self.frames.size)

    @property
    def names(self) -> tuple[str, ...]:
        return JOINTS

    @property
    def step(self) -> int:
        """Frames between two rows of the regular grid (1 unless every gap is a multiple)."""
        if self.frames.size < 2:
            return 1
        return int(reduce(math.gcd, (int(d) for d in np.diff(self.frames))))

    @property
    def rate(self) -> float:
        """Rows per second of the regular grid: ``fps / step``."""
        return self.fps / self.step

    def regular(self) -> "Motion":
        """The frames on an evenly spaced grid, NaN joints where a frame is missing."""
        if self.frames.size == 0:
            return self
        s = self.step
        grid = np.arange(self.frames[0], self.frames[-1] + 1, s, dtype=np.int64)
        if grid.size == self.frames.size:
            return self
        J = np.full((grid.size, N_JOINTS, 3), np.nan)
        J[(self.frames - self.frames[0]) // s] = self.joints
        return Motion(grid, J, self.fps, self.holds)

    @property
    def times(self) -> np.ndarray:
        """Seconds of each frame: ``frame / fps``."""
        return self.frames / self.fps

    def valid(self) -> np.ndarray:
        """(T,) whether every joint of the frame is known."""
        return np.all(np.isfinite(self.joints), axis=(1, 2)) if len(self) else np.zeros(0, bool)
