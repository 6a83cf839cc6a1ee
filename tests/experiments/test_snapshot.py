"""The restructuring changes no result (issue 17): the metrics.json of the 14 published tests,
under every reading of the source, equal a committed snapshot bit for bit.

The snapshot ``data/snapshot_0.2.json`` was taken on pneumpc 0.2 (main at da2577a) just before
``experiments/`` was split by job (DESIGN 2). It is keyed by the variant string, then by test name;
each entry holds every leaf of metrics.json (flattened to dotted keys) except the ones a machine's
clock decides (:data:`CLOCK_KEYS`) and the ones that name the code rather than the result
(:data:`NOT_RESULT_KEYS`). Numbers are compared with ``==`` (JSON keeps every bit of a float).

Each run goes through the library's own run path, :func:`pneumpc.runs.runner.run_experiment`,
the function ``pneumpc run NAME --out DIR`` calls, and its metrics.json is read back from disk.

Regenerate deliberately (only when a result is meant to change, with a docs/decisions.md entry)::

    .venv/bin/python -m tests.experiments.test_snapshot --regen
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import run_experiment

SNAPSHOT = Path(__file__).parent / "data" / "snapshot_0.2.json"
#: the 14 published tests (SPEC 11.1)
TESTS: tuple[str, ...] = (*(f"PTest{i}" for i in range(1, 7)), *(f"VTest{i}" for i in range(1, 7)),
                          "DPC-long", "VC-long")
#: the readings of the source snapshotted (the key of the snapshot; a rename is one edit here)
VARIANTS: tuple[str, ...] = ("rig-0.2", "literal")  # "rig-0.2" was "rig" in 0.2
#: metrics.json keys decided by the wall clock (solver timing, run time)
CLOCK_KEYS: frozenset[str] = frozenset({"solve_time_ms", "wall_time_s"})
#: keys that name the code or the input, not the result
NOT_RESULT_KEYS: frozenset[str] = frozenset({"fingerprint", "pneumpc_version", "config", "description",
                                           "overrides"})  # overrides: the variant's name since 0.3
#: the fault detector's verdict on the run (SPEC 20, added after the snapshot): it depends on the
#: thresholds of the default reading, not on the control result the snapshot guards
DIAGNOSIS_KEYS: frozenset[str] = frozenset({"alarms", "alarms_error"})


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of a JSON value as ``{dotted.key: value}`` (lists indexed ``key.0``)."""
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    if isinstance(obj, list):
        if not obj:
            return {prefix[:-1]: []}
        out = {}
        for i, v in enumerate(obj):
            out.update(_flatten(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: obj}


def result_leaves(metrics: dict[str, Any]) -> dict[str, Any]:
    """The leaves of a metrics.json that a restructuring must not change."""
    kept = {k: v for k, v in metrics.items() if k not in CLOCK_KEYS | NOT_RESULT_KEYS | DIAGNOSIS_KEYS}
    return _flatten(kept)


def run_one(name: str, variant: str, out_dir: Path) -> dict[str, Any]:
    """Run published test ``name`` under ``variant`` the way ``pneumpc run`` does; its result leaves."""
    cfg = apply_overrides(get_experiment(name), {"variant": variant})
    run_experiment(cfg, out_dir, figures=False)
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics.get("reason")
    return result_leaves(metrics)


def regenerate(path: Path = SNAPSHOT) -> dict[str, dict[str, dict[str, Any]]]:
    """Run every test under every variant and write the snapshot to ``path``."""
    snap: dict[str, dict[str, dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for variant in VARIANTS:
            snap[variant] = {n: run_one(n, variant, Path(tmp) / variant / n) for n in TESTS}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(snap, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return snap


def test_flatten_keeps_every_leaf_and_drops_only_clock_and_code_keys():
    """The comparison's own oracle: nested numbers survive, the excluded keys do not."""
    m = {"rmse_mm": 0.5, "energy_J": {"pump": 1.0, "valve": 2.0}, "sse_mm": [0.1, None],
         "solve_time_ms": {"median": 3.0}, "wall_time_s": 9.0, "fingerprint": "ab", "replenishments": []}
    assert result_leaves(m) == {"rmse_mm": 0.5, "energy_J.pump": 1.0, "energy_J.valve": 2.0,
                                "sse_mm.0": 0.1, "sse_mm.1": None, "replenishments": []}


def test_snapshot_covers_the_14_published_tests_under_each_variant():
    snap = json.loads(SNAPSHOT.read_text())
    assert sorted(snap) == sorted(VARIANTS)
    for variant in VARIANTS:
        assert sorted(snap[variant]) == sorted(TESTS)
        for name in TESTS:
            leaves = snap[variant][name]
            assert isinstance(leaves["rmse_mm"], float) and isinstance(leaves["energy_J.system"], float)


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_published_test_metrics_equal_the_snapshot_bit_for_bit(variant, tmp_path):
    snap = json.loads(SNAPSHOT.read_text())[variant]
    diffs = []
    for name in TESTS:
        got = run_one(name, variant, tmp_path / name)
        want = snap[name]
        for key in sorted(set(got) | set(want)):
            if key not in got or key not in want or got[key] != want[key]:
                diffs.append(f"{name}.{key}: snapshot {want.get(key, '<missing>')!r}, "
                             f"now {got.get(key, '<missing>')!r}")
    assert not diffs, f"{len(diffs)} metric(s) moved under variant={variant!r}:\n" + "\n".join(diffs[:40])


if __name__ == "__main__":
    if "--regen" not in sys.argv[1:]:
        sys.exit("usage: python -m tests.experiments.test_snapshot --regen   (rewrites " f"{SNAPSHOT})")
    s = regenerate()
    print(f"wrote {SNAPSHOT}: " + ", ".join(f"{v}: {len(t)} tests" for v, t in s.items()))
