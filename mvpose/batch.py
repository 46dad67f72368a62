"""Many sessions at once: ``mvpose batch MANIFEST --out DIR``.

A manifest (TOML) lists sessions as ``[[session]]`` tables with ``name`` and ``data`` required
and any ``run`` option besides (``calibration``, ``frames``, ``cameras``, ``background_frames``,
``objective``, ``seed``, ``raw_images``, ``fit``); relative paths resolve against the manifest's
folder. Each session writes ``DIR/<name>/recording.rrd``, ``summary.json``, ``joints.csv`` and
``joints.trc``, and when it fits (the default) ``joints.c3d`` and ``joints.bvh``; the batch writes
``DIR/batch.json`` and ``DIR/batch.md``.

Sessions are independent, frames within one are not: a session is the unit of work. Locally
they run in worker processes (``--workers N``); with ``--scheduler ADDRESS`` they run on an
existing Dask distributed cluster (``pip install mvpose[dask]``). A session whose four outputs
exist and whose summary says it completed is skipped on a rerun (``--force`` redoes it); a
session that fails is reported with its error and does not stop the others. Every output is
written atomically, so a killed batch leaves only complete sessions behind.
"""
from __future__ import annotations

import json
import re
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import InputError, MvposeError

try:
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover
    import tomli as _toml  # type: ignore[no-redef]

OUTPUTS = ("recording.rrd", "summary.json", "joints.csv", "joints.trc")
#: written besides by sessions that fit (not needed for a session to count as complete)
FIT_OUTPUTS = ("joints.c3d", "joints.bvh")
_RUN_KEYS = {"calibration", "frames", "cameras", "background_frames", "objective", "seed", "raw_images", "fit",
             "threads", "height"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass
class Session:
    name: str
    data: Path
    options: dict = field(default_factory=dict)


def load_manifest(path: str | Path) -> list[Session]:
    """Parse and validate a batch manifest; one-line InputError on any problem."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: manifest not found")
    try:
        doc = _toml.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, _toml.TOMLDecodeError) as e:
        raise InputError(f"{p}: not a valid TOML manifest ({str(e).splitlines()[0]})") from None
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
        if "calibration" in opts:
            opts["calibration"] = str((base / opts["calibration"]).resolve())
        if "cameras" in opts and isinstance(opts["cameras"], str):
            opts["cameras"] = [c.strip() for c in opts["cameras"].split(",") if c.strip()]
        sessions.append(Session(name, (base / str(t["data"])).resolve(), opts))
    return sessions


def run_options(session: Session, out_dir: Path):
    """The RunOptions of one session (the same as ``mvpose run`` with those options)."""
    from .options import RunOptions, parse_frames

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
        objective=str(o.get("objective", "robust")), threads=int(o.get("threads", 1)), seed=int(o.get("seed", 0)),
        height=float(o["height"]) if o.get("height") is not None else None,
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


def run_session(session: Session, out_dir: str | Path) -> dict:
    """Run one session; never raises: returns {name, ok, summary | error, seconds}."""
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    try:
        from .pipeline import run

        opts = run_options(session, out_dir)
        (out_dir / session.name).mkdir(parents=True, exist_ok=True)
        summary = run(opts)
        return {"name": session.name, "ok": True, "summary": summary, "seconds": time.perf_counter() - t0}
    except MvposeError as e:
        return {"name": session.name, "ok": False, "error": str(e), "seconds": time.perf_counter() - t0}
    except Exception as e:  # noqa: BLE001 - a failing session must not stop the others
        last = traceback.format_exception_only(type(e), e)[-1].strip()
        return {"name": session.name, "ok": False, "error": last, "seconds": time.perf_counter() - t0}


def _row(name: str, status: str, s: dict | None, error: str | None = None) -> dict:
    row = {"name": name, "status": status, "frames": None, "seconds_per_frame": None, "error_mm_mean": None,
           "failed_frames": None, "error": error}
    if s:
        row.update(frames=s.get("frames"), seconds_per_frame=s.get("seconds_per_frame", {}).get("total"),
                   error_mm_mean=s.get("error_mm", {}).get("mean"), failed_frames=len(s.get("failed_frames", [])))
    return row


def run_batch(manifest: str | Path, out_dir: str | Path, *, workers: int = 2, scheduler: str | None = None,
              force: bool = False, progress: Callable[[int, int], None] | None = None) -> dict:
    """Run every session of a manifest; returns the batch report (also written as JSON and Markdown)."""
    sessions = load_manifest(manifest)
    out = Path(out_dir)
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
            try:
                from dask.distributed import Client, as_completed as dask_completed
            except ImportError:
                raise InputError("--scheduler needs Dask: pip install 'mvpose[dask]'") from None
            try:
                client = Client(scheduler, timeout="10s")
            except OSError as e:
                raise InputError(f"{scheduler}: cannot reach the Dask scheduler ({e})") from None
            try:
                futs = [client.submit(run_session, s, str(out), key=f"mvpose-{s.name}-{time.time_ns()}", pure=False)
                        for s in todo]
                for f in dask_completed(futs):
                    record(f.result())
            finally:
                client.close()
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
