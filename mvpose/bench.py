"""``mvpose bench``: per-stage speed, peak memory and accuracy over a sweep of synthetic sequences.

Each configuration is rendered to disk first (not timed), then run from disk in a fresh
process exactly as ``mvpose run --data DIR`` would, so that peak memory (the child's maximum
resident set size) and timings belong to that configuration alone. The sweep covers cameras
(3, 4, 8), resolution (960x540, 1920x1080) and sequence length (50, 200 frames).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

PAPER_SECONDS_PER_FRAME = 129.0
PAPER_MEAN_ERROR_MM = 75.0


@dataclass(frozen=True)
class BenchConfig:
    cameras: int
    size: tuple[int, int]
    frames: int
    fps: float = 25.0

    @property
    def name(self) -> str:
        return f"{self.cameras}cam_{self.size[0]}x{self.size[1]}_{self.frames}f" + (f"_{self.fps:g}fps" if self.fps != 25.0 else "")


def sweep(quick: bool = False) -> list[BenchConfig]:
    """The standard sweep (``quick``: a small subset for smoke tests)."""
    if quick:
        return [BenchConfig(3, (640, 360), 6)]
    base = BenchConfig(3, (1920, 1080), 50)
    # the 200-frame sequence is the same 2 s of walking sampled at 100 fps, so that the person
    # stays in the capture volume: cost and memory against length, same motion
    return [base, BenchConfig(4, (1920, 1080), 50), BenchConfig(8, (1920, 1080), 50),
            BenchConfig(3, (960, 540), 50), BenchConfig(3, (960, 540), 200, fps=100.0)]


_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from mvpose.pipeline import RunOptions, run
data, out, reference = sys.argv[1], Path(sys.argv[2]), sys.argv[3] == "1"
t0 = time.perf_counter()
s = run(RunOptions(data=Path(data), save=out / "bench.rrd", summary=out / "summary.json"))
s["wall_seconds"] = time.perf_counter() - t0
s["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps(s))
"""


def _synth(cfg: BenchConfig, folder: Path) -> None:
    from .synth.rig import DEFAULT_CAMERAS
    from .synth.sequence import SynthOptions, SyntheticSequence, write_sequence

    kw = dict(frames=(0, cfg.frames, 1), cameras=8, size=cfg.size, seed=1)
    if cfg.fps != 25.0:
        kw["fps"] = cfg.fps
    names = list(DEFAULT_CAMERAS) if cfg.cameras == 3 else None
    if cfg.cameras == 4:
        names = ["cam1", "cam3", "cam5", "cam7"]
    if cfg.cameras == 8:
        names = None
    if names:
        kw["select"] = tuple(names)
    write_sequence(SyntheticSequence(SynthOptions(**kw)), folder)


def run_config(cfg: BenchConfig, workdir: Path) -> dict:
    seq = workdir / cfg.name
    if not (seq / "calibration.toml").is_file():
        _synth(cfg, seq)
    out = workdir / (cfg.name + "_out")
    out.mkdir(exist_ok=True)
    p = subprocess.run([sys.executable, "-c", _CHILD, str(seq), str(out), "0"], capture_output=True, text=True)
    if p.returncode != 0:
        return {"config": cfg.name, "error": (p.stderr.strip().splitlines() or ["?"])[-1]}
    s = json.loads(p.stdout.strip().splitlines()[-1])
    spf = s["seconds_per_frame"]
    row = {
        "config": cfg.name, "cameras": cfg.cameras, "size": f"{cfg.size[0]}x{cfg.size[1]}", "frames": s["frames"],
        "ms_per_frame": {k: round(v * 1000, 1) for k, v in spf.items()},
        "ms_per_frame_detail": {k: round(v * 1000, 1) for k, v in s.get("seconds_per_frame_detail", {}).items()},
        "features_ms_per_view": round(spf.get("features", 0) * 1000 / cfg.cameras, 1),
        "peak_rss_mb": round(s["peak_rss_mb"], 1),
        "error_mm_mean": s["error_mm"]["mean"], "init_error_mm_mean": s["error_mm"]["init_mean"],
        "speedup_vs_paper": round(PAPER_SECONDS_PER_FRAME / spf["total"], 1) if spf.get("total") else None,
        "failed_frames": len(s["failed_frames"]),
    }
    return row


def markdown(rows: list[dict]) -> str:
    stages = ["read", "features", "init", "fit", "record", "total"]
    head = "| config | frames | " + " | ".join(f"{s} ms" for s in stages) + " | features ms/view | peak MB | mean error mm | x paper speed |"
    lines = [head, "|" + "---|" * (len(stages) + 6)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['config']} | failed: {r['error']} |")
            continue
        ms = r["ms_per_frame"]
        lines.append(f"| {r['config']} | {r['frames']} | " + " | ".join(str(ms.get(s, "")) for s in stages)
                     + f" | {r['features_ms_per_view']} | {r['peak_rss_mb']} | {r['error_mm_mean']} | {r['speedup_vs_paper']} |")
    lines.append(f"| paper (3 cameras, 1920x1080) | 50 | | | | | | {PAPER_SECONDS_PER_FRAME * 1000:.0f} | | | {PAPER_MEAN_ERROR_MM} | 1 |")
    return "\n".join(lines) + "\n"


def run_bench(out: Path, configs: list[BenchConfig], workdir: Path | None = None, progress=None) -> list[dict]:
    from .io.atomic import write_text

    rows = []
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="mvpose-bench-")
        workdir = Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        for i, cfg in enumerate(configs):
            rows.append(run_config(cfg, workdir))
            if progress:
                progress(i + 1, len(configs))
    finally:
        if tmp is not None:
            tmp.cleanup()
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "bench.json", json.dumps({"machine": machine(), "rows": rows}, indent=2) + "\n")
    write_text(out / "bench.md", markdown(rows))
    return rows


def machine() -> dict:
    import platform

    return {"python": platform.python_version(), "cpu_count": os.cpu_count(), "platform": platform.platform()}
