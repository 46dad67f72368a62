"""Property tests (Hypothesis) of every reader of user input: calibration TOML, EasyMocap YAML,
Qualisys QCA, person masks, batch manifests and reference TRCs.

Each reader gets two kinds of input: what its writer (or a generator) makes from random valid
content, which must read back as written; and a valid file damaged at random (a field's value
replaced, the text cut short), which must either read or fail with the package's own one-line
error naming the file -- never another exception.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mvpose.cameras import Camera, Rig
from mvpose.errors import InputError, MvposeError

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _one_line_naming(e: MvposeError, path: Path) -> None:
    msg = str(e)
    assert "\n" not in msg and str(path) in msg, msg


# -- random rigs and damaged text ----------------------------------------------------------------
_finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def rigs(draw, max_cameras: int = 4) -> Rig:
    n = draw(st.integers(1, max_cameras))
    cams = []
    for k in range(n):
        w, h = draw(st.integers(32, 4096)), draw(st.integers(32, 4096))
        f = draw(st.floats(100.0, 5000.0))
        K = np.array([[f, 0.0, draw(st.floats(0.0, w))], [0.0, f * draw(st.floats(0.9, 1.1)), draw(st.floats(0.0, h))],
                      [0.0, 0.0, 1.0]])
        dist = draw(st.sampled_from([0, 4, 5]))
        d = np.array(draw(st.lists(st.floats(-0.3, 0.3, **_finite), min_size=dist, max_size=dist)))
        rvec = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)))
        t = np.array(draw(st.lists(st.floats(-8.0, 8.0), min_size=3, max_size=3)))
        cams.append(Camera(f"cam{k + 1}", K, d if dist else np.zeros(5), cv2.Rodrigues(rvec)[0], t, (w, h)))
    return Rig(tuple(cams))


def _same_rig(a: Rig, b: Rig) -> None:
    assert a.names == b.names
    for x, y in zip(a, b):
        assert x.size == y.size
        np.testing.assert_allclose(x.K, y.K, rtol=1e-9)
        np.testing.assert_allclose(x.R, y.R, atol=1e-5)  # OpenCV's Rodrigues drops rotations under ~1e-5 rad
        np.testing.assert_allclose(x.t, y.t, atol=1e-9)
        np.testing.assert_allclose(np.r_[x.dist, np.zeros(5 - x.dist.size)] if x.dist.size < 5 else x.dist,
                                   np.r_[y.dist, np.zeros(5 - y.dist.size)] if y.dist.size < 5 else y.dist, atol=1e-12)


_toml_values = st.one_of(
    st.integers(-10**12, 10**12).map(str),
    st.floats().map(lambda x: "nan" if x != x else ("inf" if x == float("inf") else "-inf" if x == -float("inf") else repr(x))),
    st.text(max_size=20).map(json.dumps),
    st.lists(st.floats(-1e6, 1e6).map(repr), max_size=10).map(lambda v: "[" + ", ".join(v) + "]"),
    st.lists(st.lists(st.integers(-5, 5).map(str), max_size=4).map(lambda v: "[" + ", ".join(v) + "]"),
             max_size=4).map(lambda v: "[" + ", ".join(v) + "]"),
    st.sampled_from(["true", "{}", "[]", '""', "[[1, 2, 3], [4, 5, 6]]", "[0, 0]", "[-1, 480]"]),
)


def _damaged(text: str, data) -> str:
    """``text`` with one ``key = value`` line's value replaced by a random TOML value, or cut."""
    lines = text.splitlines()
    fields = [i for i, ln in enumerate(lines) if " = " in ln]
    if data.draw(st.booleans(), label="cut") or not fields:
        return text[: data.draw(st.integers(0, len(text)), label="cut at")]
    i = data.draw(st.sampled_from(fields), label="line")
    key = lines[i].split(" = ", 1)[0]
    lines[i] = f"{key} = {data.draw(_toml_values, label='value')}"
    return "\n".join(lines) + "\n"


# -- calibration TOML ------------------------------------------------------------------------------
@SETTINGS
@given(rig=rigs())
def test_calibration_toml_reads_back_what_was_written(rig):
    from mvpose.io.calibration import load_toml, save_toml

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calibration.toml"
        save_toml(rig, p)
        _same_rig(load_toml(p), rig)


@SETTINGS
@given(rig=rigs(max_cameras=2), data=st.data())
def test_damaged_calibration_toml_reads_or_fails_in_one_line(rig, data):
    from mvpose.io.calibration import dumps_toml, load_toml

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calibration.toml"
        p.write_text(_damaged(dumps_toml(rig), data), encoding="utf-8")
        try:
            load_toml(p)
        except MvposeError as e:
            _one_line_naming(e, p)


