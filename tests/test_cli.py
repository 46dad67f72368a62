"""The command line: every command listed in the help, one-line errors and non-zero exits on bad input."""
from __future__ import annotations

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from mvpose.cli import app
from mvpose.options import OptionError, parse_frames

runner = CliRunner()


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mvpose", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def one_line_error(p: subprocess.CompletedProcess) -> str:
    assert p.returncode != 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr + p.stdout
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert 1 <= len(lines) <= 3, p.stderr
    return " ".join(lines)


def _listed_commands(help_text: str) -> list[str]:
    """The command names of a help text's "Commands:" section, in order."""
    section = help_text.split("\nCommands:\n", 1)[1]
    rows = []
    for line in section.splitlines():
        if not line.startswith("  "):
            break
        rows.append(line.split()[0])
    return rows


def test_help_lists_every_command():
    """Every registered command and sub-command is a row of its group's help (not merely a word
    somewhere in it: "run" is in "Rerun")."""
    import typer.main

    root = typer.main.get_command(app)
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0
    listed = _listed_commands(r.output)
    assert listed == ["run", "export", "synth", "inspect", "masks", "batch", "bench", "skin", "calib"]
    assert sorted(listed) == sorted(root.commands)
    for group, subcommands in (("skin", ["train"]), ("calib", ["convert", "check"])):
        sub = runner.invoke(app, [group, "--help"])
        assert sub.exit_code == 0 and _listed_commands(sub.output) == subcommands, group
        assert sorted(subcommands) == sorted(root.commands[group].commands)


def test_parse_frames():
    assert parse_frames("3:9") == (3, 9, 1)
    assert parse_frames("0:10:2") == (0, 10, 2)
    assert parse_frames("5:") == (5, -1, 1)
    for bad in ("a:b", "5:2", "1:2:0", "1:2:3:4", "-1"):
        with pytest.raises(OptionError, match="--frames"):
            parse_frames(bad)


@pytest.mark.parametrize("args, option", [
    (["run", "--frames", "a:b"], "--frames"),
    (["run", "--cameras", "cam1"], "--cameras"),
    (["run", "--objective", "nope"], "--objective"),
    (["synth", "out", "--size", "10x10"], "--size"),
])
def test_a_bad_option_value_is_a_usage_error_naming_the_option(args, option, tmp_path):
    p = cli(*args, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and "internal error" not in p.stderr
    err = [l for l in p.stderr.splitlines() if l.startswith("Error:")]
    assert len(err) == 1 and "Invalid value" in err[0] and option in err[0], p.stderr
    assert not any(tmp_path.iterdir())  # nothing run, nothing written


def test_synth_bad_inputs(tmp_path):
    (tmp_path / "x.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    for args, needle in [
        (["--motion", "/etc/hostname"], "not a BVH"),
        (["--motion", tmp_path / "x.bvh"], "not a BVH"),
        (["--motion", tmp_path / "missing.bvh"], "not found"),
        (["--frames", "80:200"], "out of range"),
        (["--size", "big"], "WIDTHxHEIGHT"),
        (["--sleeves", "none"], "short or long"),
        (["--skin-tone", "purple"], "light, medium, dark"),
    ]:
        p = cli("synth", tmp_path / "out", "--cameras", "3", "--size", "320x240", *args) if "--size" not in args \
            else cli("synth", tmp_path / "out", "--cameras", "3", *args)
        assert needle in one_line_error(p), (args, p.stderr)


def test_run_bad_inputs(tmp_path):
    assert "not found" in one_line_error(cli("run", "--data", tmp_path / "nope", "--save", tmp_path / "x.rrd"))
    assert ".rrd" in one_line_error(cli("run", "--save", tmp_path / "x.txt"))
    assert "at least 2" in one_line_error(cli("run", "--cameras", "cam3", "--save", tmp_path / "x.rrd"))
    assert "unknown camera" in one_line_error(cli("run", "--cameras", "cam3,cam99", "--frames", "30:31",
                                                 "--save", tmp_path / "x.rrd"))
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "calibration" in one_line_error(cli("run", "--data", empty, "--save", tmp_path / "x.rrd"))
    assert not (tmp_path / "x.rrd").exists()


def test_inspect_rejects_garbage(tmp_path):
    g = tmp_path / "g.rrd"
    g.write_bytes(b"\x00garbage" * 100)
    assert str(g) in one_line_error(cli("inspect", g))
    assert "g2.rrd" in one_line_error(cli("inspect", tmp_path / "g2.rrd"))


def test_skin_train_from_uci_text(tmp_path):
    rows = ["r,g,b,skin"] + [f"{b},{g},{r},1" for r, g, b in [(200, 140, 110), (210, 150, 120)] * 50] \
        + [f"{b},{g},{r},2" for r, g, b in [(20, 40, 200), (30, 200, 40)] * 50]
    src = tmp_path / "skin.txt"
    src.write_text("\r\n".join(rows))
    out = tmp_path / "h.npz"
    p = cli("skin", "train", src, "--out", out)
    assert p.returncode == 0, p.stderr
    from mvpose.features.skin import SkinModel, likelihood

    m = SkinModel.load(out)
    import numpy as np

    img = np.array([[[205, 145, 115], [25, 45, 205]]], np.uint8)
    L = likelihood(img, m)
    assert L[0, 0] > L[0, 1]
    bad = tmp_path / "bad.txt"
    bad.write_text("hello\nworld\n")
    assert "bad.txt" in one_line_error(cli("skin", "train", bad, "--out", tmp_path / "b.npz"))


def test_calib_check_names_the_camera(tmp_path):
    p = cli("synth", tmp_path / "s", "--cameras", "3", "--size", "320x180", "--frames", "30:31", "-q")
    assert p.returncode == 0, p.stderr
    p = cli("calib", "check", tmp_path / "s")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "cam1" in p.stdout and "calibration check: ok" in p.stdout


def test_the_command_line_knows_the_fit_presets():
    """The command line checks --preset against options.PRESETS (without importing the fit):
    the list must be the presets that exist."""
    from mvpose.fit.config import FitConfig
    from mvpose.options import PRESETS

    assert sorted(PRESETS) == sorted(FitConfig.NAMED)


def test_a_static_trial_that_cannot_be_read_stops_the_run_in_one_line(tmp_path):
    bad = tmp_path / "trial.csv"
    bad.write_text("frame,joint,x,y,z\n0,head,0,0,1.7\n")
    msg = one_line_error(cli("run", "--skeleton-from", bad, "--frames", "0:1", "--save", tmp_path / "x.rrd"))
    assert str(bad) in msg and "no frame has both joints" in msg
    msg = one_line_error(cli("run", "--skeleton-from", tmp_path / "nope.trc", "--frames", "0:1", "--save", tmp_path / "x.rrd"))
    assert "nope.trc" in msg
    assert not (tmp_path / "x.rrd").exists()
