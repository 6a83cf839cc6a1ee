"""``pneumpc keys``, ``docs/keys.md`` and the commented ``--print-config`` (SPEC 17.3; D-WF5)."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from pneumpc.cli import cli
from pneumpc.experiments.config import CONTROLLER_KINDS, ExperimentConfig, allowed_keys
from pneumpc.experiments.keys import key_table, keys_markdown
from pneumpc.experiments.registry import get_experiment

DOCS = Path(__file__).resolve().parents[2] / "docs" / "keys.md"


@pytest.mark.parametrize("kind", list(CONTROLLER_KINDS))
def test_keys_are_exactly_what_set_accepts(kind):
    cfg = ExperimentConfig("x", "DPC", "", 2, CONTROLLER_KINDS[kind]())
    listed = [r.key for r in key_table(kind=kind)]
    assert len(listed) == len(set(listed))
    assert sorted(listed) == sorted(allowed_keys(cfg))


@pytest.mark.parametrize("kind", list(CONTROLLER_KINDS))
def test_every_key_has_a_unit_and_a_meaning(kind):
    missing = [r.key for r in key_table(kind=kind) if not r.unit.strip() or len(r.meaning) < 8]
    assert missing == [], f"document these fields with a [unit] and a meaning: {missing}"


def test_units_and_ranges_come_from_the_docs():
    t = {r.key: r for r in key_table()}
    assert (t["params.geometry.M"].unit, t["controller.w_v"].unit) == ("kg", "m^2/J")
    assert (t["metrics.settle_tol_m"].unit, t["idle_s"].unit, t["plant.noise_p"].unit) == ("m", "s", "Pa")
    assert t["controller.predict_substeps"].range == "1..50"
    assert t["controller.solver"].range == '{"bnb", "exhaustive", "oracle"}'
    assert t["plant.thermal"].unit == "-" and t["plant.thermal"].default is False
    assert t["params.geometry.M"].rig == pytest.approx(0.641, abs=1e-3)   # the rig reading's value
    assert t["model.geometry.M"].meaning.startswith("the controller's prediction model only")
    # a key's default is the dataclass default, and --set of it is accepted
    cfg = get_experiment("PTest5")
    from pneumpc.experiments.config import apply_overrides, get_key
    assert get_key(apply_overrides(cfg, {"plant.noise_y": t["plant.noise_y"].default}),
                   "plant.noise_y") == 0.0


def test_cli_keys_lists_every_key():
    res = CliRunner().invoke(cli, ["keys"])
    assert res.exit_code == 0, res.output
    listed = [ln.split()[0] for ln in res.output.splitlines() if ln and not ln.startswith(" ")]
    assert listed == [r.key for r in key_table()]
    res = CliRunner().invoke(cli, ["keys", "--controller", "pid", "--grep", "Kp"])
    assert "controller.Kp" in res.output and "1/m" in res.output


def test_docs_keys_md_is_up_to_date():
    assert DOCS.read_text() == keys_markdown() + "\n", (
        "docs/keys.md is out of date: run `pneumpc keys --markdown > docs/keys.md`")
    for kind in CONTROLLER_KINDS:
        assert f'`controller.kind = "{kind}"`' in DOCS.read_text()   # every kind's section


def test_print_config_comments_each_key_with_its_unit_and_reads_back(tmp_path):
    res = CliRunner().invoke(cli, ["run", "VTest6", "--print-config"])
    assert res.exit_code == 0, res.output
    units = {r.key: r.unit for r in key_table()}
    section, seen = "", 0
    info = {"experiment", "circuit", "description", "long", "overrides"}
    for line in res.output.splitlines():
        if m := re.match(r"^\[(.+)\]$", line):
            section = m.group(1) + "."
            continue
        if m := re.match(r'^"?([^"=#]+?)"?\s*=', line):
            key = section + m.group(1).strip() if section else m.group(1).strip()
            if key in info:
                continue
            assert key in units, f"{key} is written by --print-config but not a listed key"
            assert f"# [{units[key]}]" in line, line
            seen += 1
    assert seen > 120   # every key of the file (model.* and unset options are not written)
    f = tmp_path / "v6.toml"
    f.write_text(res.output)
    tomllib.loads(res.output)
    back = CliRunner().invoke(cli, ["run", "VTest6", "--config", str(f), "--print-config"])
    assert back.output == res.output
