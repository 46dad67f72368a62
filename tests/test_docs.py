"""The docs stay true: the README is a user guide (short, its quick start the two commands, its
commands table the app's commands and options, its links inside the repository), and the
recording's entity table in docs/recording.md is the recorder's."""
import re
from pathlib import Path

import typer

from mvpose.cli import app
from mvpose.record import entity_table

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
RECORDING = (ROOT / "docs" / "recording.md").read_text()


def test_entity_table_matches_the_recorder():
    block = RECORDING.split("<!-- entity-table", 1)[1].split("<!-- /entity-table -->", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| ([^|]+) \| ([^|]+) \|$", block, flags=re.M)
    assert [(p, a.strip(), w.strip()) for p, a, w in rows] == [tuple(r) for r in entity_table()]


def test_quick_start_has_the_two_commands():
    qs = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    cmds = [l.strip() for l in qs.splitlines() if l.startswith("    ")]
    assert len(cmds) == 2
    assert "mvpose run --save recordings/walk.rrd" in cmds[0]
    assert "pytest" in cmds[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert cmds[1] in ci  # CI runs the README's test command verbatim


def _commands(group, prefix=()) -> dict:
    """(name, subname) -> the command, over the app's groups."""
    out = {}
    for name, cmd in group.commands.items():
        if hasattr(cmd, "commands"):
            out.update(_commands(cmd, prefix + (name,)))
        else:
            out[prefix + (name,)] = cmd
    return out


def test_readme_commands_are_the_apps_with_their_options():
    table = README.split("## Commands", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `mvpose ([^`]+)` \|", table, flags=re.M)
    commands = _commands(typer.main.get_command(app))
    listed = {}
    for row in rows:
        words = row.split()
        path = tuple(words[:2]) if tuple(words[:2]) in commands else tuple(words[:1])
        assert path in commands, row
        listed[path] = row
    assert set(listed) == set(commands)  # every command, each once
    for path, row in listed.items():
        options = {o for p in commands[path].params for o in getattr(p, "opts", []) + getattr(p, "secondary_opts", [])}
        for opt in re.findall(r"--[a-z][a-z0-9-]*", row):
            assert opt in options, (path, opt)
    # the run options named in the paragraph after the table exist too
    run_opts = {o for p in commands[("run",)].params for o in p.opts + getattr(p, "secondary_opts", [])}
    more = table.split("More `mvpose run` options:", 1)[1]
    for opt in re.findall(r"`(--[a-z][a-z0-9-]*)", more):
        assert opt in run_opts, opt


def test_readme_is_a_short_guide_with_links_inside_the_repository():
    assert len(README.splitlines()) <= 300
    for heading in ("## Install", "## Quick start", "## Your own footage", "## What a run gives", "## Commands",
                    "## Limitations", "## Troubleshooting"):
        assert heading in README
    assert "../shared" not in README
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), target
