"""Accuracy bounds that a worse fit fails: the whole pipeline (default preset) on small synthetic
runs, its mean, limb-mean, worst-frame and per-joint errors each bounded near the measured figure.

Each bound is ``measured x 1.2 + 5 mm`` (:func:`bound_mm`): loose enough for the run-to-run
noise of another machine's floating point, tight enough that a real loss of accuracy (a limb
lost, a prior switched off, a weight halved) fails. The figures are measured on this code with
``python -m pytest tests/test_accuracy.py -q -s`` (each test prints them). When the fit gets
better, move the figures down in the same commit; when a change makes it worse on purpose, say
why in that commit.
"""
from __future__ import annotations

import pytest

from mvpose.pipeline import RunOptions, run
from mvpose.skeleton import JOINTS
from mvpose.synth.sequence import SynthOptions


def bound_mm(measured: float) -> float:
    """The bound of a figure measured at ``measured`` mm."""
    return 1.2 * measured + 5.0


# -- the default sequence's first frames: the small run of conftest.py (3 cameras, 640x360) ----------
# (the take's start repaired, the default since the sixth round of 2026-12-22: frames 0-1 of these
# six tracked again from frame 2, their self-check below the take's median by more than its spread -- 21.16 -> 21.38
# mm, the left hand 7.7 -> 15.2, frame 0 better, frame 1 worse; on the real demo 52.9 -> 44.1)
DEFAULT_MEAN_MM = 21.38
DEFAULT_LIMB_MEAN_MM = 22.34
DEFAULT_WORST_FRAME_MM = 28.56
DEFAULT_PER_JOINT_MM = {
    "pelvis": 15.66, "left_hip": 15.38, "left_knee": 19.9, "left_ankle": 20.58, "right_hip": 19.69,
    "right_knee": 12.45, "right_ankle": 21.05, "neck": 13.91, "head": 23.06, "left_shoulder": 35.83,
    "left_elbow": 45.56, "left_hand": 15.23, "right_shoulder": 29.07, "right_elbow": 19.82, "right_hand": 13.55,
}

# -- a hard rig: 3 cameras on a 2.5 m circle, 2.2 m high (the suite's radius_2.5), 640x360 --------------
HARD_RIG = SynthOptions(frames=(0, 6, 1), cameras=3, size=(640, 360), seed=31, radius=2.5, camera_height=2.2,
                        select=("cam1", "cam2", "cam3"))
HARD_MEAN_MM = 50.97
HARD_WORST_FRAME_MM = 56.36
HARD_PER_JOINT_MM = {
    "pelvis": 36.76, "left_hip": 50.92, "left_knee": 78.27, "left_ankle": 74.08, "right_hip": 36.64,
    "right_knee": 49.13, "right_ankle": 70.12, "neck": 11.01, "head": 33.3, "left_shoulder": 59.26,
    "left_elbow": 86.04, "left_hand": 84.04, "right_shoulder": 41.25, "right_elbow": 33.77, "right_hand": 19.97,
}


@pytest.fixture(scope="module")
def hard_rig() -> dict:
    return run(RunOptions(synth=HARD_RIG))


def _fitted_every_frame(summary: dict, n: int) -> dict:
    assert summary["frames"] == n and not summary["failed_frames"], summary["failed_frames"]
    e = summary["error_mm"]
    print(f"\nmean {e['mean']} mm (initialisation {e['init_mean']}), limb mean {e['limb_mean']}, "
          f"per frame {e['per_frame']}\nper joint {e['per_joint']}")
    assert len(e["per_frame"]) == n
    return e


def test_default_run_mean_error(small_run):
    error_mm = _fitted_every_frame(small_run.summary, 6)
    assert error_mm["mean"] < bound_mm(DEFAULT_MEAN_MM), error_mm["mean"]
    assert error_mm["limb_mean"] < bound_mm(DEFAULT_LIMB_MEAN_MM), error_mm["limb_mean"]


def test_default_run_worst_frame(small_run):
    errors = _fitted_every_frame(small_run.summary, 6)["per_frame"]
    assert max(errors) < bound_mm(DEFAULT_WORST_FRAME_MM), errors


def test_default_run_per_joint_errors(small_run):
    errors = _fitted_every_frame(small_run.summary, 6)["per_joint"]
    assert set(errors) == set(JOINTS) == set(DEFAULT_PER_JOINT_MM)
    assert all(errors[j] < bound_mm(m) for j, m in DEFAULT_PER_JOINT_MM.items()), \
        {j: (errors[j], bound_mm(m)) for j, m in DEFAULT_PER_JOINT_MM.items() if not errors[j] < bound_mm(m)}


def test_default_run_beats_its_initialisation(small_run):
    """The fit improves on the initialisation it starts from, so the bounds above are the fit's
    doing."""
    error_mm = _fitted_every_frame(small_run.summary, 6)
    assert error_mm["init_mean"] is not None and error_mm["mean"] < error_mm["init_mean"], error_mm["init_mean"]


def test_hard_rig_mean_error(hard_rig):
    error_mm = _fitted_every_frame(hard_rig, 6)
    assert error_mm["mean"] < bound_mm(HARD_MEAN_MM), error_mm["mean"]
    assert max(error_mm["per_frame"]) < bound_mm(HARD_WORST_FRAME_MM), error_mm["per_frame"]


def test_hard_rig_per_joint_errors(hard_rig):
    errors = _fitted_every_frame(hard_rig, 6)["per_joint"]
    assert set(errors) == set(HARD_PER_JOINT_MM)
    assert all(errors[j] < bound_mm(m) for j, m in HARD_PER_JOINT_MM.items()), \
        {j: (errors[j], bound_mm(m)) for j, m in HARD_PER_JOINT_MM.items() if not errors[j] < bound_mm(m)}
