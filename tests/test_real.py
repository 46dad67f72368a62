"""Real footage: masks as input, Qualisys calibrations, a reference from another system, the plate
from the footage, and a limb-error bound on a few frames of Pose2Sim's demo (skipped without
``../shared/data``)."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose.errors import InputError
from mvpose.options import RunOptions
from mvpose.pipeline import run

DEMO = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "pose2sim_demo"
needs_demo = pytest.mark.skipif(not (DEMO / "videos").is_dir(), reason="the Pose2Sim demo (../shared/data) is not here")

QCA = """<?xml version='1.0' encoding='ASCII'?>
<calibration><cameras>
<camera serial="camA"><fov_video bottom="1919" left="0" right="1087" top="0"/>
<transform r11="0.5536380477336265" r12="0.8046719867383512" r13="0.2144479094331626" r21="-0.4345300743838753"
 r22="0.05946489349975602" r23="0.8986921279821063" r31="0.7104002579937896" r32="-0.5907342212870501"
 r33="0.3825762057979294" x="1460.2" y="-1909.2" z="1896.5"/>
<intrinsic centerPointU="34110.3" centerPointV="60680.8" focalLengthU="107599.7" focalLengthV="107588.8"
 radialDistortion1="-0.046183" radialDistortion2="0.139983" tangentalDistortion1="0.000608" tangentalDistortion2="0.00069"/>
</camera>
<camera serial="camB"><fov_video bottom="1919" left="8" right="1087" top="0"/>
<transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1" x="1000" y="2000" z="1500"/>
<intrinsic centerPointU="34000" centerPointV="60000" focalLengthU="107000" focalLengthV="107000"
 radialDistortion1="0" radialDistortion2="0" tangentalDistortion1="0" tangentalDistortion2="0"/>
