"""Tests of the synthetic studio (mvpose.synth): BVH, mocap mapping, renderer, sequences, disk layout."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.cameras import Camera
from mvpose.io.calibration import load_toml
from mvpose.errors import InputError
from mvpose.parts import PART_ID
from mvpose.skeleton import BONE_JOINT_PAIRS, JOINT_INDEX, JOINTS
from mvpose.synth.bvh import forward_kinematics, load_bvh
from mvpose.synth.mocap import default_motion_path, joints_from_bvh
from mvpose.synth.render import (M_SHIRT, Appearance, Primitive, background_plate, render_primitives,
                                 render_view)
from mvpose.synth.rig import DEFAULT_CAMERAS, studio_rig
from mvpose.synth.sequence import (SynthOptions, SyntheticSequence, read_joints_csv, write_sequence)

SMALL = (320, 180)


@pytest.fixture(scope="module")
def motion():
    return load_bvh(default_motion_path())


@pytest.fixture(scope="module")
def walk(motion):
    return joints_from_bvh(motion)


@pytest.fixture(scope="module")
def studio_walk():
    """The default sequence's ground truth: retargeted, centred on frames 0..49 (the capture volume)."""
    from mvpose.synth.sequence import SynthOptions, SyntheticSequence

    return SyntheticSequence(SynthOptions(frames=(0, 50, 1), size=(320, 180))).joints


# -- BVH ------------------------------------------------------------------------------------
def test_shipped_clip_parses(motion):
    assert motion.n_frames == 418
    assert len(motion.joint_names) == 31
    assert motion.frames.shape == (418, 96)
    assert motion.fps == pytest.approx(120.0, rel=1e-3)
    assert motion.joint_names[0] == "Hips"


def test_fk_root_and_offsets(motion):
    pos, rot = forward_kinematics(motion, slice(1, 2))
    assert np.allclose(pos[0, 0], [7.5514, 15.923, -40.3324])
    # bone lengths equal the OFFSET lengths
    j = motion.index("LeftLeg")
    par = motion.parents[j]
    assert np.linalg.norm(pos[0, j] - pos[0, par]) == pytest.approx(np.linalg.norm(motion.offsets[j]))
    assert np.allclose(rot[0, 5] @ rot[0, 5].T, np.eye(3), atol=1e-9)


def test_fk_rotation_order(tmp_path):
    # child offset (1, 0, 0); Z 90 then Y 90 (intrinsic, R = Rz @ Ry): Ry maps x -> -z; Rz keeps z
    text = ("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n"
            " End Site\n {\n  OFFSET 1 0 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n90 90 0\n")
    p = tmp_path / "r.bvh"
    p.write_text(text)
    pos, _ = forward_kinematics(load_bvh(p))
    assert np.allclose(pos[0, 1], [0, 0, -1], atol=1e-12)


def test_bvh_line_endings_and_trailing_spaces(tmp_path, motion):
    raw = default_motion_path().read_bytes().decode()
    lf = raw.replace("\r\n", "\n").replace("\n", "   \n")
    p = tmp_path / "lf.bvh"
    p.write_text(lf, newline="")
    m = load_bvh(p)
    assert m.n_frames == 418 and np.array_equal(m.frames, motion.frames)


