"""``pneumpc identify``: files written, JSON keys, TOML loadable with load_params."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneumpc.cli import main
from pneumpc.params import DEFAULT_PARAMS, load_params


def _run(args):
    with pytest.raises(SystemExit) as exc:
        main(args)
    return exc.value.code


def _ok(args):
    # click's standalone_mode=False returns normally on success
    assert main(args) in (None, 0)


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    paths = {}
    for kind, ext in (("valve", "parquet"), ("pump", "csv"), ("arx", "csv"), ("friction", "parquet")):
        paths[kind] = d / f"{kind}.{ext}"
        _ok(["identify", "simulate", kind, "--out", str(paths[kind]), "--seed", "3"])
    return paths


def test_arx_cli(sims, tmp_path):
    out = tmp_path / "arx"
    _ok(["identify", "arx", str(sims["arx"]), "--out", str(out), "--pump", "B"])
    j = json.loads((out / "params.json").read_text())
    assert {"na", "nb", "delay", "a", "b", "fp_1", "fp_6", "fp_9"} <= set(j)
    assert (j["na"], j["nb"], j["delay"]) == (2, 1, 2)
    p = load_params(out / "params.toml")
    assert p.pumps.B.arx.a == pytest.approx(j["a"]) and p.pumps.B.arx.delay == 2
    assert p.pumps.A == DEFAULT_PARAMS.pumps.A  # other sections keep their defaults
    assert (out / "fit.png").stat().st_size > 1000


def test_pump_cli(sims, tmp_path):
    out = tmp_path / "pump"
    _ok(["identify", "pump", str(sims["pump"]), "--out", str(out)])
    j = json.loads((out / "params.json").read_text())
    for key in ("flow_coeffs", "power_coeffs"):
        assert len(j[key]) == 9
    for key in ("speed_bounds_rpm", "pressure_bounds_Pa", "power_bounds_W"):
        assert len(j[key]) == 2 and j[key][0] < j[key][1]
    assert j["meanae_kPa"] <= j["maxae_kPa"]
    assert j["prediction_record"] == "training record (in-sample)"
    p = load_params(out / "params.toml")
    assert list(p.pumps.A.flow_coeffs) == pytest.approx(j["flow_coeffs"])
    assert p.pumps.A.P_max == pytest.approx(j["pressure_bounds_Pa"][1])


def test_friction_cli(sims, tmp_path):
    out = tmp_path / "fr"
    _ok(["identify", "friction", str(sims["friction"]), "--out", str(out), "--mass", "1.0"])
    j = json.loads((out / "params.json").read_text())
    assert len(j["static"]) == 3 and len(j["dynamic_pos"]) == 6 and len(j["dynamic_neg"]) == 6
    assert all(np.isfinite([j["static_rmse_N"], j["dynamic_pos_rmse_N"], j["dynamic_neg_rmse_N"]]))
    p = load_params(out / "params.toml")
    assert list(p.friction.dynamic_neg) == pytest.approx(j["dynamic_neg"])
    # the default simulated source is the plant: its RC filters are inverted on request
    out2 = tmp_path / "fr2"
    _ok(["identify", "friction", str(sims["friction"]), "--out", str(out2),
         "--pressure-filter-hz", "5", "--shift", "0"])
    j2 = json.loads((out2 / "params.json").read_text())
    assert j2["dynamic_pos_rmse_N"] < j["dynamic_pos_rmse_N"]


def test_valve_cli(sims, tmp_path):
    out = tmp_path / "valve"
    _ok(["identify", "valve", str(sims["valve"]), "--out", str(out), "--volume", "574e-6"])
    j = json.loads((out / "params.json").read_text())
    for role in ("charge", "exhaust"):
        assert {"c_choked", "c_unchoked", "b", "rmspe_train_kPa", "rmspe_val_kPa"} <= set(j[role])
    p = load_params(out / "params.toml")
    assert p.valves.CV1.c_choked == pytest.approx(j["charge"]["c_choked"])
    assert p.valves.EV1.b == pytest.approx(j["exhaust"]["b"])
    assert p.valves.CV1.power_W == DEFAULT_PARAMS.valves.CV1.power_W


def test_bad_option_exit_2(sims, tmp_path, capsys):
    code = _run(["identify", "arx", str(sims["arx"]), "--out", str(tmp_path / "x"), "--orders", "2,1"])
    assert code == 2
    assert "three integers" in capsys.readouterr().err


def test_pump_cli_validation_record(sims, tmp_path, capsys):
    val = tmp_path / "val.csv"
    _ok(["identify", "simulate", "pump", "--out", str(val), "--seed", "4"])
    out = tmp_path / "pump_val"
    _ok(["identify", "pump", str(sims["pump"]), "--out", str(out), "--validation", str(val)])
    assert "(validation record)" in capsys.readouterr().out
    j = json.loads((out / "params.json").read_text())
    assert j["prediction_record"] == "validation record" and j["meanae_kPa"] < 0.2
