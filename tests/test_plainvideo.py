"""From plain videos to a recording: Pose2Sim's session layout as it is (the calibration found in
the session, its camera names paired with the videos'), and ``mvpose masks`` (the tracked person's
clean-up, the files it writes, one line when MediaPipe is missing, and -- where the ``masks``
extra is installed -- its masks on Pose2Sim's demo against the shared ones)."""
from __future__ import annotations

import ast
import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose.errors import InputError
from mvpose.io.footage import camera_names, find_calibration, open_footage
from mvpose.synth.sequence import SynthOptions, SyntheticSequence, write_sequence

PKG = Path(__file__).resolve().parents[1] / "mvpose"
DEMO = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "pose2sim_demo"
CAMS = ("cam3", "cam5", "cam7")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("plainvideo") / "seq"
    write_sequence(SyntheticSequence(SynthOptions(frames=(30, 32, 1), cameras=8, size=(320, 180), select=CAMS, seed=4)), d)
    return d


def _session(seq_dir: Path, tmp: Path, rename=lambda n: n.replace("cam", "cam_0")) -> Path:
    """Pose2Sim's layout: SESSION/S00_Calibration/Calib.toml (cameras renamed) and the footage in
    SESSION/P00/T01/ with a Pose2Sim Config.toml beside it; returns the trial folder."""
    session = tmp / "S00_Session"
    trial = session / "S00_P00_Participant" / "S00_P00_T01_Trial"
    (session / "S00_Calibration").mkdir(parents=True)
    toml = (seq_dir / "calibration.toml").read_text()
    toml = re.sub(r'^name = "([^"]+)"', lambda m: f'name = "{rename(m.group(1))}"', toml, flags=re.M)
    (session / "S00_Calibration" / "Calib.toml").write_text(toml)
    shutil.copytree(seq_dir / "images", trial / "images")
    (trial / "Config.toml").write_text("[project]\nframe_range = []\n")  # Pose2Sim's settings, not a calibration
    (session / "Config.toml").write_text("[project]\n")
    return trial


def test_session_layout_finds_the_calibration_and_pairs_the_cameras(seq_dir, tmp_path):
    trial = _session(seq_dir, tmp_path)
    assert find_calibration(trial) == tmp_path / "S00_Session" / "S00_Calibration" / "Calib.toml"
    f = open_footage(trial)
    assert f.rig.names == list(CAMS)  # the footage's names: masks/<cam>/ and --cameras use them
    said = [w for w in f.warnings if "paired" in w]
    assert said == ["the calibration's camera names are not the footage's: paired in sorted order, as Pose2Sim does: "
                    "cam_03 -> cam3, cam_05 -> cam5, cam_07 -> cam7"]
    plain = open_footage(seq_dir)  # the same cameras as with the calibration's own names
    for a, b in zip(f.rig, plain.rig):
        assert a.name == b.name and np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
    # --cameras by either name
    assert open_footage(trial, cameras=["cam_05", "cam7"]).rig.names == ["cam5", "cam7"]


def test_pairing_is_in_natural_sorted_order_on_both_sides(seq_dir, tmp_path):
    # calibration cam_3 / cam_5 / cam_7 against footage cam3 / cam5 / cam7, reversed names on one side
    trial = _session(seq_dir, tmp_path, rename={"cam3": "z10", "cam5": "z9", "cam7": "z8"}.get)
    f = open_footage(trial)
    said = next(w for w in f.warnings if "paired" in w)
    assert said.endswith("z8 -> cam3, z9 -> cam5, z10 -> cam7")  # z8 < z9 < z10 (numbers by value)


def test_no_pairing_when_the_counts_differ_or_a_shared_name_would_move(seq_dir, tmp_path):
    trial = _session(seq_dir, tmp_path)
    shutil.rmtree(trial / "images" / "cam7")
    with pytest.raises(InputError, match="no image folder or video for camera cam_03"):
        open_footage(trial)
    # a name both sides have must stay itself: cam3 would pair with cam5 here
    other = _session(seq_dir, tmp_path / "b", rename={"cam3": "cam3", "cam5": "cam4", "cam7": "cam2"}.get)
    with pytest.raises(InputError, match="no image folder or video for camera cam"):
        open_footage(other)


def test_calibration_search_nearest_first_and_config_toml_is_not_one(seq_dir, tmp_path):
    trial = _session(seq_dir, tmp_path)
    (trial / "calibration").mkdir()
    shutil.copy(seq_dir / "calibration.toml", trial / "calibration" / "calib_trial.toml")
    assert find_calibration(trial) == trial / "calibration" / "calib_trial.toml"
    lone = tmp_path / "lone"
    (lone / "images").mkdir(parents=True)
    (lone / "Config.toml").write_text("[project]\n")
    with pytest.raises(InputError, match="no calibration found"):
        find_calibration(lone)
    # a sibling whose name merely holds "calib" (as pytest's own folders do) is not a calibration folder
    (tmp_path / "test_calib_check0").mkdir()
    shutil.copy(seq_dir / "calibration.toml", tmp_path / "test_calib_check0" / "calibration.toml")
    with pytest.raises(InputError, match="no calibration found"):
        find_calibration(lone)


def test_camera_names_of_the_footage(tmp_path):
    (tmp_path / "videos").mkdir()
    for n in ("cam10.mp4", "cam2.mp4", "notes.txt"):
        (tmp_path / "videos" / n).write_bytes(b"")
    assert camera_names(tmp_path) == ["cam2", "cam10"]
    flat = tmp_path / "flat"
    for n in ("c1", "c2", "masks", "S00_Calibration", "empty"):
        (flat / n).mkdir(parents=True)
    for n in ("c1", "c2", "masks", "S00_Calibration"):
        cv2.imwrite(str(flat / n / "000000.png"), np.zeros((4, 4), np.uint8))
    assert camera_names(flat) == ["c1", "c2"]


