"""Open-loop runs, result object and the CLI (``pneumpc openloop``, ``pneumpc calibrate``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcInputError
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.plant import (DPCPlant, PlantOptions, VCPlant, make_plant, parse_schedule,
                           run_open_loop)
from pneumpc.plant.openloop import COLUMNS

DEFAULT_RES = DEFAULT_PARAMS.timing.encoder_resolution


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


# ------------------------------------------------------------------ review B1
@pytest.mark.parametrize("flag,on", [
    (True, True), (False, False), (np.bool_(True), True), (1, True), (0, False),
    (1.0, True), (np.int64(0), False), ("off", False), ("OFF", False), ("on", True),
    (" P ", True), ("0", False), ("1", True), ("no", False), ("yes", True),
])
def test_pump_flag_accepts_bools_zero_one_and_the_on_off_strings(flag, on):
    assert parse_schedule([(1, 0.5, flag)]) == [(1, 0.5, on)]


@pytest.mark.parametrize("flag", [math.nan, 2, -1, 0.5, "maybe", "offf", None, [1]])
def test_pump_flag_rejects_anything_else_naming_the_item(flag):
    with pytest.raises(PneumpcInputError, match=r"schedule item \(1, 0\.5"):
        parse_schedule([(1, 0.5, flag)])


def test_off_string_really_switches_the_vc_pump_off():
    res = run_open_loop(VCPlant(), [(1, 0.3, "off")])
    assert res.energy["pump_A"] == 0.0 and np.all(res.data["pump_on_cmd"][:-1] == 0.0)


@pytest.mark.parametrize("dur", [0.004, 0.005, 0.015, 0.3049, 1e-9])
def test_durations_that_are_not_whole_periods_are_rejected(dur):
    with pytest.raises(PneumpcInputError, match="whole number of control periods"):
        parse_schedule([(2, dur)], Ts=0.01)
    with pytest.raises(PneumpcInputError, match="whole number of control periods"):
        run_open_loop(DPCPlant(), [(1, 0.02), (2, dur)])


def test_whole_period_durations_survive_decimal_round_off():
    # 0.3 / 0.01 = 29.999999999999996 and 0.07 / 0.01 = 7.000000000000001
    assert parse_schedule("M2:0.3,M1:0.07", Ts=0.01) == [(2, 0.3, False), (1, 0.07, False)]
    res = run_open_loop(DPCPlant(), "M2:0.3,M1:0.07,M3:0.01")
    assert len(res.data["t_s"]) == 30 + 7 + 1 + 1
    assert list(res.data["mode_cmd"][:-1]) == [2] * 30 + [1] * 7 + [3]


# ------------------------------------------------------------------ review F2
def test_continued_run_starts_from_the_measured_not_the_true_state():
    # noise on and the pressure filters unsettled: row 0 of a continued run must hold the
    # plant's own reading at that sample (quantised, filtered, noisy), as every later row
    plant = DPCPlant(options=PlantOptions(noise_y=4e-6, noise_p=200.0, noise_n=3.0))
    plant.reset(y=0.0301, pa=250e3, pa_meas=101325.0, seed=5)
    last = None
    for _ in range(7):
        last = plant.step(2)
    truth = plant.true_state()
    res = run_open_loop(plant, "M1:0.05", reset=False)
    d = res.data
    assert d["t_s"][0] == pytest.approx(0.07)
    for col, key in (("y_m", "y"), ("pa_Pa", "pa"), ("pb_Pa", "pb"), ("n_a_rpm", "n_a"),
                     ("n_b_rpm", "n_b")):
        assert d[col][0] == getattr(last, key), col
    assert d["y_m"][0] != truth["y"] and d["pa_Pa"][0] != truth["pa"]
    assert d["y_true_m"][0] == truth["y"] and d["pa_true_Pa"][0] == truth["pa"]
    counts = d["y_m"][0] / DEFAULT_RES
    assert counts == pytest.approx(round(counts), abs=1e-6)  # encoder-quantised
