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


def _rounded(raw: dict) -> dict:
    """Table 2 figures to 0.1 mm, for the summary."""
    return {k: {kk: (_mm(vv, 1) if isinstance(vv, float) else vv) for kk, vv in v.items()} for k, v in raw.items()}


def _mm(x, nd: int = 2):
    """A figure rounded for the summary; None when it is undefined (a reference that lacks a
    joint: Pose2Sim's markers have no pelvis)."""
    x = float(x)
    return round(x, nd) if np.isfinite(x) else None


class Evaluation:
    """The run's errors against ground truth: a consumer of the frame results (:meth:`add`)
    whose :meth:`figures` are the summary's ``error_mm``.

    Beside the fit's errors it scores the "initialisation only" baseline of every frame (the
    height-scaled default skeleton standing at the frame's triangulated silhouette centroid,
    facing the first frame's initial direction), as the paper's comparison does.
    """

    def __init__(self, rig):
        self.rig = rig
        self.errors: list[np.ndarray] = []
        self.estimates: list[np.ndarray] = []
        self.truths: list[np.ndarray] = []
        self.init_errors: list[np.ndarray] = []
        self.init_pairs: list[tuple[np.ndarray, np.ndarray]] = []
        self.frames: list[int] = []

    def add(self, result) -> None:
        err = result.errors_mm
        if err is None:
            return
        self.frames.append(int(result.frame))
        self.errors.append(err)
        self.estimates.append(result.fit.joints)
        self.truths.append(result.gt_joints)
        base = self.init_only_joints(result)
        if base is not None:
            self.init_errors.append(joint_errors(base, result.gt_joints))
            self.init_pairs.append((base, result.gt_joints))

    def init_only_joints(self, result) -> np.ndarray | None:
        """The initialisation-only baseline of a frame (None when the centroid is not seen)."""
        from .fit.init import triangulate_keypoints
        from .skeleton import forward_kinematics, standing_params

        kp = triangulate_keypoints(list(result.features.values()), self.rig, ("root",), max_error=25.0)
        if "root" not in kp:
            return None
        return forward_kinematics(standing_params(result.skeleton, xy=kp["root"][:2], yaw=result.init_yaw),
                                  result.skeleton)

    def track_errors(self, frames, joints) -> tuple[np.ndarray, np.ndarray]:
        """Another trajectory of the same take (the filtered one: ``frames`` (T,) ids, ``joints``
        (T, 15, 3)) scored against this run's ground truth: (frame ids, errors (n, 15) mm) of
        the frames that have both."""
        truth = dict(zip(self.frames, self.truths))
        keep = [(int(f), j) for f, j in zip(frames, joints) if int(f) in truth]
        if not keep:
            return np.zeros(0, np.int64), np.zeros((0, len(JOINTS)))
        return (np.array([f for f, _ in keep]), np.stack([joint_errors(j, truth[f]) for f, j in keep]))

    def track_figures(self, frames, joints) -> dict | None:
        """:meth:`track_errors` pooled as the summary's ``error_mm`` is (``mean``, ``limb_mean``,
        ``per_joint``, ``per_frame``, ``frames``); None without ground truth."""
        ids, E = self.track_errors(frames, joints)
        if not len(ids):
            return None
        import warnings

        with warnings.catch_warnings():  # joints the reference lacks are NaN and left out
            warnings.simplefilter("ignore", RuntimeWarning)
            return {"mean": _mm(np.nanmean(E)), "limb_mean": _mm(limb_mean(E)),
                    "per_joint": {j: _mm(np.nanmean(E[:, i])) for i, j in enumerate(JOINTS)},
                    "per_frame": [_mm(x) for x in np.nanmean(E, axis=1)], "frames": [int(f) for f in ids]}

    def table2_text(self) -> str:
        """Table 2 as text ("" without ground truth)."""
        import warnings

        with warnings.catch_warnings():  # joints the reference lacks are NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            return format_table(table2(np.stack(self.estimates), np.stack(self.truths))) if self.truths else ""

    def figures(self) -> dict:
        """The summary's ``error_mm`` (docs/recording.md, "The summary")."""
        if not self.errors:
            return {"mean": None, "limb_mean": None, "per_joint": {}, "init_mean": None}
        import warnings

        with warnings.catch_warnings():  # joints the reference lacks are NaN and left out
            warnings.simplefilter("ignore", RuntimeWarning)
            return self._figures()

    def _figures(self) -> dict:
        E = np.stack(self.errors)
        init = np.stack(self.init_errors) if self.init_errors else None
        return {
            "mean": _mm(np.nanmean(E)),
            "limb_mean": _mm(limb_mean(E)),  # the 12 LIMB_JOINTS: comparable across systems
            "per_joint": {j: _mm(np.nanmean(E[:, i])) for i, j in enumerate(JOINTS)},
            "init_mean": _mm(np.nanmean(init)) if init is not None else None,
            "per_frame": [_mm(x) for x in np.nanmean(E, axis=1)],
            "frames": list(self.frames),
            "table2": _rounded(table2(np.stack(self.estimates), np.stack(self.truths))),
            "init_per_joint": ({j: _mm(np.nanmean(init[:, i])) for i, j in enumerate(JOINTS)}
                               if init is not None else None),
            "init_table2": (_rounded(table2(np.stack([b for b, _ in self.init_pairs]),
                                            np.stack([g for _, g in self.init_pairs]))) if self.init_pairs else None),
        }
