"""Snapshot tests of recordings: read an .rrd back and compare its figures with JSON snapshots.

:func:`extract` reads a recording (through :func:`mvpose.record.read_recording`, i.e. rerun's
``RrdReader``) and pulls out, per view and frame: the silhouette area and a SHA-1 of the mask
bytes (the mask filled back in from its logged outline, :func:`mvpose.record.outline_mask`),
the skin area and hash, the skin ellipses' parameters, the contour's label counts; per
stage and frame: the Nelder-Mead iteration and evaluation counts and the final cost; per frame:
the estimated and ground-truth 3D joints and the per-joint errors. :func:`compare` compares two
such dicts (exact for ints, strings, hashes and list lengths; floats within a tolerance) and
returns the differences; :func:`check_snapshot` compares against ``tests/snapshots/<name>.json``.

Regenerate every snapshot with ONE command (from the project root)::

    MVPOSE_UPDATE_SNAPSHOTS=1 .venv/bin/python -m pytest tests/test_record.py -q

(or ``python tests/snapshot_tools.py update``, which runs the same). Review the JSON diff with
``git diff tests/snapshots`` before committing it.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

SNAPSHOT_DIR = Path(__file__).resolve().parent / "snapshots"
UPDATE_ENV = "MVPOSE_UPDATE_SNAPSHOTS"
#: Float tolerances: |a - b| <= ATOL + RTOL * |b|. Pixels, millimetres, metres and costs all sit
#: comfortably inside these at float32 precision; a real change (a moved ellipse, a different
#: fit) does not.
RTOL = 1e-4
ATOL = 1e-3


def _round(x: float, sig: int = 7) -> float | None:
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{sig}g}")


def _sha1(a: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def extract(path: str | os.PathLike) -> dict[str, Any]:
    """The snapshot figures of a recording (JSON-serialisable; see the module docstring)."""
    from mvpose.record import JOINTS, LIMBS, entity_arrays, entity_rows, outline_mask, read_recording

    _, chunks = read_recording(path)
    entities = sorted({c.entity.lstrip("/") for c in chunks})
    cams = sorted(p.split("/")[2] for p in entities if p.startswith("world/cameras/") and p.count("/") == 2)
    stages = sorted(p.split("/")[1] for p in entities if p.startswith("optimizer/") and p.count("/") == 1)
    out: dict[str, Any] = {"cameras": cams, "views": {}, "stages": {}, "joints": {}, "errors_mm": {}}
    frames: set[int] = set()

    for cam in cams:
        base = f"world/cameras/{cam}"
        view: dict[str, dict] = {}

        def slot(f):
            frames.add(f)
            return view.setdefault(str(f), {})

        res = entity_rows(chunks, base, "Pinhole:resolution")
        size = tuple(int(round(v)) for v in res[-1][1][0]) if res else (1, 1)
        for kind in ("silhouette", "skin"):  # the masks drawn back from their logged outlines
            for f, strips in entity_rows(chunks, f"{base}/{kind}", "LineStrips2D:strips"):
                if f is None:
                    continue
                mask = outline_mask([np.asarray(p, float).reshape(-1, 2) for p in strips], size)
                slot(f)[f"{kind}_area"] = int(np.count_nonzero(mask))
                slot(f)[f"{kind}_sha1"] = _sha1(mask.astype(np.uint8))
        cols = {k: entity_rows(chunks, f"{base}/skin_ellipses", f"mvpose.EllipseParams:{k}")
                for k in ("center_x", "center_y", "major", "minor", "angle_deg", "area", "role")}
        for i, (f, _) in enumerate(cols["center_x"]):
            if f is None:
                continue
            ells = []
            for j in range(len(cols["center_x"][i][1])):
                ells.append({k: (cols[k][i][1][j] if k == "role" else int(cols[k][i][1][j]) if k == "area"
                                 else _round(cols[k][i][1][j])) for k in cols})
            slot(f)["ellipses"] = ells
        for f, ids in entity_arrays(chunks, f"{base}/contour", "Points2D:class_ids"):
            if f is None:
                continue
            vals, counts = np.unique(ids.astype(int), return_counts=True)
            slot(f)["contour_labels"] = {LIMBS.get(int(v), str(int(v))): int(c) for v, c in zip(vals, counts)}
        out["views"][cam] = dict(sorted(view.items(), key=lambda kv: int(kv[0])))

    for st in stages:
        rows = {k: entity_rows(chunks, f"optimizer/{st}", f"mvpose.StageStats:{k}")
                for k in ("iterations", "evaluations", "converged", "final_cost")}
        per = {}
        for i, (f, it) in enumerate(rows["iterations"]):
            if f is None:
                continue
            per[str(f)] = {"iterations": int(it[0]), "evaluations": int(rows["evaluations"][i][1][0]),
                           "converged": bool(rows["converged"][i][1][0]), "final_cost": _round(rows["final_cost"][i][1][0])}
        n_cost = sum(len(v) for _, v in entity_arrays(chunks, f"optimizer/{st}/cost", "Scalars:scalars", timeline="iteration"))
        out["stages"][st] = {"frames": per, "cost_rows": n_cost}

    for which in ("estimate", "ground_truth"):
        pos = entity_arrays(chunks, f"world/skeleton/{which}", "Points3D:positions")
        kps = entity_arrays(chunks, f"world/skeleton/{which}", "Points3D:keypoint_ids")
        kp_by_frame = {f: k for f, k in kps}
        per = {}
        for f, p in pos:
            if f is None:
                continue
            P = p.reshape(-1, 3)
            ids = kp_by_frame.get(f, np.arange(len(P)))
            per[str(f)] = {JOINTS[int(k)]: [_round(v) for v in P[i]] for i, k in enumerate(ids)}
            frames.add(f)
        out["joints"][which] = per

    for name in list(JOINTS) + ["mean"]:
        for f, v in entity_arrays(chunks, f"errors/{name}", "Scalars:scalars"):
            if f is None:
                continue
            out["errors_mm"].setdefault(str(f), {})[name] = _round(v[0])
    out["frames"] = sorted(frames)
    return out


def compare(actual: Any, expected: Any, path: str = "", rtol: float = RTOL, atol: float = ATOL) -> list[str]:
    """Differences between two extracted dicts: ``path: actual != expected`` lines (empty if equal)."""
    diffs: list[str] = []
    if isinstance(expected, dict) and isinstance(actual, dict):
        for k in sorted(set(expected) | set(actual), key=str):
            p = f"{path}.{k}" if path else str(k)
            if k not in actual:
                diffs.append(f"{p}: missing (expected {_short(expected[k])})")
            elif k not in expected:
                diffs.append(f"{p}: unexpected {_short(actual[k])}")
            else:
                diffs.extend(compare(actual[k], expected[k], p, rtol, atol))
        return diffs
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{path}: length {len(actual)} != {len(expected)}"]
        for i, (a, e) in enumerate(zip(actual, expected)):
            diffs.extend(compare(a, e, f"{path}[{i}]", rtol, atol))
        return diffs
    if isinstance(expected, bool) or isinstance(actual, bool) or isinstance(expected, str) or isinstance(actual, str):
        return [] if actual == expected else [f"{path}: {_short(actual)} != {_short(expected)}"]
    if isinstance(expected, int) and isinstance(actual, int):
        return [] if actual == expected else [f"{path}: {actual} != {expected}"]
    if isinstance(expected, (int, float)) and isinstance(actual, (int, float)):
        if abs(actual - expected) <= atol + rtol * abs(expected):
            return []
        return [f"{path}: {actual} != {expected} (tolerance {atol} + {rtol}*|expected|)"]
    return [] if actual == expected else [f"{path}: {_short(actual)} != {_short(expected)}"]


def _short(v: Any) -> str:
    s = json.dumps(v) if not isinstance(v, str) else repr(v)
    return s if len(s) < 80 else s[:77] + "..."


def updating() -> bool:
    return os.environ.get(UPDATE_ENV, "") not in ("", "0", "false", "no")


def snapshot_path(name: str) -> Path:
    return SNAPSHOT_DIR / f"{name}.json"


def check_snapshot(name: str, actual: dict) -> None:
    """Assert ``actual`` matches ``tests/snapshots/<name>.json`` (a missing or unreadable snapshot
    fails); only with the explicit MVPOSE_UPDATE_SNAPSHOTS=1 (re)write the snapshot instead."""
    p = snapshot_path(name)
    if updating():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        return
    if not p.is_file():
        raise AssertionError(f"no snapshot {p}; create it with: {UPDATE_ENV}=1 python -m pytest tests/test_record.py")
    try:
        expected = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise AssertionError(f"unreadable snapshot {p} ({e}); regenerate it with {UPDATE_ENV}=1") from None
    diffs = compare(json.loads(json.dumps(actual)), expected)
    if diffs:
        more = f"\n... and {len(diffs) - 30} more" if len(diffs) > 30 else ""
        raise AssertionError(f"recording differs from snapshot {p.name} ({len(diffs)} differences; regenerate with "
                             f"{UPDATE_ENV}=1 if intended):\n" + "\n".join(diffs[:30]) + more)


if __name__ == "__main__":  # python tests/snapshot_tools.py update
    if sys.argv[1:] != ["update"]:
        sys.exit("usage: python tests/snapshot_tools.py update")
    import subprocess

    root = Path(__file__).resolve().parent.parent
    sys.exit(subprocess.call([sys.executable, "-m", "pytest", "-q", "tests/test_record.py"], cwd=root,
                             env=dict(os.environ, **{UPDATE_ENV: "1"})))
