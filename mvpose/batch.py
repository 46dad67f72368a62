"""Many sessions at once: ``mvpose batch MANIFEST --out DIR``.

A manifest (TOML) lists sessions as ``[[session]]`` tables with ``name`` and ``data`` required
and any ``run`` option besides (``calibration``, ``frames``, ``cameras``, ``background_frames``,
``preset`` (or its older name ``objective``), ``seed``, ``raw_images``, ``fit``, ``detail``, ``filter``,
``filter_hz``); relative paths resolve against the manifest's
folder. Each session writes ``DIR/<name>/recording.rrd``, ``summary.json``, ``joints.csv`` and
``joints.trc``, and when it fits (the default) ``joints.c3d`` and ``joints.bvh``; the batch writes
``DIR/batch.json`` and ``DIR/batch.md``.

Sessions are independent, frames within one are not: a session is the unit of work. Locally
they run in worker processes (``--workers N``); with ``--scheduler ADDRESS`` they run on an
existing Dask distributed cluster (``pip install mvpose[dask]``). A session whose four outputs
exist and whose summary says it completed is skipped on a rerun (``--force`` redoes it); a
session that fails is reported with its error and does not stop the others. Every output is
written atomically, so a killed batch leaves only complete sessions behind.

On a cluster the workers run in their own folders, usually on other machines: every path a task
gets is absolute, the client first checks that the workers see the data and the out folder,
and after each session that it sees the session's outputs (otherwise the session is failed,
naming the unshared filesystem). ``collect=True`` (``--collect``) instead returns the outputs
to the client as bytes through Dask, for workers that cannot write into the client's folder.
"""
from __future__ import annotations

import json
import os
import re
import socket
import tempfile
import time
import traceback
import uuid
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import InputError, MvposeError

from .io.tomlfile import read_toml

