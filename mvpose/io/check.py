"""Calibration sanity check before a run: sizes, capture volume, reprojection.

Every failure is named per camera. ``mvpose calib check DIR`` prints the report; ``mvpose run``
runs the same checks and stops on a failure that makes the run impossible.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..cameras import Rig
from ..errors import CalibrationError


def capture_centre(rig: Rig) -> np.ndarray:
    """The point closest (least squares) to every camera's optical axis, metres."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c in rig:
        d = c.R[2]  # optical axis in world coordinates
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c.center
    return np.linalg.lstsq(A, b, rcond=None)[0]


@dataclass
class CheckReport:
    lines: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures

    def text(self) -> str:
        out = list(self.lines)
        out += [f"FAIL {f}" for f in self.failures]
        out.append("calibration check: " + ("ok" if self.ok else f"{len(self.failures)} problem(s)"))
        return "\n".join(out)


def check_rig(rig: Rig, report: CheckReport | None = None) -> CheckReport:
    """Geometric checks that need no images: every camera sees the capture volume."""
    report = report or CheckReport()
    centre = capture_centre(rig)
    report.lines.append(f"capture volume centre {np.round(centre, 2).tolist()} m; camera spread {rig.spread():.2f} m")
    for c in rig:
        depth = c.depth(centre[None])[0]
        uv = c.project(centre[None])[0]
        if not depth > 0:
            report.failures.append(f"{c.name}: the capture volume lies behind the camera")
        elif not c.in_image(uv[None])[0]:
            report.failures.append(f"{c.name}: the capture volume centre projects outside the image at {np.round(uv).tolist()}")
        else:
            report.lines.append(f"{c.name}: sees the capture volume at {depth:.2f} m, pixel {np.round(uv).astype(int).tolist()}")
    return report


def check_footage(data: Path, calibration: Path | None = None) -> CheckReport:
    """Full check of a capture folder: sizes of the first frame, capture volume, and, where
    ground-truth joints and silhouettes exist, the share of joints projecting inside them."""
    from .footage import open_footage, read_mask

    fo = open_footage(data, calibration)
    report = check_rig(fo.rig)
    first = fo.frame_ids[0]
    for c in fo.rig:
        try:
            fo.streams[c.name].read(first, c.size)
            report.lines.append(f"{c.name}: image size {c.size[0]}x{c.size[1]} matches the calibration")
        except Exception as e:  # noqa: BLE001 - reported per camera
            report.failures.append(f"{c.name}: {e}")
    if fo.gt_joints:
        for c in fo.rig:
            inside = total = 0
            for fid in fo.frame_ids[:10]:
                j = fo.gt_joints.get(fid)
                m = read_mask(fo.root / "ground_truth" / "silhouettes" / c.name / f"{fid:06d}.png")
                if j is None or m is None:
                    continue
                m = cv2.dilate((m > 0).astype(np.uint8), np.ones((5, 5), np.uint8))  # joints on the outline count
                uv = np.round(c.project(j)).astype(int)
                ok = (uv[:, 0] >= 0) & (uv[:, 0] < m.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < m.shape[0])
                inside += int(np.sum(m[uv[ok, 1], uv[ok, 0]] > 0))
                total += len(uv)
            if total:
                share = inside / total
                line = f"{c.name}: {share:.1%} of ground-truth joints reproject inside the ground-truth silhouettes"
                (report.lines if share >= 0.95 else report.failures).append(line)
    fo.close()
    return report


def ensure_rig_usable(rig: Rig, where: str) -> None:
    """Raise CalibrationError when a camera cannot see the capture volume."""
    rep = check_rig(rig)
    if rep.failures:
        raise CalibrationError(f"{where}: " + "; ".join(rep.failures))
