"""The trajectory filter (mvpose.fit.filtering, mvpose run --filter): known trajectories with
known noise, gaps and jumps; and the small run's summary, recording and exports."""
from __future__ import annotations

import numpy as np
import pytest

from mvpose.fit.filtering import (JUMP_RAD, FilterSpec, TrajectoryFilter, filter_params, filter_track,
                                  frame_step)
from mvpose.skeleton import (BONES, JOINT_INDEX, PARAM_INDEX, YAW, Skeleton, forward_kinematics,
                             standing_params)

FPS = 25.0
SKELETON = Skeleton.default(1.75)


def walking_params(frames, fps=FPS) -> np.ndarray:
    """A smooth take: the pelvis walking along +Y, legs and arms swinging at 1 Hz, the body
    turning slowly."""
    t = np.asarray(frames, float) / fps
    P = np.stack([standing_params(SKELETON) for _ in t])
    P[:, PARAM_INDEX["torso.ty"]] += 1.2 * t
    P[:, YAW] = 0.3 * t
    for name, amp, phase in (("left_thigh.rx", 0.4, 0.0), ("right_thigh.rx", 0.4, np.pi),
                             ("left_upper_arm.rx", 0.3, np.pi), ("right_upper_arm.rx", 0.3, 0.0)):
        P[:, PARAM_INDEX[name]] = amp * np.sin(2 * np.pi * t + phase)
    P[:, PARAM_INDEX["left_shin.rx"]] = -0.3 - 0.3 * np.sin(2 * np.pi * t)
    P[:, PARAM_INDEX["right_forearm.rx"]] = 0.4 + 0.2 * np.sin(2 * np.pi * t)
    return P


