"""The built-in studies of studies/ (issue 10, docs/studies.md): every file parses and
expands to the runs it documents, every one has its make target, and the figure
script's DPC-versus-VC saving is 1 - E_DPC/E_VC per cycle (hand-made study folder)."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pandas as pd
import pytest

from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.plant.options import ROD_LEAK_CONDUCTANCE, TANK_LEAK_CONDUCTANCE_STUDY
from pneumpc.studies.run import point_configs
from pneumpc.studies.spec import expand, load_study, load_tune

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ROOT / "studies"
RUNS = {"payload": 28, "mismatch-friction": 20, "mismatch-rod-leak": 16, "mismatch-valve": 20,
        "mismatch-pump": 20, "duty-cycle": 20, "duty-cycle-noleak": 10,
        "seeds": 32,
        "duty-cycle-thermal": 20}
TUNES = ("front-dpc-nm3", "front-dpc-nm5", "front-vc-nm3")
SETTINGS = ("PTest5", "VTest6", "PTest5-Nm5", "VTest6-Nm5")


@pytest.mark.parametrize("name", sorted(RUNS))
def test_study_files_parse_and_expand(name):
    spec = load_study(STUDIES / f"{name}.toml")
    assert len(expand(spec)) == RUNS[name]
    if not name.startswith("duty-cycle"):
        assert spec.experiments == SETTINGS  # published and long-horizon, both circuits


def test_payload_is_plant_only_and_spans_half_to_twice_nominal():
    spec = load_study(STUDIES / "payload.toml")
    assert min(spec.grid["plant.mass_scale"]) == 0.5 and max(spec.grid["plant.mass_scale"]) == 2.0
    for _keys, cfg in point_configs(spec):
        assert cfg.params.geometry.M == get_experiment(cfg.name).params.geometry.M  # model: nominal
        assert cfg.model_params == get_experiment(cfg.name).model_params


def test_mismatch_ranges_are_the_documented_ones():
    g = {n: load_study(STUDIES / f"mismatch-{n}.toml").grid for n in ("friction", "rod-leak",
                                                                        "valve", "pump")}
    assert (min(g["friction"]["plant.friction_scale"]), max(g["friction"]["plant.friction_scale"])) == (0.7, 1.5)
    leak = g["rod-leak"]["plant.rod_leak_conductance"]
    assert min(leak) == ROD_LEAK_CONDUCTANCE and max(leak) == pytest.approx(10 * ROD_LEAK_CONDUCTANCE)
    for n, k in (("valve", "plant.valve_conductance_scale"), ("pump", "plant.pump_flow_scale")):
        assert (min(g[n][k]), max(g[n][k])) == (0.8, 1.2)


def test_duty_cycle_study_uses_the_documented_tank_leak_and_gaps():
    spec = load_study(STUDIES / "duty-cycle.toml")
    assert spec.fixed["plant.tank_leak_conductance"] == TANK_LEAK_CONDUCTANCE_STUDY
    assert spec.grid["idle_s"] == (0.0, 10.0, 20.0, 40.0, 60.0)
    durations = {cfg.idle_s: cfg.duration_s for _k, cfg in point_configs(spec)}
    assert durations == {i: 1.5 + 10 * (3.0 + i) for i in spec.grid["idle_s"]}


@pytest.mark.parametrize("name", TUNES)
def test_tune_files_parse(name):
    spec = load_tune(STUDIES / f"{name}.toml")
    assert spec.objectives == ("energy_system_J", "rmse_mm")
    assert spec.constraints == {"msse_mm": 1.0}
    base = get_experiment(spec.experiment)
    for key, (lo, hi) in spec.search.items():  # the published weight lies inside the range
        field = key.split(".", 1)[1]
        assert lo <= getattr(base.controller, field) <= hi
        apply_overrides(base, {key: hi})


def test_every_builtin_study_has_a_make_target():
    mk = (ROOT / "Makefile").read_text()
    for name in list(RUNS) + list(TUNES):
        assert re.search(rf"\bstudy-{re.escape(name)}\b", mk), name
    assert re.search(r"^studies:", mk, re.M)


def _figures():
    spec = importlib.util.spec_from_file_location("study_figures", STUDIES / "figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_duty_cycle_map_is_one_minus_dpc_over_vc_per_cycle(tmp_path, capsys):
    res = tmp_path / "res"
    d = res / "duty-cycle"
    rows = []
    # E_DPC = 10 J per cycle; E_VC = 400 J pre-charge + (20 + idle) J per cycle
    for idle in (0.0, 30.0):
        for exp, per, off in (("DPC-long", 10.0, 0.0), ("VC-long", 20.0 + idle, 400.0)):
            rd = d / "runs" / f"{exp}-{idle:g}"
            rd.mkdir(parents=True)
            e = [off + per * (i + 1) for i in range(3)]
            vc30 = exp == "VC-long" and idle == 30.0  # one 250 J refill; 10 kPa short at the end
            (rd / "metrics.json").write_text(json.dumps({
                "energy_by_cycle_J": e, "replenishments": [{"energy_J": 250.0}] if vc30 else [],
                "tank_pressure_drop_kPa": 10.0 if vc30 else 0.0}))
            rows.append({"experiment": exp, "idle_s": idle, "run_dir": f"runs/{exp}-{idle:g}",
                         "rmse_mm": 1.0, "stalled": False, "status": "complete",
                         "energy_system_J": e[-1], "energy_pump_J": e[-1], "energy_valve_J": 0.0})
    pd.DataFrame(rows).to_parquet(d / "results.parquet")
    out = tmp_path / "fig"
    out.mkdir()
    _figures().duty_cycle(res, out)
    text = capsys.readouterr().out
    # idle 0: 1 - 10/420, 1 - 20/440, 1 - 30/460; idle 30: 1 - 10/450, 1 - 20/500, 1 - 30/550
    assert "| 0 | 97.6 % | 95.5 % | 93.5 % |" in text
    assert "| 30 | 97.8 % | 96.0 % | 94.5 % |" in text
    # the deficit is valued at 250 J / 50 kPa = 5 J/kPa: 550 + 5 * 10 = 600 J, 1 - 30/600 = 95 %
    assert "5.00 J/kPa" in text
    row30 = next(line for line in text.splitlines() if line.startswith("| 30 | 30.0 | 550.0 |"))
    assert "| 600.0 |" in row30 and "| 95.0% |" in row30
    assert (out / "duty-cycle.png").stat().st_size > 1000


@pytest.mark.slow
def test_workers_are_warm_before_the_first_run():
    """engine.warm_workers (used by study run / tune): every worker has imported the run
    code and hashed the source before any task, so no run pays it (docs/studies.md 7)."""
    import sys

    from pneumpc.studies.engine import dask_client, warm_workers

    def state() -> tuple[bool, int]:
        from pneumpc.experiments.fingerprint import source_fingerprint

        return "pneumpc.runs.runner" in sys.modules, source_fingerprint.cache_info().currsize

    cfg = apply_overrides(get_experiment("PTest5"), {"n_patterns": 0})
    with dask_client(workers=2) as client:
        assert warm_workers(client, [cfg, cfg]) > 0.0
        after = client.run(state)
    assert len(after) == 2 and all(v == (True, 1) for v in after.values())
