"""No alarm on the fault-free runs (SPEC 20, issue 19 "Done when"): the fourteen published tests
with three noise seeds, the campaign's reference experiments and the payload runs at 0.5-2x the
nominal mass (SPEC 14, D-K9).

These are the runs the packaged thresholds were set on (``pneumpc rig calibrate-detector``), so
the test guards them: it fails when the twin's default reading, the controllers or the detector
change without the thresholds being re-calibrated -- re-run the command and commit
``src/pneumpc/diagnosis/thresholds.json`` (docs/diagnosis.md).
"""

from __future__ import annotations

import pytest

from pneumpc.studies.diagnosis import alarms_on, fault_free_configs

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("circuit", ["DPC", "VC"])
def test_no_alarm_on_published_tests_and_payload_runs(circuit):
    cfgs = fault_free_configs(circuit)
    names = {c.name for c in cfgs}
    p = "P" if circuit == "DPC" else "V"
    assert {f"{p}Test{i}_seed{s}" for i in range(1, 7) for s in range(3)} <= names
    assert {f"{circuit}-long_seed{s}" for s in range(3)} <= names
    assert any(n.startswith("payload_") and n.endswith("_x0.5") for n in names)
    assert any(n.startswith("payload_") and n.endswith("_x2") for n in names)
    hits = {c.name: a for c in cfgs if (a := alarms_on(c))}
    assert not hits, hits
