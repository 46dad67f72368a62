"""mvpose bench: a quick configuration runs from disk in its own process and reports every figure
(speed is the benchmark's to judge, not the tests': only that each figure is there and adds up)."""
import json

from mvpose.bench import PAPER_SECONDS_PER_FRAME, BenchConfig, markdown, run_bench

#: The quick configuration's mean joint error, measured 28.99 mm (3 cameras, 640x360, 3 frames).
BENCH_MEAN_MM = 28.99


def test_quick_bench_reports_stages_memory_and_accuracy(tmp_path):
    rows = run_bench(tmp_path / "out", [BenchConfig(3, (640, 360), 3)], workdir=tmp_path / "work")
    (row,) = rows
    assert "error" not in row, row
    assert row["frames"] == 3 and row["peak_rss_mb"] > 50
    ms = row["ms_per_frame"]
    for stage in ("read", "features", "fit", "record", "total"):  # every stage did some work
        assert ms[stage] > 0, (stage, ms)
    assert ms["total"] >= ms["fit"]  # the fit runs in the main process, inside the total
    # the report's arithmetic (ms_per_frame is rounded to 0.1 ms, the ratio to 0.1)
    assert abs(row["speedup_vs_paper"] - PAPER_SECONDS_PER_FRAME * 1000 / ms["total"]) < 0.05 + 1e-3 * row["speedup_vs_paper"]
    print(f"\nbench error_mm_mean {row['error_mm_mean']}")
    assert row["error_mm_mean"] < 1.2 * BENCH_MEAN_MM + 5.0, row["error_mm_mean"]
    # the unoptimised path beside it: the same accuracy (identical joints)
    assert row["unoptimised"]["mean_error_difference_mm"] == 0.0, row["unoptimised"]
    assert "fit.torso" in row["ms_per_frame_detail"]
    saved = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert saved["rows"][0]["config"] == row["config"]
    md = (tmp_path / "out" / "bench.md").read_text()
    assert md == markdown(rows) and "paper" in md and "unoptimised path" in md and "fit: torso" in md
