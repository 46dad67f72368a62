"""Fixtures shared by several test files: one small run of the whole pipeline (the default
preset on a few frames of the default synthetic sequence at 640x360), recorded once per session
and read by the accuracy bounds (test_accuracy.py) and the pipeline snapshot (test_record.py)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from mvpose.pipeline import RunOptions, run
from mvpose.synth.rig import DEFAULT_CAMERAS
from mvpose.synth.sequence import SynthOptions

#: The small run: the default sequence's first 6 frames and default cameras, at 640x360.
SMALL_RUN = SynthOptions(frames=(0, 6, 1), cameras=8, size=(640, 360), select=tuple(DEFAULT_CAMERAS), seed=0)


@dataclass(frozen=True)
class SmallRun:
    summary: dict
    recording: Path


@pytest.fixture(scope="session")
def small_run(tmp_path_factory) -> SmallRun:
    """The whole pipeline, default options and the trajectory filter, on :data:`SMALL_RUN`, recorded."""
    d = tmp_path_factory.mktemp("small_run")
    summary = run(RunOptions(synth=SMALL_RUN, save=d / "run.rrd", filter="butterworth"))
    return SmallRun(summary, d / "run.rrd")
