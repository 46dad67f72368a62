"""``mvpose inspect REC.rrd``: what a recording holds, without a viewer.

:func:`inspect` reads a recording back (through :func:`mvpose.record.read_recording`) and
returns its frames, cameras, entities with their archetypes (each matched against
:func:`mvpose.record.entity_table`), the optimiser's iteration range, and the run summary
stored in it. :func:`print_inspect` prints that for people. A file that is not a valid
recording (missing, empty, a folder, random bytes, a recording that mvpose did not write)
raises :class:`mvpose.errors.InputError` with one line naming the path and the problem.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .errors import InputError


def _archetype(column: str) -> str:
    return column.split(":", 1)[0] if ":" in column else column


def inspect(path: str | os.PathLike) -> dict:
    """The contents of a recording as a dict:

    ``path``, ``size_bytes``, ``application_id``, ``recording_id``, ``blueprint`` (embedded
    default blueprint present), ``frames`` (count), ``frame_range`` ([first, last] or None),
    ``iterations`` (number of iteration ticks), ``cameras`` ({name: {"resolution": [w, h]}}),
    ``entities`` ({path: {"archetypes": [...], "static": bool, "rows": n, "bytes": size of its
    Arrow data (what a viewer holds in memory), "stored_bytes": about its share of the file (its
    chunks LZ4-compressed), "pattern": table pattern or None}}), ``table`` (the entity table rows present: pattern -> count of entities),
    ``unknown_entities`` (paths not in the table), ``summary`` (the stored summary dict or None).
    """
    from .record import RecordingReadError, entity_rows, match_entity, read_recording

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not a Rerun recording (.rrd)")
    size = p.stat().st_size
    if size == 0:
        raise InputError(f"{p}: empty file, not a Rerun recording")
    try:
        info, chunks = read_recording(p, sizes=True)
    except RecordingReadError as e:
        raise InputError(f"{p}: {e}") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror or e})") from None

    entities: dict[str, dict[str, Any]] = {}
    frames: set[int] = set()
    iterations: set[int] = set()
    for ch in chunks:
        if not ch.columns:
            continue
        e = entities.setdefault(ch.entity.lstrip("/") or "/", {"archetypes": set(), "static": True, "rows": 0, "bytes": 0,
                                                                 "stored_bytes": 0})
        e["archetypes"].update(_archetype(c) for c in ch.columns)
        e["static"] = e["static"] and ch.static
        e["rows"] += ch.num_rows
        e["bytes"] += ch.nbytes
        e["stored_bytes"] += ch.stored_bytes
        if "frame" in ch.times:
            frames.update(int(x) for x in ch.times["frame"])
        if "iteration" in ch.times:
            iterations.update(int(x) for x in ch.times["iteration"])
    if not entities:
        raise InputError(f"{p}: the recording holds no data")
    if "world" not in entities and not any(k.startswith("world/") for k in entities):
        raise InputError(f"{p}: a Rerun recording, but not one written by mvpose (no 'world' entity)")

    table: dict[str, int] = {}
    unknown = []
    for path_, e in sorted(entities.items()):
        e["archetypes"] = sorted(e["archetypes"])
        pat = match_entity(path_)
        e["pattern"] = pat
        if pat is None:
            unknown.append(path_)
        else:
            table[pat] = table.get(pat, 0) + 1

    cameras: dict[str, dict] = {}
    for path_, e in entities.items():
        parts = path_.split("/")
        if len(parts) == 3 and parts[:2] == ["world", "cameras"] and "Pinhole" in e["archetypes"]:
            res = entity_rows(chunks, path_, "Pinhole:resolution")
            r = res[-1][1][0] if res and res[-1][1] else None
            cameras[parts[2]] = {"resolution": [int(round(v)) for v in r] if r else None}

    summary = None
    rows = entity_rows(chunks, "summary", "TextDocument:text")
    if rows and rows[-1][1]:
        try:
            summary = json.loads(rows[-1][1][0])
        except (ValueError, TypeError):
            summary = None

    cameras = dict(sorted(cameras.items()))
    return {
        "path": str(p),
        "size_bytes": size,
        "application_id": info["application_id"],
        "recording_id": info["recording_id"],
        "blueprint": info["blueprints"] > 0,
        "frames": len(frames),
        "frame_range": [min(frames), max(frames)] if frames else None,
        "iterations": len(iterations),
        "cameras": cameras,
        "entities": entities,
        "table": table,
        "unknown_entities": unknown,
        "summary": summary,
    }


def _fmt_summary(summary: dict) -> list[str]:
    lines = []
    err = summary.get("error_mm") or {}
    if isinstance(err, dict) and err.get("mean") is not None:
        lines.append(f"  mean joint error: {err['mean']} mm" + (f" (initialisation {err['init_mean']} mm)" if err.get("init_mean") is not None else ""))
        pj = err.get("per_joint") or {}
        if pj:
            lines.append("  per joint (mm): " + ", ".join(f"{k} {v}" for k, v in pj.items()))
    if summary.get("frame_rate"):
        lines.append(f"  frame rate: {summary['frame_rate']:g} fps (from {summary.get('frame_rate_source', '?')})")
    rec = summary.get("recording")
    if isinstance(rec, dict):
        lines.append(f"  level of detail: {rec.get('detail', '?')}; cameras logged as video: "
                     + (", ".join(rec.get("video_cameras") or []) or "none"))
    for k in ("frames", "cameras", "source", "interrupted"):
        if k in summary:
            lines.append(f"  {k}: {summary[k] if not isinstance(summary[k], list) else ', '.join(map(str, summary[k]))}")
    failed = summary.get("failed_frames") or []
    lines.append(f"  failed frames: {len(failed)}" + (": " + ", ".join(str(f.get('frame')) for f in failed[:20]) if failed else ""))
    q = summary.get("quality")
    if isinstance(q, dict) and q:
        lines.append("  feature quality: " + json.dumps(q, sort_keys=True)[:400])
    return lines


def _fmt_bytes(n: int) -> str:
    """``123 B``, ``45.6 KB``, ``7.8 MB`` (powers of 1000, as the file size above)."""
    if n < 1000:
        return f"{n} B"
    return f"{n / 1e3:.1f} KB" if n < 1e6 else f"{n / 1e6:.1f} MB"


def format_inspect(info: dict) -> str:
    """The human-readable report of :func:`inspect`."""
    from .record import entity_table

    mb = info["size_bytes"] / 1e6
    fr = info["frame_range"]
    out = [
        f"{info['path']}: Rerun recording '{info['recording_id']}' of '{info['application_id']}', {mb:.1f} MB",
        f"frames: {info['frames']}" + (f" ({fr[0]}..{fr[1]})" if fr else "") + f"; optimiser iteration ticks: {info['iterations']}",
        f"embedded default blueprint: {'yes' if info['blueprint'] else 'no'}",
        "cameras: " + (", ".join(f"{n} ({'x'.join(map(str, c['resolution'])) if c['resolution'] else '?'})" for n, c in info["cameras"].items()) or "none"),
        "",
        "entities (layout of mvpose.record.entity_table): count, archetypes, rows, bytes in the file (about: "
        f"LZ4-compressed chunks, {_fmt_bytes(sum(e['stored_bytes'] for e in info['entities'].values()))} in all) "
        f"and in the viewer's memory (Arrow data, {_fmt_bytes(sum(e['bytes'] for e in info['entities'].values()))} in all):",
    ]
    by_pat: dict[str, list[str]] = {}
    for path, e in info["entities"].items():
        if e["pattern"]:
            by_pat.setdefault(e["pattern"], []).append(path)
    w = max(len(p) for p, _, _ in entity_table())
    for pat, arch, what in entity_table():
        paths = by_pat.get(pat, [])
        if not paths:
            mark = "  -  "
        else:
            mark = f"{len(paths):>4} "
        rows = sum(info["entities"][p]["rows"] for p in paths)
        stored = _fmt_bytes(sum(info["entities"][p]["stored_bytes"] for p in paths)) if paths else "-"
        memory = _fmt_bytes(sum(info["entities"][p]["bytes"] for p in paths)) if paths else "-"
        logged = sorted({a for p in paths for a in info["entities"][p]["archetypes"]})
        out.append(f"  {mark}{pat:<{w}}  {', '.join(logged) if logged else arch:<40} {rows:>7} rows {stored:>9} {memory:>9}  {what}")
    if info["unknown_entities"]:
        out.append("  not in the table: " + ", ".join(info["unknown_entities"]))
    rest = info["size_bytes"] - sum(e["stored_bytes"] for e in info["entities"].values())
    out.append(f"  the rest of the file (the embedded blueprint, the file's framing): about {_fmt_bytes(max(0, rest))}")
    out.append("")
    if info["summary"] is not None:
        out.append("summary (stored in the recording; wall-clock figures are only in the --summary JSON):")
        out.extend(_fmt_summary(info["summary"]))
    else:
        out.append("summary: none stored (the run did not finish?)")
    return "\n".join(out)


def print_inspect(path: str | os.PathLike) -> dict:
    """Print the report of a recording; returns :func:`inspect`'s dict. Raises InputError."""
    info = inspect(path)
    print(format_inspect(info))
    return info
