"""Exports read back by other people's readers: C3D with ezc3d, BVH with bvhio, the TRC's header;
the frame rate travelling from the data to every file; `mvpose export` from a recording; bad input."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose.errors import InputError, MvposeError
from mvpose.export import Motion, check_writable, motion_from_recording, write
from mvpose.export.bvh import HIERARCHY, WORLD_TO_BVH, bvh_text
from mvpose.export.csv import read_csv
from mvpose.export.trc import WORLD_TO_TRC, read_trc
from mvpose.skeleton import JOINT_LIMITS, JOINTS, Skeleton, forward_kinematics, standing_params

ezc3d = pytest.importorskip("ezc3d")
bvhio = pytest.importorskip("bvhio")


def _walk(n: int = 12, seed: int = 0, height: float = 1.8) -> np.ndarray:
    """(n, 15, 3) joints of random poses within the joint limits, turning and moving."""
    rng = np.random.default_rng(seed)
    sk = Skeleton.default(height)
    out = []
    for t in range(n):
        p = standing_params(sk, xy=(0.5 * t / n, -0.2), yaw=0.3 + 0.4 * t)
        for i, (lo, hi) in JOINT_LIMITS.items():
            p[i] = rng.uniform(lo, hi)
        out.append(forward_kinematics(p, sk))
    return np.stack(out)


def _bvh_world(path: Path, n_frames: int) -> dict[str, np.ndarray]:
    """Every joint's world position per frame as bvhio computes it, in world axes (Z up)."""
    root = bvhio.readAsHierarchy(str(path))
    by = {j.Name: j for j, _, _ in root.layout()}
    out = {name: np.zeros((n_frames, 3)) for name in by}
    for k in range(n_frames):
        root.loadPose(k)
        for name, j in by.items():
            q = j.PositionWorld
            out[name][k] = np.array([q.x, q.y, q.z]) @ WORLD_TO_BVH  # BVH -> world
    return out


# ------------------------------------------------------------------------------------------
# the writers on joints from the skeleton's forward kinematics
# ------------------------------------------------------------------------------------------
def test_c3d_read_back_with_ezc3d(tmp_path):
    J = _walk(10)
    J[4] = np.nan  # a frame that was not fitted
    m = Motion(np.arange(10) + 100, J, 50.0)
    write({"c3d": tmp_path / "j.c3d"}, m)
    c = ezc3d.c3d(str(tmp_path / "j.c3d"))
    P = c["parameters"]["POINT"]
    assert list(P["LABELS"]["value"]) == list(JOINTS)
    assert float(P["RATE"]["value"][0]) == 50.0 and P["UNITS"]["value"][0].strip() == "mm"
    pts = c["data"]["points"]
    assert pts.shape == (4, 15, 10)
    ok = np.arange(10) != 4
    got = np.transpose(pts[:3], (2, 1, 0)) / 1000.0
    assert np.max(np.linalg.norm(got[ok] - J[ok], axis=-1)) < 5e-5  # float32 millimetres
    assert np.all(np.isnan(got[4])) and np.all(c["data"]["meta_points"]["residuals"][0, :, 4] == -1)
    assert np.all(c["data"]["meta_points"]["residuals"][0, :, ok] >= 0)
    assert not list(tmp_path.glob(".*"))  # written atomically, nothing left beside it


def test_bvh_read_back_with_bvhio_reproduces_the_joints(tmp_path):
    J = _walk(16, seed=3)
    m = Motion(np.arange(16), J, 50.0)
    write({"bvh": tmp_path / "j.bvh"}, m)
    text = (tmp_path / "j.bvh").read_text()
    assert "Frames: 16" in text and "Frame Time: 0.02000000" in text
    assert text.count("End Site") == 5  # hands, feet, head
    for name in ("left_ankle", "right_ankle", "left_hand", "right_hand", "head"):
        block = text.split(f"JOINT {name}\n", 1)[1].split("JOINT", 1)[0]
        assert "End Site" in block, name
    assert bvhio.readAsBvh(str(tmp_path / "j.bvh")).FrameTime == pytest.approx(0.02)
    world = _bvh_world(tmp_path / "j.bvh", 16)
    assert set(JOINTS) <= set(world)
    err = max(np.max(np.linalg.norm(world[n] - J[:, i], axis=1)) for i, n in enumerate(JOINTS))
    assert err < 1e-3, err * 1000
    assert err < 1e-5  # in fact exact to the decimals written


