"""mvpose batch on a real Dask cluster: a `dask scheduler` and two `dask worker` processes, each
started in its own temporary folder (as on other machines), not an in-process LocalCluster.

The outputs must land in the client's --out folder (given relative to the client's folder), the
workers' folders stay empty, the joints equal a local batch's, a worker that dies mid-session
fails that session only and a rerun redoes it. Where `unshare` may make a mount namespace (root
in a container or on Linux), the workers are also started with a folder of the client hidden
from them, as on machines that share no filesystem with the client: the batch refuses to send
work there without --collect, and with --collect the outputs come back through Dask.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import mvpose
from mvpose.batch import OUTPUTS, is_complete, run_batch, settle
from mvpose.synth.sequence import SynthOptions, SyntheticSequence, write_sequence
from waiting import wait_until

distributed = pytest.importorskip("distributed")

SIZE = (640, 360)  # the fit is cheaper and surer here than at smaller sizes
TIMEOUT_S = 240  # any one batch command: a hang guard (the whole module takes well under a minute)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _can_hide_folders() -> bool:
    """Whether `unshare -m` may mount a tmpfs here (needs root or user namespaces)."""
    if sys.platform != "linux" or shutil.which("unshare") is None:
        return False
    try:
        r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs none /mnt"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def _files_under(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file()]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


class Cluster:
    def __init__(self, root: Path, address: str, workers: list[Path], hidden: Path | None, worker_tmp: Path):
        self.root, self.address, self.workers, self.hidden, self.worker_tmp = root, address, workers, hidden, worker_tmp
        self.client_dir = root / "client"

    def batch(self, *args: str) -> subprocess.CompletedProcess:
        """`mvpose batch manifest.toml ARGS --scheduler ADDRESS` run from the client's folder."""
        cmd = [sys.executable, "-m", "mvpose", "batch", *args, "--scheduler", self.address, "-q"]
        return subprocess.run(cmd, cwd=self.client_dir, capture_output=True, text=True, timeout=TIMEOUT_S,
                              env=_env())


