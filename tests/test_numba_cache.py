"""The numba cache cannot go stale when a model kernel changes (issue 13, pneumpc._numba_cache).

The package is copied to a temporary directory; a subprocess calls
``plant._kernel.orifice_flow`` (cached, in ``plant/_kernel.py``), which inlines
``models/valve.py``'s ``iso6358_flow``. Editing only ``models/valve.py`` must
change what the next subprocess computes, and the cache must still work
(a third run loads the recompiled function from disk instead of compiling).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import pneumpc
from pneumpc import _numba_cache

SRC = Path(pneumpc.__file__).resolve().parent

PROBE = """
from pneumpc.plant._kernel import orifice_flow
print("locator", type(orifice_flow._cache._impl._locator).__name__)
print("value", repr(orifice_flow(5e5, 1e5, 2.64e-9, 2.34e-9, 0.5, 1.185, 293.15, 293.15, 0.999, 0, 0.0)))
print("hits", sum(orifice_flow.stats.cache_hits.values()))
print("misses", sum(orifice_flow.stats.cache_misses.values()))
"""


def _env(root: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env["PYTHONPATH"] = str(root)
    return env


def _parse(out: subprocess.CompletedProcess) -> dict[str, str]:
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines() if " " in line)
    assert lines["locator"] in ("InTree", "UserProvided", "UserWide"), lines  # pneumpc's locator
    return lines


def _run(root: Path) -> dict[str, str]:
    return _parse(subprocess.run([sys.executable, "-c", PROBE], env=_env(root), cwd=root,
                                 capture_output=True, text=True, timeout=600))


@pytest.mark.slow
def test_editing_an_inlined_kernel_recompiles(tmp_path):
    root = tmp_path / "site"
    shutil.copytree(SRC, root / "pneumpc", ignore=shutil.ignore_patterns("__pycache__"))
    first = _run(root)
    assert first["misses"] == "1" and first["hits"] == "0"  # a fresh copy compiles
    again = _run(root)  # unchanged sources: loaded from the cache, same value
    assert again["value"] == first["value"]
    assert again["hits"] == "1" and again["misses"] == "0"
    valve = root / "pneumpc" / "models" / "valve.py"
    text = valve.read_text()
    old = "return sign * c_choked * k\n"
    assert text.count(old) == 1
    valve.write_text(text.replace(old, "return 2.0 * sign * c_choked * k\n"))  # choked flow doubled
    edited = _run(root)
    assert edited["misses"] == "1"  # the stale entry was not used
    assert float(edited["value"]) == pytest.approx(2.0 * float(first["value"]), rel=1e-12)
    warm = _run(root)  # the recompiled function is cached again
    assert float(warm["value"]) == float(edited["value"])
    assert warm["hits"] == "1" and warm["misses"] == "0"
    # several processes compiling the same edit at once (Dask workers): all right, one cache
    valve.write_text(text.replace(old, "return 3.0 * sign * c_choked * k\n"))
    procs = [subprocess.Popen([sys.executable, "-c", PROBE], env=_env(root), cwd=root,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    for p in procs:
        stdout, stderr = p.communicate(timeout=600)
        res = _parse(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
        assert float(res["value"]) == pytest.approx(3.0 * float(first["value"]), rel=1e-12)
    after = _run(root)
    assert after["hits"] == "1" and float(after["value"]) == pytest.approx(3.0 * float(first["value"]))


def test_hashed_files_cover_the_kernels():
    files = _numba_cache.hashed_files()
    for rel in ("models/valve.py", "models/cylinder.py", "models/inline.py", "plant/_kernel.py",
                "control/predict_nb.py", "modes.py",
                "control/layout.py", "params.py"):  # imported by kernel files: their constants
        assert rel in files
    # editing the command line or a pure-Python controller does not recompile the kernels
    assert "cli/run.py" not in files and "control/dvmpc.py" not in files
    assert len(_numba_cache.source_hash()) == 20


def test_locator_declines_foreign_files(tmp_path):
    from numba.core import caching

    _numba_cache.install()
    loc = caching.CacheImpl._locator_classes[0]
    assert getattr(loc, "_pneumpc", False)
    f = tmp_path / "mod.py"
    f.write_text("def g():\n    return 1\n")
    ns: dict = {}
    exec(compile(f.read_text(), str(f), "exec"), ns)
    assert loc.from_function(ns["g"], str(f)) is None
    # installing twice does not stack locators
    _numba_cache.install()
    assert sum(getattr(c, "_pneumpc", False) for c in caching.CacheImpl._locator_classes) == 1
