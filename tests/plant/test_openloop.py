"""Open-loop runs, result object and the CLI (``pneumpc openloop``, ``pneumpc calibrate``)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcInputError
from pneumpc.plant import DPCPlant, VCPlant, make_plant, parse_schedule, run_open_loop
from pneumpc.plant.openloop import COLUMNS


def _cli(args):
    """Run the CLI; return its exit code (0 when main returns normally)."""
    try:
        main(args)
    except SystemExit as exc:
        return exc.code or 0
    return 0


def test_parse_schedule_forms():
    assert parse_schedule("M2:0.3, M1:1.0") == [(2, 0.3, False), (1, 1.0, False)]
    assert parse_schedule("M1:6.5:P,3:0.1") == [(1, 6.5, True), (3, 0.1, False)]
    assert parse_schedule([(2, 0.3), ("M1", 1, True)]) == [(2, 0.3, False), (1, 1.0, True)]


@pytest.mark.parametrize("bad", ["M6:1", "M2", "M2:x", "M2:-1", "", "M1:1:maybe", [(2,)]])
def test_parse_schedule_rejects_bad_items(bad):
    with pytest.raises(PneumpcInputError):
        parse_schedule(bad)


def test_run_open_loop_result(tmp_path):
    res = run_open_loop(DPCPlant(), "M2:0.3,M1:0.2")
    df = res.to_pandas()
    assert list(df.columns) == list(COLUMNS)
    assert len(df) == 51 and df["t_s"].iloc[-1] == pytest.approx(0.5)
    assert df["y_m"].iloc[-1] > 0.02
    assert res.energy["system"] == pytest.approx(df["E_system_J"].iloc[-1])
    assert np.all(np.diff(df["E_system_J"]) >= 0)
    assert df["mode_cmd"].iloc[0] == 2 and df["mode_applied"].iloc[1] == 1
    assert df["mode_applied"].iloc[3] == 2  # the delay of 2 samples
    fig = res.plot()
    assert len(fig.axes) == 3
    paths = res.write(tmp_path, csv=True)
    assert {p.name for p in paths} == {"timeseries.parquet", "timeseries.csv", "energy.json"}
    back = pd.read_parquet(tmp_path / "timeseries.parquet")
    assert back.shape == df.shape
    info = json.loads((tmp_path / "energy.json").read_text())
    assert info["circuit"] == "DPC" and info["energy_J"]["system"] == res.energy["system"]


def test_vc_open_loop_with_pump_switch():
    res = run_open_loop(VCPlant(), [(1, 1.0, True), (2, 0.2)])
    df = res.to_pandas()
    assert df["pt_Pa"].iloc[-1] > 110e3
    assert df["E_pump_B_J"].iloc[-1] == 0.0
    assert (df["mdot_CV1_kg_s"] > 0).any()


def test_make_plant():
    assert isinstance(make_plant("vc"), VCPlant)
    with pytest.raises(ValueError):
        make_plant("XYZ")


def test_cli_openloop_writes_files(tmp_path, capsys):
    out = tmp_path / "ol"
    code = _cli(["openloop", "--circuit", "DPC", "--schedule", "M2:0.2,M1:0.1", "--out",
                 str(out), "--csv", "--set", "geometry.M=2.0", "--no-plot"])
    assert code == 0
    assert (out / "timeseries.parquet").exists() and (out / "timeseries.csv").exists()
    printed = json.loads(capsys.readouterr().out)
    assert printed["energy_J"]["system"] > 0


def test_cli_openloop_bad_input_exits_2(tmp_path, capsys):
    assert _cli(["openloop", "--circuit", "DPC", "--schedule", "M9:1", "--out",
                 str(tmp_path)]) == 2
    assert "M9" in capsys.readouterr().err
    assert _cli(["openloop", "--circuit", "VC", "--schedule", "M1:1", "--out", str(tmp_path),
                 "--set", "geometry.nope=1"]) == 2
    assert "nope" in capsys.readouterr().err


def test_cli_calibrate_prints_json(capsys):
    assert _cli(["calibrate", "--no-search"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["current"]["residual_time"]) < 0.05