def _env(**extra: str) -> dict:
    env = dict(os.environ, **extra)
    tree = str(Path(mvpose.__file__).resolve().parents[1])  # the workers import this tree's mvpose
    env["PYTHONPATH"] = tree + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    root = tmp_path_factory.mktemp("cluster")
    client_dir = root / "client"
    for k, name in enumerate(("a", "b", "long")):
        frames = (0, 4, 1) if name == "long" else (0, 2, 1)
        write_sequence(SyntheticSequence(SynthOptions(frames=frames, cameras=3, size=SIZE, seed=40 + k)),
                       client_dir / name)
    (client_dir / "manifest.toml").write_text('[[session]]\nname = "a"\ndata = "a"\n\n'
                                              '[[session]]\nname = "b"\ndata = "b"\n')
    (client_dir / "one.toml").write_text('[[session]]\nname = "a"\ndata = "a"\n')
    (client_dir / "dying.toml").write_text('[[session]]\nname = "long"\ndata = "long"\n\n'
                                           '[[session]]\nname = "a"\ndata = "a"\n')
    hidden = client_dir / "private" if _can_hide_folders() else None
    if hidden:
        hidden.mkdir()
    worker_tmp = root / "worker-tmp"
    worker_tmp.mkdir()
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    # a worker death fails its session at once (the default, 3, would rerun it elsewhere first)
    env = _env(DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0")
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                                       str(port), "--no-dashboard"], cwd=root, env=env, start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        workers = []
        for w in ("w1", "w2"):
            (root / w).mkdir()
            cmd = [sys.executable, "-m", "dask", "worker", address, "--nworkers", "1", "--nthreads", "1",
                   "--no-dashboard"]
            if hidden:  # this worker's view of the filesystem lacks the client's private folder
                cmd = ["unshare", "-m", "sh", "-c", f'mount -t tmpfs none "{hidden}" && exec "$@"', "sh", *cmd]
            procs.append(subprocess.Popen(cmd, cwd=root / w, env=dict(env, TMPDIR=str(worker_tmp)),
                                          start_new_session=True, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
            workers.append(root / w)
        def two_workers() -> bool:
            try:
                with distributed.Client(address, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=30)
                return True
            except (OSError, TimeoutError):  # the scheduler is not listening yet
                return False

        wait_until(two_workers, "a scheduler with two workers", every_s=0.5)
        yield Cluster(root, address, workers, hidden, worker_tmp)
    finally:
        _stop(procs)


@pytest.fixture(scope="module")
def local_batch(cluster, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    rep = run_batch(cluster.client_dir / "manifest.toml", out, workers=1)
    assert [r["status"] for r in rep["sessions"]] == ["ok", "ok"]
    return out


def test_relative_out_lands_in_the_clients_folder(cluster, local_batch):
    r = cluster.batch("manifest.toml", "--out", "out_cluster")
    assert r.returncode == 0, r.stdout + r.stderr
    out = cluster.client_dir / "out_cluster"
    for s in ("a", "b"):
        assert all((out / s / f).stat().st_size > 0 for f in OUTPUTS), s
        assert (out / s / "joints.csv").read_bytes() == (local_batch / s / "joints.csv").read_bytes(), s
    assert [r["status"] for r in json.loads((out / "batch.json").read_text())["sessions"]] == ["ok", "ok"]
    for w in cluster.workers:
        assert _files_under(w) == [], f"files written in the worker's folder {w}"


def test_a_worker_dying_mid_session_fails_that_session_only_and_a_rerun_redoes_it(cluster):
    cmd = [sys.executable, "-m", "mvpose", "batch", "dying.toml", "--out", "out_dying", "--scheduler",
           cluster.address, "-q"]
    batch = subprocess.Popen(cmd, cwd=cluster.client_dir, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True, start_new_session=True)
    try:
        with distributed.Client(cluster.address, timeout="10s") as mon:
            victim = wait_until(
                lambda: next((w for w, keys in mon.processing().items() if any("mvpose-long-" in str(k) for k in keys)),
                             None),
                "the long session started on a worker", give_up=lambda: batch.poll() is not None)
            pid = mon.run(os.getpid, workers=[victim])[victim]
            os.kill(pid, signal.SIGKILL)  # the worker process dies; its nanny starts a new one
        text, _ = batch.communicate(timeout=TIMEOUT_S)
    finally:
        if batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
    out = cluster.client_dir / "out_dying"
    assert batch.returncode == 1, text
    assert "long: failed" in text and "died" in text and "rerun" in text, text
    assert "a: ok" in text, text
    assert is_complete(out / "a") and not is_complete(out / "long")
    stamp = (out / "a" / "recording.rrd").stat().st_mtime_ns
    r = cluster.batch("dying.toml", "--out", "out_dying")  # the nanny has restarted the worker meanwhile
    assert r.returncode == 0, r.stdout + r.stderr
    assert "a: skipped" in r.stdout and "long: ok" in r.stdout, r.stdout
    assert is_complete(out / "long") and (out / "a" / "recording.rrd").stat().st_mtime_ns == stamp
    for w in cluster.workers:
        assert _files_under(w) == [], f"files written in the worker's folder {w}"


def test_workers_that_cannot_see_the_out_folder(cluster, local_batch):
    if cluster.hidden is None:
        pytest.skip("cannot hide a folder from the workers here (unshare -m not permitted)")
    r = cluster.batch("one.toml", "--out", "private/out")
    assert r.returncode == 1
    assert "do not share" in r.stderr and "--collect" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (cluster.hidden / "out" / "a").exists()
    r = cluster.batch("one.toml", "--out", "private/out", "--collect")
    assert r.returncode == 0, r.stdout + r.stderr
    out = cluster.hidden / "out"
    assert is_complete(out / "a")
    assert (out / "a" / "joints.csv").read_bytes() == (local_batch / "a" / "joints.csv").read_bytes()
    for f in ("joints.c3d", "joints.bvh"):  # the fitted sessions' C3D and BVH come back too
        assert (out / "a" / f).read_bytes() == (local_batch / "a" / f).read_bytes(), f
    assert not list(cluster.worker_tmp.glob("mvpose-collect-*")), "a worker kept its temporary outputs"
    for w in cluster.workers:
        assert _files_under(w) == []


def test_a_session_whose_outputs_the_client_cannot_see_is_failed(tmp_path):
    res = settle({"name": "a", "ok": True, "host": "node7", "summary": {"frames": 3}}, tmp_path, wait_s=0)
    assert res["ok"] is False
    assert "node7" in res["error"] and "do not share" in res["error"] and "--collect" in res["error"]
    files = {f: b"x" for f in OUTPUTS} | {"summary.json": b'{"frames": 3}'}
    res = settle({"name": "b", "ok": True, "host": "node7", "files": files}, tmp_path, wait_s=0)
    assert res["ok"] is True and "files" not in res and is_complete(tmp_path / "b")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == sorted(OUTPUTS)  # no temporary files left
