"""Feature extraction: hand-made shapes with known answers, degenerate input, the skin model,
and quality on a few synthetic frames at reduced size."""
import cv2
import numpy as np
import pytest

from mvpose.errors import InputError
from mvpose.features import FeatureConfig, extract_view, relabel
from mvpose.features import contour as C
from mvpose.features import quality as Q
from mvpose.features import silhouette as S
from mvpose.features import skin as K

BLUE = (38, 72, 168)


def _figure(H=540, W=960):
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = BLUE
    cx = W // 2
    skin, shirt, trousers = (205, 150, 112), (48, 128, 78), (66, 66, 70)
    cv2.rectangle(img, (cx - 45, 150), (cx + 45, 300), shirt, -1)
    cv2.ellipse(img, (cx, 100), (28, 36), 0, 0, 360, skin, -1)
    cv2.rectangle(img, (cx - 12, 130), (cx + 12, 155), skin, -1)
    cv2.line(img, (cx - 50, 160), (cx - 110, 280), skin, 22)
    cv2.line(img, (cx + 50, 160), (cx + 110, 280), skin, 22)
    cv2.line(img, (cx - 25, 300), (cx - 70, 500), trousers, 34)
    cv2.line(img, (cx + 25, 300), (cx + 70, 500), trousers, 34)
    return img


def test_rectangle_centroid_and_feet():
    m = np.zeros((200, 300), np.uint8)
    m[40:161, 100:141] = 1
    sil = S.from_mask(m)
    assert np.allclose(sil.keypoints["root"], [120, 100], atol=0.01)
    assert sil.area == 121 * 41
    assert np.allclose(sil.keypoints["head_top"], [120, 40], atol=1)
    assert "foot_a" in sil.keypoints and "foot_b" not in sil.keypoints
    assert sil.contour.shape[1] == 2 and len(sil.contour) > 300


def test_figure_keypoints_and_labels():
    img = _figure()
    vf = extract_view(img, "c", config=FeatureConfig(working_scale=0.5))
    kp = vf.silhouette.keypoints
    assert kp["foot_a"][0] < kp["foot_b"][0]
    assert 290 < kp["crotch"][1] < 320
    assert "armpit_a" in kp and "armpit_b" in kp
    assert "head" in vf.skin.joints and abs(vf.skin.joints["head"][1] - 64) < 12
    assert {"hand_a", "hand_b"} <= set(vf.skin.joints)
    # no prior: image-left is the person's right (facing the camera)
    assert vf.contour.sides["right_arm"].visible and vf.contour.sides["left_leg"].visible
    assert set(np.unique(vf.contour.labels)) >= {1, 2, 3, 4, 5, 6}
    for k in ("silhouette", "skin", "contour"):
        assert vf.seconds[k] >= 0
    # relabel with a prior saying the person faces away: sides swap
    prior = {"left_hand": vf.skin.joints["hand_a"], "right_hand": vf.skin.joints["hand_b"],
             "left_ankle": kp["foot_a"], "right_ankle": kp["foot_b"]}
    vf2 = relabel(vf, prior)
    assert vf2.skin.hand_visible == {"left_hand": True, "right_hand": True}
    assert np.allclose(vf2.skin.joints["left_hand"], vf.skin.joints["hand_a"])
    a_side = vf.contour.sides["right_leg"].side2
    assert np.array_equal(vf2.contour.sides["left_leg"].side2, a_side)


def test_ellipse_fit_axes_and_ends():
    m = np.zeros((300, 300), np.uint8)
    cv2.ellipse(m, (150, 140), (80, 30), 30, 0, 360, 1, -1)
    (e,) = K.fit_ellipses(m)
    assert abs(e.axes[0] - 160) < 4 and abs(e.axes[1] - 60) < 4
    assert abs(e.angle_deg - 30) < 2
    d = np.array([np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))]) * 80
    ends = sorted(map(tuple, e.ends))
    exp = sorted([tuple(np.array([150, 140]) - d), tuple(np.array([150, 140]) + d)])
    assert np.allclose(ends, exp, atol=3)
    # half-resolution mask, coordinates back at full resolution
    (e2,) = K.fit_ellipses(cv2.resize(m, (150, 150), interpolation=cv2.INTER_NEAREST), scale=0.5)
    assert np.allclose(e2.center, [150, 140], atol=2)