def test_bvh_offsets_are_the_fitted_bone_lengths_and_knees_bend_about_x(tmp_path):
    sk = Skeleton.default(1.62)
    J = _walk(6, seed=5, height=1.62)
    text, err = bvh_text(Motion(np.arange(6), J, 25.0))
    assert err < 1e-5
    lines = text.splitlines()
    off = {}
    for i, ln in enumerate(lines):
        if ln.strip().startswith(("JOINT", "ROOT")):
            off[ln.split()[1]] = np.array([float(v) for v in lines[i + 2].split()[1:]])
    assert np.linalg.norm(off["left_knee"]) == pytest.approx(sk.lengths["left_thigh"], abs=1e-6)
    assert np.linalg.norm(off["left_ankle"]) == pytest.approx(sk.lengths["left_shin"], abs=1e-6)
    assert np.linalg.norm(off["right_hand"]) == pytest.approx(sk.lengths["right_forearm"], abs=1e-6)
    assert np.allclose(off["left_knee"], [0, -sk.lengths["left_thigh"], 0], atol=1e-6)  # Y up
    # a knee's or elbow's rotation is a pure Xrotation (the hinge), as in the model
    names = [j.name for j in HIERARCHY]
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[lines.index("MOTION") + 3:]])
    for joint in ("left_knee", "right_knee", "left_elbow", "right_elbow"):
        k = 6 + 3 * (names.index(joint) - 1)  # after the root's 6 channels, Z Y X per joint
        assert np.max(np.abs(rows[:, k:k + 2])) < 1e-3, joint
        assert np.max(np.abs(rows[:, k + 2])) > 1.0, joint


def test_bvh_with_changing_bone_lengths_warns(tmp_path):
    J = np.concatenate([_walk(4, seed=1, height=1.70), _walk(4, seed=2, height=1.76)])
    notes = write({"bvh": tmp_path / "j.bvh"}, Motion(np.arange(8), J, 25.0))
    assert len(notes) == 1 and "differ from the fit" in notes[0]


def test_trc_header_rate_markers_and_axes(tmp_path):
    J = _walk(5)
    frames = np.array([10, 12, 14, 18, 20])  # every second frame of a 60 fps capture, frame 16 missing
    write({"trc": tmp_path / "j.trc"}, Motion(frames, J, 60.0))
    lines = (tmp_path / "j.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    head = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    assert set(head) == {"DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                         "OrigDataStartFrame", "OrigNumFrames"}
    assert float(head["DataRate"]) == 30.0 and float(head["CameraRate"]) == 30.0 and float(head["OrigDataRate"]) == 30.0
    assert head["NumFrames"] == "6" and head["NumMarkers"] == "15" and head["Units"] == "m"
    assert [s for s in lines[3].split("\t")[2:] if s] == list(JOINTS)
    rows = [ln.split("\t") for ln in lines[6:]]
    assert [int(r[0]) for r in rows] == [10, 12, 14, 16, 18, 20]
    assert [float(r[1]) for r in rows] == pytest.approx([f / 60.0 for f in (10, 12, 14, 16, 18, 20)], abs=1e-6)
    assert all(v == "" for v in rows[3][2:])  # the missing frame: empty fields
    # OpenSim's Y up: TRC (X, Y, Z) = world (y, z, x); the pelvis height is the TRC's Y
    assert float(rows[0][3]) == pytest.approx(J[0, 0, 2], abs=1e-6)
    names, fr, P, rate = read_trc(tmp_path / "j.trc")
    assert names == list(JOINTS) and rate == 30.0 and fr.tolist() == [10, 12, 14, 16, 18, 20]
    np.testing.assert_allclose(P[[0, 1, 2, 4, 5]], J, atol=1e-6)
    assert np.allclose(WORLD_TO_TRC @ WORLD_TO_TRC.T, np.eye(3)) and np.linalg.det(WORLD_TO_TRC) == pytest.approx(1)


