"""Oracle features: :class:`ViewFeatures` built from a ground-truth part-label map.

Used to develop and test the fitting independently of the real feature extraction, and to
measure how much of the pose error comes from the features rather than from the fitting.

* silhouette = ``parts > 0`` (largest connected component for the contour);
* every contour pixel is labelled with the limb (:data:`mvpose.parts.PART_LIMB`) of the
  ground-truth part under it;
* each limb's labelled contour pixels are split into its two sides the way the graph labelling
  does: arms and legs are walked in contour order starting after the largest gap and cut at the
  pixel farthest from the proximal joint (the foot end of a leg, the hand end of an arm); the
  torso and head are split into the contour left and right of their image axis (pelvis -> neck,
  neck -> crown). A limb with a side shorter than ``min_side`` pixels is not visible;
* keypoints from the mask (root = centroid, head_top = topmost pixel, foot_a / foot_b = foot
  centroids image-left first, crotch) and skin joints from the ground-truth skin mask (face
  ellipse ends -> head, neck; hand centroids -> hand_a / hand_b image-left first and the assigned
  left_hand / right_hand).

Also :func:`render_capsules`, a tiny painter's-algorithm renderer of a skeleton as capsules into
a part-label map, for tests that do not need the synthetic studio.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..features.contour import split_sides
from ..features.types import ContourLabels, Ellipse, LimbSides, Silhouette, Skin, ViewFeatures
from ..parts import LIMB_ID, PART_ID, PART_LIMB, PARTS
from ..skeleton import JOINT_INDEX, JOINTS

#: Limbs whose two sides are the contour left and right of the limb's axis (proximal -> distal
#: joint in the image) rather than the two halves of a walk around the contour.
AXIS_SPLIT = {"torso": ("pelvis", "neck"), "head": ("neck", "head")}

#: Proximal joint of each limb (the split of its contour is at the far end from it).
LIMB_PROXIMAL = {
    "head": "neck",
    "torso": "pelvis",
    "left_arm": "left_shoulder",
    "right_arm": "right_shoulder",
    "left_leg": "left_hip",
    "right_leg": "right_hip",
}

_PART_TO_LIMB_ID = np.zeros(256, np.uint8)
for _pid, _pname in PARTS.items():
    _PART_TO_LIMB_ID[_pid] = LIMB_ID[PART_LIMB[_pname]]


def _joints2d_array(gt_joints_2d) -> np.ndarray:
    if isinstance(gt_joints_2d, dict):
        out = np.full((len(JOINTS), 2), np.nan)
        for k, v in gt_joints_2d.items():
            out[JOINT_INDEX[k]] = v
        return out
    return np.asarray(gt_joints_2d, float).reshape(len(JOINTS), 2)


def _largest_component(mask: np.ndarray) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return mask.astype(bool)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == k


def outer_contour(mask: np.ndarray) -> np.ndarray:
    """(K, 2) int (x, y) pixels of the outer boundary of the largest component, in order."""
    m = _largest_component(mask).astype(np.uint8)
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2), int)
    c = max(cs, key=len)
    return c.reshape(-1, 2).astype(int)


def split_by_axis(points: np.ndarray, labels: np.ndarray, limb_id: int, a, b):
    """Split a limb's contour pixels by the side of the image line ``a -> b`` they lie on.

    Returns side1 (left of a->b in image coordinates, i.e. negative cross product) and side2.
    """
    sel = points[labels == limb_id].astype(float)
    if not len(sel) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return np.zeros((0, 2)), np.zeros((0, 2))
    d = np.asarray(b, float) - np.asarray(a, float)
    r = sel - np.asarray(a, float)
    cross = d[0] * r[:, 1] - d[1] * r[:, 0]
    return sel[cross < 0], sel[cross >= 0]


def _ellipse(mask: np.ndarray, role: str) -> Ellipse | None:
    m = mask.astype(np.uint8)
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return None
    c = max(cs, key=len)
    if len(c) < 6:
        return None
    (cx, cy), (a, b), ang = cv2.fitEllipseDirect(c.astype(np.float32))
    # OpenCV: axes (width, height) with angle of the width axis; make 'major' first
    if a < b:
        a, b, ang = b, a, ang + 90.0
    t = np.deg2rad(ang)
    d = 0.5 * a * np.array([np.cos(t), np.sin(t)])
    ends = np.array([[cx, cy] - d, [cx, cy] + d])
    ends = ends[np.argsort(ends[:, 1])]  # upper end first
    return Ellipse(np.array([cx, cy]), np.array([a, b]), float(ang % 180), ends, int(m.sum()), role)


def oracle_features(gt_parts: np.ndarray, gt_skin: np.ndarray | None, camera_name: str, gt_joints_2d,
                    *, min_side: int | None = None, min_hand: int | None = None) -> ViewFeatures:
    """A :class:`ViewFeatures` from ground truth (see the module docstring).

    Parameters
    ----------
    gt_parts : (H, W) uint8
        Ground-truth part ids (:data:`mvpose.parts.PARTS`, 0 = background).
    gt_skin : (H, W) bool or None
        Ground-truth skin mask (None: the head and hand parts).
    camera_name : str
    gt_joints_2d : (15, 2) array or dict joint -> (2,)
        Projected ground-truth joints (pixels); used only to know each limb's proximal end.
    min_side : int, optional
        Minimum pixels per side for a limb to count as visible (default ~ 1% of image height).
    min_hand : int, optional
        Minimum visible hand pixels for the hand to count as visible (default ~ (H/270)^2 * 6).
    """
    parts = np.asarray(gt_parts)
    H, W = parts.shape
    if min_side is None:
        min_side = max(4, int(round(0.012 * H)))
    if min_hand is None:
        min_hand = max(4, int(round(6 * (H / 270.0) ** 2)))
    j2 = _joints2d_array(gt_joints_2d)
    mask = parts > 0
    area = int(mask.sum())
    contour = outer_contour(mask) if area else np.zeros((0, 2), int)
    labels = _PART_TO_LIMB_ID[parts[contour[:, 1], contour[:, 0]]] if len(contour) else np.zeros(0, np.uint8)
    # keypoints
    kp: dict[str, np.ndarray] = {}
    if area:
        ys, xs = np.nonzero(mask)
        kp["root"] = np.array([xs.mean(), ys.mean()])
        top = ys.min()
        kp["head_top"] = np.array([xs[ys == top].mean(), float(top)])
        kp["bottom"] = np.array([xs[ys == ys.max()].mean(), float(ys.max())])
        feet = []
        for name in ("left_foot", "right_foot"):
            fy, fx = np.nonzero(parts == PART_ID[name])
            if len(fx) >= 3:
                feet.append((fx.mean(), fy.mean()))
        if not feet:  # bottom rectangle of the silhouette
            y0 = ys.max() - 0.06 * (ys.max() - top)
            sel = ys >= y0
            feet.append((xs[sel].mean(), ys[sel].mean()))
        feet.sort()
        for name, f in zip(("foot_a", "foot_b"), feet):
            kp[name] = np.array(f, float)
    # sides
    sides: dict[str, LimbSides] = {}
    for limb, prox in LIMB_PROXIMAL.items():
        if not len(contour):
            s1 = s2 = np.zeros((0, 2))
        elif limb in AXIS_SPLIT:
            a, b = (j2[JOINT_INDEX[j]] for j in AXIS_SPLIT[limb])
            s1, s2 = split_by_axis(contour, labels, LIMB_ID[limb], a, b)
        else:
            s1, s2 = split_sides(contour, labels, LIMB_ID[limb], j2[JOINT_INDEX[prox]])
        vis = len(s1) >= min_side and len(s2) >= min_side
        sides[limb] = LimbSides(limb, s1, s2, vis)
    # skin
    skin_mask = np.isin(parts, [PART_ID["head"], PART_ID["left_hand"], PART_ID["right_hand"]]) if gt_skin is None else np.asarray(gt_skin, bool)
    ellipses = []
    sj: dict[str, np.ndarray] = {}
    face = skin_mask & np.isin(parts, [PART_ID["head"], PART_ID["neck"]])
    if face.sum() >= 20:
        e = _ellipse(face, "face")
        if e is not None:
            ellipses.append(e)
            sj["head"], sj["neck"] = e.ends[0].copy(), e.ends[1].copy()
    hand_vis = {}
    hands = []
    for name in ("left_hand", "right_hand"):
        hm = skin_mask & (parts == PART_ID[name])
        n = int(hm.sum())
        hand_vis[name] = n >= min_hand
        if hand_vis[name]:
            hy, hx = np.nonzero(hm)
            c = np.array([hx.mean(), hy.mean()])
            sj[name] = c
            hands.append(c)
            e = _ellipse(hm, "hand")
            if e is not None:
                ellipses.append(e)
    for name, c in zip(("hand_a", "hand_b"), sorted(hands, key=lambda c: c[0])):
        sj[name] = c
    sil = Silhouette(mask, kp, contour, area)
    skin = Skin(skin_mask.astype(np.float32), 1.0, skin_mask, tuple(ellipses), sj, hand_vis)
    cl = ContourLabels(contour, labels, sides, dict(kp))
    return ViewFeatures(camera_name, sil, skin, cl)


# --------------------------------------------------------------------------------------------
# a tiny capsule renderer (tests)
# --------------------------------------------------------------------------------------------
#: (part name, from joint, to joint, radius m) of the capsule body used by :func:`render_capsules`.
CAPSULES = (
    ("torso", "pelvis", "neck", 0.13),
    ("torso", "left_hip", "right_hip", 0.09),
    ("torso", "left_shoulder", "right_shoulder", 0.06),
    ("head", "neck", "head", 0.085),
    ("left_upper_arm", "left_shoulder", "left_elbow", 0.045),
    ("left_forearm", "left_elbow", "left_hand", 0.038),
    ("left_hand", "left_hand", "left_hand", 0.05),
    ("right_upper_arm", "right_shoulder", "right_elbow", 0.045),
    ("right_forearm", "right_elbow", "right_hand", 0.038),
    ("right_hand", "right_hand", "right_hand", 0.05),
    ("left_thigh", "left_hip", "left_knee", 0.075),
    ("left_shin", "left_knee", "left_ankle", 0.055),
    ("left_foot", "left_ankle", "left_ankle", 0.06),
    ("right_thigh", "right_hip", "right_knee", 0.075),
    ("right_shin", "right_knee", "right_ankle", 0.055),
    ("right_foot", "right_ankle", "right_ankle", 0.06),
)


def render_capsules(joints: np.ndarray, camera, n_disks: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Render a skeleton's capsule body into a part map (painter's algorithm, far to near).

    Parameters
    ----------
    joints : (15, 3) world joints, metres. camera : Camera.

    Returns
    -------
    parts : (H, W) uint8 part ids. skin : (H, W) bool (head and hands).
    """
    W, H = camera.size
    f = camera.K[0, 0]
    items = []
    for part, a, b, r in CAPSULES:
        A, B = joints[JOINT_INDEX[a]], joints[JOINT_INDEX[b]]
        t = np.linspace(0, 1, n_disks if a != b else 1)[:, None]
        P = A + t * (B - A)
        z = camera.depth(P)
        uv = camera.project(P)
        items.append((float(np.mean(z)), PART_ID[part], uv, f * r / z))
    parts = np.zeros((H, W), np.uint8)
    for _, pid, uv, rad in sorted(items, key=lambda it: -it[0]):
        for (u, v), rr in zip(uv, rad):
            if np.isfinite(u) and np.isfinite(v):
                cv2.circle(parts, (int(round(u * 8)), int(round(v * 8))), max(1, int(round(rr * 8))), int(pid), -1,
                           lineType=cv2.LINE_8, shift=3)
    skin = np.isin(parts, [PART_ID["head"], PART_ID["left_hand"], PART_ID["right_hand"]])
    return parts, skin