def test_shortest_path_on_square_contour():
    m = np.zeros((40, 40), np.uint8)
    m[10:31, 10:31] = 1
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = cs[0].reshape(-1, 2)
    G, pix, vert = C.contour_graph(pts)
    assert len(pix) == 80
    src = int(np.flatnonzero((pix == [10, 10]).all(1))[0])
    dst = int(np.flatnonzero((pix == [30, 30]).all(1))[0])
    path, w = C.shortest_path(G, src, dst)
    assert w == pytest.approx(38 + np.sqrt(2))  # two sides, the corner cut by one diagonal edge
    assert len(path) == 40  # 41 pixels of the two sides less the cut corner


def test_arc_positions_are_the_shortest_paths_on_rendered_contours():
    """The labelling takes the contour positions of an arc between two keypoints; that is the
    restricted shortest path of eq. 2 plus the corner pixels it cuts: every arc pixel the path
    skips has two path pixels 4-adjacent to it (a cut corner), on real rendered silhouettes."""
    from mvpose.synth.sequence import SynthOptions, SyntheticSequence

    seq = SyntheticSequence(SynthOptions(cameras=8, select=("cam3", "cam6"), size=(640, 360), frames=(5, 40, 30)))
    checked = 0
    for i in range(len(seq)):
        for name, r in seq.render(i).items():
            sil = S.extract(r.image, seq.backgrounds[name])
            c = np.asarray(sil.contour).reshape(-1, 2)
            G, pix, vert = C.contour_graph(c)
            arcs = S.side_arcs(c, sil.keypoints)
            for key in ("arc_a", "arc_b"):
                arc = arcs[key]
                for j0 in range(0, len(arc) - 10, 25):  # segments of 25 positions, like keypoint to keypoint
                    sel = arc[j0:j0 + 26]
                    path, w = C.shortest_path(G, vert[sel[0]], vert[sel[-1]], allowed=vert[sel])
                    assert np.isfinite(w) and path[0] == vert[sel[0]] and path[-1] == vert[sel[-1]]
                    on = {tuple(pix[v]) for v in path}
                    for v in set(vert[sel].tolist()) - set(path.tolist()):
                        x, y = pix[v]
                        n4 = [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]
                        assert sum(q in on for q in n4) >= 2, (name, key, j0, (x, y))
                    checked += 1
    assert checked > 40


def _random_blobs(rng, size, blobs, radii) -> np.ndarray:
    """A random 0/1 uint8 mask of a (H, W) drawn from ``size``: ``blobs`` (a range) filled discs
    of ``radii`` (a range), then up to 7 small holes punched (radius 1-3), as the clean-up meets."""
    H, W = (int(v) for v in rng.integers(*size, 2))
    m = np.zeros((H, W), np.uint8)
    for _ in range(int(rng.integers(*blobs))):
        cv2.circle(m, (int(rng.integers(0, W)), int(rng.integers(0, H))), int(rng.integers(*radii)), 1, -1)
    for _ in range(int(rng.integers(0, 8))):
        cv2.circle(m, (int(rng.integers(0, W)), int(rng.integers(0, H))), int(rng.integers(1, 4)), 0, -1)
    return m


