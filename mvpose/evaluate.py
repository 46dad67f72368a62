"""Evaluation against ground truth (paper section 6, eq. 12 and Table 2).

All errors in millimetres; joints in metres on input.
"""
from __future__ import annotations

import numpy as np

from .skeleton import JOINTS

#: The paper's figures (mm): Table 2 mean distance per joint P1..P15 for the proposed method, its
#: average row, the mean error over the 50-frame i3DPost walking sequence (Fig. 12) and the
#: reported time per frame (s).
PAPER_TABLE2: dict = {
    "per_joint": {
        "P1": 36.6, "P2": 25.9, "P3": 67.0, "P4": 72.3, "P5": 35.4, "P6": 86.1, "P7": 69.3, "P8": 27.0,
        "P9": 132.2, "P10": 30.0, "P11": 15.8, "P12": 11.1, "P13": 31.9, "P14": 13.4, "P15": 12.4,
    },
    "average": 44.4,
    "sequence_mean": 75.0,
    "seconds_per_frame": 129.0,
    "zhu_2010_average": 118.0,
}


#: The 12 limb joints: defined alike by most systems (a landmark at the joint centre), unlike the
#: pelvis, neck and head, whose definitions differ between systems (hip midpoint or root,
#: shoulder midpoint or lower neck, ears or crown). ``error_mm.limb_mean`` averages these only.
LIMB_JOINTS: tuple[str, ...] = tuple(f"{s}_{j}" for s in ("left", "right")
                                     for j in ("shoulder", "elbow", "hand", "hip", "knee", "ankle"))
LIMB_INDEX = tuple(JOINTS.index(j) for j in LIMB_JOINTS)


def limb_mean(errors_mm: np.ndarray) -> float:
    """Mean error (mm) over the 12 :data:`LIMB_JOINTS` of per-joint errors (..., 15), NaN ignored."""
    return float(np.nanmean(np.asarray(errors_mm, float)[..., list(LIMB_INDEX)]))


def joint_errors(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean error per joint, mm: (..., 15) from est, gt (..., 15, 3) metres. NaN stays NaN."""
    return 1000.0 * np.linalg.norm(np.asarray(est, float) - np.asarray(gt, float), axis=-1)


def frame_error(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Eq. 12: mean over the 15 joints of the Euclidean error, mm; (T,) for (T, 15, 3) inputs."""
    return np.nanmean(joint_errors(est, gt), axis=-1)


def table2(est: np.ndarray, gt: np.ndarray) -> dict:
    """The paper's Table 2 for a sequence est, gt (T, 15, 3) metres.

    Returns a dict joint name -> {"label": "P1".., "mean_dx", "std_dx", "mean_dy", "std_dy",
    "mean_dz", "std_dz", "mean_d"} (mm; dx = |x_est - x_gt| etc. as in the paper's absolute
    coordinate errors) and "average" -> the same keys averaged over joints.
    """
    est = np.asarray(est, float).reshape(-1, len(JOINTS), 3)
    gt = np.asarray(gt, float).reshape(-1, len(JOINTS), 3)
    d = 1000.0 * np.abs(est - gt)
    dist = joint_errors(est, gt)
    out = {}
    for k, name in enumerate(JOINTS):
        out[name] = {
            "label": f"P{k + 1}",
            "mean_dx": float(np.nanmean(d[:, k, 0])), "std_dx": float(np.nanstd(d[:, k, 0])),
            "mean_dy": float(np.nanmean(d[:, k, 1])), "std_dy": float(np.nanstd(d[:, k, 1])),
            "mean_dz": float(np.nanmean(d[:, k, 2])), "std_dz": float(np.nanstd(d[:, k, 2])),
            "mean_d": float(np.nanmean(dist[:, k])),
        }
    keys = [k for k in out[JOINTS[0]] if k != "label"]
    out["average"] = {"label": "avg", **{k: float(np.mean([out[j][k] for j in JOINTS])) for k in keys}}
    return out


def format_table(tab: dict, paper: bool = True) -> str:
    """Text rendering of :func:`table2` (mm), with the paper's per-joint mean distance beside it."""
    head = f"{'joint':18s} {'dX mean/std':>12s} {'dY mean/std':>12s} {'dZ mean/std':>12s} {'dist':>7s}"
    if paper:
        head += f" {'paper':>7s}"
    lines = [head]
    for name in list(JOINTS) + ["average"]:
        r = tab[name]
        s = (f"{r['label'] + ' ' + name:18s} {r['mean_dx']:6.1f}/{r['std_dx']:<5.1f} {r['mean_dy']:6.1f}/{r['std_dy']:<5.1f}"
             f" {r['mean_dz']:6.1f}/{r['std_dz']:<5.1f} {r['mean_d']:7.1f}")
        if paper:
            pv = PAPER_TABLE2["average"] if name == "average" else PAPER_TABLE2["per_joint"][r["label"]]
            s += f" {pv:7.1f}"
        lines.append(s)
    return "\n".join(lines)
