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

__all__ = ["config_fingerprint", "source_fingerprint"]


#: package parts that do not shape a run's result (presentation, orchestration)
_NOT_RESULT_SHAPING = ("cli/", "studies/", "ident/", "report/build.py", "runs/figures.py",
                       "report/comparison.py")


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """Hash of the package source that shapes run results (every ``.py`` of pneumpc except
    the command line, the study orchestration and the report/figure code).

    Part of :func:`config_fingerprint`: numba does not notice edits to inlined
    kernels and the version string changes rarely, so a resumed study or
    reproduction must compare the code itself (DESIGN 2, SPEC 12).
    """
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root).as_posix()
        if rel.startswith(_NOT_RESULT_SHAPING):
            continue
        h.update(rel.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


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
