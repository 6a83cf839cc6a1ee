"""The run fingerprint's scope is a per-folder allow-list (issue 17, DESIGN 2): it changes when a
file that shapes results changes, and only then.

The end-to-end test copies the package to a temporary folder and computes the run fingerprints
of a built-in study (``studies/payload.toml``, the way ``pneumpc study run`` does) in a fresh
interpreter that imports the copy: editing the Modbus server there leaves them unchanged, editing a
plant file changes every one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from pneumpc.experiments.fingerprint import (
    NOT_RESULT_SHAPING,
    RESULT_SHAPING,
    hash_source,
    package_root,
    result_shaping_files,
    source_fingerprint,
    unclassified_files,
)

STUDY = Path(__file__).resolve().parents[2] / "studies" / "payload.toml"

_PRINT_FPS = """
import json, sys
import pneumpc
from pneumpc.experiments.fingerprint import config_fingerprint, source_fingerprint
from pneumpc.studies.run import point_configs
from pneumpc.studies.spec import load_study
fps = [config_fingerprint(cfg) for _, cfg in point_configs(load_study(sys.argv[1]))]
print(json.dumps({"file": pneumpc.__file__, "source": source_fingerprint(), "fps": fps}))
"""


def _copy_package(tmp_path: Path) -> Path:
    dst = tmp_path / "site" / "pneumpc"
    shutil.copytree(package_root(), dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dst


def _study_fingerprints(pkg: Path) -> dict:
    """The run fingerprints of the payload study computed by a fresh interpreter importing ``pkg``."""
    env = {**os.environ, "PYTHONPATH": str(pkg.parent), "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", _PRINT_FPS, str(STUDY)], env=env, cwd=pkg.parent,
                         capture_output=True, text=True, timeout=300, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert Path(res["file"]).resolve() == (pkg / "__init__.py").resolve(), res["file"]  # the copy ran
    return res


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text(encoding="utf-8") + text, encoding="utf-8")


def test_every_package_file_is_classified():
    """A new file or folder needs a decision: result-shaping (hashed) or not."""
    assert unclassified_files() == []


def test_the_allow_list_hashes_the_physics_and_not_the_server_gym_bench_report_cli_or_ident():
    files = result_shaping_files()
    for must in ("models/valve.py", "plant/simulated.py", "control/dvmpc.py", "loop.py", "closedloop.py",
                 "experiments/config.py", "experiments/metrics.py", "params.py", "runs/runner.py"):
        assert must in files, must
    for part in ("rig/", "gym.py", "bench/", "report/", "cli/", "ident/", "studies/", "runs/figures.py"):
        assert not any(f == part or f.startswith(part) for f in files), part
    assert not set(RESULT_SHAPING) & set(NOT_RESULT_SHAPING)


def test_a_copy_hashes_like_the_package_and_an_edit_outside_the_list_changes_nothing(tmp_path):
    pkg = _copy_package(tmp_path)
    assert hash_source(pkg) == hash_source() == source_fingerprint()
    _append(pkg / "rig" / "server.py", "\n# an edit of the Modbus server\n")
    _append(pkg / "report" / "build.py", "\n# an edit of the report\n")
    _append(pkg / "gym.py", "\n# an edit of the environments\n")
    assert hash_source(pkg) == source_fingerprint()
    _append(pkg / "models" / "friction.py", "\n# an edit of the physics\n")
    assert hash_source(pkg) != source_fingerprint()


def test_editing_the_modbus_server_keeps_a_studys_fingerprints_editing_a_plant_file_changes_them(tmp_path):
    pkg = _copy_package(tmp_path)
    before = _study_fingerprints(pkg)
    assert len(before["fps"]) >= 2 and len(set(before["fps"])) == len(before["fps"])

    _append(pkg / "rig" / "server.py", "\n# an edit of the Modbus server: no result depends on it\n")
    after_server = _study_fingerprints(pkg)
    assert after_server["source"] == before["source"]
    assert after_server["fps"] == before["fps"]

    _append(pkg / "plant" / "simulated.py", "\n# an edit of a plant file: every result may depend on it\n")
    after_plant = _study_fingerprints(pkg)
    assert after_plant["source"] != before["source"]
    assert len(after_plant["fps"]) == len(before["fps"])
    assert all(a != b for a, b in zip(after_plant["fps"], before["fps"]))