# -- EasyMocap intri.yml / extri.yml ---------------------------------------------------------------
@SETTINGS
@given(rig=rigs(max_cameras=3))
def test_easymocap_reads_back_what_was_written(rig):
    from mvpose.io.easymocap import load_easymocap, save_easymocap

    with tempfile.TemporaryDirectory() as d:
        save_easymocap(rig, d)
        _same_rig(load_easymocap(d), rig)


@SETTINGS
@given(rig=rigs(max_cameras=2), which=st.sampled_from(["intri.yml", "extri.yml"]), data=st.data())
def test_damaged_easymocap_reads_or_fails_in_one_line(rig, which, data):
    from mvpose.io.easymocap import load_easymocap, save_easymocap

    with tempfile.TemporaryDirectory() as d:
        save_easymocap(rig, d)
        p = Path(d) / which
        text = p.read_text()
        lines = text.splitlines()
        if data.draw(st.booleans(), label="cut"):
            text = text[: data.draw(st.integers(0, len(text)), label="cut at")]
        else:  # one line replaced by random text
            i = data.draw(st.integers(0, len(lines) - 1), label="line")
            lines[i] = data.draw(st.text(st.characters(codec="ascii"), max_size=30), label="new line")
            text = "\n".join(lines) + "\n"
        p.write_text(text)
        try:
            load_easymocap(d)
        except MvposeError as e:
            assert "\n" not in str(e) and d in str(e), str(e)


# -- Qualisys QCA ----------------------------------------------------------------------------------
def _qca() -> str:
    from test_real import QCA

    return QCA


@SETTINGS
@given(data=st.data())
def test_damaged_qca_reads_or_fails_in_one_line(data):
    import re

    from mvpose.io.calibration import load_calibration

    text = _qca()
    attrs = list(re.finditer(r'(\w+)="([^"]*)"', text))
    if data.draw(st.booleans(), label="cut"):
        text = text[: data.draw(st.integers(0, len(text)), label="cut at")]
    else:
        m = data.draw(st.sampled_from(attrs), label="attribute")
        value = data.draw(st.one_of(st.floats().map(repr), st.text(st.characters(codec="ascii", exclude_characters='"<&'),
                                                                   max_size=12)), label="value")
        text = text[: m.start(2)] + value + text[m.end(2):]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "Calib.qca.txt"
        p.write_text(text)
        try:
            rig = load_calibration(p)
        except MvposeError as e:
            _one_line_naming(e, p)
        else:
            assert all(c.size[0] > 0 and c.size[1] > 0 and np.isfinite(c.K).all() for c in rig)


# -- person masks ------------------------------------------------------------------------------------
_mask_arrays = st.tuples(st.integers(1, 40), st.integers(1, 40), st.sampled_from([np.uint8, np.uint16]),
                         st.sampled_from([1, 3]), st.integers(0, 2**32 - 1))


@SETTINGS
@given(spec=_mask_arrays, image_hw=st.sampled_from([None, (20, 30)]), junk=st.one_of(st.none(), st.binary(max_size=200)))
def test_masks_read_as_written_or_fail_naming_the_file(spec, image_hw, junk):
    """A PNG mask reads as its non-zero pixels (first channel of a colour one); a mask whose size
    is not its image's is a MaskSizeError; bytes that are no image fail the frame (InputError)."""
    from mvpose.io.footage import MaskFolders, MaskSizeError

    h, w, dtype, channels, seed = spec
    a = np.random.default_rng(seed).integers(0, 3, (h, w) if channels == 1 else (h, w, channels)).astype(dtype)
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d) / "cam1"
        folder.mkdir()
        p = folder / "000007.png"
        if junk is None:
            assert cv2.imwrite(str(p), a)
        else:
            p.write_bytes(junk)
        masks = MaskFolders(Path(d), {"cam1": folder}, {"cam1": SimpleNamespace(files=None)})
        images = {"cam1": np.zeros((*image_hw, 3), np.uint8)} if image_hw else {}
        try:
            got = masks.read(7, images)
        except MaskSizeError as e:
            assert junk is None and image_hw != (h, w)
            _one_line_naming(e, p)
        except InputError as e:
            assert junk is not None or cv2.imread(str(p), cv2.IMREAD_UNCHANGED) is None
            _one_line_naming(e, p)
        else:
            assert junk is None and image_hw in (None, (h, w))
            first = a if channels == 1 else a[..., 0]  # cv2 writes BGR: the file's first channel is ours
            np.testing.assert_array_equal(got["cam1"], first > 0)