def test_clean_fills_holes_as_on_the_whole_image():
    """clean() looks for holes in the mask's box only; on random blobs, with holes and blobs
    at the image border, it fills exactly what the whole-image search fills."""
    def reference(m, frac):  # the whole-image hole filling
        inv = (1 - m).astype(np.uint8)
        n2, lab2, st2, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
        if n2 > 2:
            H, W = m.shape
            x, y, w, h, a = st2.T
            inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H) & (a <= frac * m.sum())
            inner[0] = False
            m = m.copy()
            m[inner[lab2]] = 1
        return m

    rng = np.random.default_rng(0)
    filled = 0
    for _ in range(150):
        m = _random_blobs(rng, (20, 100), blobs=(1, 5), radii=(3, 30))
        for frac in (0.004, 1.0):
            # no opening / closing / re-attachment: the hole filling alone, after the biggest blob
            out = S.clean(m, open_px=1, close_px=1, max_hole_fraction=frac, reattach_gap=0)
            n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
            big = (lab == 1 + int(np.argmax(st[1:, 4]))).astype(np.uint8)
            ref = reference(big, frac)
            assert np.array_equal(out, ref)
            filled += int(ref.sum() > big.sum())
    assert filled > 20  # holes were there to fill


def _clean_reference(fg, open_px=3, close_px=3, max_hole_fraction=0.004, reattach_gap=0.04, reattach_min_fraction=0.002):
    """clean() written plainly: OpenCV's component statistics on the whole image at every step."""
    m = fg.astype(np.uint8)
    for op, k in ((cv2.MORPH_OPEN, open_px), (cv2.MORPH_CLOSE, close_px)):
        if k > 1:
            m = cv2.morphologyEx(m, op, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.zeros_like(m)
    big = 1 + int(np.argmax(st[1:, 4]))
    keep = np.zeros(n, bool)
    keep[big] = True
    r = max(1, int(round(reattach_gap * st[big, 3])))
    near = cv2.dilate((lab == big).astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    for i in range(1, n):
        if i != big and st[i, 4] >= reattach_min_fraction * st[1:, 4].max() and reattach_gap > 0 and (near[lab == i]).any():
            keep[i] = True
    m = keep[lab].astype(np.uint8)
    n2, lab2, st2, _ = cv2.connectedComponentsWithStats((1 - m).astype(np.uint8), connectivity=4)
    H, W = m.shape
    x, y, w, h, a = st2.T
    inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H) & (a <= max_hole_fraction * m.sum())
    inner[0] = False
    m[inner[lab2]] = 1
    return m


def test_clean_matches_the_plain_whole_image_version():
    """clean() labels without statistics where one component is found and searches holes in the
    mask's box; on random masks (one or several blobs, specks, holes, blobs at the border) it
    returns what the plain whole-image version with OpenCV's statistics returns."""
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(200):
        m = _random_blobs(rng, (30, 120), blobs=(0, 5), radii=(2, 25))
        m |= (rng.random(m.shape) < 0.01).astype(np.uint8)
        fg = m.astype(bool)
        for kw in ({}, {"open_px": 1, "close_px": 1}, {"reattach_gap": 0.3, "max_hole_fraction": 0.05}):
            out = S.clean(fg, **kw)
            assert out.dtype == np.uint8
            assert np.array_equal(out, _clean_reference(fg, **kw)), kw
            seen.add(min(cv2.connectedComponents(out)[0], 3))
    assert seen == {1, 2, 3}  # empty results, one component, several (re-attached) components


def test_drop_small_keeps_the_regions_of_at_least_min_area():
    rng = np.random.default_rng(2)
    for _ in range(50):
        m = (rng.random((40, 60)) < 0.45).astype(np.uint8)
        n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        for min_area in (1, 3, 10, 200):
            ref = np.isin(lab, [i for i in range(1, n) if st[i, cv2.CC_STAT_AREA] >= min_area]).astype(np.uint8)
            assert np.array_equal(K.drop_small(m, min_area), ref)


def test_nearest_parts_is_the_feature_transforms_choice():
    """contour_gt_labels looks for the nearest ground-truth part of a pixel off the silhouette
    in a small disk instead of the crop's whole Euclidean feature transform; on random part maps
    (lattices: many pixels at equal distances from several parts) it picks the very pixel the
    feature transform picks, and the labels of random contours are the plain version's."""
    from scipy import ndimage

    def plain(points, parts):  # contour_gt_labels with the feature transform of the whole crop
        P = np.asarray(points, int).reshape(-1, 2)
        H, W = parts.shape
        x, y = np.clip(P[:, 0], 0, W - 1), np.clip(P[:, 1], 0, H - 1)
        lab = parts[y, x].astype(np.int64)
        bad = lab == 0
        x0, x1, y0, y1 = max(0, x.min() - 40), min(W, x.max() + 41), max(0, y.min() - 40), min(H, y.max() + 41)
        sub = parts[y0:y1, x0:x1]
        if bad.any() and sub.any():
            _, (iy, ix) = ndimage.distance_transform_edt(sub == 0, return_indices=True)
            lab[bad] = sub[iy[y[bad] - y0, x[bad] - x0], ix[y[bad] - y0, x[bad] - x0]]
        return Q._PART_TO_LIMB[lab]

    rng = np.random.default_rng(3)
    ids = np.array(sorted(Q.PARTS), np.uint8)
    far = 0
    for it in range(300):
        H, W = (int(v) for v in rng.integers(5, 50, 2))
        parts = np.zeros((H, W), np.uint8)
        if it % 2:
            parts[::int(rng.integers(2, 5)), ::int(rng.integers(2, 5))] = 1
            parts = parts * rng.choice(ids, (H, W))
        else:
            parts[rng.random((H, W)) < 0.05] = 1
            parts = parts * rng.choice(ids[:3], (H, W))
        if not parts.any():
            continue
        ys, xs = np.nonzero(parts == 0)
        _, (iy, ix) = ndimage.distance_transform_edt(parts == 0, return_indices=True)
        d2 = (iy[ys, xs] - ys) ** 2 + (ix[ys, xs] - xs) ** 2
        near = d2 <= 64
        got = Q._nearest_parts(parts, ys[near], xs[near])
        assert np.array_equal(got, parts[iy[ys[near], xs[near]], ix[ys[near], xs[near]]])
        far += int(not near.all())
        pts = np.stack([rng.integers(-3, W + 3, 40), rng.integers(-3, H + 3, 40)], 1)
        assert np.array_equal(Q.contour_gt_labels(pts, parts), plain(pts, parts))
    assert far > 10  # pixels beyond the disk (the feature transform's path) were there too


def test_foreground_plate_is_the_plain_formula_and_its_terms_cut_to_a_box():
    """foreground_plate (reused buffers, a copied to three channels) is the plain float32
    formula, and the plate terms of a whole image cut to a box give the box's own result."""
    rng = np.random.default_rng(4)
    one = np.ones((1, 3), np.float32)
    for _ in range(20):
        H, W = (int(v) for v in rng.integers(10, 60, 2))
        plate = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        img = np.clip(plate * rng.uniform(0.3, 1.6, (H, W, 1)) + rng.normal(0, 20, (H, W, 3)), 0, 255).astype(np.uint8)
        I, B = img.astype(np.float32), plate.astype(np.float32) + 1.0
        bb = cv2.transform(B * B, one)
        a = cv2.transform(I * B, one) / bb
        cd = np.sqrt(cv2.transform((I - a[..., None] * B) ** 2, one) / bb)
        ref = (cd > 0.12) | (a < 0.45) | (a > 1.35)
        assert np.array_equal(S.foreground_plate(img, plate), ref)
        assert 0 < ref.sum() < ref.size
        y0, x0 = (int(v) for v in rng.integers(0, 5, 2))
        y1, x1 = H - int(rng.integers(0, 5)), W - int(rng.integers(0, 5))
        Bt, bbt = S._plate_terms(plate)
        box = S.foreground_plate(np.ascontiguousarray(img[y0:y1, x0:x1]), None, terms=(Bt[y0:y1, x0:x1], bbt[y0:y1, x0:x1]))
        assert np.array_equal(box, ref[y0:y1, x0:x1])


def test_root_is_the_whole_masks_centroid():
    """keypoints_small takes the moments of the mask's box, moved to the image's origin: the
    root is the whole mask's centroid to the last bit."""
    rng = np.random.default_rng(6)
    for _ in range(100):
        H, W = (int(v) for v in rng.integers(20, 200, 2))
        m = np.zeros((H, W), np.uint8)
        for _ in range(int(rng.integers(1, 4))):
            cv2.ellipse(m, (int(rng.integers(0, W)), int(rng.integers(0, H))), (int(rng.integers(1, 60)), int(rng.integers(1, 60))),
                        float(rng.uniform(0, 180)), 0, 360, 1, -1)
        M = cv2.moments(m, binaryImage=True)
        root = S.keypoints_small(m, 0.5, 0.5)["root"]
        assert np.array_equal(root, S._full(M["m10"] / M["m00"], M["m01"] / M["m00"], 0.5, 0.5))


def test_degenerate_inputs():
    img = np.zeros((120, 160, 3), np.uint8)
    img[:] = BLUE
    vf = extract_view(img, "c")
    assert vf.silhouette.area == 0 and vf.silhouette.keypoints == {}
    assert vf.skin.joints == {} and not any(vf.skin.hand_visible.values())
    assert not any(s.visible for s in vf.contour.sides.values())
    sil = S.from_mask(np.zeros((50, 50), bool))
    assert sil.area == 0 and sil.contour.shape == (0, 2)
    # a mask touching the border
    m = np.zeros((100, 100), np.uint8)
    m[30:, 0:40] = 1
    sil = S.from_mask(m)
    assert sil.area == 70 * 40 and "root" in sil.keypoints
    cl = C.label_segments(sil, None, None)  # a box cut by the border: labelled, no arms made up
    assert np.array_equal(cl.points, sil.contour.reshape(-1, 2)) and cl.labels.shape == (len(sil.contour),)
    assert cl.labels.min() > 0 and set(np.unique(cl.labels)) <= set(range(1, 7))
    assert cl.sides["head"].visible and cl.sides["torso"].visible
    assert not cl.sides["left_arm"].visible and not cl.sides["right_arm"].visible
    # a person without skin (all clothes)
    img2 = _figure()
    img2[(img2 == (205, 150, 112)).all(2)] = (48, 128, 78)
    vf2 = extract_view(img2, "c", prior={"left_hand": np.array([370.0, 292]), "right_hand": np.array([590.0, 292])})
    assert vf2.skin.hand_visible == {"left_hand": False, "right_hand": False}


def test_skin_model_column_order_and_io(tmp_path):
    m = K.load_default()
    L = K.likelihood(np.array([[[205, 150, 112], [40, 70, 200]]], np.uint8), m)
    assert L[0, 0] > 1.0 > L[0, 1]
    f = tmp_path / "uci.txt"
    f.write_text("r,g,b,skin\r\n112,150,205,1\r\n200,70,40,2\r\n")  # B,G,R order
    mm = K.train(f, None, tmp_path / "m.npz")
    assert mm.H[205 >> 3, 150 >> 3, 112 >> 3] == 1 and mm.H.sum() == len(K.SHADES)  # one count per shade
    assert mm.h[40 >> 3, 70 >> 3, 200 >> 3] == 1
    m2 = K.SkinModel.load(tmp_path / "m.npz")
    assert np.allclose(m2.lut, mm.lut)
    with pytest.raises(InputError):
        K.train(tmp_path / "missing.txt", None, tmp_path / "x.npz")
    bad = tmp_path / "bad.txt"
    bad.write_text("r,g,b,skin\n1,2,3,7\n")
    with pytest.raises(InputError):
        K.train(bad, None, tmp_path / "x.npz")


def test_skin_smoothing_equals_scipy_gaussian_filter():
    """The histograms' smoothing is scipy's Gaussian filter, written out (the feature process no
    longer imports scipy.ndimage): the shipped model's likelihood table is the same to the bit."""
    from scipy import ndimage

    m = K.load_default()
    for sigma in (0.7, 1.0, 2.0):
        for c in (m.H, m.h):
            d = c / c.sum()
            assert np.allclose(K.gaussian_smooth(d, sigma), ndimage.gaussian_filter(d, sigma, mode="constant"),
                               rtol=1e-12, atol=1e-18)
    dH, dh = (ndimage.gaussian_filter(c / c.sum(), m.smooth_sigma, mode="constant") for c in (m.H, m.h))
    lut = (np.log(dH + m.eps) - np.log(dh + m.eps)).astype(np.float32).ravel()
    assert np.array_equal(m.lut, lut)


def test_train_from_image_folder(tmp_path):
    (tmp_path / "img").mkdir()
    (tmp_path / "mask").mkdir()
    img = _figure(120, 200)
    cv2.imwrite(str(tmp_path / "img" / "a.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "mask" / "a.png"), (img == (205, 150, 112)).all(2).astype(np.uint8) * 255)
    m = K.train(tmp_path / "img", tmp_path / "mask", tmp_path / "o.npz")
    assert m.H.sum() > 0 and m.h.sum() > 0
    with pytest.raises(InputError):
        K.train(tmp_path / "img", None, tmp_path / "o.npz")


def test_synthetic_quality_reduced_size():
    synth = pytest.importorskip("mvpose.synth.sequence")
    from mvpose.skeleton import JOINTS
    seq = synth.SyntheticSequence(synth.SynthOptions(cameras=8, select=("cam3", "cam7"), size=(960, 540), frames=(0, 20, 10)))
    ious, counts, accs = [], [], []
    for i in range(len(seq)):
        for name, r in seq.render(i).items():
            uv = seq.rig[name].project(seq.joints[i])
            prior = {n: uv[k] for k, n in enumerate(JOINTS)}
            vf = extract_view(r.image, name, background=seq.backgrounds[name], prior=prior)
            ious.append(Q.silhouette_iou(vf.silhouette.mask, r.silhouette))
            counts.append(Q.skin_precision_recall(vf.skin.mask, r.skin))
            accs.append(Q.contour_label_accuracy(vf.contour, r.parts)["accuracy"])
    p, rc = Q.pooled_precision_recall(counts)
    assert np.mean(ious) > 0.95
    assert p > 0.9 and rc > 0.85
    assert np.mean(accs) > 0.6  # people are 100-200 px tall at this size


def _capsule_region(p0, p1, thick=20, shape=(420, 300)):
    m = np.zeros(shape, np.uint8)
    cv2.line(m, p0, p1, 1, thick)
    (e,) = K.fit_ellipses(m)
    return e


def test_arm_region_hand_and_elbow_from_region_ends():
    # forearm + hand (short sleeves): elbow at the top end, fingertips at the bottom (y ~ 310)
    e = _capsule_region((150, 100), (150, 300))
    assert e.boundary is not None and e.boundary.shape[1] == 2
    opts = K.arm_options(e, 400.0)
    hands = sorted(opts, key=lambda o: -o[0][1])
    hand, elbow = hands[0]
    assert abs(hand[1] - (310 - 0.051 * 400)) < 3 and abs(hand[0] - 150) < 1.5
    assert elbow is not None and abs(elbow[1] - (90 - 0.013 * 400)) < 3
    # the ellipse's end overshoots the region; the hand is inside it
    assert max(e.ends[:, 1]) > hand[1] + 20
    # a hand-only region (long sleeves): no elbow, the hand is the region's centre
    e2 = _capsule_region((150, 200), (150, 220))
    for hand, elbow in K.arm_options(e2, 400.0):
        assert elbow is None and np.allclose(hand, [150, 210], atol=2)


def test_interpret_head_neck_hands_on_figure():
    img = _figure()
    vf = extract_view(img, "c", config=FeatureConfig(working_scale=0.5))
    j, kp = vf.skin.joints, vf.silhouette.keypoints
    H = kp["bottom"][1] - kp["head_top"][1]
    # crown: the silhouette top (y 64) less crown_depth; neck: the bottom of the neck skin (y 155)
    assert abs(j["head"][1] - (64 + 0.0174 * H)) < 3 and abs(j["head"][0] - 480) < 3
    assert abs(j["neck"][1] - (155 + 0.0124 * H)) < 4 and abs(j["neck"][0] - 480) < 3
    # arms drawn from the shoulders (480 -+ 50, 160) to the hands (480 -+ 110, 280), 22 px thick
    for tag, sx in (("a", -1), ("b", 1)):
        tip = np.array([480 + sx * 110, 280.0]) + 11 * np.array([sx * 60, 120]) / np.hypot(60, 120)
        d = (tip - np.array([480 + sx * 50, 160.0])) / np.linalg.norm(tip - np.array([480 + sx * 50, 160.0]))
        assert np.linalg.norm(j[f"hand_{tag}"] - (tip - 0.051 * H * d)) < 4
        assert np.linalg.norm(j[f"elbow_{tag}"] - np.array([480 + sx * 50, 160.0])) < 20
    # a prior with the hands up at the shoulders flips the interpretation of the regions
    prior = {"left_hand": np.array([540.0, 160]), "right_hand": np.array([420.0, 160]),
             "left_elbow": np.array([590.0, 280]), "right_elbow": np.array([370.0, 280])}
    sk = K.assign_hands(vf.skin, prior)
    assert sk.joints["left_hand"][1] < 200 and sk.joints["left_elbow"][1] > 250
    assert K.assign_hands(sk, None).joints["hand_a"][1] > 250  # candidates kept


def _legs_mask(lift=0, close_feet=False):
    m = np.zeros((400, 300), np.uint8)
    cv2.rectangle(m, (110, 40), (190, 200), 1, -1)  # head + torso
    cv2.line(m, (130, 200), (120, 370), 1, 24)  # stance leg, sole ~ y 382
    cv2.line(m, (170, 200), (200, 370 - lift), 1, 24)  # other leg, maybe lifted
    if close_feet:
        cv2.line(m, (120, 378), (200, 378), 1, 10)
    return m


def test_feet_and_crotch_from_the_gap_between_the_legs():
    # both feet on the floor
    kp = S.from_mask(_legs_mask()).keypoints
    assert {"foot_a", "foot_b", "crotch"} <= set(kp)
    assert abs(kp["foot_a"][0] - 120) < 6 and abs(kp["foot_b"][0] - 200) < 6
    assert 195 <= kp["crotch"][1] <= 225 and 140 < kp["crotch"][0] < 165
    # one foot lifted by 60 px (above the bottom rectangle): still two feet, each its own centroid
    kp = S.from_mask(_legs_mask(lift=60)).keypoints
    assert "foot_b" in kp and abs(kp["foot_b"][0] - 198) < 8 and abs(kp["foot_b"][1] - (310 - 12)) < 20
    assert abs(kp["foot_a"][1] - 360) < 15
    # feet joined at the floor: the gap is a hole, not on the outer contour: no crotch from it
    kp = S.from_mask(_legs_mask(close_feet=True)).keypoints
    assert "crotch" not in kp or kp["crotch"][1] > 330


def _legs_prior():
    P = {"pelvis": (150, 200), "neck": (150, 60), "head": (150, 30), "right_shoulder": (115, 70), "left_shoulder": (185, 70),
         "right_elbow": (115, 130), "left_elbow": (185, 130), "right_hand": (115, 185), "left_hand": (185, 185),
         "right_hip": (130, 200), "right_knee": (125, 285), "right_ankle": (120, 370),
         "left_hip": (170, 200), "left_knee": (185, 285), "left_ankle": (200, 370)}
    return {k: np.array(v, float) for k, v in P.items()}


def test_runs_wrap_around_and_leg_sides_from_prior():
    m = np.array([1, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    runs = C._runs(m)
    assert sorted(map(list, runs)) == [[4, 5, 6], [8, 0, 1]]
    # legs apart: both legs visible, inner and outer sides of comparable length
    sil = S.from_mask(_legs_mask())
    cl = C.label_segments(sil, None, _legs_prior())
    for nm in ("left_leg", "right_leg"):
        sd = cl.sides[nm]
        assert sd.visible and min(len(sd.side1), len(sd.side2)) > 0.5 * max(len(sd.side1), len(sd.side2))
        assert len(sd.side1) > 100  # inner: sole to crotch (~170 px)
    # the inner side (side1) of the image-left leg lies towards the other leg
    assert cl.sides["right_leg"].side1[:, 0].mean() > cl.sides["right_leg"].side2[:, 0].mean()
    # feet joined at the floor: the inner sides are not on the outer contour -> not separable
    sil2 = S.from_mask(_legs_mask(close_feet=True))
    cl2 = C.label_segments(sil2, None, _legs_prior())
    assert not cl2.sides["left_leg"].visible and not cl2.sides["right_leg"].visible


def _legs_overlap_ndimage(parts, gap_px=1):
    """legs_overlap as first written, on scipy.ndimage (the reference of the OpenCV version)."""
    from scipy import ndimage
    from mvpose.parts import PART_ID

    left = np.isin(parts, [PART_ID["left_thigh"], PART_ID["left_shin"], PART_ID["left_foot"]])
    right = np.isin(parts, [PART_ID["right_thigh"], PART_ID["right_shin"], PART_ID["right_foot"]])
    if not left.any() or not right.any():
        return bool(left.any() or right.any())
    ys, xs = np.nonzero(left | right)
    y_top = int(ys.min() + 0.33 * (ys.max() - ys.min()))
    sl = (slice(y_top, ys.max() + 3), slice(max(0, xs.min() - 2), xs.max() + 3))
    L, R = left[sl], right[sl]
    if np.any(ndimage.binary_dilation(L, np.ones((2 * gap_px + 1,) * 2, bool)) & R):
        return True
    for M in (L, R):
        lab, n = ndimage.label(M)
        if n > 1:
            sizes = ndimage.sum(M, lab, range(1, n + 1))
            if np.sort(sizes)[-2] > 0.05 * sizes.sum():
                return True
    return False


def test_legs_overlap_equals_the_ndimage_version():
    """Random leg layouts (apart, touching diagonally, one leg cut in two pieces, one hidden):
    the OpenCV morphology gives scipy.ndimage's answers."""
    rng = np.random.default_rng(3)
    answers = []
    for _ in range(120):
        parts = np.zeros((90, 70), np.uint8)
        for pid in rng.choice([10, 11, 13, 14], size=rng.integers(1, 5)):
            y, x = rng.integers(0, 80), rng.integers(0, 60)
            parts[y:y + rng.integers(2, 30), x:x + rng.integers(1, 12)] = pid
        for gap in (1, 2):
            want = _legs_overlap_ndimage(parts, gap)
            assert Q.legs_overlap(parts, gap) == want
            answers.append(want)
    assert 0.2 < np.mean(answers) < 0.95  # both answers are exercised


def test_the_leg_gap_does_not_depend_on_the_empty_columns_around_the_person():
    """silhouette.leg_gap works on the columns that hold the silhouette: the same gap pixels
    (shifted) when the mask sits in a wider image, on random masks, with specks and with parts
    touching the image's sides."""
    rng = np.random.default_rng(1)
    found = 0
    for _ in range(200):
        h, w = int(rng.integers(40, 120)), int(rng.integers(40, 160))
        m = np.zeros((h, w), np.uint8)
        for _ in range(rng.integers(1, 5)):
            cv2.ellipse(m, (int(rng.integers(0, w)), int(rng.integers(0, h))),
                        (int(rng.integers(2, 20)), int(rng.integers(5, 40))), float(rng.integers(0, 180)), 0, 360, 1, -1)
        if rng.random() < 0.3:
            m[rng.random(m.shape) < 0.02] ^= 1
        cy, y1, hgt = float(rng.integers(0, h // 2)), int(rng.integers(h // 2, h)), float(rng.integers(20, 100))
        a, b = int(rng.integers(0, 30)), int(rng.integers(0, 30))
        wide = np.pad(m, ((0, 0), (a, b)))
        g, gw = S.leg_gap(m, cy, y1, hgt), S.leg_gap(wide, cy, y1, hgt)
        assert (g is None) == (gw is None)
        if g is not None:
            found += 1
            assert np.array_equal(g[0], gw[0]) and np.array_equal(g[1] + a, gw[1])
    assert found > 50
