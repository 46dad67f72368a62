"""Markdown tables for the README from a run summary (``mvpose run --summary s.json``).

    python benchmarks/readme_tables.py s.json [paper_preset_summary.json]
"""
from __future__ import annotations

import json
import sys

from mvpose.evaluate import PAPER_TABLE2
from mvpose.skeleton import JOINTS


def table2_md(t2: dict, title: str) -> str:
    rows = [f"**{title}**", "",
            "| joint | dX mean | dX std | dY mean | dY std | dZ mean | dZ std | distance | paper (distance) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k, name in enumerate(JOINTS):
        r = t2[name]
        p = PAPER_TABLE2["per_joint"][f"P{k + 1}"]
        rows.append(f"| P{k + 1} {name} | {r['mean_dx']:.1f} | {r['std_dx']:.1f} | {r['mean_dy']:.1f} | {r['std_dy']:.1f} | "
                    f"{r['mean_dz']:.1f} | {r['std_dz']:.1f} | {r['mean_d']:.1f} | {p} |")
    a = t2["average"]
    rows.append(f"| average | {a['mean_dx']:.1f} | {a['std_dx']:.1f} | {a['mean_dy']:.1f} | {a['std_dy']:.1f} | "
                f"{a['mean_dz']:.1f} | {a['std_dz']:.1f} | {a['mean_d']:.1f} | {PAPER_TABLE2['average']} |")
    return "\n".join(rows) + "\n"


def main(path: str, paper_path: str | None = None) -> None:
    s = json.load(open(path))
    q = s["quality"]
    t = s["seconds_per_frame"]
    n = len(s["cameras"])
    print("| feature figure | target | measured |\n|---|---|---|")
    print(f"| silhouette IoU (mean over views and frames) | >= 0.97 | {q['silhouette_iou']} |")
    print(f"| skin precision / recall (pooled) | >= 0.90 each | {q['skin_precision']} / {q['skin_recall']} |")
    print(f"| ellipse end points, median distance to projected GT head, neck, hands, elbows | < 15 px | {q['ellipse_endpoint_px']} px |")
    print(f"| contour labelling accuracy, all frames / leg-overlap frames | >= 0.85 | {q['contour_label_accuracy']} / {q['contour_label_accuracy_overlap']} |")
    print(f"| feature extraction per 1080p view | <= 100 ms | {t['features'] / n * 1000:.0f} ms |")
    print()
    e = s["error_mm"]
    print(table2_md(e["table2"], f"Fitted ({s['frames']} frames): mean {e['mean']} mm"))
    if e.get("init_table2"):
        print(table2_md(e["init_table2"], f"Initialisation only, no fitting: mean {e['init_mean']} mm"))
    if paper_path:
        p = json.load(open(paper_path))
        print(table2_md(p["error_mm"]["table2"], f"The paper's exact objective (--objective paper): mean {p['error_mm']['mean']} mm"))
    print("| stage | s/frame |\n|---|---:|")
    for k, v in {**t, **s.get("seconds_per_frame_detail", {})}.items():
        print(f"| {k} | {v} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