</camera>
</cameras></calibration>
"""


def test_qca_is_converted_as_pose2sim_does(tmp_path):
    from mvpose.io.calibration import load_calibration

    p = tmp_path / "Calib.qca.txt"
    p.write_text(QCA)
    rig = load_calibration(p)
    a, b = rig["camA"], rig["camB"]
    assert a.size == (1088, 1920) and b.size == (1080, 1920)  # fov_video right - left + 1
    assert np.allclose([a.K[0, 0], a.K[1, 1], a.K[0, 2], a.K[1, 2]], [107599.7 / 64, 107588.8 / 64, 34110.3 / 64, 60680.8 / 64])
    assert np.isclose(b.K[0, 2], 34000 / 64 - 8)  # the principal point less fov_video left
    assert np.allclose(a.dist, np.array([-0.046183, 0.139983, 0.000608, 0.00069]) / 64)
    # the transform is the camera's pose in the world (mm): its centre, in metres
    assert np.allclose(a.center, [1.4602, -1.9092, 1.8965]) and np.allclose(b.center, [1.0, 2.0, 1.5])
    # an identity transform turned by pi about its own x axis
    assert np.allclose(b.R, np.diag([1.0, -1.0, -1.0]))


def test_qca_bad_field_is_one_line(tmp_path):
    from mvpose.errors import CalibrationError
    from mvpose.io.calibration import load_calibration

    p = tmp_path / "Calib.qca.txt"
    p.write_text(QCA.replace('focalLengthU="107000"', 'focalLengthU="abc"'))
    with pytest.raises(CalibrationError, match="camB.*focalLengthU"):
        load_calibration(p)


def test_given_mask_replaces_background_subtraction():
    from mvpose.features import extract_view

    img = np.full((200, 120, 3), 90, np.uint8)  # nothing to subtract: a flat grey image
    mask = np.zeros((200, 120), np.uint8)
    cv2.ellipse(mask, (60, 100), (18, 80), 0, 0, 360, 255, -1)
    vf = extract_view(img, "c", mask=mask)
    m = mask > 0
    iou = (vf.silhouette.mask & m).sum() / (vf.silhouette.mask | m).sum()
    assert iou > 0.95 and "head_top" in vf.silhouette.keypoints
    assert abs(vf.silhouette.keypoints["head_top"][1] - 20) <= 2


def test_reference_trc_y_up_or_z_up_reads_as_world(tmp_path):
    from mvpose.export.trc import write_trc
    from mvpose.io.footage import read_reference
    from mvpose.skeleton import Skeleton, forward_kinematics, standing_params

    sk = Skeleton.default(1.7)
    J = forward_kinematics(standing_params(sk, xy=(0.5, -0.3)), sk)
    # mvpose's TRC is OpenSim's Y-up, (X, Y, Z) = world (y, z, x), like Pose2Sim's
    write_trc(tmp_path / "y.trc", J[None], rate=60.0, frames=[7])
    ids, back = read_reference(tmp_path / "y.trc")
    assert ids == [7] and np.allclose(back[0], J, atol=1e-5)
    # a TRC holding the world's axes as they are (Z up) reads the same
    write_trc(tmp_path / "z.trc", J[None][..., [2, 0, 1]], rate=60.0, frames=[7])
    assert np.allclose(read_reference(tmp_path / "z.trc")[1][0], J, atol=1e-5)


def test_limb_mean_is_over_the_twelve_limb_joints():
    from mvpose.evaluate import LIMB_JOINTS, limb_mean
    from mvpose.skeleton import JOINTS

    E = np.zeros(15)
    E[[JOINTS.index(j) for j in ("pelvis", "neck", "head")]] = 1000.0
    assert len(LIMB_JOINTS) == 12 and limb_mean(E) == 0.0
    E[JOINTS.index("left_knee")] = 120.0
    assert limb_mean(E) == pytest.approx(10.0)


def test_temporal_median_plate_and_lingering_region():
    from mvpose.features.silhouette import region_words, temporal_median_plate

    rng = np.random.default_rng(0)
    bg = rng.integers(40, 200, (120, 160, 3), dtype=np.uint8)
    frames = []
    for k in range(15):
        f = bg.copy()
        x = 10 + 9 * k  # a walker crossing the picture
        f[30:90, x:x + 12] = (230, 40, 40)
        f[10:40, 120:150] = (20, 220, 20) if k < 9 else bg[10:40, 120:150]  # one who stays 9 of 15 frames
        frames.append(f)
    plate, lingering = temporal_median_plate(frames)
    assert np.mean(np.abs(plate[:, :110].astype(int) - bg[:, :110])) < 2  # the walker left no trace
    assert lingering[10:40, 120:150].mean() > 0.8 and lingering[60:, :100].mean() < 0.05
    assert "x 7" in region_words(lingering)


# --------------------------------------------------------------------------------------------
SCALE = 0.5
FRAMES = 5


@pytest.fixture(scope="module")
def demo_small(tmp_path_factory) -> Path:
    """The demo's first frames at half size as image folders, with their masks, the calibration
    converted from the QCA and scaled, the reference as ground truth."""
    from mvpose.cameras import Rig
    from mvpose.io.calibration import load_calibration, save_toml

    d = tmp_path_factory.mktemp("demo") / "demo"
    rig = load_calibration(DEMO / "calibration" / "Calib.qca.txt")
    cams = []
    for c in rig:
        cap = cv2.VideoCapture(str(DEMO / "videos" / f"{c.name}.mp4"))
        (d / "images" / c.name).mkdir(parents=True)
        (d / "masks" / c.name).mkdir(parents=True)
        for f in range(FRAMES):
            ok, img = cap.read()
            assert ok
            h, w = img.shape[:2]
            small = cv2.resize(img, (round(w * SCALE), round(h * SCALE)), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(d / "images" / c.name / f"{f:06d}.png"), small)
            m = cv2.imread(str(DEMO / "masks" / c.name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            cv2.imwrite(str(d / "masks" / c.name / f"{f:06d}.png"), cv2.resize(m, small.shape[1::-1], interpolation=cv2.INTER_NEAREST))
        cap.release()
        from dataclasses import replace
        cams.append(replace(c, size=(w, h)).scaled(SCALE))
    save_toml(Rig(tuple(cams)), d / "calibration.toml")
    (d / "ground_truth").mkdir()
    shutil.copy(DEMO / "reference" / "joints.csv", d / "ground_truth" / "joints.csv")
    return d


@needs_demo
def test_demo_with_masks_limb_error(demo_small, tmp_path):
    s = run(RunOptions(data=demo_small, summary=tmp_path / "s.json", feature_process=False, log_search=False))
    assert s["frames"] == FRAMES and not s["failed_frames"]
    assert "masks from" in s["source"]
    # a first frame facing the wrong way or a lost arm gives 300 mm and more
    print(f"\ndemo limb mean {s['error_mm']['limb_mean']} mm, mean {s['error_mm']['mean']}, per joint {s['error_mm']['per_joint']}")
    assert s["error_mm"]["limb_mean"] < LIMB_BOUND_MM, s["error_mm"]


#: measured 67.23 mm on this input (half size, frames 0-4, 4 cameras): x 1.2 + 5
LIMB_BOUND_MM = 1.2 * 67.23 + 5.0


@needs_demo
def test_demo_mask_missing_fails_that_frame_and_wrong_size_is_one_line(demo_small, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(demo_small, d)
    (d / "masks" / "cam02" / "000001.png").unlink()
    s = run(RunOptions(data=d, frames=(0, 3, 1), fit=False, feature_process=False))
    assert [f["frame"] for f in s["failed_frames"]] == [1] and "000001.png" in s["failed_frames"][0]["error"]
    m = cv2.imread(str(d / "masks" / "cam03" / "000002.png"))
    cv2.imwrite(str(d / "masks" / "cam03" / "000002.png"), m[:-4])
    with pytest.raises(InputError, match=r"cam03.000002\.png: mask is"):
        run(RunOptions(data=d, frames=(0, 3, 1), fit=False, feature_process=False))


@pytest.mark.parametrize("count", [1, 2, 7, 12, 19, 20])
def test_median_u8_is_numpys_median(count):
    """The plate's median by selection gives numpy's values exactly, for odd and even counts
    (an even count: the two middle values' mean, truncated as astype(np.uint8) truncates)."""
    from mvpose.features.silhouette import median_u8

    rng = np.random.default_rng(count)
    stack = rng.integers(0, 256, (count, 17, 23, 3), dtype=np.uint8)
    stack[:, 0, 0] = 255  # ties and the extremes
    stack[:, 1, 1] = 0
    np.testing.assert_array_equal(median_u8(stack), np.median(stack, axis=0).astype(np.uint8))
