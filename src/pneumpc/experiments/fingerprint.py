"""The run fingerprint: a short hash of everything that decides a run's result (SPEC 12; DESIGN 2).

A resumed study or reproduction reuses a run folder only if its
fingerprint equals the configuration's: the configuration itself (without
its name and description), the pneumpc version and a hash of the package
source that shapes results (:func:`source_fingerprint`).
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from pneumpc import _version
from pneumpc.experiments.config import ExperimentConfig, config_to_dict

__all__ = ["config_fingerprint", "source_fingerprint", "RESULT_SHAPING", "NOT_RESULT_SHAPING",
           "result_shaping_files", "unclassified_files", "package_root", "hash_source"]


#: what shapes a run's result, hashed by :func:`source_fingerprint` (an allow-list, DESIGN 2): the
#: base modules, the physics, the plants, the controllers, the loop, the experiment definition and
#: scoring, the fault detector (metrics.json alarms, SPEC 20), and the run-folder writer that
#: assembles metrics.json. A folder ends in "/".
RESULT_SHAPING: tuple[str, ...] = (
    "__init__.py", "_version.py", "errors.py", "params.py", "readings.py", "modes.py", "signals.py", "data/",
    "models/", "plant/", "control/", "diagnosis/", "loop.py", "closedloop.py", "experiments/",
    "runs/__init__.py", "runs/records.py", "runs/runner.py",
)
#: what does not (presentation, orchestration, hardware I/O, benchmarks, identification); listed
#: so that every part of the package is classified (a test checks it: a new folder needs a decision)
NOT_RESULT_SHAPING: tuple[str, ...] = (
    "_numba_cache.py", "runs/figures.py", "runs/compare.py", "runs/export.py", "report/", "studies/", "bench/", "rig/", "gym.py", "ident/",
    "dashboard/", "cli/",
    "runs/warmup.py",  # the compile stage and progress bar before runs (D-P12)
)


def package_root() -> Path:
    """The folder of the installed pneumpc package (what :func:`source_fingerprint` hashes)."""
    return Path(__file__).resolve().parent.parent


def _matches(rel: str, entries: tuple[str, ...]) -> bool:
    return any(rel.startswith(e) if e.endswith("/") else rel == e for e in entries)


def result_shaping_files(root: Path | None = None) -> list[str]:
    """The ``.py`` files under ``root`` (default: the package) that :data:`RESULT_SHAPING` names,
    as sorted POSIX paths relative to ``root``."""
    base = package_root() if root is None else Path(root)
    rels = (f.relative_to(base).as_posix() for f in base.rglob("*.py") if "__pycache__" not in f.parts)
    return sorted(r for r in rels if _matches(r, RESULT_SHAPING))


def unclassified_files(root: Path | None = None) -> list[str]:
    """``.py`` files in neither :data:`RESULT_SHAPING` nor :data:`NOT_RESULT_SHAPING` (should be none)."""
    base = package_root() if root is None else Path(root)
    rels = (f.relative_to(base).as_posix() for f in base.rglob("*.py") if "__pycache__" not in f.parts)
    return sorted(r for r in rels if not _matches(r, RESULT_SHAPING) and not _matches(r, NOT_RESULT_SHAPING))


def hash_source(root: Path | None = None) -> str:
    """Hash of the path and bytes of every ``.py`` file :data:`RESULT_SHAPING` names under
    ``root`` (default: the installed package; a copy of it in tests). Not cached."""
    base = package_root() if root is None else Path(root)
    h = hashlib.sha256()
    for rel in result_shaping_files(base):
        h.update(rel.encode())
        h.update((base / rel).read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """Hash of the package source that shapes run results (:func:`hash_source` of the package,
    once per process): editing the Modbus server, the report or the command line leaves every
    run fingerprint as it was.

    Part of :func:`config_fingerprint`: numba does not notice edits to inlined
    kernels and the version string changes rarely, so a resumed study or
    reproduction must compare the code itself (DESIGN 2, SPEC 12).
    """
    return hash_source()


def config_fingerprint(cfg: ExperimentConfig) -> str:
    """Short hash of everything that changes the run's result (not name/description).

    Includes ``pneumpc.__version__`` and :func:`source_fingerprint`: a run made
    by other code is not "the same configuration", so ``reproduce`` and the
    studies never reuse it.
    """
    d = config_to_dict(cfg)
    for k in ("description", "overrides"):
        d.pop(k)
    d["pneumpc_version"] = _version.__version__  # read at call time (tests patch it)
    d["pneumpc_source"] = source_fingerprint()
    blob = json.dumps(d, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
