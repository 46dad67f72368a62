"""Users' own footage: disk layouts, calibration formats, videos, selection, and bad input."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from mvpose.errors import MvposeError
from mvpose.pipeline import RunOptions, run
from mvpose.synth.sequence import SynthOptions, SyntheticSequence, write_sequence

SIZE = (640, 360)  # the fit is cheaper and surer here than at 480x270, where limbs are 3 px thin
FRAMES = (30, 33, 1)
CAMS = ("cam3", "cam5", "cam7")


def _synth_options(**kw):
    base = dict(frames=FRAMES, cameras=8, size=SIZE, select=CAMS, seed=4)
    base.update(kw)
    return SynthOptions(**base)


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("userdata") / "seq"
    write_sequence(SyntheticSequence(_synth_options()), d)
    return d


def _run_disk(data: Path, tmp: Path, **kw) -> dict:
    return run(RunOptions(data=data, save=tmp / "r.rrd", csv=tmp / "r.csv", **kw))


def _joints(csv_path: Path) -> np.ndarray:
    from mvpose.fit.export import read_csv

    return read_csv(csv_path)[1]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mvpose", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def _one_line_error(p: subprocess.CompletedProcess) -> str:
    assert p.returncode != 0, p.stdout + p.stderr
    err = [l for l in p.stderr.splitlines() if l.strip()]
    assert "Traceback" not in p.stderr
    assert len(err) <= 2 and err[-1].startswith("error: "), p.stderr
    return err[-1]


@pytest.fixture(scope="module")
def disk_run(seq_dir, tmp_path_factory) -> Path:
    """The sequence run from its image folders (TOML calibration): the folder of r.rrd, r.csv."""
    out = tmp_path_factory.mktemp("disk_run")
    return out, _run_disk(seq_dir, out)


@pytest.fixture(scope="module")
def memory_run(tmp_path_factory):
    """The same sequence rendered in memory: (folder of m.csv, summary)."""
    out = tmp_path_factory.mktemp("memory_run")
    return out, run(RunOptions(synth=_synth_options(), csv=out / "m.csv"))


# -- the same answer from memory, from image folders (TOML or EasyMocap), from videos --------------
#: The disk run's mean joint error, measured 28.04 mm (3 frames, 3 views at 640x360).
DISK_MEAN_MM = 28.04


def test_disk_input_reads_ground_truth(disk_run):
    out, s = disk_run
    assert s["frames"] == 3 and not s["failed_frames"]
    assert s["quality"]["silhouette_iou"] > 0.95
    assert s["error_mm"]["mean"] < 1.2 * DISK_MEAN_MM + 5.0, s["error_mm"]
    assert _joints(out / "r.csv").shape == (3, 15, 3)


def test_disk_joints_match_memory_within_1mm(disk_run, memory_run):
    ja, jb = _joints(memory_run[0] / "m.csv"), _joints(disk_run[0] / "r.csv")
    assert np.abs(ja - jb).max() * 1000 < 1.0


def test_easymocap_calibration_gives_the_same_joints(seq_dir, disk_run, tmp_path):
    from mvpose.io.calibration import load_toml
    from mvpose.io.easymocap import save_easymocap

    em = tmp_path / "em"
    shutil.copytree(seq_dir, em)
    (em / "calibration.toml").unlink()
    save_easymocap(load_toml(seq_dir / "calibration.toml"), em)
    _run_disk(em, tmp_path)
    assert np.abs(_joints(disk_run[0] / "r.csv") - _joints(tmp_path / "r.csv")).max() * 1000 < 1.0


def test_calib_convert_round_trip(seq_dir, tmp_path):
    p = _cli("calib", "convert", seq_dir / "calibration.toml", tmp_path / "yml")
    assert p.returncode == 0, p.stderr
    p = _cli("calib", "convert", tmp_path / "yml", tmp_path / "back.toml")
    assert p.returncode == 0, p.stderr
    from mvpose.io.calibration import load_toml

    a, b = load_toml(seq_dir / "calibration.toml"), load_toml(tmp_path / "back.toml")
    assert a.names == b.names and all(np.allclose(x.P, y.P) for x, y in zip(a, b))


def _to_videos(src: Path, dst: Path, size) -> None:
    """Image folders -> one MP4 per camera (lossy), ground truth renumbered to video frames 0.."""
    dst.mkdir()
    shutil.copy(src / "calibration.toml", dst)
    shutil.copytree(src / "background", dst / "background")
    (dst / "videos").mkdir()
    for cam_dir in sorted((src / "images").iterdir()):
        files = sorted(cam_dir.glob("*.png"))
        w = cv2.VideoWriter(str(dst / "videos" / f"{cam_dir.name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, size)
        for f in files:
            w.write(cv2.imread(str(f)))
        w.release()
    lines = (src / "ground_truth" / "joints.csv").read_text().splitlines()
    ids = sorted({int(l.split(",")[0]) for l in lines[1:]})
    ren = {i: k for k, i in enumerate(ids)}
    (dst / "ground_truth").mkdir()
    (dst / "ground_truth" / "joints.csv").write_text(
        "\n".join([lines[0]] + [f"{ren[int(l.split(',')[0])]},{l.split(',', 1)[1]}" for l in lines[1:]]) + "\n")


def test_videos_within_5mm_of_images(tmp_path):
    """Lossy MP4 input against the lossless PNGs it was made from (960x540, where skin regions are
    large enough to be found): the mean joint error agrees within 5 mm, and the joints themselves
    within 25 mm on average (the fit's answer moves by about a centimetre when compression noise
    moves the silhouette edges by a pixel)."""
    size = (960, 540)
    seq = tmp_path / "seq"
    write_sequence(SyntheticSequence(_synth_options(size=size)), seq)
    vid = tmp_path / "vid"
    _to_videos(seq, vid, size)
    o1, o2 = tmp_path / "o1", tmp_path / "o2"
    o1.mkdir(), o2.mkdir()
    a = _run_disk(seq, o1)
    s = _run_disk(vid, o2)
    assert s["frames"] == 3 and not s["failed_frames"]
    assert abs(s["error_mm"]["mean"] - a["error_mm"]["mean"]) < 5.0, (s["error_mm"]["mean"], a["error_mm"]["mean"])
    d = np.linalg.norm(_joints(o1 / "r.csv") - _joints(o2 / "r.csv"), axis=-1).mean() * 1000
    assert d < 25.0, d


def test_camera_and_frame_selection(seq_dir, tmp_path):
    """What is read is what was selected (features only: the selection is the reader's)."""
    s = _run_disk(seq_dir, tmp_path, cameras=["cam3", "cam7"], frames=(31, 33, 1), fit=False)
    assert s["cameras"] == ["cam3", "cam7"] and s["frames"] == 2
    s = _run_disk(seq_dir, tmp_path, frames=(30, 33, 2), fit=False)
    assert s["frames"] == 2 and s["cameras"] == list(CAMS)


def test_distorted_rig_fits_as_well_as_undistorted(memory_run):
    plain = memory_run[1]
    dist = run(RunOptions(synth=_synth_options(distortion=(-0.12, 0.03, 0.0, 0.0, 0.0))))
    assert dist["frames"] == 3 and not dist["failed_frames"]
    assert dist["error_mm"]["mean"] <= plain["error_mm"]["mean"] * 1.25 + 10.0, (dist["error_mm"]["mean"], plain["error_mm"]["mean"])


# -- robustness: bad input gives one line and a non-zero exit, or a per-frame warning ------------
def test_missing_data_folder_cli(tmp_path):
    line = _one_line_error(_cli("run", "--data", tmp_path / "nope", "--save", tmp_path / "x.rrd"))
    assert "nope" in line
    assert not (tmp_path / "x.rrd").exists()


def test_missing_camera_folder(seq_dir, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(seq_dir, d)
    shutil.rmtree(d / "images" / "cam5")
    line = _one_line_error(_cli("run", "--data", d, "--save", tmp_path / "x.rrd"))
    assert "cam5" in line
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize("edit,needle", [
    (lambda s: s.replace("matrix = ", 'matrix = "oops" #', 1), "matrix"),
    (lambda s: s.replace("rotation = ", "rot_gone = ", 1), "rotation"),
    (lambda s: s.replace("translation = [", 'translation = ["x", ', 1), "translation"),
])
def test_bad_calibration_cli(seq_dir, tmp_path, edit, needle):
    d = tmp_path / "d"
    shutil.copytree(seq_dir, d)
    p = d / "calibration.toml"
    p.write_text(edit(p.read_text()))
    line = _one_line_error(_cli("run", "--data", d, "--save", tmp_path / "x.rrd"))
    assert needle in line and "calibration.toml" in line


def test_image_size_differs_from_calibration(seq_dir, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(seq_dir, d)
    for f in (d / "images" / "cam3").glob("*.png"):
        cv2.imwrite(str(f), cv2.resize(cv2.imread(str(f)), (320, 180)))
    line = _one_line_error(_cli("run", "--data", d, "--save", tmp_path / "x.rrd"))
    assert "320x180" in line and "cam3" in line


def _broken_copy(seq_dir: Path, tmp: Path) -> Path:
    d = tmp / "d"
    shutil.copytree(seq_dir, d)
    return d


def test_frame_missing_from_one_camera_fails_only_that_frame(seq_dir, tmp_path):
    d = _broken_copy(seq_dir, tmp_path)
    (d / "images" / "cam5" / "000031.png").unlink()
    s = _run_disk(d, tmp_path)
    assert [f["frame"] for f in s["failed_frames"]] == [31]
    assert "cam5" in s["failed_frames"][0]["error"]
    assert s["frames"] == 3  # every frame is logged, the failed one as failed
    assert _joints(tmp_path / "r.csv").shape[0] == 2


@pytest.fixture(scope="module")
def corrupt_run(seq_dir, tmp_path_factory):
    """The sequence with cam7's frame 32 no image (a PNG header, then garbage): (folder, summary)."""
    out = tmp_path_factory.mktemp("corrupt")
    d = _broken_copy(seq_dir, out)
    (d / "images" / "cam7" / "000032.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return out, _run_disk(d, out)


def test_corrupt_image_fails_only_that_frame(corrupt_run):
    _, s = corrupt_run
    assert [f["frame"] for f in s["failed_frames"]] == [32]
    assert "000032.png" in s["failed_frames"][0]["error"]


def test_person_leaves_the_view(seq_dir, tmp_path):
    d = _broken_copy(seq_dir, tmp_path)
    for cam in CAMS:  # frame 31: the empty studio in every view
        shutil.copy(d / "background" / f"{cam}.png", d / "images" / cam / "000031.png")
    s = _run_disk(d, tmp_path)
    assert [f["frame"] for f in s["failed_frames"]] == [31]
    assert "silhouette" in s["failed_frames"][0]["error"]
    assert _joints(tmp_path / "r.csv").shape[0] == 2  # the frames around it are fitted


def test_no_skin_visible_is_a_warning_not_a_failure(tmp_path):
    d = tmp_path / "green"
    write_sequence(SyntheticSequence(_synth_options(skin_tone=(40, 150, 40), frames=(30, 32, 1))), d)
    s = _run_disk(d, tmp_path)
    assert s["frames"] == 2 and not s["failed_frames"]
    assert any("skin" in w for w in s["warnings"])


def test_recording_holds_the_failed_frame(corrupt_run):
    """The failed frame is in the recording: an ERROR line naming it and its file on the run log
    at that frame, no estimate there, the frames around it fitted."""
    from mvpose.record import entity_rows, read_recording

    _, chunks = read_recording(corrupt_run[0] / "r.rrd")
    log = entity_rows(chunks, "log", "TextLog:text")
    failed = [(f, t) for f, t in log if "FAILED" in str(t)]
    assert len(failed) == 1 and failed[0][0] == 32 and "000032.png" in str(failed[0][1]), log
    levels = {f: v for f, v in entity_rows(chunks, "log", "TextLog:level") if "ERROR" in str(v)}
    assert list(levels) == [32], levels
    fitted = sorted(f for f, _ in entity_rows(chunks, "world/skeleton/estimate", "Points3D:positions"))
    assert fitted == [30, 31]


# -- readers never raise anything but InputError on garbage ------------------------------------
_garbage = st.one_of(st.binary(max_size=400), st.text(max_size=400).map(str.encode))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=_garbage)
@example(data=b"-")  # a bare YAML sequence: OpenCV asserted on the first field lookup
@example(data=b"")
def test_readers_survive_garbage(tmp_path, data):
    from mvpose.batch import load_manifest
    from mvpose.io.calibration import load_toml
    from mvpose.io.easymocap import load_easymocap
    from mvpose.io.footage import read_image, read_joints_csv
    from mvpose.synth.bvh import load_bvh

    for name, reader in [("c.toml", load_toml), ("j.csv", read_joints_csv), ("m.bvh", load_bvh),
                         ("i.png", read_image), ("b.toml", load_manifest)]:
        p = tmp_path / name
        p.write_bytes(data)
        try:
            reader(p)
        except MvposeError:
            pass
    y = tmp_path / "y"
    y.mkdir(exist_ok=True)
    (y / "intri.yml").write_bytes(data)
    (y / "extri.yml").write_bytes(data)
    try:
        load_easymocap(y)
    except MvposeError:
        pass
