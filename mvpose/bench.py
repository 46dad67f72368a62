"""``mvpose bench``: per-stage speed, peak memory and accuracy over a sweep of synthetic sequences.

Each configuration is rendered to disk first (not timed), then run from disk in a fresh
process exactly as ``mvpose run --data DIR`` would, so that peak memory and timings belong to
that configuration alone. Peak memory is that of the whole process tree (the run and its
feature and recorder processes, sampled every 50 ms). The sweep covers cameras (3, 4, 8),
resolution (960x540, 1920x1080) and sequence length (50, 200 frames); the first configuration
is also run on the unoptimised path (``parallel=False``: one thread, no worker processes), to
show that the optimisations leave the result alone.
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
import json, os, sys, threading, time
from pathlib import Path
from mvpose.pipeline import RunOptions, run
from mvpose.bench import tree_rss_mb
data, out, reference = sys.argv[1], Path(sys.argv[2]), sys.argv[3] == "1"
peak, done = [0.0], threading.Event()
def sample():
    while not done.wait(0.05):
        peak[0] = max(peak[0], tree_rss_mb(os.getpid()))
threading.Thread(target=sample, daemon=True).start()
t0 = time.perf_counter()
s = run(RunOptions(data=Path(data), save=out / "reference.rrd", parallel=False, threads=1) if reference
        else RunOptions(data=Path(data), save=out / "bench.rrd", summary=out / "summary.json"))
s["wall_seconds"] = time.perf_counter() - t0
done.set()
s["peak_rss_mb"] = max(peak[0], tree_rss_mb(os.getpid()))
print(json.dumps(s))
"""


def tree_rss_mb(pid: int) -> float:
    """Resident memory (MB) of a process and all its descendants, from /proc (0 elsewhere)."""
    try:
        kids: dict[int, list[int]] = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except (OSError, ValueError, IndexError):
                    continue
                kids.setdefault(ppid, []).append(int(d))
        total, todo = 0, [pid]
        while todo:
            p = todo.pop()
            todo.extend(kids.get(p, []))
            try:
                with open(f"/proc/{p}/status") as f:
                    for line in f:
                        if line.startswith("VmRSS:"):
                            total += int(line.split()[1])
                            break
            except OSError:
                continue
        return total / 1024.0
    except OSError:
        return 0.0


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


def run_config(cfg: BenchConfig, workdir: Path, reference: bool = False) -> dict:
    """One configuration's row (``reference``: also run it on the unoptimised path)."""
    seq = workdir / cfg.name
    if not (seq / "calibration.toml").is_file():
        _synth(cfg, seq)
    out = workdir / (cfg.name + "_out")
    out.mkdir(exist_ok=True)
    s = _run_child(seq, out, reference=False)
    if "error" in s:
        return {"config": cfg.name, "error": s["error"]}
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
    if reference:
        r = _run_child(seq, out, reference=True)
        row["unoptimised"] = ({"error": r["error"]} if "error" in r else
                              {"ms_per_frame_total": round(r["seconds_per_frame"]["total"] * 1000, 1),
                               "error_mm_mean": r["error_mm"]["mean"],
                               "mean_error_difference_mm": round(abs(r["error_mm"]["mean"] - s["error_mm"]["mean"]), 3)})
    return row


def _run_child(seq: Path, out: Path, reference: bool) -> dict:
    p = subprocess.run([sys.executable, "-c", _CHILD, str(seq), str(out), "1" if reference else "0"],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(p.stdout.strip().splitlines()[-1])


STAGES = ["read", "features", "init", "fit", "record", "total"]
FIT_STAGES = ["torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"]


def markdown(rows: list[dict]) -> str:
    """The sweep as Markdown: the stages (CPU ms per frame of the threads and processes doing
    them; they overlap, so ``total``, the wall clock, is less than their sum), the fitting
    stages within ``fit``, memory and accuracy, with the paper's figures beside ours."""
    head = ("| config | frames | " + " | ".join(f"{s} ms" for s in STAGES) + " | features ms/view | "
            + " | ".join(f"fit: {s}" for s in FIT_STAGES) + " | peak MB | mean error mm | x paper speed |")
    lines = [head, "|" + "---|" * (len(STAGES) + len(FIT_STAGES) + 6)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['config']} | failed: {r['error']} |")
            continue
        ms, det = r["ms_per_frame"], r.get("ms_per_frame_detail", {})
        lines.append(f"| {r['config']} | {r['frames']} | " + " | ".join(str(ms.get(s, "")) for s in STAGES)
                     + f" | {r['features_ms_per_view']} | " + " | ".join(str(det.get(f"fit.{s}", "")) for s in FIT_STAGES)
                     + f" | {r['peak_rss_mb']} | {r['error_mm_mean']} | {r['speedup_vs_paper']} |")
    cells = [""] * (len(STAGES) - 1) + [f"{PAPER_SECONDS_PER_FRAME * 1000:.0f}"] + [""] * (1 + len(FIT_STAGES) + 1)
    lines.append("| paper (3 cameras, 1920x1080) | 50 | " + " | ".join(cells) + f" | {PAPER_MEAN_ERROR_MM} | 1 |")
    for r in rows:
        u = r.get("unoptimised")
        if u and "error" not in u:
            lines.append(f"\n{r['config']} on the unoptimised path (one thread, no worker processes): "
                         f"{u['ms_per_frame_total']} ms per frame, mean error {u['error_mm_mean']} mm "
                         f"(difference {u['mean_error_difference_mm']} mm).")
    return "\n".join(lines) + "\n"


def run_bench(out: Path, configs: list[BenchConfig], workdir: Path | None = None, progress=None,
              reference: bool = True) -> list[dict]:
    """Run the configurations, write bench.json and bench.md to ``out``; ``reference``: also
    run the first configuration on the unoptimised path."""
    from .io.atomic import write_text

    rows = []
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="mvpose-bench-")
        workdir = Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    before = reference_loop()
    try:
        for i, cfg in enumerate(configs):
            rows.append(run_config(cfg, workdir, reference=reference and i == 0))
            if progress:
                progress(i + 1, len(configs))
    finally:
        if tmp is not None:
            tmp.cleanup()
    out.mkdir(parents=True, exist_ok=True)
    m = machine()
    m["reference_loop_s_before"] = before
    write_text(out / "bench.json", json.dumps({"machine": m, "rows": rows}, indent=2) + "\n")
    write_text(out / "bench.md", markdown(rows))
    return rows


def machine() -> dict:
    import platform

    return {"python": platform.python_version(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "reference_loop_s": reference_loop()}


def reference_loop(n: int = 5_000_000) -> float:
    """Seconds of a fixed pure-Python loop on one core: how fast this machine is right now.
    A shared virtual machine's speed drifts (here by up to 1.5x within an hour); divide a
    sweep's times by this figure to compare sweeps taken at different times."""
    import time

    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return round(time.perf_counter() - t0, 3)
