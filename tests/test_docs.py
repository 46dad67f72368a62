"""The README stays true: its entity table is the recorder's, its quick start the two commands."""
import re
from pathlib import Path

from mvpose.record import entity_table

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_readme_entity_table_matches_the_recorder():
    rows = re.findall(r"^\| `([^`]+)` \| ([^|]+) \| ([^|]+) \|$", README, flags=re.M)
    assert [(p, a.strip(), w.strip()) for p, a, w in rows] == [tuple(r) for r in entity_table()]


def test_quick_start_has_the_two_commands():
    qs = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    cmds = [l.strip() for l in qs.splitlines() if l.startswith("    ")]
    assert len(cmds) == 2
    assert "mvpose run --save recordings/walk.rrd" in cmds[0]
    assert "pytest" in cmds[1]
    ci = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    assert cmds[1] in ci  # CI runs the README's test command verbatim
