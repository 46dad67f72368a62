"""Contour labelling with a graph (paper section 3-3, Fig. 5).

The silhouette's contour pixels are the vertices of a graph (:func:`contour_graph`); 8-connected
contour pixels are joined by edges weighted by their Euclidean distance (1 or sqrt 2). The
shortest path (eq. 2, :func:`shortest_path`, ``scipy.sparse.csgraph.dijkstra``) between a source
and a destination contour keypoint, restricted to the arc of the contour between them, labels
the contour pixels between them as one body part. On a contour (a simple closed curve) that path
is the arc itself plus the corner pixels it cuts, so the labelling takes the arc's positions
directly; ``tests/test_features.py`` checks the equivalence with :func:`shortest_path` on rendered
silhouettes. Hands are labelled from the skin regions.

Keypoints (found along the two head-top-to-sole arcs, see
:func:`mvpose.features.silhouette.walk_side`): head top, neck_a/b, shoulder_a/b, hand_a/b
(contour extremity of an arm that stands off the torso, or the contour point nearest a skin
hand), armpit_a/b, hip_a/b, sole_a/b and the crotch. Paths and labels, per image side a / b::

    head_top -> neck          head            (head side)
    neck     -> shoulder      torso
    shoulder -> hand          arm   side1 (outer)
    hand     -> armpit        arm   side2 (inner)
    armpit   -> hip           torso side (torso side1 = side a, side2 = side b)
    hip      -> sole          leg   side2 (outer)
    sole     -> crotch        leg   side1 (inner)

Without an armpit (an arm along or in front of the torso) the path neck -> hip is torso and
that arm is not visible. With one sole (legs merged) there is no crotch: the merged leg region
is split between the legs by the nearest predicted leg bone when a prior is given, otherwise
all of it goes to one leg, and both legs get the merged region's two sides with
``visible=False``.

Left / right naming of the image sides: with a ``prior`` (joint name -> predicted pixel, e.g.
the previous pose projected) arms and legs are named independently by the assignment with the
smaller total distance between the side's keypoints (hand, shoulder / sole, knee) and the
predicted joints. Without a prior the person is assumed to face the camera: image side a
(image-left) is the person's **right**.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from ..parts import LIMB_ID
from ..skeleton import DEFAULT_PROPORTIONS
from .silhouette import side_arcs, walk_side
from .types import ContourLabels, LimbSides, Silhouette, Skin

_EMPTY = np.zeros((0, 2))


# -- the graph -----------------------------------------------------------------------------
def contour_graph(points: np.ndarray) -> tuple[sparse.csr_matrix, np.ndarray, np.ndarray]:
    """Graph of contour pixels: (V x V) symmetric CSR weights, the unique pixels (V, 2) and the
    vertex of each contour position (K,)."""
    P = np.asarray(points, np.int64).reshape(-1, 2)
    if P.shape[0] == 0:
        return sparse.csr_matrix((0, 0)), np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    x0, y0 = P.min(0) - 1
    W = int(P[:, 0].max() - x0 + 2)
    code = (P[:, 1] - y0) * W + (P[:, 0] - x0)
    ucode, inv = np.unique(code, return_inverse=True)
    V = len(ucode)
    uy, ux = np.divmod(ucode, W)
    rows, cols, wts = [], [], []
    for dx, dy, w in ((1, 0, 1.0), (0, 1, 1.0), (1, 1, np.sqrt(2.0)), (-1, 1, np.sqrt(2.0))):
        nb = ucode + dy * W + dx
        j = np.searchsorted(ucode, nb)
        j = np.minimum(j, V - 1)
        ok = ucode[j] == nb
        i = np.flatnonzero(ok)
        rows.append(i)
        cols.append(j[ok])
        wts.append(np.full(i.size, w))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    w = np.concatenate(wts)
    G = sparse.csr_matrix((np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(V, V))
    pix = np.stack([ux + x0, uy + y0], 1)
    return G, pix, inv.ravel()


def shortest_path(G: sparse.csr_matrix, src: int, dst: int, allowed: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Vertices of the shortest path src -> dst (eq. 2) and its weight; ``allowed`` restricts the
    graph to a vertex subset (e.g. one arc of the contour). Empty path and inf if unreachable."""
    if allowed is not None:
        allowed = np.unique(np.asarray(allowed, np.int64))
        sub = G[allowed][:, allowed]
        pos = {int(v): k for k, v in enumerate(allowed)}
        if int(src) not in pos or int(dst) not in pos:
            return np.zeros(0, np.int64), np.inf
        s, d = pos[int(src)], pos[int(dst)]
        dist, pred = dijkstra(sub, directed=False, indices=s, return_predecessors=True)
        if not np.isfinite(dist[d]):
            return np.zeros(0, np.int64), np.inf
        path = [d]
        while path[-1] != s:
            path.append(pred[path[-1]])
        return allowed[np.array(path[::-1])], float(dist[d])
    dist, pred = dijkstra(G, directed=False, indices=int(src), return_predecessors=True)
    if not np.isfinite(dist[dst]):
        return np.zeros(0, np.int64), np.inf
    path = [int(dst)]
    while path[-1] != src:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1], np.int64), float(dist[dst])


