"""Architecture layering over the source files (issue 13, STYLE/PREAMBLE):

    base (errors, params, modes, signals, _version, _numba_cache) < models < plant < control
    < closedloop/loop < experiments < studies/rig/gym/ident < cli

A module never imports one of a higher layer, at module level or inside a
function. Read with :mod:`ast` (nothing is imported), so a lazy import
counts too. Modules of a layer not listed here are not checked.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pneumpc

SRC = Path(pneumpc.__file__).resolve().parent

#: layer of each top-level name under pneumpc (a package or a module)
LAYERS: dict[str, int] = {
    "errors": 0, "params": 0, "modes": 0, "signals": 0, "_version": 0, "_numba_cache": 0, "data": 0,
    "models": 1,
    "plant": 2,
    "control": 3,
    "closedloop": 4, "loop": 4,
    "experiments": 5,
    "studies": 6, "rig": 6, "gym": 6, "ident": 6,
    "cli": 7,
}
#: the rule of issue 13 stated outright: these never import those
LOWER = ("models", "plant", "control")
HIGHER = ("closedloop", "loop", "experiments", "studies", "rig", "gym", "ident", "cli")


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
