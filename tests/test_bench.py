"""mvpose bench: a quick configuration runs from disk in its own process and reports every figure."""
import json

from mvpose.bench import BenchConfig, markdown, run_bench


def test_quick_bench_reports_stages_memory_and_accuracy(tmp_path):
    rows = run_bench(tmp_path / "out", [BenchConfig(3, (400, 225), 3)], workdir=tmp_path / "work")
    (row,) = rows
    assert "error" not in row, row
    assert row["frames"] == 3 and row["peak_rss_mb"] > 50
    for stage in ("read", "features", "fit", "record", "total"):
        assert row["ms_per_frame"][stage] >= 0
    assert row["error_mm_mean"] is not None and row["speedup_vs_paper"] > 1
    # the unoptimised path beside it: the same accuracy (identical joints)
    assert row["unoptimised"]["mean_error_difference_mm"] == 0.0, row["unoptimised"]
    assert "fit.torso" in row["ms_per_frame_detail"]
    saved = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert saved["rows"][0]["config"] == row["config"]
    md = (tmp_path / "out" / "bench.md").read_text()
    assert md == markdown(rows) and "paper" in md and "unoptimised path" in md and "fit: torso" in md
