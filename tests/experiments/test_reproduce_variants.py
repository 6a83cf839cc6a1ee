"""``--variant`` and ``--params`` for run and reproduce; the report's literal-reading and
fidelity sections (SPEC 10.2, issue 9)."""

from __future__ import annotations

import json

import pytest

from _cli import run_cli
from pneumpc.studies.reproduce import reproduce, reproduce_configs


_run = run_cli  # pneumpc ARGV in-process -> exit code


def test_run_ptest5_literal_still_stalls(tmp_path):
    """The literal reading of PTest5 never leaves M1 (issue 9's regression)."""
    assert _run(["run", "PTest5", "--variant", "literal", "--out", str(tmp_path / "lit"),
                 "--quiet"]) == 0
    m = json.loads((tmp_path / "lit" / "metrics.json").read_text())
    assert m["stalled"] is True and m["config"]["variant"] == "literal"
    assert m["energy_J"]["system"] == 0.0          # never left M1
    assert _run(["run", "PTest5", "--out", str(tmp_path / "rig"), "--quiet"]) == 0
    d = json.loads((tmp_path / "rig" / "metrics.json").read_text())
    assert d["config"]["variant"] == "rig" and d["stalled"] is False


def test_bad_variant_is_exit_2(tmp_path, capsys):
    assert _run(["run", "PTest5", "--variant", "rigid", "--out", str(tmp_path / "x")]) == 2
    assert "rigid" in capsys.readouterr().err


def test_reproduce_configs_add_the_literal_reading():
    cfgs = reproduce_configs(quick=True)
    names = [c.name for c in cfgs]
    assert "PTest5@literal" in names and "VC-long@literal" in names
    lit = {c.name: c for c in cfgs}["DPC-long@literal"]
    assert lit.variant == "literal" and lit.n_patterns == 4   # shortened like the quick main run
    # SPEC 16.4: the short tests on seeds 1 and 2, and the 0.2 reading beside the default
    assert {"PTest5@seed1", "PTest5@seed2", "VTest6@seed2", "DPC-long@rig-0.2"} <= set(names)
    by = {c.name: c for c in cfgs}
    assert by["PTest5@seed2"].seed == 2 and by["PTest5@seed2"].variant == "rig"
    assert by["VC-long@rig-0.2"].variant == "rig-0.2"
    assert not any(n.startswith(("DPC-long@seed", "VC-long@seed")) for n in names)
    only_lit = reproduce_configs(quick=True, variant="literal")
    assert all(c.variant == "literal" for c in only_lit)
    assert not any(c.name.endswith(("@literal", "@rig-0.2")) for c in only_lit)


@pytest.mark.slow
def test_reproduce_reports_the_literal_reading_and_params(tmp_path):
    p = tmp_path / "p.toml"
    assert _run(["params", "--export", str(p)]) == 0
    text = p.read_text()
    assert "\nM = 1.0\n" in text
    p.write_text(text.replace("\nM = 1.0\n", "\nM = 1.25\n"))
    s = reproduce(tmp_path / "out", quick=True, progress=False, params_file=p)
    assert {"PTest5", "PTest5@literal", "VTest6", "VTest6@literal"} <= set(s.ran)
    # --only runs just what it names
    assert [c.name for c in reproduce_configs(names=["PTest5"])] == ["PTest5"]
    lit = json.loads((tmp_path / "out" / "PTest5@literal" / "metrics.json").read_text())
    main_m = json.loads((tmp_path / "out" / "PTest5" / "metrics.json").read_text())
    assert lit["stalled"] is True and main_m["stalled"] is False
    assert lit["config"]["params"]["geometry"]["M"] == 1.25 == main_m["config"]["params"]["geometry"]["M"]
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Literal reading" in md and "## Fidelity to the rig (SPEC 11)" in md
    assert "| PTest5 | **stalled** |" in md
    assert "geometry.M = 1.25" in md and str(p) in md
