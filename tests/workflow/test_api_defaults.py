"""The Python API's defaults are the command line's (SPEC 17.3; D-WF6): the README's Python
snippet, run as written, gives the metrics of ``pneumpc run PTest5`` with the same settings;
the literal reading is opt-in in both."""

from __future__ import annotations

import json
import re
from pathlib import Path

from click.testing import CliRunner

from pneumpc.cli import cli
from pneumpc.control import preset
from pneumpc.experiments.config import apply_overrides, get_key
from pneumpc.experiments.registry import get_experiment
from pneumpc.params import DEFAULT_PARAMS, reading_params
from pneumpc.plant import DPCPlant, PlantOptions, make_plant, reading_options
from pneumpc.readings import CALIBRATED_CHANGES

README = Path(__file__).resolve().parents[2] / "README.md"
SAME = ("rmse_mm", "mae_mm", "sse_mm", "sse_flags", "msse_mm", "os_mm", "mos_mm", "energy_J",
        "mode_switches", "settling_time_s", "stalled")


def _snippet() -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    hits = [b for b in blocks if 'preset("PTest5"' in b and "simulate_closed_loop" in b]
    assert len(hits) == 1, "the README's controller snippet (preset + simulate_closed_loop) is gone"
    return hits[0]


def test_readme_snippet_gives_the_cli_metrics(tmp_path):
    code = _snippet()
    changes = dict(re.findall(r"(Nm|Ndelta)=(\d+)", re.search(r'preset\("PTest5"[^)]*\)', code).group(0)))
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)          # the snippet as written
    result = ns["result"]
    from pneumpc.runs.runner import run_metrics

    sets = [f"controller.{k}={v}" for k, v in changes.items()]
    cfg = apply_overrides(get_experiment("PTest5"), dict(s.split("=") for s in sets))
    mine = run_metrics(cfg, result.to_pandas(), result)
    args = ["run", "PTest5", "--out", str(tmp_path / "cli"), "--quiet"]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    theirs = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    for k in SAME:
        assert mine[k] == theirs[k], k
    assert not theirs["stalled"] and theirs["rmse_mm"] < 10.0   # it tracks


def test_defaults_are_the_rig_reading_and_literal_is_opt_in():
    rig = get_experiment("PTest5")
    assert rig.variant == "rig"
    c = preset("PTest5")
    for k, v in CALIBRATED_CHANGES.items():
        if k.startswith("controller."):
            assert getattr(c, k.split(".", 1)[1]) == v == get_key(rig, k)
    assert preset("PTest5", variant="literal") == preset("PTest5", variant="literal", Nm=3)
    lit = apply_overrides(rig, {"variant": "literal"})
    assert preset("PTest5", variant="literal") == lit.controller       # the printed table
    assert reading_params() == rig.params and reading_options() == rig.plant
    assert reading_params("literal") == DEFAULT_PARAMS == lit.params
    assert reading_options("literal") == PlantOptions() == lit.plant
    p = DPCPlant()
    assert p.params == rig.params and p.options == rig.plant
    q = make_plant("DPC", variant="literal")
    assert q.params is DEFAULT_PARAMS and q.options == PlantOptions()
