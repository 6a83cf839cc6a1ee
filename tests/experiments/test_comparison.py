"""Baselines in the experiments layer and the controller comparison (SPEC 14)."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from pneumpc.control.mpc import MPCConfig
from pneumpc.control.pid import PIDConfig
from pneumpc.control.smc import SMCConfig
from pneumpc.errors import PneumpcConfigError
from pneumpc.report.comparison import (
    COMPARED,
    MSSE_MAX_MM,
    PAYLOAD_FACTORS,
    add_comparison_section,
    choose_gains,
    is_payload,
    payload_configs,
    payload_name,
)
from pneumpc.experiments.config import (
    allowed_keys,
    apply_overrides,
    config_to_dict,
    config_to_toml,
    load_config_file,
)
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.registry import BASELINES, FULL_SET, get_experiment
from pneumpc.studies.reproduce import reproduce_configs
from pneumpc.runs.runner import run_experiment


@pytest.mark.parametrize("name", list(BASELINES))
def test_each_baseline_makes_every_move_with_msse_at_most_2mm(name, tmp_path):
    """The issue's acceptance criterion, on the registry's settings and the nominal plant."""
    out = run_experiment(get_experiment(name), tmp_path / name, figures=False)
    m = out.metrics
    assert m["circuit"] == BASELINES[name][0]
    assert not m["stalled"] and "#" not in m["sse_flags"], m["sse_flags"]
    assert m["msse_mm"] <= 2.0
    assert m["config"]["controller"]["kind"] == BASELINES[name][1]
    assert m["switches_per_s"] > 0 and m["energy_J"]["system"] > 0
    assert json.loads((tmp_path / name / "metrics.json").read_text())["msse_mm"] == m["msse_mm"]


def test_baselines_are_registered_and_reproduced():
    for name, (circuit, kind) in BASELINES.items():
        cfg = get_experiment(name.lower())
        assert cfg.circuit == circuit and cfg.n_patterns == 2 and not cfg.long
        assert isinstance(cfg.controller, {"smc": SMCConfig, "pid": PIDConfig, "mpc": MPCConfig}[kind])
        assert name in FULL_SET
    full = [c.name for c in reproduce_configs()]
    assert set(BASELINES) <= set(full)
    # the payload runs come with the full set only, never with --quick
    assert sum(map(is_payload, full)) == sum(len(c) for c in COMPARED.values()) * 4 == 10 * 4
    assert not any(is_payload(c.name) for c in reproduce_configs(quick=True))


def test_payload_runs_change_the_plant_only():
    cfgs = payload_configs(["DPC-SMC", "PTest5"])
    assert [c.name for c in cfgs] == [payload_name(n, m) for n in ("DPC-SMC", "PTest5")
                                      for m in PAYLOAD_FACTORS if m != 1.0]
    base = get_experiment("PTest5")
    for c in cfgs:
        f = float(c.name.rsplit("_x", 1)[1])
        assert c.plant.mass_scale == pytest.approx(f)
        # the controller keeps its nominal model: params (and the model overrides) unchanged
        assert c.params == base.params
        if c.name.startswith("payload_PTest5"):
            assert c.controller == base.controller and c.model == base.model


def test_controller_kind_is_a_tagged_choice():
    smc = get_experiment("DPC-SMC")
    d = config_to_dict(smc)
    assert d["controller"]["kind"] == "smc" and "lam" in d["controller"]
    assert "controller.kind" in allowed_keys(smc) and "controller.lam" in allowed_keys(smc)
    # keys validate against the dataclass present
    with pytest.raises(PneumpcConfigError, match=r"unknown key 'controller.Nm'.*lam"):
        apply_overrides(smc, {"controller.Nm": "5"})
    with pytest.raises(PneumpcConfigError, match=r"controller.lam = -2.0"):
        apply_overrides(smc, {"controller.lam": "-2"})
    # switching the kind starts from that kind's defaults, and is applied first
    p5 = get_experiment("PTest5")
    sw = apply_overrides(p5, {"controller.Kp": "80", "controller.kind": '"pid"'})
    assert isinstance(sw.controller, PIDConfig) and sw.controller.Kp == 80.0
    with pytest.raises(PneumpcConfigError, match=r"controller.kind = 'lqr'.*'dvmpc', 'smc', 'pid'"):
        apply_overrides(p5, {"controller.kind": '"lqr"'})
    # the kind is part of the fingerprint
    assert config_fingerprint(sw) != config_fingerprint(p5)
    assert apply_overrides(p5, {"controller.kind": '"dvmpc"'}).controller == p5.controller


def test_toml_round_trip_keeps_the_kind(tmp_path):
    cfg = apply_overrides(get_experiment("VC-PID"), {"controller.Kp": "123.0"})
    f = tmp_path / "c.toml"
    f.write_text(config_to_toml(cfg))
    back = load_config_file(get_experiment("VC-PID"), f)
    assert back.controller == cfg.controller and config_fingerprint(back) == config_fingerprint(cfg)
    # a DVMPC file loaded onto a DVMPC experiment stays DVMPC
    f.write_text(config_to_toml(get_experiment("VTest6")))
    assert load_config_file(get_experiment("VTest6"), f).controller == get_experiment("VTest6").controller


def test_the_literal_variant_applies_to_baselines():
    lit = apply_overrides(get_experiment("DPC-PID"), {"variant": '"literal"'})
    assert lit.variant == "literal" and lit.controller == get_experiment("DPC-PID").controller


# ---------------------------------------------------------------- tuning rule


def test_choose_gains_rule_hand_worked():
    rows = pd.DataFrame({
        "controller.x": [1, 2, 3, 4, 5, 6, 7],
        "status":   ["complete"] * 6 + ["failed"],
        "stalled":  [False, True, False, False, False, False, False],
        "unsettled_dwells": [0, 0, 1, 0, 0, 0, 0],
        "msse_mm":  [1.0, 0.1, 0.1, 2.5, 1.9, 1.5, 0.1],
        "rmse_mm":  [5.0, 1.0, 1.0, 1.0, 5.15, 5.3, 0.5],
        "energy_system_J": [100.0, 1.0, 1.0, 1.0, 90.0, 10.0, 1.0],
    })
    # MSSE <= 2 mm: feasible rows 1, 5, 6 (2 stalled, 3 unsettled, 4 MSSE > 2, 7 failed); best
    # RMSE 5.0; within 0.2 mm: rows 1 (5.0) and 5 (5.15) tie; 6 (5.3) does not; least energy: 5
    assert choose_gains(rows, msse_max_mm=2.0)["controller.x"] == 5
    assert choose_gains(rows, msse_max_mm=2.0, rmse_tie_mm=0.0)["controller.x"] == 1
    # the default bound, 1.5 mm (2 mm less a 0.5 mm margin), also drops row 5 (MSSE 1.9)
    assert MSSE_MAX_MM == 1.5 and choose_gains(rows)["controller.x"] == 1
    with pytest.raises(ValueError, match="no feasible row among 7"):
        choose_gains(rows, msse_max_mm=0.01)


# ---------------------------------------------------------------- report section


def _fake_run(root, name, circuit, rmse, energy, stalled=False, sps=5.0):
    d = root / name
    d.mkdir(parents=True)
    flags = ["#", "", "", "", ""] if stalled else [""] * 5
    m = {"experiment": name, "circuit": circuit, "rmse_mm": rmse, "mae_mm": rmse / 2,
         "msse_mm": None if stalled else 0.5, "mos_mm": 1.0, "energy_J": {"system": energy},
         "switches_per_s": sps, "sse_flags": flags, "stalled": stalled, "config": {"variant": "rig"}}
    (d / "metrics.json").write_text(json.dumps(m))


def test_comparison_section_from_measured_numbers(tmp_path):
    from pneumpc.report.build import Doc

    _fake_run(tmp_path, "PTest5", "DPC", 5.0, 60.0)
    _fake_run(tmp_path, "PTest5-Nm5", "DPC", 3.0, 40.0, sps=2.0)
    _fake_run(tmp_path, "DPC-SMC", "DPC", 4.0, 80.0, sps=3.0)
    _fake_run(tmp_path, "DPC-PID", "DPC", 9.0, 50.0, stalled=True)
    _fake_run(tmp_path, payload_name("DPC-SMC", 2.0), "DPC", 6.0, 70.0, stalled=True)
    doc, tables = Doc(), []
    add_comparison_section(doc, tmp_path, tables, tmp_path)
    names = [t.name for t in tables]
    assert names[0] == "controller_comparison" and "payload_DPC" in names
    comp = tables[0].frame
    assert list(comp["test"]) == ["PTest5", "PTest5-Nm5", "DPC-SMC", "DPC-PID"]
    text = "\n".join(x for kind, xs in doc.blocks if kind == "ul" for x in xs)
    # PTest5 (5 mm, MAE 2.5 mm, 5 /s) loses to SMC on RMSE (4 mm), MAE (2 mm) and switches
    # (3 /s), not on MSSE/MOS (equal) or energy; the stalled PID beats nothing; PTest5-Nm5
    # is at least as good as SMC everywhere in the table
    assert ("DPC, PTest5 loses** on: RMSE 5 mm vs SMC 4 mm; MAE 2.5 mm vs SMC 2 mm; "
            "mode switches per second 5 /s vs SMC 3 /s.") in text
    assert "PID-PWM" not in text.split("PTest5 loses")[1].split("\n")[0]
    assert "PTest5-Nm5 is at least as good" in text
    pay = next(t for t in tables if t.name == "payload_DPC").frame
    smc = pay[pay["controller"] == "SMC"].iloc[0]
    assert smc["M = 1 x nominal"] == "4.00 / 0.50" and smc["M = 2 x nominal"] == "6.00 / # stalled"
    assert (tmp_path / "payload_robustness.png").exists()
    assert "DPC SMC: RMSE 4.00-4.00 mm; stalled at M = 2 x nominal." in text


def test_every_compared_name_is_registered():
    for comp in COMPARED.values():
        for _, n in comp:
            assert get_experiment(n).name == n
    assert math.isclose(PAYLOAD_FACTORS[2], 1.0)


def test_no_comparison_section_without_a_baseline(tmp_path):
    """``reproduce --quick`` runs PTest5 and VTest6 only: no section, no claim about baselines."""
    from pneumpc.report.build import Doc

    _fake_run(tmp_path, "PTest5", "DPC", 5.0, 60.0)
    doc, tables = Doc(), []
    add_comparison_section(doc, tmp_path, tables, tmp_path)
    assert doc.blocks == [] and tables == []