def noisy(P, seed=0, deg=3.0, mm=10.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    Q = P + rng.normal(0.0, np.radians(deg), P.shape)
    Q[:, :3] = P[:, :3] + rng.normal(0.0, mm / 1000.0, (len(P), 3))
    return Q


def joints_of(P) -> np.ndarray:
    return np.stack([forward_kinematics(p, SKELETON) for p in P])


def rms_mm(J, G) -> float:
    return 1000.0 * float(np.sqrt(np.mean(np.sum((J - G) ** 2, axis=-1))))


def bone_lengths(J) -> np.ndarray:
    """(T, bones) lengths of every bone (hips measured pelvis to hip joint, as forward kinematics
    places them with their drop)."""
    return np.stack([np.linalg.norm(J[:, JOINT_INDEX[b.child]] - J[:, JOINT_INDEX[b.parent]], axis=1) for b in BONES],
                    axis=1)


def test_filtered_noisy_walk_keeps_bone_lengths_exactly_and_comes_closer_to_the_truth():
    frames = np.arange(75)
    truth = walking_params(frames)
    fitted = noisy(truth)
    track = filter_track(frames, fitted, [SKELETON] * len(frames), FPS)
    G, F, J = joints_of(truth), joints_of(fitted), track.joints
    np.testing.assert_allclose(bone_lengths(J), bone_lengths(G), atol=1e-12)
    before, after = rms_mm(F, G), rms_mm(J, G)
    assert before > 40.0  # 3 degrees and 10 mm of noise per frame
    assert after < 0.75 * before  # measured 0.66: at 25 fps a 6 Hz cut-off keeps about half the white noise's band
    assert track.segments == ((0, 74),) and not track.notes


def test_joint_space_filtering_would_change_the_bone_lengths():
    """Why the filter runs over the pose parameters: the same filter over the noisy joints
    changes the lengths of the bones from frame to frame."""
    from scipy import signal

    frames = np.arange(75)
    F = joints_of(noisy(walking_params(frames)))
    b, a = signal.butter(2, 6.0 / (0.5 * FPS))
    J = signal.filtfilt(b, a, F, axis=0)
    assert np.max(np.abs(bone_lengths(J) - bone_lengths(F))) > 0.005


def test_yaw_through_pi_is_unwrapped_not_spun_round():
    frames = np.arange(50)
    truth = walking_params(frames)
    truth[:, YAW] = np.pi - 0.5 + 1.0 * frames / FPS  # crosses pi at frame 12
    fitted = truth.copy()
    fitted[:, YAW] = (truth[:, YAW] + np.pi) % (2 * np.pi) - np.pi  # the fit's angle, wrapped: jumps by 2 pi
    P, segments, _ = filter_params(frames, fitted, FPS)
    assert len(segments) == 1
    np.testing.assert_allclose(joints_of(P), joints_of(truth), atol=2e-3)  # a spin would be metres off


def test_a_short_gap_is_bridged_and_left_out_a_long_gap_splits_the_take():
    frames = np.arange(60)
    truth = walking_params(frames)
    fitted = noisy(truth, seed=1)
    keep = (frames != 20) & (frames != 21)  # two failed frames
    track = filter_track(frames[keep], fitted[keep], [SKELETON] * int(keep.sum()), FPS)
    assert list(track.frames) == list(frames[keep])  # nothing invented for the failed frames
    assert track.segments == ((0, 59),)
    assert rms_mm(track.joints, joints_of(truth[keep])) < 0.75 * rms_mm(joints_of(fitted[keep]), joints_of(truth[keep]))
    long = (frames < 20) | (frames >= 35)  # 15 frames (0.6 s) missing
    track = filter_track(frames[long], fitted[long], [SKELETON] * int(long.sum()), FPS)
    assert track.segments == ((0, 19), (35, 59))


def test_a_refit_that_turns_the_body_round_splits_the_take_and_is_not_smeared():
    frames = np.arange(60)
    fitted = walking_params(frames)
    fitted[30:, YAW] += np.pi  # the tracker's refit from the "turned" start
    assert np.pi > JUMP_RAD
    P, segments, _ = filter_params(frames, fitted, FPS)
    assert segments == [(0, 29), (30, 59)]
    np.testing.assert_allclose(joints_of(P), joints_of(fitted), atol=5e-3)  # smeared, the hands would move decimetres


def test_frames_with_a_step_filter_at_the_grids_rate():
    frames = np.arange(0, 120, 2)
    assert frame_step(frames) == 2
    truth = walking_params(frames)
    fitted = noisy(truth, seed=2)
    P, segments, notes = filter_params(frames, fitted, 50.0)  # 50 fps every 2nd frame: 25 samples/s
    assert segments == [(0, 118)] and not notes
    assert rms_mm(joints_of(P), joints_of(truth)) < 0.75 * rms_mm(joints_of(fitted), joints_of(truth))


def test_a_cut_off_above_nyquist_or_a_tiny_take_is_left_as_fitted_and_said():
    frames = np.arange(30)
    fitted = noisy(walking_params(frames))
    P, segments, notes = filter_params(frames, fitted, 10.0, FilterSpec(cutoff_hz=6.0))
    np.testing.assert_array_equal(P, fitted)
    assert not segments and "Nyquist" in notes[0]
    P, segments, notes = filter_params(frames[:3], fitted[:3], FPS)
    np.testing.assert_allclose(P, fitted[:3])
    assert not segments and "too short" in notes[0]


def test_filter_spec_checks_its_values_and_says_what_it_is():
    with pytest.raises(ValueError, match="unknown filter"):
        FilterSpec("kalman")
    with pytest.raises(ValueError, match="cut-off"):
        FilterSpec(cutoff_hz=0.0)
    assert "6 Hz" in FilterSpec().describe() and "per-frame" in FilterSpec("none").describe()
    none = TrajectoryFilter(FilterSpec("none"), FPS)
    assert none.result() is None


def test_the_run_filters_records_and_exports_the_filtered_take(small_run, tmp_path):
    from mvpose.export import trajectory_from_recording

    f = small_run.summary["filter"]
    assert f["method"] == "butterworth" and f["frames"] == 6 and f["segments"] == [[0, 5]]
    e, ef = small_run.summary["error_mm"], f["error_mm"]
    assert len(ef["per_frame"]) == 6
    assert abs(ef["mean"] - e["mean"]) < 3.0  # six frames: the filter moves the joints by millimetres
    motion, _, holds = trajectory_from_recording(small_run.recording)
    assert "filtered" in holds and len(motion) == 6
    fit, _, holds = trajectory_from_recording(small_run.recording, per_frame_fit=True)
    assert "per-frame" in holds
    moved = 1000 * np.linalg.norm(motion.joints - fit.joints, axis=-1)
    assert 0.0 < moved.mean() < 20.0
    assert motion.holds == "the filtered joints" and fit.holds == "the per-frame fit"  # for C3D's descriptions


def test_the_c3d_file_says_which_joints_it_holds(tmp_path):
    """The exports say which joints they hold: the C3D's point descriptions (the other formats
    have no field for it; the command line and the summary's ``filter.holds`` say it)."""
    pytest.importorskip("ezc3d")
    from types import SimpleNamespace

    from mvpose.export import JointsExport
    from mvpose.export.c3d import c3d_descriptions

    frames = np.arange(10)
    J = joints_of(walking_params(frames))
    filtered = JointsExport(SimpleNamespace(csv=None, trc=None, c3d=tmp_path / "f.c3d", bvh=None), FPS)
    filtered.use(frames, J, FilterSpec().describe())
    assert filtered.write() == []
    unfiltered = JointsExport(SimpleNamespace(csv=None, trc=None, c3d=tmp_path / "u.c3d", bvh=None), FPS)
    unfiltered.use(frames, J, FilterSpec("none").describe())
    unfiltered.write()
    f, u = c3d_descriptions(tmp_path / "f.c3d"), c3d_descriptions(tmp_path / "u.c3d")
    assert len(f) == 15 and f[0].startswith("mvpose joint pelvis")
    assert all("zero-phase Butterworth" in d and "6 Hz" in d for d in f)
    assert all("per-frame fit" in d and "Butterworth" not in d for d in u)
