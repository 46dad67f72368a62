"""A small BVH (Biovision hierarchy) reader and its forward kinematics.

Only what the synthetic studio needs: the joint hierarchy with OFFSETs and CHANNELS, End Sites,
and the MOTION block. Line endings may be CRLF, LF or mixed; trailing white space is ignored.
Any malformed file raises :class:`mvpose.errors.InputError` with a one-line message
``"<path>: not a BVH file (<reason>)"``.

Conventions: rotation channels are Euler angles in degrees, applied in the listed order as
intrinsic rotations, i.e. ``"Zrotation Yrotation Xrotation"`` gives ``R = Rz @ Ry @ Rx``. A
joint's world transform is ``parent_world @ T(offset + position channels) @ R``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True, eq=False)
class Motion:
    """A parsed BVH clip.

    names: joint names in file order; End Sites are included, named ``"<parent>_End"``.
    parents: (J,) parent index per joint (-1 for the root).
    offsets: (J, 3) OFFSET of each joint relative to its parent, file units.
    channels: per joint, the tuple of its channel names (empty for End Sites).
    frames: (F, C) channel values per frame (C = total channel count), file units / degrees.
    frame_time: seconds per frame.
    is_end_site: (J,) bool.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frames: np.ndarray
    frame_time: float
    is_end_site: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the real joints (no End Sites), in file order."""
        return tuple(n for n, e in zip(self.names, self.is_end_site) if not e)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"BVH has no joint {name!r}") from None

    def channel_offsets(self) -> np.ndarray:
        """(J,) index of each joint's first channel in a frame row."""
        out, k = [], 0
        for ch in self.channels:
            out.append(k)
            k += len(ch)
        return np.asarray(out, int)


def _fail(path, reason: str):
    raise InputError(f"{path}: not a BVH file ({reason})")


def load_bvh(path: str | os.PathLike) -> Motion:
    """Read a BVH file.

    Parameters
    ----------
    path : path of the ``.bvh`` file.

    Returns
    -------
    Motion

    Raises
    ------
    InputError
        If the file is missing, unreadable or not a well-formed BVH file.
    """
    p = Path(path)
    items = _lines(p)
    names, parents, offsets, channels, ends, k = _hierarchy(p, items)
    frame_time, data = _motion(p, items, k, sum(len(c) for c in channels))
    return Motion(
        names=tuple(names),
        parents=np.asarray(parents, int),
        offsets=np.asarray(offsets, float),
        channels=tuple(channels),
        frames=data,
        frame_time=frame_time,
        is_end_site=np.asarray(ends, bool),
    )


def _lines(p: Path) -> list[tuple[int, str]]:
    """The file's non-empty stripped lines with their line numbers (CRLF, CR or LF)."""
    if not p.is_file():
        raise InputError(f"{p}: BVH file not found")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = raw.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover
            _fail(p, "binary data")
    if "\x00" in text:
        _fail(p, "binary data")
    lines = [ln.strip() for ln in text.replace("\r\n", "\n").replace("\r", "\n").split("\n")]
    # drop empty lines but keep numbering for messages
    items = [(i + 1, ln) for i, ln in enumerate(lines) if ln]
    if not items or items[0][1].split()[0].upper() != "HIERARCHY":
        _fail(p, "no HIERARCHY header")

    return items