@pytest.mark.parametrize("case", ["hostname", "empty", "truncated", "channels", "binary", "badnum"])
def test_garbage_bvh_raises(tmp_path, case):
    good = default_motion_path().read_text()
    p = tmp_path / f"{case}.bvh"
    if case == "hostname":
        p.write_text("myhost\n")
    elif case == "empty":
        p.write_text("")
    elif case == "truncated":
        p.write_text(good[: len(good) // 2].rsplit("\n", 1)[0])
    elif case == "channels":
        p.write_text(good.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation", 1))
    elif case == "binary":
        p.write_bytes(b"\x00\xff\xfe" * 100)
    elif case == "badnum":
        lines = good.split("\n")
        lines[-3] = "abc " + lines[-3]
        p.write_text("\n".join(lines))
    with pytest.raises(InputError) as e:
        load_bvh(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and "not a BVH file" in msg


def test_missing_bvh(tmp_path):
    with pytest.raises(InputError):
        load_bvh(tmp_path / "nope.bvh")


# -- mocap mapping ----------------------------------------------------------------------------
def test_walk_shape_and_frame(walk):
    assert walk.shape == (87, 15, 3)  # 3.47 s at 25 fps
    assert np.allclose(walk[:, 0, :2].mean(0), 0, atol=1e-9)
    # walks along world Y, upright
    travel = walk[-1, 0] - walk[0, 0]
    assert abs(travel[1]) > 3.5 and abs(travel[0]) < 0.5


def test_bone_lengths_constant(walk):
    L = np.array([[np.linalg.norm(J[a] - J[b]) for a, b in BONE_JOINT_PAIRS] for J in walk])
    assert np.all(L.max(0) - L.min(0) < 0.005)


def test_plausible_body(walk):
    pelvis_z = walk[:, 0, 2]
    assert 0.85 < pelvis_z.mean() < 1.05
    assert pelvis_z.min() > 0.8 and pelvis_z.max() < 1.1
    height = walk[:, JOINT_INDEX["head"], 2].max()  # crown above the floor
    assert 1.35 < height < 2.0
    ankles = walk[:, [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 2]
    assert ankles.min() > -0.02 and ankles.min() < 0.12
    neck, head = walk[:, JOINT_INDEX["neck"]], walk[:, JOINT_INDEX["head"]]
    assert np.allclose(np.linalg.norm(head - neck, axis=1), 0.25, atol=0.03)
    # the neck sits between the shoulders, slightly below them
    sh = 0.5 * (walk[:, JOINT_INDEX["left_shoulder"]] + walk[:, JOINT_INDEX["right_shoulder"]])
    assert np.all(np.linalg.norm(sh[:, :2] - neck[:, :2], axis=1) < 0.05)
    assert np.all(np.abs(sh[:, 2] - neck[:, 2]) < 0.08)
    # proper rotation: the person's left (left_hip - right_hip) x up = forward = walking direction
    lat = walk[:, JOINT_INDEX["left_hip"]] - walk[:, JOINT_INDEX["right_hip"]]
    fwd = np.cross(lat, [0, 0, 1.0]).mean(0)
    assert np.dot(fwd[:2], (walk[-1, 0] - walk[0, 0])[:2]) > 0


# -- rig --------------------------------------------------------------------------------------
def test_rig_layout(studio_walk):
    rig = studio_rig(size=SMALL)
    assert rig.names == [f"cam{k}" for k in range(1, 9)]
    c = np.array([cam.center for cam in rig])
    assert np.allclose(np.linalg.norm(c[:, :2], axis=1), 4.0) and np.allclose(c[:, 2], 1.7)
    sub = rig.select(DEFAULT_CAMERAS)
    d = [cam.R[2, :2] / np.linalg.norm(cam.R[2, :2]) for cam in sub]
    assert abs(d[0] @ d[1]) < 1e-9 and abs(d[1] @ d[2]) < 1e-9
    # walking direction (Y) is not along any optical axis
    assert max(abs(cam.R[2, 1]) / np.linalg.norm(cam.R[2, :2]) for cam in rig) < 0.97
    # the default sequence (frames 0..49) projects inside every image with a margin
    for cam in rig:
        uv = cam.project(studio_walk.reshape(-1, 3))
        assert cam.in_image(uv, margin=0.04 * SMALL[1]).all()
    assert studio_rig(3).names == ["cam1", "cam2", "cam3"]


# -- renderer ---------------------------------------------------------------------------------
def _hull_mask(cam: Camera, pts: np.ndarray) -> np.ndarray:
    from skimage.draw import polygon

    uv = cam.project(pts)
    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2)
    rr, cc = polygon(hull[:, 1], hull[:, 0], (cam.height, cam.width))  # pixel centres inside
    m = np.zeros((cam.height, cam.width), bool)
    m[rr, cc] = True
    return m


def _round_cone_surface(a, b, ra, rb, n=4000):
    g = np.random.default_rng(0)
    v = g.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.vstack([a + ra * v, b + rb * v])  # the hull of both spheres = the round cone


@pytest.mark.parametrize("dist", [(), (-0.12, 0.03, 0.0, 0.0, 0.0)])
@pytest.mark.parametrize("radii", [(0.05, 0.05), (0.075, 0.045)])
def test_capsule_silhouette_matches_projection(dist, radii):
    cam = Camera.look_at("c", (2.2, -1.5, 1.6), (0.1, 0.0, 0.9), 420.0, (480, 270), dist=dist)
    a, b = np.array([0.0, 0.1, 0.5]), np.array([0.3, -0.2, 1.2])
    prim = Primitive("cone", PART_ID["left_thigh"], M_SHIRT, a, b, *radii)
    bg = np.zeros((270, 480, 3), np.uint8)
    r = render_primitives([prim], cam, Appearance(), None, bg)
    ref = _hull_mask(cam, _round_cone_surface(a, b, *radii))
    iou = (r.silhouette & ref).sum() / (r.silhouette | ref).sum()
    assert iou > 0.97
    assert np.all(r.parts[r.silhouette] == PART_ID["left_thigh"]) and not r.skin.any()


def test_ellipsoid_and_depth_order():
    cam = Camera.look_at("c", (0.0, -3.0, 1.0), (0.0, 0.0, 1.0), 400.0, (320, 240))
    near = Primitive("cone", 4, M_SHIRT, np.array([-0.3, -0.5, 1.0]), np.array([0.3, -0.5, 1.0]), 0.05, 0.05)
    A = np.diag([1 / 0.1, 1 / 0.2, 1 / 0.3])
    far = Primitive("ellipsoid", 1, M_SHIRT, np.zeros(3), np.zeros(3), 1.0, 1.0, A, np.array([0.0, 0.0, 1.0]))
    r = render_primitives([far, near], cam, Appearance(), None, np.zeros((240, 320, 3), np.uint8))
    uv = cam.project(np.array([[0.0, -0.5, 1.0], [0.0, 0.0, 1.25]]))
    (u0, v0), (u1, v1) = np.round(uv).astype(int)
    assert r.parts[v0, u0] == 4 and r.parts[v1, u1] == 1
    # ellipsoid extent: half height 0.3 m at distance ~2.8..3 m
    col = r.parts[:, u1] == 1
    top = cam.project(np.array([0.0, 0.0, 1.3]))[1]
    assert abs(np.nonzero(col)[0].min() - top) < 3


def test_joints_inside_silhouette(studio_walk):
    rig = studio_rig(size=(480, 270))
    ap = Appearance()
    walk = studio_walk
    for f in (0, 12, 25, 37, 49):  # the default sequence
        for cam in rig:
            r = render_view(walk[f], cam, ap, None, background_plate(cam, ap, None) if f == 0 else _plate(cam, ap))
            uv = np.round(cam.project(walk[f])).astype(int)
            inside = _inside(r.silhouette, uv)
            assert inside.all(), (f, cam.name, [JOINTS[i] for i in np.nonzero(~inside)[0]])
            assert r.skin[r.parts == PART_ID["left_hand"]].all()
            assert set(np.unique(r.parts)) <= set(PART_ID.values())


def _inside(sil: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Joints (15, 2 int pixels) inside the silhouette; the head (the crown, 1 cm under the top of
    the skull) may sit on the outline, so it may be 1 px outside."""
    ok = sil[uv[:, 1], uv[:, 0]]
    grown = cv2.dilate(sil.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    h = JOINT_INDEX["head"]
    ok[h] = grown[uv[h, 1], uv[h, 0]]
    return ok


_PLATES: dict = {}


def _plate(cam, ap):
    if cam.name not in _PLATES:
        _PLATES[cam.name] = background_plate(cam, ap, None)
    return _PLATES[cam.name]


def test_render_colours_and_studio(walk):
    cam = studio_rig(size=(480, 270))["cam5"]
    ap = Appearance()
    plate = background_plate(cam, ap, np.random.default_rng(0))
    assert plate.dtype == np.uint8 and plate.shape == (270, 480, 3)
    # plain blue studio: blue dominates everywhere
    assert np.all(plate[..., 2].astype(int) > plate[..., :2].max(-1) + 40)
    r = render_view(walk[10], cam, ap, np.random.default_rng(1), plate)
    bgpx = r.image[~r.silhouette].astype(int)
    assert np.mean(bgpx[:, 2] > bgpx[:, :2].max(1) + 20) > 0.99  # shadow stays blue
    face = r.image[r.skin].astype(int)
    assert face.size and np.median(face[:, 0]) > np.median(face[:, 2])  # skin is red-dominant
    assert r.parts[r.silhouette].min() > 0 and not r.parts[~r.silhouette].any()
    # the floor shadow darkens the plate round the person's feet, and not a metre and a half away
    def floor_pixels(radius):
        c = walk[10, JOINT_INDEX["pelvis"], :2]
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        pts = np.c_[c + radius * np.c_[np.cos(ang), np.sin(ang)], np.zeros(len(ang))]
        uv = np.round(cam.project(pts)).astype(int)
        ok = cam.in_image(uv)
        uv = uv[ok]
        return uv[~r.silhouette[uv[:, 1], uv[:, 0]]]

    def brightness(img, uv):
        return float(img[uv[:, 1], uv[:, 0]].astype(float).mean())

    near, far = floor_pixels(0.25), floor_pixels(1.5)
    assert len(near) >= 6 and len(far) >= 6
    assert brightness(r.image, near) < 0.8 * brightness(plate, near)
    assert abs(brightness(r.image, far) - brightness(plate, far)) < 3.0


def test_long_sleeves_and_skin_tone(walk):
    cam = studio_rig(size=(480, 270))["cam3"]
    plate = _plate(cam, Appearance())
    short = render_view(walk[5], cam, Appearance(sleeves="short"), None, plate)
    long_ = render_view(walk[5], cam, Appearance(sleeves="long", skin="dark"), None, plate)
    fore = PART_ID["left_forearm"]
    assert short.skin[short.parts == fore].all()
    assert not long_.skin[long_.parts == fore].any()
    with pytest.raises(ValueError):
        Appearance(skin="purple")
    assert Appearance(skin="200,150,120").skin_rgb == (200, 150, 120)
    with pytest.raises(InputError):
        SyntheticSequence(SynthOptions(size=SMALL, sleeves="none"))


def test_distorted_rig_matches_projection(walk):
    rig = studio_rig(size=(480, 270), dist=(-0.2, 0.05, 0.0, 0.0, 0.0))
    cam = rig["cam7"]
    r = render_view(walk[30], cam, Appearance(), None, background_plate(cam, Appearance(), None))
    uv = np.round(cam.project(walk[30])).astype(int)
    assert _inside(r.silhouette, uv).all()


# -- sequences --------------------------------------------------------------------------------
def test_sequence_determinism_and_validation():
    o = SynthOptions(frames=(3, 9, 3), size=SMALL, cameras=4, select=("cam2", "cam4"), seed=5)
    seq = SyntheticSequence(o)
    assert seq.frame_ids == [3, 6] and seq.rig.names == ["cam2", "cam4"] and seq.joints.shape == (2, 15, 3)
    a = seq.render(1)
    b = SyntheticSequence(SynthOptions(frames=(6, 7, 1), size=SMALL, cameras=4, select=("cam2", "cam4"), seed=5)).render(0)
    for n in seq.rig.names:
        assert np.array_equal(a[n].image, b[n].image)
        assert np.array_equal(a[n].parts, b[n].parts)
    c = SyntheticSequence(SynthOptions(frames=(6, 7, 1), size=SMALL, cameras=4, select=("cam2", "cam4"), seed=6)).render(0)
    assert not np.array_equal(a["cam2"].image, c["cam2"].image)
    assert not np.array_equal(a["cam2"].image, a["cam4"].image)
    with pytest.raises(InputError, match="07_06.bvh.*87 frames"):
        SyntheticSequence(SynthOptions(frames=(80, 100, 1), size=SMALL))
    with pytest.raises(InputError, match="cam9"):
        SyntheticSequence(SynthOptions(size=SMALL, select=("cam9",)))


def test_render_does_not_depend_on_earlier_renders():
    """The noise an image gets is the same whatever was rendered before it in the process (the
    noise bank grows for bigger images; the offsets into it must not grow with it)."""
    from mvpose.synth import render as R

    o = SynthOptions(frames=(6, 7, 1), size=SMALL, cameras=4, select=("cam2",), seed=5)
    R._NOISE_BANK.clear()
    a = SyntheticSequence(o).render(0)["cam2"].image
    SyntheticSequence(SynthOptions(frames=(6, 7, 1), size=(SMALL[0] * 3, SMALL[1] * 3), cameras=4,
                                   select=("cam2",), seed=5)).render(0)  # a bigger bank
    b = SyntheticSequence(o).render(0)["cam2"].image
    assert np.array_equal(a, b)


def test_write_sequence_roundtrip(tmp_path):
    seq = SyntheticSequence(SynthOptions(frames=(10, 13, 1), size=SMALL, select=DEFAULT_CAMERAS))
    calls = []
    out = write_sequence(seq, tmp_path / "out", progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (3, 3)
    rig = load_toml(out / "calibration.toml")
    assert rig.names == list(DEFAULT_CAMERAS)
    for c0, c1 in zip(seq.rig, rig):
        assert np.allclose(c0.K, c1.K) and np.allclose(c0.R, c1.R, atol=1e-9) and np.allclose(c0.t, c1.t)
        assert c0.size == c1.size
    ids, J = read_joints_csv(out / "ground_truth" / "joints.csv")
    assert ids == [10, 11, 12] and np.allclose(J, seq.joints, atol=1e-6)
    views = seq.render(1)
    for cam in DEFAULT_CAMERAS:
        img = cv2.imread(str(out / "images" / cam / "000011.png"))
        assert np.array_equal(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), views[cam].image)
        sil = cv2.imread(str(out / "ground_truth" / "silhouettes" / cam / "000011.png"), cv2.IMREAD_UNCHANGED)
        assert set(np.unique(sil)) <= {0, 255} and np.array_equal(sil > 0, views[cam].silhouette)
        parts = cv2.imread(str(out / "ground_truth" / "parts" / cam / "000011.png"), cv2.IMREAD_UNCHANGED)
        assert parts.dtype == np.uint8 and np.array_equal(parts, views[cam].parts)
        skin = cv2.imread(str(out / "ground_truth" / "skin" / cam / "000011.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(skin > 0, views[cam].skin)
        assert (out / "background" / f"{cam}.png").is_file()
    assert list(out.rglob("*.csv")) == [out / "ground_truth" / "joints.csv"]
    assert "07_06" in (out / "README.md").read_text()
    assert not list(out.rglob(".*.tmp"))


@pytest.mark.parametrize("text", ["", "a,b,c\n", "frame,joint,x,y,z\n0,pelvis,1,2\n",
                                  "frame,joint,x,y,z\n0,tail,1,2,3\n", "frame,joint,x,y,z\n0,pelvis,1,2,3\n",
                                  "frame,joint,x,y,z\n0,pelvis,a,2,3\n"])
def test_read_joints_csv_errors(tmp_path, text):
    p = tmp_path / "j.csv"
    p.write_text(text)
    with pytest.raises(InputError):
        read_joints_csv(p)
