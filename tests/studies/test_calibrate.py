"""The calibration study of SPEC 16: its score, its file, its motor stage, a run end to end."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from pneumpc.data import short_test, short_tests
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.fidelity import count_cells, published_rows, score_cells
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import simulate_experiment
from pneumpc.studies.calibrate import (
    MOTOR_FIT_TABLE, STALL_LOSS, load_calibration, motor_fit, score_trial,
)


def _as_metrics(row: dict, scale: float = 1.0, start_shift: float = 0.0) -> dict:
    """A metrics.json dict holding the published row's numbers (times ``scale``)."""
    return {
        "rmse_mm": row["rmse_mm"] * scale, "mae_mm": row["mae_mm"] * scale,
        "msse_mm": row["msse_mm"] * scale, "mos_mm": row["mos_mm"] * scale,
        "start_time_s": row["start_s"] + start_shift, "settling_time_s": row["settling_s"],
        "energy_J": {"system": row["system_J"] * scale, "pump": row["pump_J"], "valve": row["valve_J"]},
        "sse_mm": [row[f"sse{j}_mm"] for j in range(1, 6)],
        "os_mm": [row[f"os{j}_mm"] for j in range(1, 6)],
        "sse_flags": [row[f"sse{j}_flag"] for j in range(1, 6)],
        "status": "complete", "stalled": False,
        "init_time_s": 6.43, "init_energy_J": 412.73,
    }


def test_the_rig_itself_scores_every_cell():
    runs = {r["test"]: [_as_metrics(r)] * 3 for r in short_tests()}
    sc = score_trial(runs)
    assert (sc.cells, sc.n_cells, sc.loss, sc.stalled) == (72, 72, 0.0, [])


def test_band_edges_follow_spec_16_3():
    p1, v1 = short_test("PTest1"), short_test("VTest1")
    # DPC: RMSE 1.5x in band, 1.6x out; energy 1.5x in, VC energy +5 % in, +6 % out
    c = {x.cell: x for x in score_cells("PTest1", _as_metrics(p1, 1.49), p1)}
    assert c["rmse"].in_band and c["energy"].in_band and c["mae"].in_band
    c = {x.cell: x for x in score_cells("PTest1", _as_metrics(p1, 1.6), p1)}
    assert not c["rmse"].in_band and c["mae"].in_band   # MAE's band is 0.5-2x
    assert c["rmse"].distance > 0
    c = {x.cell: x for x in score_cells("VTest1", _as_metrics(v1, 1.04), v1)}
    assert c["energy"].in_band
    c = {x.cell: x for x in score_cells("VTest1", _as_metrics(v1, 1.06), v1)}
    assert not c["energy"].in_band
    # start time: +-0.04 s
    assert {x.cell: x for x in score_cells("PTest1", _as_metrics(p1, 1, 0.04), p1)}["start"].in_band
    assert not {x.cell: x for x in score_cells("PTest1", _as_metrics(p1, 1, 0.05), p1)}["start"].in_band


def test_a_stall_disqualifies_and_is_named():
    runs = {r["test"]: [_as_metrics(r)] * 3 for r in short_tests()}
    runs["PTest5"] = [dict(runs["PTest5"][0], stalled=True)] + runs["PTest5"][1:]
    sc = score_trial(runs)
    assert sc.stalled == ["PTest5/0"] and sc.loss == STALL_LOSS and sc.cells == 72


def test_a_precharge_off_the_component_fact_disqualifies():
    runs = {r["test"]: [_as_metrics(r)] * 3 for r in short_tests()}
    runs["VTest2"] = [dict(runs["VTest2"][0], init_time_s=6.43 * 0.94)] + runs["VTest2"][1:]
    sc = score_trial(runs)
    assert sc.stalled == ["VTest2/0: pre-charge"] and sc.loss == STALL_LOSS
    runs["VTest2"][0]["init_time_s"] = 6.43 * 0.96     # inside the 5 % of SPEC 2.6
    assert score_trial(runs).stalled == []


def test_the_score_is_the_median_over_seeds():
    r = short_test("PTest2")
    runs = {"PTest2": [_as_metrics(r, 3.0), _as_metrics(r), _as_metrics(r, 1.1)]}
    sc = score_trial(runs)
    assert sc.cells == sc.n_cells == 6    # medians 1.1x: every cell in band


def test_published_rows_show_every_number_beside_the_twin():
    rows = published_rows({"VTest3": [_as_metrics(short_test("VTest3"))] * 3}, short_tests())
    by = {r.column: r for r in rows}
    assert by["rmse_mm"].rig == 1.82 and by["rmse_mm"].ratio == pytest.approx(1.0)
    assert by["sse1_mm"].rig is None and by["sse1_mm"].rig_flag == "#"
    assert by["sse4_mm"].rig == 0.27 and by["sse4_mm"].twin_flags == ". . ."
    assert count_cells(rows) == (6, 6)