# -- labelling -----------------------------------------------------------------------------
def _sil_height(sil: Silhouette) -> float:
    kp = sil.keypoints
    return float(kp.get("bottom", kp["root"])[1] - kp["head_top"][1])


def _empty_sides() -> dict[str, LimbSides]:
    return {n: LimbSides(n, _EMPTY.copy(), _EMPTY.copy(), False)
            for n in ("head", "torso", "left_arm", "right_arm", "left_leg", "right_leg")}


def _hand_points(skin: Skin | None) -> list[np.ndarray]:
    if skin is None:
        return []
    return [np.asarray(v, float) for k, v in skin.joints.items() if k.endswith("hand") or k.startswith("hand_")]


def _seg_cost(pairs) -> float | None:
    ds = [float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float))) for a, b in pairs
          if a is not None and b is not None and np.all(np.isfinite(b))]
    return sum(ds) if ds else None


def _name_sides(kp_ab: dict, prior: dict | None, kind: str) -> tuple[dict[str, str], bool]:
    """Map image sides a / b to 'left' / 'right' for arms or legs. Returns (map, from_prior)."""
    default = {"a": "right", "b": "left"}  # facing the camera
    if not prior:
        return default, False
    P = {k: np.asarray(v, float) for k, v in prior.items() if v is not None}
    if kind == "arm":
        names = (("hand", "hand", 1.0), ("shoulder", "shoulder", 0.5), ("elbow", "elbow", 0.5))
    else:
        names = (("sole", "ankle", 1.0), ("foot", "ankle", 1.0), ("knee", "knee", 0.7))
    costs = {}
    for assign in (default, {"a": "left", "b": "right"}):
        c, n = 0.0, 0
        for tag in "ab":
            for mine, theirs, w in names:
                p, q = kp_ab.get(f"{mine}_{tag}"), P.get(f"{assign[tag]}_{theirs}")
                if p is not None and q is not None and np.all(np.isfinite(q)):
                    c += w * float(np.linalg.norm(p - q))
                    n += 1
        costs[tuple(assign.items())] = (c, n)
    (c0, n0), (c1, n1) = costs.values()
    if n0 == 0:
        return default, False
    return (default if c0 <= c1 else {"a": "left", "b": "right"}), True


def _majority_filter(lab: np.ndarray, w: int) -> np.ndarray:
    """Majority vote of the labels in a window of ``w`` (odd) pixels along the closed contour."""
    ids = np.unique(lab)
    pad = w // 2
    votes = []
    for i in ids:
        v = np.concatenate([(lab == i)[-pad:], lab == i, (lab == i)[:pad]]).astype(float)
        votes.append(np.convolve(v, np.ones(w), mode="valid"))
    return ids[np.argmax(np.stack(votes), 0)]