def test_run_says_how_it_paired_the_cameras(seq_dir, tmp_path):
    trial = _session(seq_dir, tmp_path)
    p = subprocess.run([sys.executable, "-m", "mvpose", "run", "--data", str(trial), "--no-fit", "-q",
                        "--save", str(tmp_path / "r.rrd"), "--summary", str(tmp_path / "s.json")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "warning: the calibration's camera names are not the footage's" in p.stderr and "cam_03 -> cam3" in p.stderr
    assert "cam_03 -> cam3" in (tmp_path / "s.json").read_text()


# -- mvpose masks ------------------------------------------------------------------------------------

def _disc(shape, centre, radius) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return ((yy - centre[0]) ** 2 + (xx - centre[1]) ** 2 <= radius ** 2).astype(np.float32)


def test_person_mask_keeps_the_tracked_person_and_cleans_it():
    from mvpose.masks import person_mask

    shape = (200, 300)
    person, other = _disc(shape, (100, 60), 30), _disc(shape, (100, 220), 45)  # the other is larger
    soft = 0.9 * np.maximum(person, other)
    soft[100, 60] = 0.1  # a pinhole: filled
    assert person_mask(soft)[100, 220] and not person_mask(soft)[100, 60 - 25]  # alone: the largest
    tracked = person_mask(soft, previous=person > 0)
    assert tracked[100, 60] and not tracked[100, 220]  # the one near the previous frame's person
    assert abs(int(tracked.sum()) - int(person.sum())) < 0.03 * person.sum()
    assert not person_mask(0.4 * person).any()  # below one half: not the person
    far = person_mask(soft * 0 + 0.9 * other, previous=person > 0)
    assert far[100, 220]  # nothing near the track: the largest blob again (the track moved on)


def test_masks_without_mediapipe_is_one_line(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from mvpose.cli import app

    monkeypatch.setitem(sys.modules, "mediapipe", None)  # as if not installed
    monkeypatch.setitem(sys.modules, "mediapipe.python.solutions", None)
    r = CliRunner().invoke(app, ["masks", str(tmp_path)])
    assert r.exit_code == 1
    lines = [l for l in r.output.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: mvpose masks needs MediaPipe") and "mvpose[masks]" in lines[0]


def test_masks_are_written_where_mvpose_run_reads_them(seq_dir, tmp_path, monkeypatch):
    """The layout, with a stand-in segmenter (a disc): image folders get the images' names."""
    import mvpose.masks as masks

    class Disc:
        def soft_mask(self, rgb):
            return _disc(rgb.shape[:2], (rgb.shape[0] // 2, rgb.shape[1] // 2), rgb.shape[0] // 4)

        def close(self):
            pass

    monkeypatch.setattr(masks, "segmenter_name", lambda: "a disc")
    monkeypatch.setattr(masks, "PersonSegmenter", Disc)
    d = tmp_path / "d"
    shutil.copytree(seq_dir, d)
    rep = masks.write_masks(d, frames=(31, -1, 1), cameras=["cam3", "cam7"])
    assert rep.cameras == ("cam3", "cam7") and rep.written == 2 and rep.empty == ()
    assert sorted(p.relative_to(d / "masks").as_posix() for p in (d / "masks").rglob("*.png")) == \
        ["cam3/000031.png", "cam7/000031.png"]
    m = cv2.imread(str(d / "masks" / "cam3" / "000031.png"), cv2.IMREAD_UNCHANGED)
    assert m.shape == (180, 320) and set(np.unique(m)) == {0, 255}
    f = open_footage(d, frames=(31, 32, 1))
    assert f.masks.cameras == ["cam3", "cam7"]
    got = f.read_masks(31, f.read(31))
    assert got["cam3"][90, 160] and not got["cam3"][5, 5]


def test_only_the_shell_knows_the_segmenter():
    """No learned model in the pipeline: MediaPipe only in mvpose/masks.py, which only the CLI imports."""
    for p in PKG.rglob("*.py"):
        src = p.read_text()
        if p.name != "masks.py":
            assert "mediapipe" not in src, p
        if p.name != "cli.py":
            mods = {n.module or "" for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)}
            mods |= {a.name for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Import) for a in n.names}
            assert not any(m == "masks" or m.endswith(".masks") for m in mods), p


needs_mediapipe = pytest.mark.skipif(importlib.util.find_spec("mediapipe") is None or not (DEMO / "videos").is_dir(),
                                     reason="the masks extra (pip install '.[masks]') or ../shared/data is not here")


@needs_mediapipe
def test_masks_on_the_demo_match_the_shared_ones(tmp_path):
    from mvpose.masks import write_masks

    d = tmp_path / "demo"
    (d / "videos").mkdir(parents=True)
    for cam in ("cam01", "cam03"):
        shutil.copy(DEMO / "videos" / f"{cam}.mp4", d / "videos")
    rep = write_masks(d, frames=(0, 4, 1))
    assert rep.written == 8 and rep.empty == ()
    ious = []
    for cam in ("cam01", "cam03"):
        for f in range(4):
            a = cv2.imread(str(DEMO / "masks" / cam / f"{f:06d}.png"), 0) > 0
            b = cv2.imread(str(d / "masks" / cam / f"{f:06d}.png"), 0) > 0
            ious.append((a & b).sum() / (a | b).sum())
    assert min(ious) > 0.99  # measured 0.996-0.9998 over frames 0-59 of the four cameras