def test_motion_grid():
    m = Motion([4, 0, 2], np.zeros((3, 15, 3)), 50.0)
    assert m.frames.tolist() == [0, 2, 4] and m.step == 2 and m.rate == 25.0
    r = Motion([0, 1, 3], np.zeros((3, 15, 3)), 50.0).regular()
    assert r.frames.tolist() == [0, 1, 2, 3] and np.isnan(r.joints[2]).all() and r.rate == 50.0
    with pytest.raises(MvposeError):
        Motion([0], np.zeros((1, 15, 3)), 0.0)


def test_unwritable_path_is_a_one_line_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        check_writable([tmp_path / "file" / "j.c3d"])
    with pytest.raises(InputError, match="cannot write the BVH file"):
        write({"bvh": tmp_path / "file" / "j.bvh"}, Motion(np.arange(3), _walk(3), 25.0))
    with pytest.raises(InputError, match="is a folder"):
        check_writable([tmp_path])


# ------------------------------------------------------------------------------------------
# the frame rate travels with the data
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def seq50(tmp_path_factory) -> Path:
    """4 frames at 50 fps, 3 cameras, 640x360, written by the CLI (so capture.json is too)."""
    d = tmp_path_factory.mktemp("exports") / "seq"
    p = _cli("synth", d, "--frames", "0:4", "--fps", "50", "--cameras", "3", "--size", "640x360", "--seed", "2", "-q")
    assert p.returncode == 0, p.stderr
    return d


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mvpose", *map(str, args)], capture_output=True, text=True, timeout=300)


def _one_line_error(p) -> str:
    assert p.returncode == 1, p.stdout + p.stderr
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in p.stderr and len(err) == 1 and err[0].startswith("error: "), p.stderr
    return err[0]


def test_synth_writes_its_rate_and_the_reader_takes_it(seq50, tmp_path):
    from mvpose.io.footage import open_footage

    assert json.loads((seq50 / "capture.json").read_text())["fps"] == 50.0
    f = open_footage(seq50)
    assert (f.fps, f.fps_source) == (50.0, "capture.json")
    bad = tmp_path / "bad"
    shutil.copytree(seq50, bad)
    (bad / "capture.json").write_text('{"fps": "fast"}')
    with pytest.raises(InputError, match="capture.json: fps must be a positive number"):
        open_footage(bad)
    (bad / "capture.json").unlink()
    f = open_footage(bad)
    assert (f.fps, f.fps_source) == (25.0, "default")


