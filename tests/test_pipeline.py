"""The optimised pipeline (feature process or prefetch thread, parallel views, background
recording) gives exactly the joints of the unoptimised sequential path."""
import numpy as np

from mvpose.fit.export import read_csv
from mvpose.pipeline import RunOptions, run
from mvpose.synth.sequence import SynthOptions


def test_parallel_equals_sequential(tmp_path):
    synth = SynthOptions(frames=(20, 22, 1), cameras=8, size=(640, 360), select=("cam3", "cam5", "cam7"), seed=7)
    fast = run(RunOptions(synth=synth, save=tmp_path / "a.rrd", csv=tmp_path / "a.csv", threads=2, parallel=True))
    slow = run(RunOptions(synth=synth, save=tmp_path / "b.rrd", csv=tmp_path / "b.csv", threads=1, parallel=False))
    thread = run(RunOptions(synth=synth, csv=tmp_path / "c.csv", threads=2, parallel=True, feature_process=False))
    a, b, c = (read_csv(tmp_path / f"{k}.csv")[1] for k in "abc")
    assert a.shape == (2, 15, 3)
    assert np.abs(a - b).max() < 1e-9  # within 1 mm is asked; they are identical
    assert np.abs(c - b).max() < 1e-9
    assert fast["error_mm"] == slow["error_mm"] == thread["error_mm"]
    assert fast["quality"] == slow["quality"] == thread["quality"]
    assert fast["quality"]["silhouette_iou"] > 0.9 and fast["quality"]["contour_label_accuracy"] > 0.5
