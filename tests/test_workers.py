"""The feature process: exact transport of the features, errors that keep their message,
and a clean stop."""
import numpy as np
import pytest

from mvpose.errors import InputError
from mvpose.pipeline import RunOptions
from mvpose.workers import Cropped, ProcessSource
from mvpose.synth.sequence import SynthOptions
from waiting import HANG_GUARD_S, wait_until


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
    # the feature process yields the CPU to the fit (the main process) when both want it
    import os

    from mvpose.workers import CHILD_NICENESS

    assert os.getpriority(os.PRIO_PROCESS, src._proc.pid) == min(19, os.getpriority(os.PRIO_PROCESS, 0) + CHILD_NICENESS)
    src.close()
    assert not src._proc.is_alive()


def test_close_returns_when_half_an_item_is_left_in_the_pipe():
    """A read of half an item (a child terminated mid-write, or the main process's own read cut
    short by Ctrl-C) waits for the rest for ever: the pipe's writing end is open in the main
    process too. close() must still return, and stop the child (Ctrl-C once hung a run here)."""
    import os
    import struct
    import threading

    src = ProcessSource(RunOptions(synth=SynthOptions(frames=(0, 40, 1), cameras=8, size=(160, 90),
                                                      select=("cam3", "cam5"), seed=3)), image_mode="none", depth=2)
    next(iter(src.frames()))
    wait_until(src._q.full, "a full queue (the child waiting to put more)")
    os.write(src._q._writer.fileno(), struct.pack("!i", 1 << 24) + b"half")  # a header, 4 bytes of 16 MiB
    closing = threading.Thread(target=src.close, daemon=True)
    closing.start()
    closing.join(timeout=HANG_GUARD_S)  # a hang guard: close() returns at once or never
    assert not closing.is_alive(), "close() hung on half an item"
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


def test_ctrl_c_ends_with_a_valid_recording(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) in the middle of a run
    with the feature and recorder processes: exit code 130, the frames so far in a valid
    recording at the target, an interrupted summary, no temporary file and no process left."""
    import json
    import os
    import signal
    import subprocess
    import sys

    from mvpose.synth.sequence import SynthOptions, SyntheticSequence, write_sequence

    seq = tmp_path / "seq"
    n = 40
    write_sequence(SyntheticSequence(SynthOptions(frames=(0, n, 1), cameras=8, size=(320, 180),
                                                  select=("cam3", "cam5"), seed=2)), seq)
    out = tmp_path / "run.rrd"
    p = subprocess.Popen([sys.executable, "-m", "mvpose", "run", "--data", str(seq), "--save", str(out),
                          "--summary", str(tmp_path / "s.json"), "-q"], start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    def frames_being_written():
        tmps = list(tmp_path.glob(".run.rrd.*.tmp"))
        return tmps and tmps[0].stat().st_size > STATIC_AND_A_FRAME_BYTES

    wait_until(frames_being_written, "frames written", give_up=lambda: p.poll() is not None)
    os.killpg(p.pid, signal.SIGINT)
    p.communicate(timeout=HANG_GUARD_S)
    assert p.returncode == 130
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["interrupted"] and 1 <= s["frames"] < n
    assert out.is_file() and not list(tmp_path.glob(".run.rrd.*"))
    from mvpose.inspect import inspect

    assert inspect(out)["frames"] >= 1

    def group_left():
        ps = subprocess.run(["ps", "-eo", "pid,pgid,stat,args"], capture_output=True, text=True).stdout
        return [line for line in ps.splitlines() if line.split()[1:2] == [str(p.pid)] and "Z" not in line.split()[2]]

    wait_until(lambda: not group_left(), "the end of the run's process group")  # nothing of it still runs


#: The recording of the Ctrl-C test once its static part and a first frame are written (2 views
#: at 320x180: measured 532 kB for one frame, 795 kB for three).
STATIC_AND_A_FRAME_BYTES = 600_000


def test_a_child_starts_without_running_the_main_script(tmp_path):
    """``spawn`` runs the parent's ``__main__`` file in each child before its target (for the
    ``mvpose`` command: the whole command line); :func:`mvpose.workers.start_child` keeps it
    from doing so. The script below counts how often its top level runs, in its own process."""
    import subprocess
    import sys

    marker = tmp_path / "runs.txt"
    script = tmp_path / "main_script.py"
    script.write_text(
        "import multiprocessing as mp, time\n"
        f"open({str(marker)!r}, 'a').write('x')\n"
        "if __name__ == '__main__':\n"
        "    from mvpose.workers import start_child\n"
        "    ctx = mp.get_context('spawn')\n"
        "    import sys\n"
        "    for hide in (False, True):\n"
        "        p = ctx.Process(target=time.sleep, args=(0,))\n"
        "        start_child(p) if hide else p.start()\n"
        "        p.join()\n"
        f"        open({str(marker)!r}, 'a').write('|')\n")
    subprocess.run([sys.executable, str(script)], check=True, timeout=HANG_GUARD_S)
    # the parent once, the plain child once, then nothing for the child started by start_child
    assert marker.read_text() == "xx||"