def _write(tmp_path, text):
    p = tmp_path / "cal.toml"
    p.write_text(text)
    return p


def test_calibration_file_errors_name_the_fix(tmp_path):
    with pytest.raises(PneumpcConfigError, match="no published numbers"):
        load_calibration(_write(tmp_path, 'tests = ["DPC-long"]\n[search]\n"plant.mass_scale" = [0.9, 1.1]\n'))
    with pytest.raises(PneumpcConfigError, match="low must be below high"):
        load_calibration(_write(tmp_path, '[search]\n"plant.mass_scale" = [1.1, 0.9]\n'))
    with pytest.raises(PneumpcConfigError, match="plant.bogus"):
        load_calibration(_write(tmp_path, '[search]\n"plant.bogus" = [0.9, 1.1]\n'))
    with pytest.raises(PneumpcConfigError, match="both"):
        load_calibration(_write(tmp_path, '[motor]\n"plant.mass_scale" = [1.0]\n'
                                          '[search]\n"plant.mass_scale" = [0.9, 1.1]\n'))
    with pytest.raises(PneumpcConfigError, match="unknown entr"):
        load_calibration(_write(tmp_path, 'trials = 3\n[search]\n"plant.mass_scale" = [0.9, 1.1]\n'))


def test_the_shipped_calibration_file_loads():
    spec = load_calibration("studies/calibrate.toml")
    assert len(spec.tests) == 12 and len(spec.seeds) >= 3      # SPEC 16.2
    assert spec.kind("controller.friction_rule") == "choice"
    assert spec.kind("plant.valve_extra_delay") == "int"
    # the published weights and horizons are never a lever (SPEC 16.1)
    for key in spec.search:
        assert key.split(".")[-1] not in ("w_bi", "w_i", "w_v", "w_p", "w_cv", "Nm", "Ndelta", "Np")


def test_motor_fit_of_the_printed_arx_on_its_own_plant_is_perfect():
    # oracle: a plant whose motor IS the printed ARX, noise-free, fed from the logged
    # setpoint -> every k-step prediction is exact, FP = 100 % (SPEC 16.5)
    cfg = apply_overrides(get_experiment("PTest3"), {"variant": "rig-0.2",
                                                     "plant.pump_command_path": "direct"})
    df = simulate_experiment(cfg).to_pandas()
    fit = motor_fit(df, cfg.params)
    for pump in ("A", "B"):
        assert all(v == pytest.approx(100.0, abs=1e-6) for v in fit[pump]), fit
    # a faster plant motor than the ARX lowers the long-range fit first (SPEC 16.5)
    fast = apply_overrides(cfg, {"plant.motor_time_scale": 2.0})
    f2 = motor_fit(simulate_experiment(fast).to_pandas(), fast.params)
    assert f2["A"][2] < f2["A"][1] < f2["A"][0] < 100.0
    assert set(MOTOR_FIT_TABLE) == {(p, t) for p in "AB" for t in ("PTest3", "PTest5", "PTest6")}


@pytest.mark.slow
def test_calibrate_end_to_end_resumes(tmp_path):
    from click.testing import CliRunner

    from pneumpc.cli import cli

    f = _write(tmp_path, 'tests = ["PTest1"]\nseeds = [0]\n'
                         '[motor]\n"plant.motor_time_scale" = [1.0]\n'
                         '[search]\n"plant.static_friction_scale" = [0.8, 1.2]\n'
                         '[[start]]\n"plant.static_friction_scale" = 1.0\n')
    out = tmp_path / "out"
    args = ["study", "calibrate", str(f), "--out", str(out), "--trials", "2", "--workers", "1",
            "--from-variant", "rig-0.2"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    info = json.loads((out / "study.json").read_text())
    assert info["trials"] == 2 and info["motor"] == {"plant.motor_time_scale": 1.0}
    trials = pd.read_parquet(out / "trials.parquet")
    assert list(trials["state"]) == ["COMPLETE", "COMPLETE"]
    # trial 0 is the baseline reading (rig-0.2's static friction scale: 1.0)
    assert trials.loc[0, "plant.static_friction_scale"] == 1.0
    abl = pd.read_csv(out / "ablation.csv")
    assert abl.loc[0, "lever"] == "(best)"
    assert "static_friction_scale" in (out / "best.toml").read_text()
    n_runs = len(list((out / "runs").iterdir()))
    # a rerun with the same total resumes: no new trial, no new run
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert len(pd.read_parquet(out / "trials.parquet")) == 2
    assert len(list((out / "runs").iterdir())) == n_runs
