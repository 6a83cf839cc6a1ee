"""The repository is all a user gets (issue 22): a wheel built from it works on its own.

Builds a wheel from a clean copy of the repository (``pip wheel --no-deps``), installs it
with its core dependencies into a fresh virtual environment (no system site packages, pip's
own index and cache), and from an empty working folder with no ``shared`` folder anywhere
above it runs ``pneumpc reproduce --quick``. The report must exist and the packaged
published table (SPEC 11.1) must load from the installed package.

Slow (a cold numba compile in the fresh environment: 5-6 min on a busy 2-core machine,
about half that idle); still part of the suite, so CI runs it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]

#: what a clean copy of the repository leaves out: environments, build products, results
_NOT_SOURCE_ANYWHERE = {".git", ".venv", "__pycache__", ".pytest_cache", ".hypothesis"}
_NOT_SOURCE_AT_TOP = {"venv", "build", "dist"}


def _not_source(folder: str, names: list[str]) -> set[str]:
    top = Path(folder).resolve() == ROOT
    return {
        n for n in names
        if n in _NOT_SOURCE_ANYWHERE or n.endswith((".egg-info", ".nbi", ".nbc"))
        or (top and (n in _NOT_SOURCE_AT_TOP or n.startswith("results")))
    }


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, (
        f"{' '.join(map(str, cmd))} failed ({done.returncode}) in {cwd}\n"
        f"--- stdout\n{done.stdout[-4000:]}\n--- stderr\n{done.stderr[-4000:]}"
    )
    return done


def _clean_env(venv: Path | None = None) -> dict[str, str]:
    """The caller's environment without anything that points Python at this checkout."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}
    if venv is not None:
        env["VIRTUAL_ENV"] = str(venv)
        env["PATH"] = str(venv / "bin") + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """Build the wheel, install it in a fresh venv, run ``reproduce --quick`` from an empty folder."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "repo"
    shutil.copytree(ROOT, src, ignore=_not_source)
    wheels = base / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)],
         cwd=base, env=_clean_env(), timeout=600)
    (wheel,) = wheels.glob("pneumpc-*.whl")

    venv = base / "venv"
    # a fresh environment of the base interpreter, system site packages off (venv's default)
    _run([sys.executable, "-m", "venv", str(venv)], cwd=base, env=_clean_env(), timeout=300)
    assert "include-system-site-packages = false" in (venv / "pyvenv.cfg").read_text()
    python = venv / "bin" / "python"
    # the wheel and its core dependencies only (not [all]); --no-compile skips byte-compiling
    # scipy/pandas, which costs more than the install itself
    _run([str(python), "-m", "pip", "install", "-q", "--no-compile", str(wheel)],
         cwd=base, env=_clean_env(venv), timeout=900)

    work = base / "x" / "a" / "b"  # an empty working folder, no repository around it
    work.mkdir(parents=True)
    for parent in [work, *work.parents]:
        assert not (parent / "shared").exists(), f"{parent / 'shared'} exists: the test would not prove anything"
    run = _run([str(venv / "bin" / "pneumpc"), "reproduce", "--quick", "--quiet", "--out", "OUT"],
               cwd=work, env=_clean_env(venv), timeout=1500)
    return {"wheel": wheel, "venv": venv, "python": python, "work": work, "out": work / "OUT", "stdout": run.stdout}


def test_wheel_ships_the_package_data(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    assert "pneumpc/data/short_tests.csv" in names
    assert "pneumpc/py.typed" in names
    assert "pneumpc/data/__init__.py" in names
    # the example trajectories, found by name (`--trajectory pick-and-place`, SPEC 17.1, D-T5)
    for f in ("steps.csv", "pick-and-place.toml", "standard.toml"):
        assert f"pneumpc/data/trajectories/{f}" in names, f
    # the dashboard's page and vendored uPlot (SPEC 18: offline, nothing from a CDN)
    for f in ("index.html", "app.js", "style.css", "uPlot.iife.min.js", "uPlot.min.css", "uPlot.LICENSE"):
        assert f"pneumpc/dashboard/static/{f}" in names, f


def test_installed_wheel_reproduces_from_an_empty_folder(installed):
    out = installed["out"]
    assert (out / "report.md").stat().st_size > 1000, installed["stdout"]
    assert (out / "report.html").stat().st_size > 1000
    report = (out / "report.md").read_text(encoding="utf-8")
    for name in ("PTest5", "VTest6"):  # the quick set
        assert name in report
        metrics = json.loads((out / name / "metrics.json").read_text())
        assert metrics["experiment"].lower() == name.lower() and metrics["rmse_mm"] > 0

    # the packaged published table loads from the installed package, not from this checkout
    probe = ("import pneumpc, pneumpc.data as d; print(len(d.short_tests())); print(pneumpc.__file__); "
             "print(d.short_test('PTest5')['rmse_mm'])")
    done = _run([str(installed["python"]), "-c", probe], cwd=installed["work"], env=_clean_env(installed["venv"]),
                timeout=300)
    count, location, rmse = done.stdout.split()
    assert count == "12"
    assert Path(location).resolve().is_relative_to(installed["venv"].resolve()), location
    assert float(rmse) == 4.22


def test_report_shows_the_published_numbers(installed):
    # SPEC 16.4: "Published and reproduced" beside the twin; PTest5's published RMSE is 4.22 mm
    report = (installed["out"] / "report.md").read_text(encoding="utf-8")
    assert "Published and reproduced" in report
    assert "4.22" in report
