"""mvpose batch: local workers and a Dask cluster give the same figures as `mvpose run` alone."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mvpose.batch import OUTPUTS, is_complete, load_manifest, run_batch
from mvpose.errors import InputError
from mvpose.pipeline import RunOptions, run
from mvpose.synth.sequence import SynthOptions, SyntheticSequence, write_sequence
from waiting import wait_until

SIZE = (640, 360)  # the fit is cheaper and surer here than at smaller sizes


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> Path:
    """Three one-frame sessions (walk3 a frame of two, chosen by the manifest)."""
    root = tmp_path_factory.mktemp("batch")
    for k, name in enumerate(("walk1", "walk2", "walk3")):
        opts = SynthOptions(frames=(30 + 5 * k, 31 + 5 * k + (k == 2), 1), cameras=8, size=SIZE,
                            select=("cam3", "cam5", "cam7"), seed=10 + k)
        write_sequence(SyntheticSequence(opts), root / name)
    (root / "manifest.toml").write_text(
        '[[session]]\nname = "walk1"\ndata = "walk1"\n\n'
        '[[session]]\nname = "walk2"\ndata = "walk2"\n\n'
        '[[session]]\nname = "walk3"\ndata = "walk3"\nframes = "40:41"\n'
    )
    return root


def figures(summary: dict) -> dict:
    """The deterministic figures of a summary (timings excluded)."""
    return {"frames": summary["frames"], "cameras": summary["cameras"], "error_mm": summary["error_mm"],
            "quality": summary["quality"], "failed_frames": summary["failed_frames"]}


def test_local_dask_and_single_runs_agree(sessions, tmp_path):
    distributed = pytest.importorskip("distributed")
    local = run_batch(sessions / "manifest.toml", tmp_path / "local", workers=2)
    assert [r["status"] for r in local["sessions"]] == ["ok", "ok", "ok"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        dask = run_batch(sessions / "manifest.toml", tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert [r["status"] for r in dask["sessions"]] == ["ok", "ok", "ok"]
    for name in ("walk1", "walk2", "walk3"):
        a = json.loads((tmp_path / "local" / name / "summary.json").read_text())
        b = json.loads((tmp_path / "dask" / name / "summary.json").read_text())
        assert figures(a) == figures(b), name
        assert all((tmp_path / "local" / name / f).is_file() for f in OUTPUTS)
    # and `mvpose run` alone, for the session whose manifest selects its frames
    alone = run(RunOptions(data=sessions / "walk3", frames=(40, 41, 1), save=tmp_path / "walk3.rrd"))
    assert figures(alone) == figures(json.loads((tmp_path / "local" / "walk3" / "summary.json").read_text()))
    md = (tmp_path / "local" / "batch.md").read_text()
    assert "walk1" in md and "mean error" in md
    report = json.loads((tmp_path / "local" / "batch.json").read_text())
    assert [r["name"] for r in report["sessions"]] == ["walk1", "walk2", "walk3"]


def test_rerun_skips_complete_sessions_and_a_failure_does_not_stop_others(sessions, tmp_path):
    m = tmp_path / "m.toml"
    m.write_text(f'[[session]]\nname = "good"\ndata = "{sessions / "walk1"}"\n\n'
                 f'[[session]]\nname = "bad"\ndata = "{tmp_path / "missing"}"\n')
    rep = run_batch(m, tmp_path / "out", workers=1)
    status = {r["name"]: r for r in rep["sessions"]}
    assert status["good"]["status"] == "ok" and status["bad"]["status"] == "failed"
    assert "missing" in status["bad"]["error"]
    stamp = (tmp_path / "out" / "good" / "recording.rrd").stat().st_mtime_ns
    rep2 = run_batch(m, tmp_path / "out", workers=1)
    assert {r["name"]: r["status"] for r in rep2["sessions"]}["good"].startswith("skipped")
    assert (tmp_path / "out" / "good" / "recording.rrd").stat().st_mtime_ns == stamp
    rep3 = run_batch(m, tmp_path / "out", workers=1, force=True)
    assert {r["name"]: r["status"] for r in rep3["sessions"]}["good"] == "ok"


def test_killed_batch_completes_only_missing_sessions(sessions, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "mvpose", "batch", str(sessions / "manifest.toml"), "--out", str(out), "--workers", "1", "-q"]
    p = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: is_complete(out / "walk1"), "walk1 complete", give_up=lambda: p.poll() is not None)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    done_before = {n: (out / n / "recording.rrd").stat().st_mtime_ns for n in ("walk1", "walk2", "walk3") if is_complete(out / n)}
    killed = [n for n in ("walk2", "walk3") if not is_complete(out / n)]
    assert killed, "the batch finished before it could be killed"
    for n in killed:  # a killed session leaves none of its outputs behind, whole or half-written
        left = [f for f in OUTPUTS if (out / n / f).exists()]
        assert left == [], (n, left)
    rep = run_batch(sessions / "manifest.toml", out, workers=1)
    st = {r["name"]: r["status"] for r in rep["sessions"]}
    for n, t in done_before.items():
        assert st[n].startswith("skipped") and (out / n / "recording.rrd").stat().st_mtime_ns == t
    assert all(st[n] == "ok" for n in killed), st
    assert all(is_complete(out / n) for n in ("walk1", "walk2", "walk3"))


def test_manifest_errors(tmp_path):
    p = tmp_path / "m.toml"
    for text, msg in [("", "no [[session]]"), ('[[session]]\nname = "a"\n', "required"),
                      ('[[session]]\nname = "a"\ndata = "x"\nbogus = 1\n', "unknown option"),
                      ('[[session]]\nname = "a"\ndata = "x"\n[[session]]\nname = "a"\ndata = "y"\n', "twice"),
                      ("[[session", "not a valid TOML")]:
        p.write_text(text)
        with pytest.raises(InputError, match=msg.replace("[", r"\[")):
            load_manifest(p)
    p.write_text('[[session]]\nname = "a"\ndata = "sub/x"\ncalibration = "c.toml"\n')
    s = load_manifest(p)[0]
    assert s.data == (tmp_path / "sub" / "x").resolve() and s.options["calibration"] == str((tmp_path / "c.toml").resolve())


def test_a_session_filters_as_mvpose_run_does_unless_told_otherwise(tmp_path):
    from mvpose.batch import run_options
    from mvpose.options import OptionError

    p = tmp_path / "m.toml"
    p.write_text('[[session]]\nname = "a"\ndata = "x"\n'
                 '[[session]]\nname = "b"\ndata = "y"\nfilter = "Butterworth"\nfilter_hz = 4\n'
                 '[[session]]\nname = "c"\ndata = "z"\nfilter = "kalman"\n')
    a, b, c = load_manifest(p)
    oa, ob = run_options(a, tmp_path / "out"), run_options(b, tmp_path / "out")
    assert (oa.filter, oa.filter_hz) == (RunOptions().filter, RunOptions().filter_hz) == ("none", 6.0)
    assert (ob.filter, ob.filter_hz) == ("butterworth", 4.0)
    with pytest.raises(OptionError, match="c: filter"):
        run_options(c, tmp_path / "out")


def test_a_sessions_static_trial_resolves_beside_the_manifest(tmp_path):
    from mvpose.batch import run_options

    (tmp_path / "sub").mkdir()
    p = tmp_path / "sub" / "m.toml"
    p.write_text('[[session]]\nname = "a"\ndata = "x"\nskeleton_from = "trials/static.trc"\n'
                 '[[session]]\nname = "b"\ndata = "y"\n')
    a, b = load_manifest(p)
    assert run_options(a, tmp_path / "out").skeleton_from == (tmp_path / "sub" / "trials" / "static.trc").resolve()
    assert run_options(b, tmp_path / "out").skeleton_from is None
