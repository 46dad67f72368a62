"""The package's shape (docs/architecture.md): no import cycle between its modules, the test
oracle used by no production module, rerun imported only where it is recorded, a short
``pipeline.run``, no raw index into a pose vector or its joints outside skeleton.py and no
private name imported across modules."""
import ast
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

PKG = Path(__file__).resolve().parents[1] / "mvpose"


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imports(name: str, path: Path, mods: dict) -> set[str]:
    """The package modules that ``name`` imports (anywhere in its body, also inside functions)."""
    base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    deps = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            stem = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else [])) \
                if node.level else (node.module or "")
            targets = [stem] + [f"{stem}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t not in mods and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in mods and t != name and t != "mvpose" and not name.startswith(t + "."):
                deps.add(t)
    return deps


def _graph():
    mods = _modules()
    return mods, {m: _imports(m, p, mods) for m, p in mods.items()}


def _cycles(deps: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of a module graph: its strong components of more than one module."""
    names = sorted(deps)
    idx = {m: i for i, m in enumerate(names)}
    rows = [idx[a] for a in names for b in deps[a]]
    cols = [idx[b] for a in names for b in deps[a]]
    g = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(names), len(names)))
    n, labels = connected_components(g, directed=True, connection="strong")
    return [sorted(m for m in names if labels[idx[m]] == k) for k in range(n) if np.count_nonzero(labels == k) > 1]


def test_no_import_cycle():
    _, deps = _graph()
    assert _cycles(deps) == []


def test_the_graph_sees_a_cycle_when_there_is_one(tmp_path):
    """The detector itself: two modules importing each other form one strong component, found
    by the same ``_cycles`` as above; a third module importing one of them is not in it."""
    a, b, c = tmp_path / "a.py", tmp_path / "b.py", tmp_path / "c.py"
    a.write_text("from . import b\n")
    b.write_text("from .a import x\n")
    c.write_text("from .a import x\n")
    mods = {"pkg.a": a, "pkg.b": b, "pkg.c": c}
    deps = {m: _imports(m, p, mods) for m, p in mods.items()}
    assert deps == {"pkg.a": {"pkg.b"}, "pkg.b": {"pkg.a"}, "pkg.c": {"pkg.a"}}
    assert _cycles(deps) == [["pkg.a", "pkg.b"]]
    c.write_text("x = 1\n")
    b.write_text("from . import c\n")
    assert _cycles({m: _imports(m, p, mods) for m, p in mods.items()}) == []


def test_rules_of_the_layers():
    _, deps = _graph()
    assert [m for m, d in deps.items() if "mvpose.fit.oracle" in d and m != "mvpose.fit.oracle"] == []
    assert not any(d.startswith("mvpose.io") for d in deps["mvpose.cameras"])
    assert "mvpose.pipeline" not in deps["mvpose.workers"]
    assert "mvpose.cli" not in deps["mvpose.batch"]
    stages = [m for m in deps if m.startswith(("mvpose.features", "mvpose.fit"))]
    for m in stages:  # stages never import rerun, nor the run's machinery
        src = _modules()[m].read_text()
        assert "import rerun" not in src, m
        assert not deps[m] & {"mvpose.pipeline", "mvpose.workers", "mvpose.record", "mvpose.cli"}, m


def test_pipeline_run_is_short():
    tree = ast.parse((PKG / "pipeline.py").read_text())
    run = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "run")
    assert run.end_lineno - run.lineno + 1 <= 60


# -- the named pose layout and the modules' privacy (docs/architecture.md, "The engine") ------
#: the names the method's modules give a pose vector or its joints
POSE_NAMES = {"p", "q", "x", "x0", "xs", "params", "start", "base", "pose", "prev", "pred", "prediction", "theta",
              "init", "best", "cand", "J", "joints", "base_joints"}
#: the method's modules: everything that handles poses, except the layout itself (skeleton.py)
#: and the test oracle
METHOD = [p for p in PKG.rglob("*.py") if p.parent.name in ("fit", "features") and p.name != "oracle.py"] + \
    [PKG / "record.py", PKG / "pipeline.py"]


def _raw_pose_indices(src: str) -> list[int]:
    """Line numbers of integer literals >= 3 that index a pose vector or its joints (also in a
    slice), or key a dict display: what a named layout (skeleton.PARAMS, JOINT_INDEX) says."""
    out = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Subscript):
            v = node.value
            name = v.id if isinstance(v, ast.Name) else v.attr if isinstance(v, ast.Attribute) else None
            if name in POSE_NAMES:
                out += [n.lineno for n in ast.walk(node.slice)
                        if isinstance(n, ast.Constant) and type(n.value) is int and n.value >= 3]
        elif isinstance(node, ast.Dict):
            out += [k.lineno for k in node.keys if isinstance(k, ast.Constant) and type(k.value) is int and k.value >= 3]
    return sorted(out)


def _private_imports(src: str) -> list[int]:
    """Line numbers of ``from .module import _name``: a module's private names stay its own."""
    return [n.lineno for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom) and n.level
            and any(a.name.startswith("_") and not a.name.startswith("__") for a in n.names)]


def test_the_detectors_see_raw_indices_and_private_imports():
    assert _raw_pose_indices("q[5] = q[5] + 1\nx = J[2] - J[5]\np[6:14] = 0\nd = {17: 0.15}\n") == [1, 1, 2, 3, 3, 4]
    assert _raw_pose_indices("q[YAW] = 0\nJ[JOINT_INDEX['neck']]\nuv[:, 2]\nd = {'left_clavicle.ry': 0.15}\n") == []
    assert _private_imports("from .stages import _legs_close\nfrom .init import CROWN\nfrom . import init\n") == [1]


def test_no_raw_pose_index_outside_the_layout():
    """Parameters and joints are indexed by name (skeleton.PARAM_INDEX, JOINT_INDEX) outside
    skeleton.py: adding a degree of freedom then breaks no literal."""
    found = {str(p.relative_to(PKG.parent)): lines for p in METHOD if (lines := _raw_pose_indices(p.read_text()))}
    assert found == {}


def test_no_private_import_across_modules():
    found = {str(p.relative_to(PKG.parent)): lines for p in PKG.rglob("*.py")
             if (lines := _private_imports(p.read_text()))}
    assert found == {}
