"""Cameras, triangulation and calibration files on known geometry."""
import numpy as np
import pytest

from mvpose.cameras import Camera, Rig
from mvpose.io.calibration import dumps_toml, load_calibration, load_toml, save_toml
from mvpose.errors import CalibrationError
from mvpose.io.easymocap import save_easymocap
from mvpose.io.check import capture_centre, check_rig


def ring(n=3, dist=(), radius=4.0):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        cams.append(Camera.look_at(f"cam{i + 1}", (radius * np.cos(a), radius * np.sin(a), 1.7), (0, 0, 1.0), 1100.0,
                                   (1920, 1080), dist=dist))
    return Rig(tuple(cams))


def test_projection_matches_opencv_with_distortion():
    import cv2

    cam = ring(1, dist=(0.12, -0.05, 0.001, -0.002, 0.01))[0]
    X = np.random.default_rng(0).uniform(-1, 1, (50, 3)) + [0, 0, 1]
    ref = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    assert np.abs(cam.project(X) - ref).max() < 1e-6


def test_point_behind_camera_is_nan():
    cam = ring(1)[0]
    behind = cam.center + 2 * (cam.center - np.array([0, 0, 1.0]))
    assert np.all(np.isnan(cam.project(behind[None])))


@pytest.mark.parametrize("dist", [(), (0.1, -0.03, 0.0, 0.0, 0.0)])
def test_project_then_triangulate_is_submillimetre(dist):
    rig = ring(3, dist=dist)
    X = np.random.default_rng(1).uniform(-0.8, 0.8, (40, 3)) + [0, 0, 1]
    Y = rig.triangulate(rig.project(X))
    assert np.abs(Y - X).max() < 1e-4  # 0.1 mm


def test_triangulation_skips_missing_views():
    rig = ring(3)
    X = np.array([[0.1, 0.2, 1.1]])
    uv = rig.project(X)
    uv[1] = np.nan
    assert np.abs(rig.triangulate(uv) - X).max() < 1e-6
    uv[2] = np.nan
    assert np.all(np.isnan(rig.triangulate(uv)))


def test_ray_passes_through_the_point():
    cam = ring(1, dist=(0.1, -0.02, 0, 0, 0))[0]
    X = np.array([[0.3, -0.2, 1.4]])
    o, d = cam.ray(cam.project(X))
    v = X[0] - o
    assert np.linalg.norm(np.cross(v, d[0])) < 1e-6


def test_scaled_camera_projects_consistently():
    cam = ring(1)[0]
    half = cam.scaled(0.5)
    X = np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 0.5]])
    full = cam.project(X)
    assert np.allclose(half.project(X), (full + 0.5) * 0.5 - 0.5)


def test_toml_round_trip(tmp_path):
    rig = ring(4, dist=(0.1, -0.03, 0.001, 0.0, 0.002))
    p = tmp_path / "calibration.toml"
    save_toml(rig, p)
    back = load_toml(p)
    assert back.names == rig.names
    for a, b in zip(rig, back):
        assert np.allclose(a.K, b.K) and np.allclose(a.R, b.R, atol=1e-12) and np.allclose(a.t, b.t)
        assert np.allclose(a.dist, b.dist) and a.size == b.size
    assert "[metadata]" in p.read_text()


def test_easymocap_round_trip(tmp_path):
    rig = ring(3, dist=(0.1, -0.03, 0, 0, 0))
    save_easymocap(rig, tmp_path)
    back = load_calibration(tmp_path)
    for a, b in zip(rig, back):
        assert np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t) and a.size == b.size


@pytest.mark.parametrize("edit,msg", [
    (lambda s: s.replace("matrix = ", "matrix_gone = ", 1), "missing field 'matrix'"),
    (lambda s: s.replace("matrix = [[", 'matrix = "oops" #', 1), "matrix"),
    (lambda s: s.replace("translation = [", 'translation = ["a", ', 1), "translation"),
    (lambda s: s + "\n[[[not toml", "not a valid TOML"),
])
def test_bad_toml_gives_one_line_error(tmp_path, edit, msg):
    p = tmp_path / "c.toml"
    p.write_text(edit(dumps_toml(ring(2))))
    with pytest.raises(CalibrationError) as e:
        load_toml(p)
    assert msg in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_millimetre_translations_are_reported(tmp_path):
    rig = ring(3)
    mm = Rig(tuple(Camera(c.name, c.K, c.dist, c.R, c.t * 1000, c.size) for c in rig))
    p = tmp_path / "mm.toml"
    p.write_text(dumps_toml(mm))
    with pytest.raises(CalibrationError, match="millimetres"):
        load_toml(p)


def test_capture_volume_check():
    rig = ring(3)
    assert np.linalg.norm(capture_centre(rig) - [0, 0, 1.0]) < 1e-6
    assert check_rig(rig).ok
    c = rig[0]
    away = Camera.look_at(c.name, c.center, 2 * c.center - np.array([0, 0, 1.0]), 1100.0, c.size)  # looking away
    bad = check_rig(Rig((away,) + rig.cameras[1:]))
    assert not bad.ok and any("cam1" in f for f in bad.failures)