def _hierarchy(p: Path, items) -> tuple:
    """The HIERARCHY section: (names, parents, offsets, channels, end-site flags, index of the
    MOTION line)."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    ends: list[bool] = []
    stack: list[int] = []
    pending: int | None = None  # joint declared, waiting for '{'
    k = 1
    seen_root = False
    while k < len(items):
        lineno, ln = items[k]
        tok = ln.split()
        key = tok[0].upper()
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and (seen_root or stack):
                _fail(p, f"line {lineno}: unexpected ROOT")
            if key == "JOINT" and not stack:
                _fail(p, f"line {lineno}: JOINT outside ROOT")
            if len(tok) < 2:
                _fail(p, f"line {lineno}: joint without a name")
            seen_root = True
            names.append(" ".join(tok[1:]))
            parents.append(stack[-1] if stack else -1)
            offsets.append([np.nan] * 3)
            channels.append(())
            ends.append(False)
            pending = len(names) - 1
        elif key == "END":
            if not stack:
                _fail(p, f"line {lineno}: End Site outside a joint")
            names.append(f"{names[stack[-1]]}_End")
            parents.append(stack[-1])
            offsets.append([np.nan] * 3)
            channels.append(())
            ends.append(True)
            pending = len(names) - 1
        elif ln == "{":
            if pending is None:
                _fail(p, f"line {lineno}: unexpected '{{'")
            stack.append(pending)
            pending = None
        elif ln == "}":
            if not stack:
                _fail(p, f"line {lineno}: unbalanced '}}'")
            j = stack.pop()
            if not np.all(np.isfinite(offsets[j])):
                _fail(p, f"joint {names[j]!r} has no OFFSET")
        elif key == "OFFSET":
            if not stack:
                _fail(p, f"line {lineno}: OFFSET outside a joint")
            try:
                vals = [float(v) for v in tok[1:]]
            except ValueError:
                _fail(p, f"line {lineno}: non-numeric OFFSET")
            if len(vals) != 3 or not np.all(np.isfinite(vals)):
                _fail(p, f"line {lineno}: OFFSET needs 3 numbers")
            offsets[stack[-1]] = vals
        elif key == "CHANNELS":
            if not stack or ends[stack[-1]]:
                _fail(p, f"line {lineno}: CHANNELS outside a joint")
            try:
                n = int(tok[1])
            except (IndexError, ValueError):
                _fail(p, f"line {lineno}: bad CHANNELS count")
            chans = tuple(tok[2:])
            if len(chans) != n:
                _fail(p, f"line {lineno}: CHANNELS says {n} but lists {len(chans)}")
            bad = [c for c in chans if c not in _CHANNELS]
            if bad:
                _fail(p, f"line {lineno}: unknown channel {bad[0]!r}")
            channels[stack[-1]] = chans
        elif key == "MOTION":
            break
        else:
            _fail(p, f"line {lineno}: unexpected {tok[0][:30]!r}")
        k += 1
    if not names:
        _fail(p, "no joints")
    if stack or pending is not None:
        _fail(p, "hierarchy not closed before MOTION")
    if k >= len(items):
        _fail(p, "no MOTION section")
    return names, parents, offsets, channels, ends, k


def _motion(p: Path, items, k: int, n_chan: int) -> tuple[float, np.ndarray]:
    """The MOTION section from line index ``k``: (frame time, (frames, channels) values)."""
    k += 1

    def header(label: str) -> str:
        nonlocal k
        if k >= len(items):
            _fail(p, f"missing '{label}' line")
        lineno, ln = items[k]
        if not ln.lower().startswith(label.lower()):
            _fail(p, f"line {lineno}: expected '{label}'")
        k += 1
        return ln[len(label):].strip()

    try:
        n_frames = int(header("Frames:"))
    except ValueError:
        _fail(p, "bad 'Frames:' count")
    try:
        frame_time = float(header("Frame Time:"))
    except ValueError:
        _fail(p, "bad 'Frame Time:'")
    if n_frames < 1:
        _fail(p, "no frames")
    if not (np.isfinite(frame_time) and frame_time > 0):
        _fail(p, "frame time must be positive")
    rows = items[k:]
    if len(rows) < n_frames:
        _fail(p, f"truncated motion: header says {n_frames} frames, found {len(rows)}")
    if len(rows) > n_frames:
        _fail(p, f"{len(rows) - n_frames} motion lines beyond the {n_frames} frames announced")
    data = np.empty((n_frames, n_chan))
    for f, (lineno, ln) in enumerate(rows):
        tok = ln.split()
        if len(tok) != n_chan:
            _fail(p, f"line {lineno}: {len(tok)} values, expected {n_chan} channels")
        try:
            data[f] = [float(v) for v in tok]
        except ValueError:
            _fail(p, f"line {lineno}: non-numeric motion value")
    if not np.all(np.isfinite(data)):
        _fail(p, "non-finite motion value")
    return frame_time, data


def _axis_rotation(axis: str, deg: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about ``axis`` by ``deg`` degrees (F,)."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = [(1, 2), (2, 0), (0, 1)][i]
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def forward_kinematics(motion: Motion, frames: slice | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every BVH joint (End Sites included).

    Parameters
    ----------
    motion : the clip.
    frames : which frames (a slice or index array); all frames by default.

    Returns
    -------
    positions : (F, J, 3) world positions, file units, file axes.
    rotations : (F, J, 3, 3) world rotation of each joint's frame.
    """
    data = motion.frames if frames is None else motion.frames[frames]
    F = data.shape[0]
    J = len(motion.names)
    pos = np.zeros((F, J, 3))
    rot = np.zeros((F, J, 3, 3))
    starts = motion.channel_offsets()
    for j in range(J):
        local_t = np.broadcast_to(motion.offsets[j], (F, 3)).copy()
        local_R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        for c, name in enumerate(motion.channels[j]):
            v = data[:, starts[j] + c]
            if name.endswith("position"):
                local_t[:, "XYZ".index(name[0])] += v
            else:
                local_R = local_R @ _axis_rotation(name[0], v)
        par = motion.parents[j]
        if par < 0:
            pos[:, j] = local_t
            rot[:, j] = local_R
        else:
            pos[:, j] = pos[:, par] + np.einsum("fij,fj->fi", rot[:, par], local_t)
            rot[:, j] = rot[:, par] @ local_R
    return pos, rot