OUTPUTS = ("recording.rrd", "summary.json", "joints.csv", "joints.trc")
#: written besides by sessions that fit (not needed for a session to count as complete)
FIT_OUTPUTS = ("joints.c3d", "joints.bvh")
_RUN_KEYS = {"calibration", "frames", "cameras", "background_frames", "preset", "objective", "seed", "raw_images", "fit",
             "threads", "height", "skeleton_from", "detail", "filter", "filter_hz"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass
class Session:
    name: str
    data: Path
    options: dict = field(default_factory=dict)


def load_manifest(path: str | Path) -> list[Session]:
    """Parse and validate a batch manifest; one-line InputError on any problem."""
    p = Path(path)
    doc = read_toml(p, InputError, "manifest not found", "not a valid TOML manifest")
    tables = doc.get("session")
    if not isinstance(tables, list) or not tables:
        raise InputError(f"{p}: no [[session]] tables")
    base = p.parent
    sessions, seen = [], set()
    for i, t in enumerate(tables):
        where = f"{p} session {i + 1}"
        if not isinstance(t, dict) or "name" not in t or "data" not in t:
            raise InputError(f"{where}: 'name' and 'data' are required")
        name = str(t["name"])
        if not _NAME.match(name):
            raise InputError(f"{where}: name {name!r} must be letters, digits, '_', '-' or '.'")
        if name in seen:
            raise InputError(f"{where}: session name {name!r} used twice")
        seen.add(name)
        unknown = set(t) - _RUN_KEYS - {"name", "data"}
        if unknown:
            raise InputError(f"{where}: unknown option(s) {', '.join(sorted(unknown))}")
        opts = {k: v for k, v in t.items() if k in _RUN_KEYS}
        for key in ("calibration", "skeleton_from"):  # files beside the manifest
            if key in opts:
                opts[key] = str((base / opts[key]).resolve())
        if "cameras" in opts and isinstance(opts["cameras"], str):
            opts["cameras"] = [c.strip() for c in opts["cameras"].split(",") if c.strip()]
        sessions.append(Session(name, (base / str(t["data"])).resolve(), opts))
    return sessions


def run_options(session: Session, out_dir: Path):
    """The RunOptions of one session (the same as ``mvpose run`` with those options)."""
    from .options import RunOptions, parse_detail, parse_filter, parse_frames

    o = session.options
    d = out_dir / session.name
    frames = o.get("frames")
    fit = bool(o.get("fit", True))
    return RunOptions(
        data=session.data,
        calibration=Path(o["calibration"]) if o.get("calibration") else None,
        cameras=o.get("cameras"),
        frames=parse_frames(str(frames), option=f"{session.name}: frames") if frames is not None else None,
        background_frames=int(o.get("background_frames", 0)),
        save=d / "recording.rrd", summary=d / "summary.json", csv=d / "joints.csv", trc=d / "joints.trc",
        c3d=d / "joints.c3d" if fit else None, bvh=d / "joints.bvh" if fit else None,
        raw_images=bool(o.get("raw_images", False)), fit=fit,
        preset=str(o.get("preset", o.get("objective", "robust"))), threads=int(o.get("threads", 1)), seed=int(o.get("seed", 0)),
        height=float(o["height"]) if o.get("height") is not None else None,
        skeleton_from=Path(o["skeleton_from"]) if o.get("skeleton_from") else None,
        detail=parse_detail(str(o.get("detail", "default")), option=f"{session.name}: detail"),
        filter=parse_filter(str(o.get("filter", "none")), option=f"{session.name}: filter"),
        filter_hz=float(o.get("filter_hz", 6.0)),
        feature_process=False,  # the sessions already run side by side, one process each
    )


def is_complete(session_dir: Path) -> bool:
    """All four outputs exist and the summary is a finished run's."""
    if not all((session_dir / f).is_file() and (session_dir / f).stat().st_size > 0 for f in OUTPUTS):
        return False
    try:
        s = json.loads((session_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(s, dict) and not s.get("interrupted", False) and "frames" in s


def run_session(session: Session, out_dir: str | Path, *, collect: bool = False, raise_unexpected: bool = False) -> dict:
    """Run one session; returns {name, ok, summary | error, seconds, host}.

    ``out_dir`` must be absolute when this runs on another machine (:func:`run_batch` makes it
    so). With ``collect=True`` the outputs are written in a temporary folder of the machine that
    runs the session and returned as bytes (``result["files"]``) for the client to write; the
    temporary folder is removed. An input error (``MvposeError``) is returned as a failed
    result; any other exception too, unless ``raise_unexpected`` (the Dask task raises it so
    that Dask's ``retries`` can run the session again).
    """
    t0 = time.perf_counter()
    base = {"name": session.name, "host": socket.gethostname()}
    try:
        from .pipeline import run

        if collect:
            with tempfile.TemporaryDirectory(prefix="mvpose-collect-") as tmp:
                summary = _run_into(run, session, Path(tmp))
                d = Path(tmp) / session.name
                files = {f: (d / f).read_bytes() for f in OUTPUTS + FIT_OUTPUTS if f in OUTPUTS or (d / f).is_file()}
            return {**base, "ok": True, "summary": summary, "files": files, "seconds": time.perf_counter() - t0}
        summary = _run_into(run, session, Path(out_dir))
        return {**base, "ok": True, "summary": summary, "seconds": time.perf_counter() - t0}
    except MvposeError as e:
        return {**base, "ok": False, "error": str(e), "seconds": time.perf_counter() - t0}
    except Exception as e:  # noqa: BLE001 - a failing session must not stop the others
        if raise_unexpected:
            raise
        last = traceback.format_exception_only(type(e), e)[-1].strip()
        return {**base, "ok": False, "error": last, "seconds": time.perf_counter() - t0}


def _run_into(run, session: Session, out_dir: Path) -> dict:
    (out_dir / session.name).mkdir(parents=True, exist_ok=True)
    return run(run_options(session, out_dir))


def _row(name: str, status: str, s: dict | None, error: str | None = None) -> dict:
    row = {"name": name, "status": status, "frames": None, "seconds_per_frame": None, "error_mm_mean": None,
           "failed_frames": None, "error": error}
    if s:
        row.update(frames=s.get("frames"), seconds_per_frame=s.get("seconds_per_frame", {}).get("total"),
                   error_mm_mean=s.get("error_mm", {}).get("mean"), failed_frames=len(s.get("failed_frames", [])))
    return row


WAIT_FOR_WORKERS_S = 30.0  # how long a batch waits for a first Dask worker to connect
NOT_SHARED_FIX = ("put --out (and the data) on storage that every worker mounts at the same path, "
                  "or pass --collect to bring the outputs back through Dask")


def settle(result: dict, out: Path, *, wait_s: float = 30.0) -> dict:
    """On the client, after a session's task ended: write collected files, then check the outputs.

    A session reported ok whose four outputs this machine cannot see (the worker wrote them on
    its own filesystem) is turned into a failure naming the likely cause and the fix. The check
    is repeated for up to ``wait_s`` seconds (a network filesystem may show new files late).
    """
    files = result.pop("files", None)
    if not result.get("ok"):
        return result
    d = out / result["name"]
    if files is not None:
        from .io.atomic import write_bytes

        try:
            for f in sorted(files, key=lambda f: f == "summary.json"):  # the summary last: it marks completion
                write_bytes(d / f, files[f])
        except OSError as e:
            return {**result, "ok": False, "error": f"{d}: cannot write the collected outputs ({e})"}
    deadline = time.monotonic() + wait_s
    while not is_complete(d):
        if time.monotonic() >= deadline:
            missing = [f for f in OUTPUTS if not (d / f).is_file()]
            return {**result, "ok": False,
                    "error": f"{d}: the session ran on {result.get('host', 'a worker')} but this machine cannot see "
                             f"its outputs ({', '.join(missing) or 'incomplete summary'}): the Dask workers do not "
                             f"share this machine's filesystem; {NOT_SHARED_FIX}"}
        time.sleep(0.5)
    return result


def _task_error(e: BaseException) -> str:
    """The failure of a Dask task that raised or whose worker died, in one line."""
    name = type(e).__name__
    text = str(e).splitlines()[0] if str(e) else ""
    if name == "KilledWorker":
        return (f"the worker running this session died ({text}); the rest of the batch went on, "
                "a rerun of the batch redoes this session")
    if name in ("CancelledError", "FutureCancelledError", "CommClosedError"):
        return f"lost the Dask cluster while this session ran ({name}); a rerun of the batch redoes this session"
    return f"{name}: {text}" if text else name


def _visible(paths: list[str]) -> list[bool]:
    """Run on each worker: which of these paths it can see."""
    return [os.path.exists(p) for p in paths]


def _check_workers(client, sessions: list[Session], out: Path, collect: bool) -> None:
    """Before sending work: every connected worker must see each session's data and, unless
    outputs are collected, the client's out folder. One-line InputError otherwise."""
    probe = out / f".mvpose-probe-{uuid.uuid4().hex}"
    probe.write_text("mvpose batch: can the workers see this folder?\n")
    try:
        # the data and calibration of each session; one missing here too fails as usual, in its session
        inputs = [s.data for s in sessions] + [Path(s.options["calibration"]) for s in sessions
                                                 if s.options.get("calibration")]
        datas = sorted({str(p) for p in inputs if p.exists()})
        seen = client.run(_visible, datas + [str(probe)])
    finally:
        probe.unlink(missing_ok=True)
    for worker, flags in sorted(seen.items()):
        if not flags[-1] and not collect:
            raise InputError(f"{out}: the Dask worker {worker} cannot see this folder: the workers do not share "
                             f"this machine's filesystem; {NOT_SHARED_FIX}")
        blind = [p for p, ok in zip(datas, flags) if not ok]
        if blind:
            raise InputError(f"{blind[0]}: the Dask worker {worker} cannot see this input: every worker must "
                             "see the data at the same path as this machine (shared or copied storage), "
                             "also with --collect")


def _run_on_dask(scheduler: str, todo: list[Session], out: Path, collect: bool, record: Callable[[dict], None]) -> None:
    try:
        from dask.distributed import Client, as_completed as dask_completed
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'mvpose[dask]'") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise InputError(f"{scheduler}: cannot reach the Dask scheduler ({e})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
        except (TimeoutError, OSError):
            raise InputError(f"{scheduler}: no Dask worker connected within {WAIT_FOR_WORKERS_S:.0f} s "
                             f"(start some with: dask worker {scheduler})") from None
        _check_workers(client, todo, out, collect)
        # retries=1: a session whose task raised runs once more; a task whose worker died is run
        # again by the scheduler (its allowed-failures) and otherwise ends in KilledWorker
        futs = {client.submit(run_session, s, str(out), collect=collect, raise_unexpected=True, retries=1,
                              key=f"mvpose-{s.name}-{time.time_ns()}", pure=False): s for s in todo}
        for f in dask_completed(futs):
            s = futs.pop(f)
            try:
                res = f.result()
            except Exception as e:  # noqa: BLE001 - one session's end must not stop the others
                res = {"name": s.name, "ok": False, "error": _task_error(e)}
            f.release()  # with --collect, the outputs' bytes leave the cluster's memory here
            record(settle(res, out))
    finally:
        client.close()


def run_batch(manifest: str | Path, out_dir: str | Path, *, workers: int = 2, scheduler: str | None = None,
              force: bool = False, collect: bool = False, progress: Callable[[int, int], None] | None = None) -> dict:
    """Run every session of a manifest; returns the batch report (also written as JSON and Markdown).

    Every path a session needs is absolute before it is handed to a worker (a Dask worker runs
    in its own folder, often on another machine). ``collect`` (with ``scheduler``) returns each
    session's outputs through Dask and writes them here, for workers without a shared filesystem.
    """
    if collect and not scheduler:
        raise InputError("--collect needs --scheduler (local workers already write into --out)")
    sessions = load_manifest(manifest)
    out = Path(os.path.abspath(out_dir))
    out.mkdir(parents=True, exist_ok=True)
    todo, rows = [], {}
    for s in sessions:
        if not force and is_complete(out / s.name):
            rows[s.name] = _row(s.name, "skipped (complete)", json.loads((out / s.name / "summary.json").read_text()))
        else:
            todo.append(s)
    done = len(rows)
    if progress:
        progress(done, len(sessions))

    def record(res):
        nonlocal done
        rows[res["name"]] = _row(res["name"], "ok" if res["ok"] else "failed", res.get("summary"), res.get("error"))
        done += 1
        if progress:
            progress(done, len(sessions))

    if todo:
        if scheduler:
            _run_on_dask(scheduler, todo, out, collect, record)
        elif workers <= 1:
            for s in todo:
                record(run_session(s, out))
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(run_session, s, str(out)) for s in todo]
                for f in as_completed(futs):
                    record(f.result())
    report = {"manifest": str(Path(manifest).resolve()), "sessions": [rows[s.name] for s in sessions]}
    from .io.atomic import write_text

    write_text(out / "batch.json", json.dumps(report, indent=2) + "\n")
    write_text(out / "batch.md", markdown(report))
    return report


def markdown(report: dict) -> str:
    lines = ["| session | status | frames | s/frame | mean error (mm) | failed frames |", "|---|---|---:|---:|---:|---:|"]
    for r in report["sessions"]:
        status = r["status"] + (f": {r['error']}" if r.get("error") else "")
        lines.append(f"| {r['name']} | {status} | {r['frames'] if r['frames'] is not None else ''} | "
                     f"{r['seconds_per_frame'] if r['seconds_per_frame'] is not None else ''} | "
                     f"{r['error_mm_mean'] if r['error_mm_mean'] is not None else ''} | "
                     f"{r['failed_frames'] if r['failed_frames'] is not None else ''} |")
    return "\n".join(lines) + "\n"