def test_videos_carry_their_rate(seq50, tmp_path):
    from mvpose.io.footage import open_footage

    d = tmp_path / "vid"
    d.mkdir()
    shutil.copy(seq50 / "calibration.toml", d)
    for cam in ("cam1", "cam2", "cam3"):
        files = sorted((seq50 / "images" / cam).glob("*.png"))
        w = cv2.VideoWriter(str(d / f"{cam}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 360))
        for fp in files:
            w.write(cv2.imread(str(fp)))
        w.release()
    f = open_footage(d)
    assert f.fps == pytest.approx(30.0) and f.fps_source == "video"


def test_run_exports_every_format_at_the_data_rate_and_export_rebuilds_them(seq50, tmp_path):
    out = {k: tmp_path / f"j.{k}" for k in ("csv", "trc", "c3d", "bvh")}
    p = _cli("run", "--data", seq50, "--save", tmp_path / "r.rrd", "--summary", tmp_path / "s.json", "-q",
             *[a for k, v in out.items() for a in (f"--{k}", v)])
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["frame_rate"] == 50.0 and s["frame_rate_source"] == "capture.json"
    frames, J = read_csv(out["csv"])
    assert frames.tolist() == [0, 1, 2, 3]
    assert float((out["trc"]).read_text().splitlines()[2].split("\t")[0]) == 50.0
    c = ezc3d.c3d(str(out["c3d"]))
    assert float(c["parameters"]["POINT"]["RATE"]["value"][0]) == 50.0
    assert np.max(np.abs(np.transpose(c["data"]["points"][:3], (2, 1, 0)) / 1000 - J)) < 5e-4
    world = _bvh_world(out["bvh"], 4)
    assert max(np.max(np.linalg.norm(world[n] - J[:, i], axis=1)) for i, n in enumerate(JOINTS)) < 1e-3
    # the recording: a time timeline in seconds beside frame
    from mvpose.record import entity_arrays, read_recording

    _, chunks = read_recording(tmp_path / "r.rrd")
    times = [ch.times for ch in chunks if ch.entity == "/world/skeleton/estimate"]
    assert times and all("time" in t for t in times)
    f_, t_ = np.concatenate([t["frame"] for t in times]), np.concatenate([t["time"] for t in times])
    np.testing.assert_allclose(t_ * 1e-9, f_ / 50.0)
    assert len(entity_arrays(chunks, "world/skeleton/estimate", "Points3D:positions")) == 4
    # mvpose export: the same files from the recording (float32 in the recording: to 1e-6 m)
    m, where = motion_from_recording(tmp_path / "r.rrd")
    assert m.fps == 50.0 and "summary" in where and m.frames.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(m.joints, J, atol=2e-6)
    again = {k: tmp_path / f"again.{k}" for k in out}
    p = _cli("export", tmp_path / "r.rrd", *[a for k, v in again.items() for a in (f"--{k}", v)])
    assert p.returncode == 0, p.stderr
    assert "4 frames at 50 fps" in p.stdout
    assert again["trc"].read_text().splitlines()[1:5] == out["trc"].read_text().splitlines()[1:5]
    np.testing.assert_allclose(read_csv(again["csv"])[1], J, atol=2e-6)
    world2 = _bvh_world(again["bvh"], 4)
    assert max(np.max(np.linalg.norm(world2[n] - J[:, i], axis=1)) for i, n in enumerate(JOINTS)) < 1e-3
    # --fps overrides the data's rate
    p = _cli("export", tmp_path / "r.rrd", "--trc", tmp_path / "o.trc", "--fps", "100")
    assert p.returncode == 0 and (tmp_path / "o.trc").read_text().splitlines()[2].startswith("100\t100\t4\t15\tm")


def test_bad_outputs_and_recordings_give_one_line_errors(seq50, tmp_path):
    (tmp_path / "file").write_text("x")
    # an unwritable export path is refused before the run starts (no recording left behind)
    e = _one_line_error(_cli("run", "--data", seq50, "--save", tmp_path / "r.rrd", "--c3d", tmp_path / "file" / "j.c3d", "-q"))
    assert "file/j.c3d" in e and not (tmp_path / "r.rrd").exists()
    # C3D / BVH need the fit
    e = _one_line_error(_cli("run", "--data", seq50, "--no-fit", "--save", tmp_path / "n.rrd", "--bvh", tmp_path / "j.bvh", "-q"))
    assert "--no-fit" in e
    # a recording without fitted joints
    p = _cli("run", "--data", seq50, "--frames", "0:2", "--no-fit", "--save", tmp_path / "nofit.rrd", "-q")
    assert p.returncode == 0, p.stderr
    e = _one_line_error(_cli("export", tmp_path / "nofit.rrd", "--bvh", tmp_path / "x.bvh"))
    assert "nofit.rrd" in e and "no fitted joints" in e and not (tmp_path / "x.bvh").exists()
    # not a recording, a missing one, no output named
    e = _one_line_error(_cli("export", tmp_path / "file", "--csv", tmp_path / "x.csv"))
    assert "not a readable Rerun recording" in e
    assert "not found" in _one_line_error(_cli("export", tmp_path / "missing.rrd", "--csv", tmp_path / "x.csv"))
    assert "name at least one output" in _one_line_error(_cli("export", tmp_path / "nofit.rrd"))
    e = _one_line_error(_cli("export", tmp_path / "nofit.rrd", "--trc", tmp_path / "file" / "x.trc"))
    assert "file/x.trc" in e
