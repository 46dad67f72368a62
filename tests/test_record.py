"""The recorder: entity layout, blueprint, determinism, atomic files, inspect, size, snapshots.

Built on synthetic inputs (tests/fake_run.py) so it does not depend on the other stages; the
real pipeline's snapshot reads the small run of tests/conftest.py.

Regenerate the snapshots: ``MVPOSE_UPDATE_SNAPSHOTS=1 python -m pytest tests/test_record.py -q``.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fake_run  # noqa: E402
import snapshot_tools  # noqa: E402
from mvpose import record  # noqa: E402
from mvpose.errors import InputError  # noqa: E402
from mvpose.inspect import format_inspect, inspect, print_inspect  # noqa: E402
from mvpose.skeleton import Skeleton, forward_kinematics, standing_params  # noqa: E402

RERUN = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
ROOT = Path(__file__).resolve().parent.parent


def _record(path, frames=3, iterations=12, size=(320, 240), perturb=None, detail="full", **kw):
    rig = fake_run.make_rig(3, size)
    rec = record.Recorder(rig, save=path, description_md="# test run\n", detail=detail, **kw)
    times = fake_run.run_fake(rec, rig, frames=frames, iterations=iterations, perturb=perturb)
    rec.close()
    return times


@pytest.fixture(scope="module")
def small_rrd(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "small.rrd"
    _record(p)
    return p


def test_fk_batch_matches_forward_kinematics():
    sk = Skeleton.default(1.8)
    rng = np.random.default_rng(3)
    P = standing_params(sk)[None] + rng.normal(0, 0.4, (20, 29))
    J = record.fk_batch(P, sk)
    for p, j in zip(P, J):
        np.testing.assert_allclose(j, forward_kinematics(p, sk), atol=1e-12)
    # restricted to one chain: the chain's joints agree
    Jl = record.fk_batch(P, sk, ("left_forearm",))
    idx = [0, 7, 9, 10, 11]  # pelvis, neck, left shoulder, elbow, hand
    np.testing.assert_allclose(Jl[:, idx], J[:, idx], atol=1e-12)


def test_entity_layout_matches_table(small_rrd):
    info = inspect(small_rrd)
    assert info["unknown_entities"] == []
    table = {p: a for p, a, _ in record.entity_table()}
    assert set(info["table"]) == set(table), set(table) ^ set(info["table"])
    for path, e in info["entities"].items():
        allowed = {x.strip() for x in table[e["pattern"]].replace(" or ", ", ").split(",")}
        assert set(e["archetypes"]) <= allowed, (path, e["archetypes"], allowed)
    assert info["frames"] == 3 and info["frame_range"] == [0, 2]
    assert sorted(info["cameras"]) == ["cam0", "cam1", "cam2"]
    assert info["cameras"]["cam0"]["resolution"] == [320, 240]
    # the docstring table lists the same patterns
    for p, _, _ in record.entity_table():
        assert f"``{p}``" in record.__doc__, p
    text = format_inspect(info)
    assert "world/cameras/<cam>/search/simplex" in text and "mean joint error" in text


def test_only_record_imports_rerun():
    offenders = [str(f.relative_to(ROOT)) for f in (ROOT / "mvpose").rglob("*.py")
                 if f.name != "record.py" and any(l.strip().startswith(("import rerun", "from rerun"))
                                                  for l in f.read_text(encoding="utf-8").splitlines())]
    assert offenders == []


def test_iteration_timeline_is_monotonic(small_rrd):
    _, chunks = record.read_recording(small_rrd)
    ticks = []
    for st in ("torso", "head", "left_arm"):
        ticks += [t for t, _ in record.entity_rows(chunks, f"optimizer/{st}/cost", "Scalars:scalars", "iteration") if t is not None]
    assert len(ticks) == len(set(ticks)) == 3 * 3 * 12
    frames = record.entity_rows(chunks, "log", "TextLog:text", "iteration")
    its = [t for t, _ in frames]
    assert its == sorted(its)
    # images sit at the start of their frame on the iteration timeline, results after the searches
    img = [t for t, _ in record.entity_rows(chunks, "world/cameras/cam0/image", "EncodedImage:media_type", "iteration")]
    est = [t for t, _ in record.entity_rows(chunks, "world/skeleton/estimate", "Points3D:keypoint_ids", "iteration")]
    assert img == [0, 73, 146] and est == [72, 145, 218]


def test_blueprint_embedded_with_named_views(small_rrd):
    from rerun.chunk import RrdReader

    r = RrdReader(small_rrd)
    assert len(r.blueprints()) == 1
    names, origins = [], []
    for ch in r.stream(store=r.blueprints()[0]).to_chunks():
        rb = ch.to_record_batch()
        for f in rb.schema:
            if f.name == "ViewBlueprint:display_name":
                names += [v[0] for v in rb.column(f.name).to_pylist() if v]
            if f.name.endswith(":space_origin"):
                origins += [v[0] for v in rb.column(f.name).to_pylist() if v]
    assert {"Camera cam0", "Camera cam1", "Camera cam2", "3D: cameras and skeletons", "Joint errors (mm)",
            "Optimiser cost", "Run log", "About this run"} <= set(names), names
    assert not set(names) & set(origins)


@pytest.mark.skipif(RERUN is None, reason="rerun CLI not found")
def test_deterministic_and_valid(tmp_path):
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    _record(a)
    _record(b)
    for p in (a, b):
        r = subprocess.run([RERUN, "rrd", "verify", str(p)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    r = subprocess.run([RERUN, "rrd", "compare", "--unordered", str(a), str(b)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.skipif(RERUN is None, reason="rerun CLI not found")
def test_timing_never_enters_the_recording(tmp_path):
    """Different wall-clock seconds and summaries with times still give equal recordings."""
    paths = []
    for k, secs in enumerate((0.1, 7.5)):
        p = tmp_path / f"t{k}.rrd"
        rig = fake_run.make_rig(2, (160, 120))
        rec = record.Recorder(rig, save=p)
        rec.log_setup(rig)
        rec.log_frame(0, {}, seconds={"features": secs}, warnings=())
        rec.log_summary({"frames": 1, "seconds_per_frame": {"total": secs}, "x": {"fit_seconds": secs, "total_time": secs,
                                                                                    "error_mm": 3.0}})
        rec.close()
        paths.append(p)
    r = subprocess.run([RERUN, "rrd", "compare", "--unordered", *map(str, paths)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    s = inspect(paths[0])["summary"]
    assert s == {"frames": 1, "x": {"error_mm": 3.0}}


def test_deterministic_summary_rule():
    s = {"seconds_per_frame": 1, "seconds_per_frame_detail": {}, "error_mm": {"mean": 2}, "fps": 3, "wall_time": 4,
         "timing": 5, "interrupted": False, "frames": 2, "stage_time_s": 1, "times": [1]}
    assert record.deterministic_summary(s) == {"error_mm": {"mean": 2}, "interrupted": False, "frames": 2}


def test_close_is_atomic(tmp_path):
    target = tmp_path / "out.rrd"
    rig = fake_run.make_rig(2, (160, 120))
    rec = record.Recorder(rig, save=target)
    rec.log_setup(rig)
    rec.log_frame(0, {c.name: np.zeros((120, 160, 3), np.uint8) for c in rig})
    assert not target.exists()  # only the hidden temporary exists while recording
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.rrd.")]
    rec.close()
    assert target.is_file() and inspect(target)["frames"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["out.rrd"]
    assert (target.stat().st_mode & 0o777) != 0o600


def test_abort_keeps_valid_file_or_removes_it(tmp_path):
    rig = fake_run.make_rig(2, (160, 120))
    kept = tmp_path / "kept.rrd"
    rec = record.Recorder(rig, save=kept)
    rec.log_setup(rig)
    for f in range(2):
        rec.log_frame(f, {c.name: np.zeros((120, 160, 3), np.uint8) for c in rig})
    rec.abort()
    info = inspect(kept)
    assert info["frames"] == 2
    gone = tmp_path / "gone.rrd"
    rec = record.Recorder(rig, save=gone)
    rec.log_setup(rig)
    rec.abort(keep=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.rrd"]


def test_crash_never_leaves_a_file_at_the_target(tmp_path):
    target = tmp_path / "crash.rrd"
    code = textwrap.dedent(f"""
        import sys, os, numpy as np
        sys.path.insert(0, {str(ROOT)!r}); sys.path.insert(0, {str(ROOT / 'tests')!r})
        import fake_run
        from mvpose.record import Recorder
        rig = fake_run.make_rig(2, (160, 120))
        rec = Recorder(rig, save={str(target)!r})
        rec.log_setup(rig)
        rec.log_frame(0, {{c.name: np.zeros((120, 160, 3), np.uint8) for c in rig}})
        os._exit(3) if sys.argv[1] == "hard" else (_ for _ in ()).throw(RuntimeError("boom"))
    """)
    for mode in ("hard", "exception"):
        r = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True)
        assert r.returncode != 0
        assert not target.exists(), mode
    # an uncaught exception runs atexit: the temporary is cleaned up as well
    leftovers = [p for p in tmp_path.iterdir()]
    assert len(leftovers) <= 1  # the os._exit one may stay behind as a hidden .crash.rrd.*.tmp
    assert all(p.name.startswith(".crash.rrd.") for p in leftovers)


@pytest.mark.parametrize("content", [b"", os.urandom(5000), b"RRF2" + os.urandom(200)])
def test_inspect_rejects_non_recordings(tmp_path, content):
    p = tmp_path / "bad.rrd"
    p.write_bytes(content)
    with pytest.raises(InputError) as e:
        inspect(p)
    msg = str(e.value)
    assert str(p) in msg and "\n" not in msg


def test_inspect_rejects_missing_and_folders(tmp_path):
    for p in (tmp_path / "nope.rrd", tmp_path):
        with pytest.raises(InputError) as e:
            print_inspect(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_summary_readable_by_inspect(small_rrd, capsys):
    info = print_inspect(small_rrd)
    out = capsys.readouterr().out
    assert info["summary"]["frames"] == 3 and "seconds_per_frame" not in info["summary"]
    assert "mean joint error" in out and "embedded default blueprint: yes" in out
    # the bytes of every entity, in the file (about) and in memory; they add up to less than the file
    assert "bytes in the file" in out and "the rest of the file" in out
    stored = [e["stored_bytes"] for e in info["entities"].values()]
    assert all(b > 0 for b in stored) and sum(stored) < info["size_bytes"]
    assert info["entities"]["world/cameras/cam0/image"]["bytes"] > 3 * 2_000  # three 320x240 JPEGs


def test_size_at_1080p(tmp_path):
    """3 cameras at 1920x1080 with 150 NM iterations per stage: the size of 50 frames,
    extrapolated from 8 (the static part counted in each), stays under 100 MB. (How fast a frame
    is logged is the benchmark's to measure: ``mvpose bench``.)"""
    p = tmp_path / "hd.rrd"
    n = 8
    _record(p, frames=n, iterations=150, size=(1920, 1080))
    est_50 = p.stat().st_size / n * 50
    print(f"\n1080p x3: {p.stat().st_size / 1e6:.1f} MB for {n} frames -> {est_50 / 1e6:.0f} MB for 50")
    assert est_50 < 100e6


# -- what a recording holds: masks as outlines, levels of detail, video -------------------------
def test_mask_outline_draws_the_mask_back():
    """A mask with a hole and an island in the hole: the outline fills back to within a pixel of
    the boundary, the hole empty and the island full, in far fewer vertices than pixels."""
    yy, xx = np.mgrid[0:120, 0:160]
    r = np.hypot(xx - 80, yy - 60)
    mask = (r < 50) & ~((r > 20) & (r < 35)) | ((xx - 10) ** 2 + (yy - 10) ** 2 < 16)
    polys = record.mask_outline(mask)
    back = record.outline_mask(polys, (160, 120))
    assert back[60, 80] and not back[60, 80 + 27] and back[60, 80 + 45] and back[10, 10]
    edge = mask ^ np.roll(mask, 1, 0) | mask ^ np.roll(mask, 1, 1)
    wrong = back ^ mask
    assert wrong.sum() < 0.5 * edge.sum()  # only boundary pixels differ, and few of them
    near = cv2.dilate(edge.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert not (wrong & ~near).any()
    assert sum(len(p) for p in polys) < 0.5 * edge.sum()
    assert len(polys) == 4 and all(np.allclose(p[0], p[-1]) for p in polys)  # 2 outer, 1 hole, island last
    assert record.mask_outline(np.zeros((10, 10), bool)) == []


def test_mask_outline_is_traced_as_on_the_whole_image():
    """The outline is traced on the mask's bounding box: the same polygons as OpenCV's contours
    of the whole image (random masks, some touching the image border, with holes and specks)."""
    rng = np.random.default_rng(5)
    for _ in range(60):
        m = np.zeros((90, 130), np.uint8)
        for _ in range(rng.integers(1, 5)):
            cv2.ellipse(m, (int(rng.integers(0, 130)), int(rng.integers(0, 90))),
                        (int(rng.integers(2, 25)), int(rng.integers(2, 25))), float(rng.integers(0, 180)), 0, 360, 1, -1)
        m[rng.random(m.shape) < 0.01] ^= 1
        want = record.contour_polygons(*cv2.findContours(m, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE))
        got = record.mask_outline(m.astype(bool))
        assert len(got) == len(want)
        for g, w in zip(got, want):  # the same polygons, in the same order and turning the same way
            assert np.array_equal(g, w)

def test_levels_of_detail(tmp_path):
    """``full`` holds every search, ``default`` those of every 10th frame and of flagged frames,
    ``light`` no features, searches or optimiser figures, but images, outlines, skeletons, errors
    and the self-check."""
    held = {}
    for level in ("full", "default", "light"):
        p = tmp_path / f"{level}.rrd"
        rig = fake_run.make_rig(2, (160, 120))
        rec = record.Recorder(rig, save=p, detail=level)
        fake_run.run_fake(rec, rig, frames=12, iterations=5, flagged=(3,))
        rec.close()
        _, chunks = record.read_recording(p)
        held[level] = info = inspect(p)
        samples = sorted(t for t, _ in record.entity_rows(chunks, "world/cameras/cam0/search/samples", "Points2D:positions"))
        held[level]["sample_frames"] = samples
        assert {"world/cameras/cam0/image", "world/cameras/cam0/silhouette", "world/cameras/cam0/skeleton",
                "world/skeleton/estimate", "errors/mean", "fit_quality/mean", "fit_quality/cam0/iou"} <= set(info["entities"])
    assert held["full"]["sample_frames"] == list(range(12))
    assert held["default"]["sample_frames"] == [0, 3, 10]
    assert held["light"]["sample_frames"] == []
    light = set(held["light"]["entities"])
    assert not {e for e in light if e.endswith(("/skin", "/contour", "/keypoints", "/skin_ellipses")) or "/search/" in e}
    assert not {e for e in light if e.startswith("optimizer/") and held["light"]["entities"][e]["rows"] > 1}
    sizes = [held[k]["size_bytes"] for k in ("full", "default", "light")]
    assert sizes[0] > sizes[1] > sizes[2]
    with pytest.raises(ValueError):
        record.Recorder(fake_run.make_rig(2, (160, 120)), detail="everything")
    from mvpose.options import OptionError, parse_detail

    assert parse_detail("Light") == "light"
    with pytest.raises(OptionError, match="--detail"):
        parse_detail("everything")


DEMO_VIDEO = ROOT.parent / "shared" / "data" / "real" / "pose2sim_demo" / "videos" / "cam01.mp4"


@pytest.mark.skipif(not DEMO_VIDEO.is_file(), reason="the Pose2Sim demo (../shared/data) is not here")
def test_video_input_is_logged_as_the_video_itself(tmp_path):
    """A camera with a video: its file once (the user's own bytes) and per frame a reference to
    the video frame the pipeline read (frame f at the video's f-th presentation time); its images
    are not logged; the other camera's are, as JPEG."""
    from mvpose.cameras import Camera, Rig

    cams = (Camera.look_at("cam01", (4.0, 0.0, 1.6), (0.0, 0.0, 1.0), 900.0, (1080, 1920)),
            Camera.look_at("cam02", (0.0, 4.0, 1.6), (0.0, 0.0, 1.0), 900.0, (1080, 1920)))
    rig = Rig(cams)
    p = tmp_path / "video.rrd"
    rec = record.Recorder(rig, save=p, videos={"cam01": DEMO_VIDEO})
    rec.log_setup(rig)
    for f in (0, 2, 5):
        rec.log_frame(f, {c.name: np.zeros((16, 16, 3), np.uint8) for c in rig})
    rec.close()
    _, chunks = record.read_recording(p)
    blob = record.entity_arrays(chunks, "world/cameras/cam01/image", "AssetVideo:blob")
    assert len(blob) == 1 and blob[0][0] is None and blob[0][1].astype(np.uint8).tobytes() == DEMO_VIDEO.read_bytes()
    refs = record.entity_rows(chunks, "world/cameras/cam01/image", "VideoFrameReference:timestamp")
    assert [(t, v[0]) for t, v in refs] == [(0, 0), (2, 33333333), (5, 83333333)]  # 60 fps
    assert record.entity_rows(chunks, "world/cameras/cam01/image", "EncodedImage:blob") == []
    assert [t for t, _ in record.entity_rows(chunks, "world/cameras/cam02/image", "EncodedImage:media_type")] == [0, 2, 5]
    info = inspect(p)
    assert info["entities"]["world/cameras/cam01/image"]["stored_bytes"] > 0.95 * DEMO_VIDEO.stat().st_size


@pytest.mark.skipif(not DEMO_VIDEO.is_file(), reason="the Pose2Sim demo (../shared/data) is not here")
def test_footage_names_the_videos_the_viewer_decodes(tmp_path):
    """H.264 MP4s are carried as they are; an MPEG-4 part 2 MP4 (OpenCV's 'mp4v') is not."""
    from mvpose.io.footage import _open_stream

    shutil.copy(DEMO_VIDEO, tmp_path / "cam01.mp4")
    w = cv2.VideoWriter(str(tmp_path / "cam02.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25, (64, 48))
    for k in range(3):
        w.write(np.full((48, 64, 3), 40 * k, np.uint8))
    w.release()
    h264, mpeg4 = _open_stream(tmp_path, "cam01"), _open_stream(tmp_path, "cam02")
    assert h264.video_codec in ("h264", "avc1") and h264.recordable
    assert mpeg4.video_codec in ("mp4v", "FMP4") and not mpeg4.recordable


# -- snapshots ---------------------------------------------------------------------------------
def test_snapshot_fake_run(small_rrd):
    snapshot_tools.check_snapshot("fake_run", snapshot_tools.extract(small_rrd))


def test_snapshot_catches_a_perturbed_array(small_rrd, tmp_path):
    """A recording with one perturbed logged array differs from the snapshot: a silhouette with
    one pixel flipped (exact hash), and an ellipse moved by half a pixel (beyond the tolerance)."""
    expected = snapshot_tools.extract(small_rrd)

    def flip_pixel(frame, cam, vf):
        if frame == 1 and cam == "cam2":
            m = vf.silhouette.mask.copy()
            m[5, 5] = ~m[5, 5]
            vf = dataclasses.replace(vf, silhouette=dataclasses.replace(vf.silhouette, mask=m))
        return vf

    def move_ellipse(frame, cam, vf):
        if frame == 2 and cam == "cam0":
            e = vf.skin.ellipses[0]
            e2 = dataclasses.replace(e, center=e.center + [0.5, 0.0])
            vf = dataclasses.replace(vf, skin=dataclasses.replace(vf.skin, ellipses=(e2,)))
        return vf

    for name, fn, where in (("pixel", flip_pixel, "views.cam2.1.silhouette"), ("ellipse", move_ellipse, "views.cam0.2.ellipses[0].center_x")):
        p = tmp_path / f"{name}.rrd"
        _record(p, perturb=fn)
        diffs = snapshot_tools.compare(snapshot_tools.extract(p), expected)
        assert diffs and all(d.startswith(where) for d in diffs), diffs
    # and the perturbation of an extracted copy is caught too, while float32 noise is not
    actual = snapshot_tools.extract(small_rrd)
    est = actual["joints"]["estimate"]["0"]["pelvis"]
    est[2] += 1e-7
    assert snapshot_tools.compare(actual, expected) == []
    est[2] += 0.01
    assert snapshot_tools.compare(actual, expected) == ["joints.estimate.0.pelvis[2]: "
                                                        + snapshot_tools.compare(actual, expected)[0].split(": ", 1)[1]]


def test_snapshot_pipeline_small_sequence(small_run):
    """The whole pipeline on the small run (tests/conftest.py: 6 frames, 3 views at 640x360),
    recorded and compared with its snapshot; a missing or unreadable snapshot fails."""
    snapshot_tools.check_snapshot("pipeline_small", snapshot_tools.extract(small_run.recording))


def test_pipeline_snapshot_holds_every_kind_of_figure_and_catches_a_perturbed_one(small_run):
    """The pipeline snapshot holds per view and frame the silhouette, skin, ellipses and contour
    labels, per stage and frame the search figures, per frame the joints and errors; changing any
    one of them (an exact figure, or a float beyond the tolerance) is caught at its path, while
    float32 noise is not."""
    import copy
    import json

    path = snapshot_tools.snapshot_path("pipeline_small")
    assert path.is_file(), f"no pipeline snapshot {path}"
    expected = json.loads(path.read_text(encoding="utf-8"))
    actual = snapshot_tools.extract(small_run.recording)
    frames = [str(f) for f in range(6)]
    assert actual["frames"] == list(range(6)) and actual["cameras"] == ["cam3", "cam5", "cam7"]
    for cam in actual["cameras"]:
        assert list(actual["views"][cam]) == frames
        for f in frames:
            v = actual["views"][cam][f]
            assert v["silhouette_area"] > 1000 and "skin_sha1" in v and v["contour_labels"], (cam, f)
            if cam != "cam7":  # the person is farthest from cam7: no skin region big enough at 640x360
                assert v["skin_area"] > 0 and v["ellipses"], (cam, f)
    assert set(actual["stages"]) == {"torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"}
    assert all(list(st["frames"]) == frames for st in actual["stages"].values())
    assert list(actual["joints"]["estimate"]) == frames and len(actual["joints"]["estimate"]["0"]) == 15
    assert list(actual["errors_mm"]) == frames
    cases = [
        (("views", "cam5", "3", "silhouette_sha1"), lambda v: "0" * 16),
        (("views", "cam7", "1", "skin_area"), lambda v: v + 1),
        (("views", "cam3", "2", "ellipses", 0, "center_x"), lambda v: v + 0.5),
        (("views", "cam3", "4", "contour_labels", "torso"), lambda v: v - 1),
        (("stages", "left_leg", "frames", "5", "iterations"), lambda v: v + 1),
        (("stages", "torso", "frames", "0", "final_cost"), lambda v: v * 1.01),
        (("joints", "estimate", "2", "left_ankle", 2), lambda v: v + 0.002),  # 2 mm
        (("errors_mm", "4", "mean"), lambda v: v + 0.1),
    ]
    for keys, change in cases:
        bad = copy.deepcopy(actual)
        node = bad
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = change(node[keys[-1]])
        diffs = snapshot_tools.compare(json.loads(json.dumps(bad)), expected)
        want = _snapshot_path(keys)
        assert len(diffs) == 1 and diffs[0].startswith(want + ":"), (want, diffs)
    noisy = copy.deepcopy(actual)
    noisy["joints"]["estimate"]["2"]["left_ankle"][2] += 1e-7
    noisy["stages"]["torso"]["frames"]["0"]["final_cost"] *= 1 + 1e-6
    assert snapshot_tools.compare(json.loads(json.dumps(noisy)), expected) == []


def _snapshot_path(keys) -> str:
    """compare()'s name of a place in an extracted dict: ``a.b[0].c``."""
    out = ""
    for k in keys:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else str(k))
    return out


def test_a_missing_or_unreadable_snapshot_fails_and_is_never_written_by_default(tmp_path, monkeypatch):
    monkeypatch.delenv(snapshot_tools.UPDATE_ENV, raising=False)
    monkeypatch.setattr(snapshot_tools, "SNAPSHOT_DIR", tmp_path)
    with pytest.raises(AssertionError, match="no snapshot"):
        snapshot_tools.check_snapshot("absent", {"frames": [0]})
    assert not (tmp_path / "absent.json").exists()
    (tmp_path / "broken.json").write_text('{"frames": [0')
    with pytest.raises(AssertionError, match="unreadable snapshot"):
        snapshot_tools.check_snapshot("broken", {"frames": [0]})
    monkeypatch.setenv(snapshot_tools.UPDATE_ENV, "1")  # the explicit flag writes it
    snapshot_tools.check_snapshot("absent", {"frames": [0]})
    assert (tmp_path / "absent.json").is_file()


def test_the_floor_grid_moves_to_the_measured_floor(tmp_path):
    """``world/floor`` is drawn at z = 0, and at the floor a frame measured (a person on a
    platform, mvpose.fit.proportions.floor_height) once one is given: its static rows, read
    back, have every point at that height."""
    def floor_z(p):
        _, chunks = record.read_recording(p)
        rows = record.entity_arrays(chunks, "world/floor", "LineStrips3D:strips")
        assert rows and all(t is None for t, _ in rows)  # static
        return np.unique(rows[-1][1].reshape(-1, 3)[:, 2])

    rig = fake_run.make_rig(2, (160, 120))
    for name, floor, want in (("level", None, 0.0), ("platform", 0.083, 0.083)):
        p = tmp_path / f"{name}.rrd"
        rec = record.Recorder(rig, save=p)
        rec.log_setup(rig)
        rec.log_frame(0, {}, floor=floor)
        rec.log_frame(1, {})
        rec.close()
        assert floor_z(p) == pytest.approx([want])
