"""Architecture layering over the source files (issue 13, issue 17, STYLE/PREAMBLE):

    base (errors, params, modes, signals, data, _version, _numba_cache) 0 < models 1 < plant 2
    < control 3 < diagnosis 4 (fault detection, SPEC 20) < closedloop/loop 5 < experiments 6
    (what an experiment is: config, variants, registry, trajectory, metrics, fidelity, build,
    fingerprint) < runs 7 (the run-folder writer) < report 8 (the reproduction report)
    < studies/bench/rig/gym/ident 9 < dashboard 10 (the web app; reads run folders, receives
    rig.live's datagrams) < cli 11

A module never imports one of a higher layer, at module level or inside a
function. Read with :mod:`ast` (nothing is imported), so a lazy import
counts too. Modules of a layer not listed here are not checked. No module
imports itself through a chain of others (no import circle anywhere in
``src/pneumpc``, issue 17), again counting imports inside functions.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pneumpc

SRC = Path(pneumpc.__file__).resolve().parent

#: layer of each top-level name under pneumpc (a package or a module)
LAYERS: dict[str, int] = {
    "errors": 0, "params": 0, "readings": 0, "modes": 0, "signals": 0, "_version": 0, "_numba_cache": 0, "data": 0,
    "models": 1,
    "plant": 2,
    "control": 3,
    "diagnosis": 4,           # fault detection (SPEC 20): uses the controller's model, used by the loop
    "closedloop": 5, "loop": 5,
    "experiments": 6,
    "runs": 7,
    "report": 8,
    "studies": 9, "bench": 9, "rig": 9, "gym": 9, "ident": 9,
    "dashboard": 10,
    "cli": 11,
}
#: the rule of issue 13 stated outright: these never import those
LOWER = ("models", "plant", "control")
HIGHER = ("diagnosis", "closedloop", "loop", "experiments", "runs", "report", "studies", "bench", "rig",
          "gym", "ident", "dashboard", "cli")


def _module_name(path: Path) -> list[str]:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, dotted target) of every pneumpc import in ``path``; ``from a import b`` gives ``a.b``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return [(ln, t) for ln, t in out if t.split(".")[0] == "pneumpc"]


def _top(dotted: str) -> str | None:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else None


def _sources() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def _violations(rule) -> list[str]:
    bad = []
    for path in _sources():
        name = _module_name(path)
        src = name[1] if len(name) > 1 else None
        if src is None:
            continue
        for line, target in _imports(path):
            dst = _top(target)
            if dst is not None and dst != src and rule(src, dst):
                bad.append(f"{path.relative_to(SRC.parent)}:{line} imports {target}")
    return bad


def test_lower_layers_never_import_the_loop_experiments_studies_rig_or_cli():
    bad = _violations(lambda s, d: s in LOWER and d in HIGHER)
    assert not bad, "layering: " + "; ".join(bad)


def test_no_module_imports_a_higher_layer():
    bad = _violations(lambda s, d: s in LAYERS and d in LAYERS and LAYERS[d] > LAYERS[s])
    assert not bad, "layering: " + "; ".join(bad)


def test_the_checker_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    """The oracle itself: a function-level and a relative import of a higher layer are found."""
    pkg = tmp_path / "pneumpc"
    (pkg / "control").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "control" / "__init__.py").write_text("")
    (pkg / "control" / "x.py").write_text(
        "def f():\n    from pneumpc.closedloop import simulate_closed_loop\n"
        "from ..experiments import config\nfrom pneumpc import cli\nfrom . import y\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", pkg)
    found = _violations(lambda s, d: s in LOWER and d in HIGHER)
    assert len(found) == 3, found
    assert any("pneumpc.closedloop" in f for f in found)
    assert any("pneumpc.experiments.config" in f for f in found)
    assert any("pneumpc.cli" in f for f in found)


# --------------------------------------------------------------------------
# no import circle (issue 17)
# --------------------------------------------------------------------------


def _import_graph() -> dict[str, set[str]]:
    """``{module: modules it imports}`` over every source file; a ``from a import b`` names the
    module ``a.b`` if it is one, else ``a`` (the longest prefix that is a module of the package)."""
    mods = {".".join(_module_name(p)): p for p in _sources()}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for _, target in _imports(path):
            parts = target.split(".")
            while parts and ".".join(parts) not in mods:
                parts.pop()
            dst = ".".join(parts)
            if dst and dst != name and dst != "pneumpc":
                graph[name].add(dst)
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph) + 100))

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_anywhere_in_the_package():
    circles = _circles(_import_graph())
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def test_the_circle_finder_sees_a_lazy_circle_through_three_modules(tmp_path, monkeypatch):
    """The oracle itself: a -> b (module level) -> c (relative) -> a (inside a function) is one circle;
    d imports a but is not part of it."""
    pkg = tmp_path / "pneumpc"
    (pkg / "x").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "x" / "__init__.py").write_text("")
    (pkg / "x" / "a.py").write_text("from pneumpc.x import b\n")
    (pkg / "x" / "b.py").write_text("from .c import thing\n")
    (pkg / "x" / "c.py").write_text("def f():\n    import pneumpc.x.a\nthing = 1\n")
    (pkg / "x" / "d.py").write_text("from pneumpc.x.a import b\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", pkg)
    assert _circles(_import_graph()) == [["pneumpc.x.a", "pneumpc.x.b", "pneumpc.x.c"]]


def test_the_new_folders_sit_in_their_layers():
    """DESIGN 2: experiments (definition) < runs (run folders) < report < studies and bench."""
    assert LAYERS["experiments"] < LAYERS["runs"] < LAYERS["report"] < LAYERS["studies"] == LAYERS["bench"]
    assert LAYERS["report"] < LAYERS["rig"] < LAYERS["cli"]
    for folder in ("experiments", "runs", "report", "studies", "bench"):
        assert (SRC / folder / "__init__.py").is_file(), folder