# -- batch manifests ---------------------------------------------------------------------------------
_names = st.one_of(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,8}", fullmatch=True), st.text(max_size=8))
_sessions = st.lists(st.fixed_dictionaries({"name": _names, "data": st.text(st.characters(codec="ascii", categories=["L", "N"]),
                                                                           min_size=1, max_size=8)},
                                           optional={"frames": st.sampled_from(["0:3", "1:9:2", 5]),
                                                     "seed": st.integers(0, 9),
                                                     "colour": st.just("blue")}), max_size=4)


@SETTINGS
@given(sessions=_sessions)
def test_manifest_accepts_exactly_the_valid_sessions(sessions):
    """load_manifest returns the sessions in order when every name is valid and unique and every
    option known; otherwise one InputError line naming the manifest."""
    import re

    from mvpose.batch import load_manifest

    text = "".join("[[session]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in s.items()) + "\n" for s in sessions)
    names = [s["name"] for s in sessions]
    valid = (bool(sessions) and all(re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", n) for n in names)
             and len(set(names)) == len(names) and not any("colour" in s for s in sessions))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "batch.toml"
        p.write_text(text, encoding="utf-8")
        try:
            got = load_manifest(p)
        except InputError as e:
            assert not valid, str(e)
            _one_line_naming(e, p)
        else:
            assert valid
            assert [s.name for s in got] == names
            assert [s.data for s in got] == [(Path(d) / s["data"]).resolve() for s in sessions]


# -- reference TRC -------------------------------------------------------------------------------------
@st.composite
def walks(draw) -> tuple[list[int], np.ndarray]:
    from mvpose.skeleton import N_PARAMS, Skeleton, forward_kinematics, standing_params

    sk = Skeleton.default(draw(st.floats(1.4, 2.0)))
    n = draw(st.integers(1, 5))
    J = []
    for _ in range(n):
        p = standing_params(sk, xy=(draw(st.floats(-3, 3)), draw(st.floats(-3, 3))), yaw=draw(st.floats(-3.1, 3.1)))
        p[6:] += np.array(draw(st.lists(st.floats(-0.3, 0.3), min_size=N_PARAMS - 6, max_size=N_PARAMS - 6)))
        J.append(forward_kinematics(p, sk))
    frames = sorted(draw(st.sets(st.integers(0, 200), min_size=n, max_size=n)))
    return frames, np.stack(J)


@SETTINGS
@given(walk=walks(), rate=st.sampled_from([25.0, 50.0, 60.0, 100.0]))
def test_reference_trc_reads_back_as_world_joints(walk, rate):
    """mvpose's own TRC (OpenSim's Y up) reads back as the world's joints (Z up)."""
    from mvpose.export.trc import write_trc
    from mvpose.io.footage import read_reference

    frames, J = walk
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "ref.trc"
        write_trc(p, J, rate=rate, frames=frames)
        ids, back = read_reference(p)
    # the TRC is a regular grid of frames: a frame missing from it is a row of empty fields
    assert set(frames) <= set(ids) and ids == sorted(ids)
    at = [ids.index(f) for f in frames]
    np.testing.assert_allclose(back[at], J, atol=1e-5)
    assert np.isnan(np.delete(back, at, axis=0)).all()


@SETTINGS
@given(walk=walks(), data=st.data())
def test_damaged_reference_trc_reads_or_fails_in_one_line(walk, data):
    from mvpose.export.trc import write_trc
    from mvpose.io.footage import read_reference

    frames, J = walk
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "ref.trc"
        write_trc(p, J, rate=50.0, frames=frames)
        text = p.read_text()
        if data.draw(st.booleans(), label="cut"):
            text = text[: data.draw(st.integers(0, len(text)), label="cut at")]
        else:  # one tab-separated field replaced
            lines = text.splitlines()
            i = data.draw(st.integers(0, len(lines) - 1), label="line")
            fields = lines[i].split("\t")
            k = data.draw(st.integers(0, len(fields) - 1), label="field")
            fields[k] = data.draw(st.one_of(st.text(max_size=6), st.floats().map(repr)), label="value")
            lines[i] = "\t".join(fields)
            text = "\n".join(lines) + "\n"
        p.write_text(text, encoding="utf-8")
        try:
            ids, back = read_reference(p)
        except MvposeError as e:
            _one_line_naming(e, p)
        else:
            assert len(ids) == len(back) and back.shape[1:] == (15, 3)
