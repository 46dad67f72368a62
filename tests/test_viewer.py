"""The real native Rerun viewer opens a recording on its embedded blueprint, with no errors.

Runs ``rerun --headless`` on Mesa's software Vulkan (lavapipe; Debian packages
mesa-vulkan-drivers and libvulkan1), bound to 127.0.0.1 on a free port, drives it through
``rerun.experimental.ViewerClient``, checks that every view of the blueprint is there with no
error report and that the viewer logged no error, and saves screenshots (whole viewer and one
per view) to ``MVPOSE_VIEWER_SHOTS`` (default: the test's tmp dir). Skipped only when the
Vulkan driver is not installed.
"""
from __future__ import annotations

import glob
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fake_run  # noqa: E402
from waiting import wait_until  # noqa: E402
from mvpose import record  # noqa: E402

RERUN = os.path.join(os.path.dirname(sys.executable), "rerun")
EXPECTED = ["Camera cam0", "Camera cam1", "Camera cam2", "3D: cameras and skeletons", "Joint errors (mm)",
            "Optimiser cost", "Run log", "About this run"]


def _vulkan_installed() -> bool:
    icds = glob.glob("/usr/share/vulkan/icd.d/*.json") + glob.glob("/etc/vulkan/icd.d/*.json")
    libs = glob.glob("/usr/lib/*/libvulkan.so.1") + glob.glob("/usr/lib/libvulkan.so.1")
    return bool(icds and libs)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_in_viewer(rrd: Path, out_png: Path, timeline: str = "frame", timeout: float = 240.0) -> dict:
    """Open ``rrd`` in a headless native viewer; returns views, errors and the screenshot paths."""
    from rerun.experimental import ViewerClient

    port = _free_port()
    log = open(str(out_png) + ".viewer.log", "w")
    viewer = subprocess.Popen(
        [RERUN, "--headless", "--bind", "127.0.0.1", "--port", str(port), "--window-size", "1600x900",
         "--hide-welcome-screen"],
        stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, WGPU_BACKEND="vulkan"), start_new_session=True)
    try:
        def connected():
            if viewer.poll() is not None:
                raise AssertionError(f"viewer exited rc={viewer.returncode}: {Path(str(out_png) + '.viewer.log').read_text()[-2000:]}")
            try:
                c = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                c.get_state()
                return c
            except Exception:  # not listening yet
                return None

        client = wait_until(connected, "a connection to the viewer", every_s=0.2)
        res = client.open(str(rrd))
        assert res.store_ids, f"viewer opened nothing from {rrd}: {res}"

        def loaded():
            st = client.get_state()
            rec = next((r for r in st.recordings if r.store_id == st.active_recording), None)
            return rec if not st.loading and rec is not None and rec.timelines else None

        rec = wait_until(loaded, "the recording loaded", guard_s=timeout, every_s=0.2)
        tl = next((t for t in rec.timelines if t.name == timeline), rec.timelines[0])
        client.set_time(tl.name, sequence=tl.end, play_state="paused")
        # drawn: a screenshot with content (an empty window compresses to a few kB)
        wait_until(lambda: len(client.take_screenshot()) > 10_000, "a drawn viewer", every_s=0.2)
        st = client.get_state()
        client.save_screenshot(str(out_png))
        shots = []
        for i, v in enumerate(st.views):
            p = Path(f"{str(out_png)[:-4]}.{i}-{v.view_class}.png")
            p.write_bytes(client.take_screenshot(v.view_id))
            shots.append(p)
        errors = [(e.target, e.message) for e in client.get_logs() if e.level == "ERROR"]
        return {"views": st.views, "errors": errors, "screenshot": out_png, "view_shots": shots,
                "version": st.viewer_version}
    finally:
        try:
            os.killpg(viewer.pid, signal.SIGTERM)
            viewer.wait(10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(viewer.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            viewer.wait()
        log.close()


@pytest.mark.skipif(not _vulkan_installed(), reason="no Vulkan driver: apt-get install mesa-vulkan-drivers libvulkan1")
def test_viewer_opens_recording_on_blueprint(tmp_path):
    out_dir = Path(os.environ.get("MVPOSE_VIEWER_SHOTS", tmp_path))
    out_dir.mkdir(parents=True, exist_ok=True)
    rrd = tmp_path / "viewer.rrd"
    rig = fake_run.make_rig(3, (480, 270))
    rec = record.Recorder(rig, save=rrd, description_md="# viewer test\n\nSynthetic stick figure, 3 cameras.\n")
    fake_run.run_fake(rec, rig, frames=6, iterations=30)
    rec.close()

    res = open_in_viewer(rrd, out_dir / "viewer.png")
    views = res["views"]
    for v in views:
        print(f"view: class={v.view_class} name={v.name!r} origin={v.origin!r} visible={v.visible} reports={v.reports}")
    names = {v.name for v in views}
    assert set(EXPECTED) <= names, f"missing views {set(EXPECTED) - names}"
    bad = [(v.name, v.reports) for v in views if any(r.severity == "error" for r in v.reports)]
    assert not bad, f"view errors: {bad}"
    assert not res["errors"], f"viewer errors: {res['errors']}"
    kinds = {v.view_class for v in views}
    assert {"2D", "3D", "TimeSeries", "TextLog", "TextDocument"} <= kinds, kinds
    assert all(v.name != v.origin.lstrip("/") for v in views)
    assert res["screenshot"].stat().st_size > 10_000
    print(f"screenshot {res['screenshot']} (viewer {res['version']})")