def _dist_to_segments(X: np.ndarray, segs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    d = np.full(len(X), np.inf)
    for a, b in segs:
        ab = b - a
        t = np.clip(((X - a) @ ab) / max(float(ab @ ab), 1e-9), 0, 1)
        np.minimum(d, _norm_to(X, a, ab, t), out=d)
    return d


def _norm_to(X: np.ndarray, a: np.ndarray, ab: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(X - (a + t[:, None] * ab), axis=1)``, the same numbers, by coordinate
    (a norm along an axis of length 2 costs several times the arithmetic)."""
    dx = X[:, 0] - (a[0] + t * ab[0])
    dy = X[:, 1] - (a[1] + t * ab[1])
    return np.sqrt(dx * dx + dy * dy)


_PRIOR_LIMBS = {
    "head": (("neck", "head"),), "torso": (("pelvis", "neck"),),
    "left_arm": (("left_shoulder", "left_elbow"), ("left_elbow", "left_hand")),
    "right_arm": (("right_shoulder", "right_elbow"), ("right_elbow", "right_hand")),
    "left_leg": (("left_hip", "left_knee"), ("left_knee", "left_ankle")),
    "right_leg": (("right_hip", "right_knee"), ("right_knee", "right_ankle")),
}
#: capsule radii as fractions of the projected torso length (pelvis to neck)
_PRIOR_RADII = {"head": 0.22, "torso": 0.42, "left_arm": 0.09, "right_arm": 0.09, "left_leg": 0.14, "right_leg": 0.14}


#: default skeleton proportions (fractions of the standing height) used by the 2D body model
_PROP = {"torso": DEFAULT_PROPORTIONS["torso"], "hip": DEFAULT_PROPORTIONS["left_hip"],
         "clavicle": DEFAULT_PROPORTIONS["left_clavicle"], "head": DEFAULT_PROPORTIONS["head"],
         "forearm": DEFAULT_PROPORTIONS["left_forearm"], "thigh": DEFAULT_PROPORTIONS["left_thigh"],
         "shin": DEFAULT_PROPORTIONS["left_shin"]}
#: the body model's reference height (m): its radii are those of a person of this height
_H_M = 1.75
_LIMB = LIMB_ID


def _body_model(P: dict, H: float) -> list[tuple[np.ndarray, np.ndarray, float, float, int]]:
    """The synthetic body's solids projected into 2D from the predicted joints: round cones
    (a, b, radius at a, radius at b, limb id), radii in pixels; ``H`` is the body height in
    pixels. Radii after :mod:`mvpose.synth.render` (metres / 1.75 m): thighs 0.075 -> 0.05,
    shins 0.05 -> 0.04, upper arms 0.045 -> 0.04, forearms 0.035 -> 0.03, hands 0.027, torso an
    elliptic capsule 0.14 -> 0.16 half width x 0.11 half depth, seen at the angle given by the
    projected shoulder and hip spans, the pelvis, the neck (0.05) and the head (0.085 x 0.12)."""
    m = H / _H_M  # pixels per metre
    out = []
    up = P["neck"] - P["pelvis"]
    tm = _PROP["torso"] * H  # true torso length, px
    # view angle of the torso: projected shoulder and hip spans against their true lengths
    cs = float(np.linalg.norm(P["left_shoulder"] - P["right_shoulder"])) / (2 * _PROP["clavicle"] * H)
    ch = float(np.linalg.norm(P["left_hip"] - P["right_hip"])) / (2 * _PROP["hip"] * H)
    cphi = float(np.clip(0.5 * (cs + ch), 0.0, 1.0))
    sphi = np.sqrt(1 - cphi ** 2)
    hw = lambda lat, fwd: m * float(np.hypot(lat * cphi, fwd * sphi))  # noqa: E731
    T = _LIMB
    for side in ("left", "right"):
        hip, knee, ank = P[f"{side}_hip"], P[f"{side}_knee"], P[f"{side}_ankle"]
        L = T[f"{side}_leg"]
        out.append((hip, knee, 0.075 * m, 0.05 * m, L))
        out.append((knee, ank, 0.05 * m, 0.04 * m, L))
        d = ank - knee
        d = d / (np.linalg.norm(d) + 1e-9)
        out.append((ank, ank + 0.05 * m * d, 0.045 * m, 0.04 * m, L))
        sh, el, hd = P[f"{side}_shoulder"], P[f"{side}_elbow"], P[f"{side}_hand"]
        A = T[f"{side}_arm"]
        out.append((sh, el, 0.045 * m, 0.04 * m, A))
        fv = hd - el
        fl = float(np.linalg.norm(fv)) + 1e-9
        wr = hd - fv * min(0.06 * m / fl, 0.7)
        out.append((el, wr, 0.035 * m, 0.03 * m, A))
        out.append((wr, hd + fv * (0.06 * m / (_PROP["forearm"] * H)), 0.027 * m, 0.027 * m, T[f"{side}_hand"]))
    t_id = T["torso"]
    bot = P["pelvis"] + up * (0.04 * m / tm)
    top = P["neck"] - up * (0.075 * m / tm)
    out.append((bot, top, hw(0.14, 0.11), hw(0.16, 0.11), t_id))
    dn = -up * (0.03 * m / tm)
    out.append((P["left_shoulder"] + dn, P["right_shoulder"] + dn, 0.05 * m, 0.05 * m, t_id))
    hm = 0.5 * (P["left_hip"] + P["right_hip"])
    c = 0.5 * (hm + P["pelvis"])
    lat = P["left_hip"] - P["right_hip"]
    ln = float(np.linalg.norm(lat))
    half = max(0.15, _PROP["hip"] * _H_M + 0.075) - 0.11
    e = lat / ln * half * m * cphi if ln > 1e-6 else np.zeros(2)
    out.append((c - e, c + e, 0.11 * m, 0.11 * m, t_id))
    hv = P["head"] - P["neck"]
    hm_ = _PROP["head"] * H
    hc = P["head"] - hv * (0.11 * m / hm_)
    hd_ = T["head"]
    out.append((hc - hv * (0.03 * m / hm_), hc + hv * (0.03 * m / hm_), 0.09 * m, 0.09 * m, hd_))
    out.append((P["neck"] - hv * (0.01 * m / hm_), P["neck"] + hv * (0.11 * m / hm_), 0.05 * m, 0.048 * m, hd_))
    return out


def _capsule_labels(c: np.ndarray, prior: dict) -> np.ndarray | None:
    """Limb ids of contour pixels from the nearest limb capsule of the predicted bones (radii
    :data:`_PRIOR_RADII`, fractions of the projected torso length), smoothed along the contour
    (window ~2%): the coarse labelling the limb sides of :func:`_run_sides` are split from."""
    P = {k: np.asarray(v, float) for k, v in prior.items() if v is not None}
    tl = float(np.linalg.norm(P["neck"] - P["pelvis"]))
    if tl < 2:
        return None
    X = c.astype(float)
    names = list(_PRIOR_LIMBS)
    D = np.stack([_dist_to_segments(X, [(P[a], P[b]) for a, b in _PRIOR_LIMBS[n]]) - _PRIOR_RADII[n] * tl for n in names])
    lab = np.array([LIMB_ID[n] for n in names], np.uint8)[np.argmin(D, 0)]
    return _majority_filter(lab, max(3, (len(c) // 50) | 1))


def _height_px(P: dict) -> float:
    """Body height in pixels from the predicted joints: the largest of the torso, thigh and
    shin lengths over their proportions (the least foreshortened bone)."""
    L = [np.linalg.norm(P["neck"] - P["pelvis"]) / _PROP["torso"]]
    for s in ("left", "right"):
        L.append(np.linalg.norm(P[f"{s}_knee"] - P[f"{s}_hip"]) / _PROP["thigh"])
        L.append(np.linalg.norm(P[f"{s}_ankle"] - P[f"{s}_knee"]) / _PROP["shin"])
    return float(max(L))


def _prior_labels(c: np.ndarray, prior: dict | None, smooth: bool = True) -> np.ndarray | None:
    """Limb ids of contour pixels from the nearest outline of the 2D body model of the
    predicted pose (:func:`_body_model`; hands included), or None when the prior lacks joints."""
    if not prior:
        return None
    P = {k: np.asarray(v, float) for k, v in prior.items() if v is not None}
    need = {j for segs in _PRIOR_LIMBS.values() for s in segs for j in s}
    if not need <= set(P) or not all(np.all(np.isfinite(P[j])) for j in need):
        return None
    H = _height_px(P)
    if H < 10:
        return None
    X = c.astype(float)
    best = np.full(len(X), np.inf)
    lab = np.zeros(len(X), np.uint8)
    for a, b, ra, rb, lid in _body_model(P, H):
        ab = b - a
        t = np.clip(((X - a) @ ab) / max(float(ab @ ab), 1e-9), 0, 1)
        d = _norm_to(X, a, ab, t) - (ra + t * (rb - ra))
        sel = d < best
        best[sel] = d[sel]
        lab[sel] = lid
    if not smooth:
        return lab
    # majority filter along the contour (closed), window ~ 1% of the contour
    return _majority_filter(lab, max(3, (len(c) // _SMOOTH_DIV) | 1))


_SMOOTH_DIV = 100
LEGS_OLD = False
_LEG_IDS = (LIMB_ID["left_leg"], LIMB_ID["right_leg"])


#: a limb side shorter than this fraction of the limb's projected length is a sliver
_MIN_SIDE = 0.3


def _sides_ok(ls: LimbSides, length: float) -> bool:
    """Visible, and both sides at least :data:`_MIN_SIDE` of the limb's projected length and of
    comparable length (the shorter at least 0.4 of the longer)."""
    if not ls.visible:
        return False
    n1, n2 = len(ls.side1), len(ls.side2)
    return min(n1, n2) >= _MIN_SIDE * length and min(n1, n2) >= 0.4 * max(n1, n2, 1)


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Contiguous runs of True positions along a closed contour (a run may wrap around)."""
    K = mask.size
    if not mask.any():
        return []
    if mask.all():
        return [np.arange(K)]
    start = int(np.flatnonzero(~mask)[0])
    order = (start + np.arange(K)) % K
    mm = mask[order].astype(np.int8)
    d = np.diff(np.concatenate([[0], mm, [0]]))
    b, e = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [order[i:j] for i, j in zip(b, e)]


def _run_sides(c: np.ndarray, labels: np.ndarray, lid: int, root: np.ndarray, ref_segs, ref_first: bool):
    """The two sides of a limb from its longest labelled contour run: split at the run's point
    farthest from ``root`` (the hand / foot end). The side nearer the ``ref_segs`` (the torso for
    an arm, the other leg for a leg) comes first when ``ref_first``, else second. None when the
    limb has no run of at least 6 pixels."""
    runs = [r for r in _runs(labels == lid) if r.size >= 6]
    if not runs:
        return None
    r = max(runs, key=len)
    X = c[r].astype(float)
    j = int(np.argmax(np.linalg.norm(X - root[None], axis=1)))
    s1, s2 = X[:j + 1], X[j:]
    if len(s1) < 2 or len(s2) < 2:
        return None
    d1 = float(np.mean(_dist_to_segments(s1, ref_segs)))
    d2 = float(np.mean(_dist_to_segments(s2, ref_segs)))
    near, far = (s1, s2) if d1 <= d2 else (s2, s1)
    return (near, far) if ref_first else (far, near)


def label_segments(silhouette: Silhouette, skin: Skin | None = None, prior: dict | None = None, *,
                   hand_radius: float = 0.055, min_armpit_depth: float = 0.03, hip_offset: float = 0.05,
                   neck_range=(0.07, 0.22)) -> ContourLabels:
    """Label the silhouette contour (see the module docstring).

    hand_radius: contour pixels within this fraction of the silhouette height of a skin hand
    estimate, and on skin, get the hand label; the other parameters as in
    :func:`mvpose.features.silhouette.walk_side`.
    """
    c = np.asarray(silhouette.contour).reshape(-1, 2)
    K = len(c)
    labels = np.zeros(K, np.uint8)
    kp = silhouette.keypoints
    if K < 16 or "head_top" not in kp:
        return ContourLabels(points=c.astype(np.int32), labels=labels, sides=_empty_sides(), keypoints={})
    height = _sil_height(silhouette)
    arcs = side_arcs(c, kp)
    hands = _hand_points(skin)
    walk = {tag: walk_side(c, arcs[f"arc_{tag}"], kp, height, neck_range=neck_range, min_armpit_depth=min_armpit_depth,
                           hip_offset=hip_offset, hand_points=hands) for tag in "ab"}
    kpos, inner, crotch_j = _contour_keypoints(c, arcs, walk, kp)
    seg = _arc_segments(arcs, walk, inner, crotch_j)
    sides, arm_map = _label_sides(c, labels, seg, kp, kpos, prior, legs_merged=crotch_j is None)
    prior_labels = _prior_labels(c, prior)
    if prior_labels is not None:
        _label_from_prior(c, labels, sides, prior, prior_labels)
    if skin is not None and skin.mask is not None and skin.mask.any() and height > 0:
        _label_hands(c, labels, skin, arm_map, hand_radius * height)
    keypoints = {k: c[v].astype(float) for k, v in kpos.items()}
    return ContourLabels(points=c.astype(np.int32), labels=labels, sides=sides, keypoints=keypoints)


def _contour_keypoints(c: np.ndarray, arcs: dict, walk: dict, kp: dict) -> tuple[dict, np.ndarray, int | None]:
    """The contour positions of the keypoints (head top, the walks' keypoints on both image
    sides, soles, crotch), the inner arc between the feet, and the crotch's position on it
    (None when the legs are not apart)."""
    kpos: dict[str, int] = {"head_top": int(arcs["top"])}
    for tag in "ab":
        for name, j in walk[tag].items():
            kpos[f"{name}_{tag}"] = int(arcs[f"arc_{tag}"][j])
    kpos["sole_a"] = int(arcs["sole_a"])
    if "sole_b" in arcs:
        kpos["sole_b"] = int(arcs["sole_b"])
    inner = arcs["inner_ab"]
    crotch_j = None
    if inner.size > 2:
        ref = kp.get("crotch")
        if ref is not None:
            crotch_j = int(np.argmin(np.linalg.norm(c[inner] - ref[None], axis=1)))
        else:
            crotch_j = int(np.argmin(c[inner, 1]))
        if 0 < crotch_j < inner.size - 1:
            kpos["crotch"] = int(inner[crotch_j])
        else:
            crotch_j = None
    return kpos, inner, crotch_j


def _path_positions(arc_idx: np.ndarray, j0: int, j1: int) -> np.ndarray:
    """Contour positions of the arc between arc positions j0 and j1: the shortest path (eq. 2)
    between the two keypoints on the arc's sub-graph, with the positions whose pixel it
    skips (diagonal corners cut by a sqrt(2) edge) kept. On a contour, a simple closed
    curve, that path runs along the arc itself, so the arc's positions are taken directly
    (``tests/test_features.py`` checks the equivalence with :func:`shortest_path` on
    rendered silhouettes); running Dijkstra per segment cost ~20 ms per frame and view."""
    if j1 < j0:
        j0, j1 = j1, j0
    return arc_idx[j0:j1 + 1]


def _arc_segments(arcs: dict, walk: dict, inner: np.ndarray, crotch_j: int | None) -> dict[str, np.ndarray]:
    """The contour segments between consecutive keypoints, by name (``head_a``, ``arm_outer_b``,
    ``leg_inner_a``, ...), as contour positions."""
    seg: dict[str, np.ndarray] = {}
    for tag in "ab":
        arc = arcs[f"arc_{tag}"]
        w = walk[tag]
        n = len(arc) - 1
        if "neck" not in w:
            seg[f"torso_{tag}"] = _path_positions(arc, 0, n)
            continue
        neck, hip = w["neck"], w.get("hip", n)
        seg[f"head_{tag}"] = _path_positions(arc, 0, neck)
        if "armpit" in w and "hand" in w:
            sh, hd, ap = w["shoulder"], w["hand"], w["armpit"]
            seg[f"torso_top_{tag}"] = _path_positions(arc, neck, sh)
            seg[f"arm_outer_{tag}"] = _path_positions(arc, sh, hd)
            seg[f"arm_inner_{tag}"] = _path_positions(arc, hd, ap)
            seg[f"torso_{tag}"] = _path_positions(arc, ap, hip)
        else:
            seg[f"torso_{tag}"] = _path_positions(arc, neck, hip)
        seg[f"leg_outer_{tag}"] = _path_positions(arc, hip, n)
    if crotch_j is not None:
        seg["leg_inner_a"] = _path_positions(inner, 0, crotch_j)
        seg["leg_inner_b"] = _path_positions(inner, crotch_j, inner.size - 1)
    return seg


def _label_sides(c: np.ndarray, labels: np.ndarray, seg: dict, kp: dict, kpos: dict, prior: dict | None,
                 legs_merged: bool) -> tuple[dict, dict]:
    """Name the segments' limbs (left / right from the prior), label their pixels in ``labels``
    and build every limb's two sides; returns (sides, image side -> arm's body side)."""
    kp_ab = {k: c[v].astype(float) for k, v in kpos.items()}
    for tag in "ab":
        for src in (f"foot_{tag}", f"knee_{tag}"):
            if src in kp:
                kp_ab[src] = kp[src]
    arm_map, _ = _name_sides(kp_ab, prior, "arm")
    leg_map, _ = _name_sides(kp_ab, prior, "leg")

    def put(positions, limb):
        labels[positions] = LIMB_ID[limb]

    for tag in "ab":
        put(seg.get(f"head_{tag}", []), "head")
        put(seg.get(f"torso_top_{tag}", []), "torso")
        put(seg.get(f"torso_{tag}", []), "torso")
        put(seg.get(f"arm_outer_{tag}", []), f"{arm_map[tag]}_arm")
        put(seg.get(f"arm_inner_{tag}", []), f"{arm_map[tag]}_arm")
    sides = _empty_sides()
    # head and torso
    ha, hb = seg.get("head_a"), seg.get("head_b")
    if ha is not None and hb is not None:
        sides["head"] = LimbSides("head", c[ha].astype(float), c[hb].astype(float), True)
    ta, tb = seg.get("torso_a"), seg.get("torso_b")
    if ta is not None and tb is not None:
        sides["torso"] = LimbSides("torso", c[ta].astype(float), c[tb].astype(float), True)
    for tag in "ab":
        if f"arm_outer_{tag}" in seg:
            nm = f"{arm_map[tag]}_arm"
            sides[nm] = LimbSides(nm, c[seg[f"arm_outer_{tag}"]].astype(float), c[seg[f"arm_inner_{tag}"]].astype(float), True)
    # legs
    if not legs_merged:
        for tag in "ab":
            nm = f"{leg_map[tag]}_leg"
            outer = seg.get(f"leg_outer_{tag}", np.zeros(0, int))
            inn = seg.get(f"leg_inner_{tag}", np.zeros(0, int))
            put(outer, nm)
            put(inn, nm)
            sides[nm] = LimbSides(nm, c[inn].astype(float), c[outer].astype(float), bool(inn.size and outer.size))
    else:
        la = seg.get("leg_outer_a", np.zeros(0, int))
        lb = seg.get("leg_outer_b", np.zeros(0, int))
        allpos = np.concatenate([la, lb])
        P = {k: np.asarray(v, float) for k, v in (prior or {}).items() if v is not None}
        bones = {s: [(P[f"{s}_hip"], P[f"{s}_knee"]), (P[f"{s}_knee"], P[f"{s}_ankle"])]
                 for s in ("left", "right") if all(f"{s}_{j}" in P for j in ("hip", "knee", "ankle"))}
        if len(bones) == 2 and allpos.size:
            X = c[allpos].astype(float)
            dl = _dist_to_segments(X, bones["left"])
            dr = _dist_to_segments(X, bones["right"])
            labels[allpos] = np.where(dl <= dr, LIMB_ID["left_leg"], LIMB_ID["right_leg"])
        else:
            put(allpos, f"{leg_map['a']}_leg")
        for nm in ("left_leg", "right_leg"):
            sides[nm] = LimbSides(nm, c[la].astype(float), c[lb].astype(float), False)
    return sides, arm_map


def _label_from_prior(c: np.ndarray, labels: np.ndarray, sides: dict, prior: dict, PR: np.ndarray) -> None:
    """Relabel ``labels`` and mend ``sides`` in place from a full prior (every joint predicted;
    ``PR``: :func:`_prior_labels`).

    Each contour pixel takes the limb whose predicted bones (as capsules) are nearest; a limb whose geometric sides are missing or not comparable (one side a
    sliver) gets its sides from its longest labelled run, split at the point farthest from
    the limb's root joint (the hand / foot end).
    """
    PC = _capsule_labels(c, prior)
    if PC is None:
        PC = PR
    if LEGS_OLD:
        legs = np.isin(PC, _LEG_IDS) | np.isin(PR, _LEG_IDS)
        PR = np.where(legs, PC, PR)
    labels[:] = PR
    P = {k: np.asarray(v, float) for k, v in prior.items()}
    for side in ("left", "right"):
        other = "right" if side == "left" else "left"
        for kind, root, mid, end in (("arm", "shoulder", "elbow", "hand"), ("leg", "hip", "knee", "ankle")):
            nm = f"{side}_{kind}"
            L = float(np.linalg.norm(P[f"{side}_{root}"] - P[f"{side}_{mid}"]) + np.linalg.norm(P[f"{side}_{mid}"] - P[f"{side}_{end}"]))
            if _sides_ok(sides[nm], L):
                continue
            if kind == "arm":  # side1 outer (away from the torso), side2 inner
                ref = [(P["pelvis"], P["neck"])]
                inner_first = False
            else:  # side1 inner (towards the other leg), side2 outer
                ref = [(P[f"{other}_hip"], P[f"{other}_knee"]), (P[f"{other}_knee"], P[f"{other}_ankle"])]
                inner_first = True
            rs = _run_sides(c, PC, LIMB_ID[nm], P[f"{side}_{root}"], ref, inner_first)
            if rs is not None and min(len(rs[0]), len(rs[1])) >= _MIN_SIDE * L:
                sides[nm] = LimbSides(nm, rs[0], rs[1], True)
            elif sides[nm].visible:  # a sliver side: the limb is not separable in this view
                sides[nm] = replace(sides[nm], visible=False)


def _label_hands(c: np.ndarray, labels: np.ndarray, skin: Skin, arm_map: dict, r: float) -> None:
    """Contour pixels on skin within ``r`` pixels of a skin hand estimate take that hand's label
    (in place)."""
    K = len(c)
    hj = {}
    for k, v in skin.joints.items():
        if k in ("left_hand", "right_hand"):
            hj[k] = v
        elif k in ("hand_a", "hand_b"):
            hj[f"{arm_map[k[-1]]}_hand"] = v
    if hj:
        m = skin.mask
        Hm, Wm = m.shape
        hit = np.zeros(K, bool)
        xs, ys = c[:, 0], c[:, 1]
        for dy in (-3, 0, 3):
            for dx in (-3, 0, 3):
                hit |= m[np.clip(ys + dy, 0, Hm - 1), np.clip(xs + dx, 0, Wm - 1)]
        best = np.full(K, np.inf)
        for nm, p in hj.items():
            d = np.linalg.norm(c - np.asarray(p, float)[None], axis=1)
            sel = hit & (d < r) & (d < best)
            labels[sel] = LIMB_ID[nm]
            best[sel] = d[sel]


def split_sides(points: np.ndarray, labels: np.ndarray, limb_id: int, proximal_xy):
    """Split one limb's contour pixels into two sides.

    Parameters
    ----------
    points : (K, 2) contour pixels in order; labels : (K,) limb ids; limb_id : the limb;
    proximal_xy : (2,) pixel of the limb's proximal joint (may be NaN: split in the middle).

    The limb's pixels are taken in contour order starting after the largest gap (the rest of
    the body) and cut at the pixel farthest from the proximal joint (the foot end of a leg, the
    hand end of an arm).

    Returns
    -------
    side1, side2 : (K1, 2), (K2, 2) float pixel arrays (possibly empty).
    """
    K = len(labels)
    idx = np.flatnonzero(labels == limb_id)
    if len(idx) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    gaps = np.diff(np.concatenate([idx, [idx[0] + K]]))  # gap after each element (circular)
    start = (int(np.argmax(gaps)) + 1) % len(idx)
    seq = np.roll(idx, -start)
    pts = points[seq].astype(float)
    if proximal_xy is not None and np.all(np.isfinite(proximal_xy)):
        cut = int(np.argmax(np.hypot(*(pts - np.asarray(proximal_xy)).T)))
    else:
        cut = len(seq) // 2
    cut = max(1, min(cut, len(seq) - 1))
    return points[seq[:cut]].astype(float), points[seq[cut:]].astype(float)
