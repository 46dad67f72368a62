"""The feature process: exact transport of the features, errors that keep their message,
and a clean stop."""
import numpy as np
import pytest

from mvpose.errors import InputError
from mvpose.pipeline import RunOptions
from mvpose.workers import Cropped, ProcessSource
from mvpose.synth.sequence import SynthOptions


@pytest.mark.parametrize("make", [
    lambda: np.pad(np.ones((3, 5), bool), ((10, 20), (7, 2))),
    lambda: np.zeros((30, 40), bool),
    lambda: np.pad(np.arange(12, dtype=np.float32).reshape(3, 4) + 1, ((4, 9), (1, 5)), constant_values=-7.5),
    lambda: np.full((6, 8), 3, np.uint8),
    lambda: np.eye(9, dtype=np.uint16),  # the box is the whole array
])
def test_cropped_roundtrip(make):
    a = make()
    c = Cropped.of(a)
    assert isinstance(c, Cropped) and c.crop.size <= a.size
    b = c.full()
    assert b.dtype == a.dtype and b.shape == a.shape and np.array_equal(a, b)


def test_cropped_keeps_what_it_cannot_crop():
    nan = np.full((4, 4), np.nan)
    assert Cropped.of(nan) is nan
    v = np.zeros(5)
    assert Cropped.of(v) is v
    m = np.zeros((1080, 1920), bool)
    m[500:700, 900:1000] = True
    assert Cropped.of(m).crop.shape == (200, 100)


def test_source_errors_come_back_with_their_message(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty"):
        ProcessSource(RunOptions(data=tmp_path / "empty"))


def test_close_stops_the_child_mid_sequence():
    synth = SynthOptions(frames=(20, 40, 1), cameras=8, size=(320, 180), select=("cam3", "cam5"), seed=3)
    src = ProcessSource(RunOptions(synth=synth), image_mode="jpeg", depth=2)
    assert src.rig.names == ["cam3", "cam5"] and len(src.frame_ids) == 20
    fr = next(iter(src.frames()))
    assert fr.frame == 20 and len(fr.views) == 2
    assert fr.views[0].silhouette.mask.shape == (180, 320)  # rebuilt at full size
    assert fr.views[0].skin.mask.shape == (180, 320) and fr.views[0].silhouette.area > 0
    assert fr.views[0].skin.likelihood.size == 0  # stays in the feature process
    assert set(fr.images) == {"cam3", "cam5"} and fr.images["cam3"].data[:2] == b"\xff\xd8"  # JPEG
    assert fr.gt_maps is None and set(fr.pre_quality) == {"cam3", "cam5"}
    src.close()
    assert not src._proc.is_alive()


def test_unwritable_recording_fails_cleanly_and_exits(tmp_path):
    """The recorder process reports the error; the run ends with it, promptly (no process or
    queue thread left waiting at exit)."""
    import subprocess
    import sys

    (tmp_path / "file").write_text("not a folder")
    code = ("from mvpose.pipeline import RunOptions, run\n"
            "from mvpose.synth.sequence import SynthOptions\n"
            "from mvpose.errors import MvposeError\n"
            "import multiprocessing as mp, sys\n"
            "if __name__ == '__main__':\n"
            "    o = SynthOptions(frames=(20, 23, 1), cameras=8, size=(320, 180), select=('cam3', 'cam5'), seed=3)\n"
            f"    try: run(RunOptions(synth=o, save={str(tmp_path / 'file' / 'x.rrd')!r}))\n"
            "    except MvposeError as e: print('ERR', e); print('children', len(mp.active_children())); sys.exit(3)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3, p.stderr[-2000:]
    assert "cannot write the recording there" in p.stdout and "children 0" in p.stdout
