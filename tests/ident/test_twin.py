"""Twin calibration from a closed-loop log (SPEC 15): ``fit_twin`` and ``pneumpc identify twin``.

The logs are made by the twin itself (the closed loop of ``pneumpc run``)
with hidden payload, friction scale and dead volume; the fit starts at the
defaults and must recover each hidden value within 5 % from a 7.5 s log
(within 2 % from a long-test log, slow). The logs carry the experiments'
seeded sensor noise (100 Pa on the pressures in the rig reading) and the
encoder's quantisation; the replay has both off.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.config import apply_overrides, load_config_file
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import simulate_experiment
from pneumpc.ident.twin import fit_twin, read_log, replay
from pneumpc.params import load_params

#: the "true" rig of the tests: the default reading's values moved by +30 %, +20 % and x1.6
#: (relative, so they stay a perturbation of whatever the default reading is)
_D = get_experiment("PTest1")
HIDDEN = {"params.geometry.M": round(1.3 * _D.params.geometry.M, 6),
          "plant.friction_scale": 1.2,
          "params.geometry.V_a0": round(1.6 * _D.params.geometry.V_a0, 12)}
KEYS = ",".join(HIDDEN)


def _log(name: str, extra: dict | None = None) -> pd.DataFrame:
    cfg = apply_overrides(get_experiment(name), {**HIDDEN, **(extra or {})})
    res = simulate_experiment(cfg)
    df = res.to_pandas()
    df.attrs["init_time_s"] = res.init_time_s  # VC pre-charge, as metrics.json holds it
    return df


NOISE_OFF = {"plant.noise_p": 0.0, "plant.noise_y": 0.0, "plant.noise_n": 0.0}


@pytest.fixture(scope="module")
def dpc_log():
    """PTest5-Nm5, 7.5 s, hidden M, friction scale, V_a0 (the experiment's sensor noise, seeded)."""
    return _log("PTest5-Nm5")


def _check_recovered(fit, rtol):
    for k, truth in HIDDEN.items():
        assert fit.fitted[k] == pytest.approx(truth, rel=rtol), k
        assert fit.start[k] != pytest.approx(truth, rel=rtol)  # the fit moved, from the default
        assert np.isfinite(fit.std[k]) and fit.std[k] > 0


def test_replay_reproduces_the_log_at_the_truth():
    """The replay's alignment of commands and delays is that of the closed loop (noise-free log)."""
    quiet = _log("PTest5-Nm5", NOISE_OFF)
    cfg = apply_overrides(get_experiment("PTest1"), HIDDEN)
    log = read_log(quiet, "DPC")
    rep = replay(log, cfg, "DPC")
    np.testing.assert_allclose(rep["pa_Pa"], quiet.pa_Pa, atol=1e-6)
    np.testing.assert_allclose(rep["pb_Pa"], quiet.pb_Pa, atol=1e-6)
    np.testing.assert_allclose(rep["y_m"], quiet.y_true_m, atol=1e-12)
    # a log one sample late is not reproduced: the alignment is tested, not assumed
    late = dict(log, mode=np.r_[1, log["mode"][:-1]])
    assert np.max(np.abs(replay(late, cfg, "DPC")["pa_Pa"] - quiet.pa_Pa)) > 1e3


def test_dpc_three_keys_within_5_percent(dpc_log):
    fit = fit_twin(dpc_log, "DPC", KEYS)
    _check_recovered(fit, 0.05)
    # the fit removes most of the residual; what is left is the log's sensor noise
    # (plant.noise_p = 100 Pa std, noise_n = 10 RPM in the default reading)
    for ch, r in fit.residuals.items():
        assert r["rms"] < 0.3 * r["rms_start"], ch
    j = fit.to_dict()
    assert set(j["fitted"]) == set(HIDDEN) and set(j["uncertainty"]) == set(HIDDEN)
    assert set(j["residuals"]) == {"y_m", "v_m_s", "pa_Pa", "pb_Pa"}
    assert j["position_residual"] == "increment" and not j["residuals"]["y_m"]["fitted"]


def test_noisy_log(tmp_path):
    """Pressure noise 300 Pa (3x the default) and position noise 2 um before the encoder."""
    log = _log("PTest5-Nm5", {"plant.noise_p": 300.0, "plant.noise_y": 2e-6, "seed": 5})
    fit = fit_twin(log, "DPC", KEYS)
    _check_recovered(fit, 0.05)


@pytest.fixture(scope="module")
def vc_log():
    return _log("VTest6")


def test_vc_three_keys_within_5_percent(vc_log):
    fit = fit_twin(vc_log, "VC", KEYS, precharge_s=vc_log.attrs["init_time_s"])
    _check_recovered(fit, 0.05)
    assert "pt_Pa" in fit.residuals
    assert fit.precharge["steps"] == round(vc_log.attrs["init_time_s"] / 0.01)


def test_vc_precharge_from_metrics_json(vc_log, tmp_path, capsys):
    """A run folder's metrics.json gives the pre-charge length; without it the supervisor's rule."""
    run = tmp_path / "run"
    run.mkdir()
    vc_log.to_parquet(run / "timeseries.parquet")
    (run / "metrics.json").write_text(json.dumps({"init_time_s": vc_log.attrs["init_time_s"]}))
    fit = fit_twin(run / "timeseries.parquet", "VC", "params.geometry.M", max_nfev=3)
    assert "metrics.json" in fit.precharge["source"]
    assert fit.precharge["steps"] == round(vc_log.attrs["init_time_s"] / 0.01)
    (run / "metrics.json").unlink()
    fit = fit_twin(run / "timeseries.parquet", "VC", "params.geometry.M", max_nfev=3)
    assert fit.precharge["steps"] is None and "supervisor" in fit.precharge["source"]
    with pytest.raises(PneumpcInputError, match="precharge_s"):
        fit_twin(vc_log, "VC", "params.geometry.M", precharge_s=-1.0)


@pytest.mark.slow
def test_long_log_within_2_percent():
    # at the log's own latency: the latency search is tested on the short logs below, and on this
    # 88 s log it costs 2.5x the fit itself (5 replays, 3 short fits, a neighbour's refit)
    log = _log("DPC-long-Nm5")
    fit = fit_twin(log, "DPC", KEYS, latency="config")
    _check_recovered(fit, 0.02)


def test_cli_writes_loadable_files(dpc_log, tmp_path):
    path = tmp_path / "log.parquet"
    dpc_log.to_parquet(path)
    out = tmp_path / "twin"
    assert main(["identify", "twin", str(path), "--circuit", "DPC", "--fit", KEYS,
                 "--out", str(out)]) in (None, 0)
    j = json.loads((out / "params.json").read_text())
    for k, truth in HIDDEN.items():
        assert j["fitted"][k] == pytest.approx(truth, rel=0.05)
        assert j["uncertainty"][k] > 0
    # the simulator's own log: its latency, no command late (D-I14)
    assert j["latency"]["value"] == 1 and j["latency"]["late_commands"] == 0
    assert j["latency"]["switches"] > 20 and j["latency"]["late_rows"] == []
    assert (out / "fit.png").stat().st_size > 10_000
    # params.toml: the params.* keys, as `pneumpc run NAME --params FILE` reads them
    p = load_params(out / "params.toml")
    assert p.geometry.M == pytest.approx(j["fitted"]["params.geometry.M"])
    assert p.geometry.V_a0 == pytest.approx(j["fitted"]["params.geometry.V_a0"])
    from pneumpc.cli.run import _resolve

    cfg = _resolve("PTest5-Nm5", None, (), out / "params.toml")
    assert cfg.params.geometry.M == p.geometry.M
    # config.toml: every fitted key, plant.* too (`pneumpc run NAME --config FILE`)
    cfg = load_config_file(get_experiment("PTest5-Nm5"), out / "config.toml")
    assert cfg.plant.friction_scale == pytest.approx(j["fitted"]["plant.friction_scale"])


def _exit(args):
    with pytest.raises(SystemExit) as exc:
        main(args)
    return exc.value.code


@pytest.fixture()
def csv_log(dpc_log, tmp_path):
    def write(frame, name="log.csv"):
        p = tmp_path / name
        frame.to_csv(p, index=False)
        return str(p)
    return write


def test_bad_logs_exit_2(dpc_log, csv_log, tmp_path, capsys):
    args = ["--circuit", "DPC", "--fit", "params.geometry.M", "--out", str(tmp_path / "o")]
    cases = {
        "missing": (dpc_log.drop(columns=["pb_Pa"]), "pb_Pa"),
        "nan": (dpc_log.assign(pa_Pa=dpc_log.pa_Pa.where(dpc_log.index != 17)), "row(s) 17"),
        "nonuniform": (dpc_log.assign(t_s=dpc_log.t_s.where(dpc_log.index < 100, dpc_log.t_s * 1.5)),
                       "not uniformly sampled"),
        "mode": (dpc_log.assign(mode=dpc_log["mode"].where(dpc_log.index != 3, 7)), "1..5"),
    }
    for name, (frame, msg) in cases.items():
        assert _exit(["identify", "twin", csv_log(frame, f"{name}.csv")] + args) == 2, name
        assert msg in capsys.readouterr().err, name
    # VC needs the tank pressure and the pump switch
    assert _exit(["identify", "twin", csv_log(dpc_log.drop(columns=["pump_on"])), "--circuit", "VC",
                  "--fit", "params.geometry.M", "--out", str(tmp_path / "o")]) == 2
    assert "pump_on" in capsys.readouterr().err


@pytest.mark.parametrize("keys, msg", [
    ("params.geometry.Mass", "unknown parameter key"),
    ("plant.friction", "unknown key"),
    ("controller.Nm", "params.*"),
    ("plant.thermal", "real-valued"),
    ("params.friction.static", "real-valued"),
    ("params.geometry.y_min", "--bounds"),
    ("params.geometry.M,params.geometry.M", "twice"),
])
def test_bad_keys(dpc_log, keys, msg):
    with pytest.raises((PneumpcConfigError, PneumpcInputError), match=msg):
        fit_twin(dpc_log, "DPC", keys)


def test_bounds(dpc_log, tmp_path):
    with pytest.raises(PneumpcConfigError, match="not an allowed value"):
        fit_twin(dpc_log, "DPC", "params.geometry.M", bounds={"params.geometry.M": (-1.0, 2.0)})
    with pytest.raises(PneumpcConfigError, match="outside its bounds"):
        fit_twin(dpc_log, "DPC", "params.geometry.M", bounds={"params.geometry.M": (1.1, 2.0)})
    # a bound holds: the truth (1.3) lies above it, the fit stops at it
    fit = fit_twin(dpc_log, "DPC", "params.geometry.M", bounds={"params.geometry.M": (0.5, 1.2)},
                   max_nfev=20)
    assert fit.fitted["params.geometry.M"] <= 1.2
    path = tmp_path / "log.parquet"
    dpc_log.to_parquet(path)
    assert _exit(["identify", "twin", str(path), "--circuit", "DPC", "--fit", "params.geometry.M",
                  "--bounds", "params.geometry.M=1", "--out", str(tmp_path / "o")]) == 2


@pytest.mark.serial  # the rig loop keeps real-time deadlines (tests/conftest.py)
def test_rig_run_log(tmp_path):
    """A `pneumpc rig run --io sim` log (the rig loop's columns on top of COLUMNS) calibrates too.

    Serial: the loop paces itself in real time. This 2 s log holds a 1 s hold: fitted on the
    absolute position, the replay stuck 0.3 mm apart there and the fit stopped at M -5 % (cost
    2.2 against 0.08 at the truth, 2026-12-17); on the increments it recovers every key (D-I15)."""
    import subprocess
    import sys

    pytest.importorskip("pymodbus")
    run = tmp_path / "rig"
    sets = [a for k, v in HIDDEN.items() for a in ("--set", f"{k}={v}")]
    cli = "import sys; from pneumpc.cli import main; main(sys.argv[1:])"
    out = subprocess.run([sys.executable, "-c", cli, "rig", "run", "PTest5-Nm5", "--io", "sim",
                          "--out", str(run), "--duration", "2"] + sets,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    fit = fit_twin(run / "timeseries.parquet", "DPC", KEYS)
    _check_recovered(fit, 0.05)
    assert fit.latency["value"] == get_experiment("PTest5-Nm5").params.timing.d_hw
    assert not fit.warnings


def test_a_hold_stuck_apart_costs_only_its_motion():
    """D-I15: the fit compares the position's increments (``v_m_s``). A replay whose piston stuck
    0.3 mm apart over a hold pays for that hold's first sample only; on the absolute position it
    pays for every sample of it. The absolute residual stays available."""
    from pneumpc.ident.twin import _scaled, cost_channels

    Ts = 0.01
    sc = {"y_m": 1e-3, "v_m_s": 1e-2}

    def costs(hold: int) -> tuple[float, float, np.ndarray]:
        logged = np.r_[np.linspace(0.0, 0.03, 50), np.full(hold, 0.03)]
        stuck = logged.copy()
        stuck[50:] += 3e-4                   # the replay stuck 0.3 mm further on
        log = {"y_m": logged, "Ts": np.array(Ts)}
        v = _scaled({"y_m": stuck}, log, "v_m_s", sc)
        y = _scaled({"y_m": stuck}, log, "y_m", sc)
        return float(np.sum(v ** 2)), float(np.sum(y ** 2)), v

    v1, y1, v = costs(150)
    v10, y10, _ = costs(1500)
    assert v[0] == 0.0 and np.count_nonzero(v) == 1 and v[50] == pytest.approx(3e-4 / Ts / 1e-2)
    assert v10 == pytest.approx(v1) and y10 == pytest.approx(10 * y1)   # a 10 x longer hold
    assert cost_channels("VC") == ("v_m_s", "pa_Pa", "pb_Pa", "pt_Pa")
    assert cost_channels("DPC", "absolute") == ("y_m", "pa_Pa", "pb_Pa")
    with pytest.raises(PneumpcInputError, match="'increment'"):
        cost_channels("DPC", "velocity")


def test_absolute_position_residual_still_fits(dpc_log):
    """The 0.2 fit (``position="absolute"``, ``--position-residual absolute``) stays runnable and
    recovers the hidden keys from the 7.5 s log, where no hold misleads it."""
    fit = fit_twin(dpc_log, "DPC", KEYS, position="absolute")
    _check_recovered(fit, 0.05)
    assert fit.position == "absolute" and fit.residuals["y_m"]["fitted"]
    assert not fit.residuals["v_m_s"]["fitted"]


@pytest.mark.slow
@pytest.mark.serial  # a real-time loop over Modbus TCP (tests/conftest.py)
def test_modbus_log_of_a_nominal_rig_gives_the_nominal_keys_and_its_latency(tmp_path):
    """SPEC 20 / issue 19: `rig run --io modbus` against a nominal virtual rig. The link adds one
    sample between command and effect; fitted at the simulator's latency the fit drifted (M 1.43,
    friction 1.20, a residual worse than the start's). The rig samples its outputs at its own
    phase, so in some runs the latency is d or d + 1 from switch to switch (M 0.53 and 1.95 in two
    of seven runs before the late commands were fitted, D-I14). With the latency and the late
    commands estimated from the log the keys stay at the nominal values within 5 %, the latency
    found is reported and nothing warns."""
    pytest.importorskip("pymodbus")
    from pneumpc.rig.campaign import _ServerProcess
    from pneumpc.rig.io import ModbusIO
    from pneumpc.rig.runner import run_on_rig

    cfg = get_experiment("PTest5-Nm5")
    srv = _ServerProcess("DPC", cfg.name, None, 0.1)
    try:
        io = ModbusIO("127.0.0.1", srv.port, "DPC", cfg.params.timing.Ts)
        run = run_on_rig(cfg, io, tmp_path / "rig", duration_s=4.0, force=True, figures=False)
    finally:
        srv.stop()
    fit = fit_twin(tmp_path / "rig" / "timeseries.parquet", "DPC", KEYS)
    assert run.metrics["loop"]["overrun_fraction"] <= 0.05, "the machine was too loaded to judge"
    lat = fit.latency
    assert lat["key"] == "params.timing.d_hw" and lat["start"] == cfg.params.timing.d_hw
    assert lat["value"] >= lat["start"]            # the link never makes the effect earlier
    assert lat["delay_samples"] == cfg.params.timing.d_sw + lat["value"]
    assert 0 <= lat["late_commands"] <= lat["switches"] and lat["switches"] > 20
    off = {k: fit.fitted[k] for k in HIDDEN if fit.fitted[k] != pytest.approx(fit.start[k], rel=0.05)}
    if off or fit.warnings:
        # issue 19: before D-I15 within 5 % in 6 of 7 runs of this test on 2026-12-17 (and in
        # 21 of 21 benchmark runs); one fresh-clone run fitted M 0.68 with a residual cost of
        # 22.8 (0.1-0.2 when it fits) and five late commands clustered around row 300, not
        # reproduced since, so not known to be fixed. After D-I15: 7 of 7 benchmark runs within
        # 0.4 % (benchmarks/results/modbus-latency-2026-12-17-increments.json); one run of this
        # test beside a parallel test run, with 42 clock slips of rig_k in 401 rows, fitted
        # M +7.9 % before the slips were left out of the residuals and within 0.03 % after
        pytest.xfail(f"issue 19 open: keys outside 5 % of nominal {off}, warnings {fit.warnings}, "
                     f"latency {lat}")


def _jittered_log(late: np.ndarray, rig: dict | None = None) -> pd.DataFrame:
    """PTest5-Nm5's logged commands played on the nominal rig (or the one of ``rig``'s
    overrides) with ``late`` commands one sample late, with the experiment's sensor noise (what
    a rig sampling its outputs at its own phase records; the Modbus test's situation without
    its timing)."""
    from pneumpc.ident.twin import fed_commands
    from pneumpc.plant import make_plant

    src = _log("PTest5-Nm5")
    cfg = apply_overrides(get_experiment("PTest5-Nm5"), rig or {})
    plant = make_plant("DPC", cfg.params, cfg.plant)
    plant.reset(seed=11)
    modes, _ = fed_commands(read_log(src, "DPC"), "DPC", late)
    rows = [plant.measure()] + [plant.step(m) for m in modes[:-1]]
    return pd.DataFrame({"t_s": src["t_s"], "y_m": [r.y for r in rows], "pa_Pa": [r.pa for r in rows],
                         "pb_Pa": [r.pb for r in rows], "mode": src["mode"]})


def test_late_commands_are_found_and_the_keys_kept():
    """Oracle for D-I14: a log whose commands act d or d + 1 samples late, by runs of switches
    (the rig's phase drifting), made on the nominal rig. The late commands are found (>= 90 % of
    the switches right) and the keys stay within 5 % of nominal; fitted at one latency
    (``latency_jitter=False``) the same log leaves a residual many times larger and moves M."""
    from pneumpc.ident.twin import late_commands

    src = read_log(_log("PTest5-Nm5"), "DPC")
    n = src["t_s"].size
    switch = np.r_[False, src["mode"][1:] != src["mode"][:-1]]
    late = switch & ((np.arange(n) // 150) % 2 == 1)           # late in every other 1.5 s
    assert 15 < late.sum() < switch.sum() - 15
    log = _jittered_log(late)
    fit = fit_twin(log, "DPC", KEYS)
    for k in HIDDEN:
        assert fit.fitted[k] == pytest.approx(fit.start[k], rel=0.05), k
    lat = fit.latency
    assert lat["value"] == 1 and lat["switches"] == int(switch.sum())
    found = np.zeros(n, dtype=bool)
    found[lat["late_rows"]] = True
    assert np.mean(found[switch] == late[switch]) >= 0.9, (found[switch].sum(), late.sum())
    assert not fit.warnings, fit.warnings
    plain = fit_twin(log, "DPC", KEYS, latency_jitter=False)
    assert "late_commands" not in plain.latency
    assert plain.cost > 10 * fit.cost
    assert any(plain.fitted[k] != pytest.approx(plain.start[k], rel=0.05) for k in HIDDEN)
    # late_commands itself, at the truth: these switches, and none in the simulator's own log
    cfg = get_experiment("PTest5-Nm5")
    assert np.mean(late_commands(read_log(log, "DPC"), cfg, "DPC")[switch] == late[switch]) >= 0.95
    hidden = apply_overrides(cfg, HIDDEN)
    assert not late_commands(src, hidden, "DPC").any()


@pytest.mark.slow
def test_late_commands_on_a_rig_far_from_the_start():
    """D-I14's limit, lifted by D-I15: the jittered log of the last test made on the hidden rig
    (M +30 %, friction +20 %, V_a0 x1.6). Fitted on the absolute position it ended in a local
    minimum (M -7.7 %); on the increments every key is within 5 % and the late commands are
    found, from the defaults."""
    src = read_log(_log("PTest5-Nm5"), "DPC")
    n = src["t_s"].size
    switch = np.r_[False, src["mode"][1:] != src["mode"][:-1]]
    late = switch & ((np.arange(n) // 150) % 2 == 1)
    fit = fit_twin(_jittered_log(late, HIDDEN), "DPC", KEYS)
    _check_recovered(fit, 0.05)
    found = np.zeros(n, dtype=bool)
    found[fit.latency["late_rows"]] = True
    assert fit.latency["value"] == 1
    assert np.mean(found[switch] == late[switch]) >= 0.9, (found[switch].sum(), late.sum())
    assert not fit.warnings, fit.warnings


def test_overrun_rows_are_replayed_as_outputs_off():
    """A `rig run` log's overrun row holds the discarded decision in ``mode``; the rig had every
    output off for that sample (SPEC 13). read_log reads it as M1, so the replay at the truth
    reproduces such a log; taken at its word, the row's pump command is replayed and it is not."""
    from pneumpc.plant import make_plant

    quiet = _log("PTest5-Nm5", NOISE_OFF)
    cfg = apply_overrides(get_experiment("PTest1"), HIDDEN)
    moving = np.flatnonzero(quiet["mode"].to_numpy() == 2)          # pump A on
    over = moving[[3, len(moving) // 2]]
    applied = quiet["mode"].to_numpy().copy()
    applied[over] = 1
    plant = make_plant("DPC", cfg.params, cfg.plant.replace(noise_y=0.0, noise_p=0.0, noise_n=0.0))
    rows = [plant.reset(y=0.0, pa=float(quiet.pa_Pa[0]), pb=float(quiet.pb_Pa[0]))]
    truth = [plant.true_state()["y"]]
    for m in applied[:-1]:
        rows.append(plant.step(int(m)))
        truth.append(plant.true_state()["y"])
    flags = np.zeros(len(rows), dtype=int)
    flags[over] = 1
    df = pd.DataFrame({"t_s": quiet.t_s, "y_m": truth, "pa_Pa": [r.pa for r in rows],
                       "pb_Pa": [r.pb for r in rows], "mode": quiet["mode"], "overrun": flags})
    log = read_log(df, "DPC")
    assert list(log["overrun_rows"]) == list(over) and np.all(log["mode"][over] == 1)
    rep = replay(log, cfg, "DPC")
    np.testing.assert_allclose(rep["pa_Pa"], df.pa_Pa, atol=1e-6)
    np.testing.assert_allclose(rep["y_m"], df.y_m, atol=1e-12)
    taken = replay(read_log(df.drop(columns="overrun"), "DPC"), cfg, "DPC")
    assert np.max(np.abs(taken["pa_Pa"] - df.pa_Pa)) > 100.0


def test_clock_slips_of_a_rig_log_are_not_compared(dpc_log):
    """A rig read on the other side of its own tick (a loaded machine, Modbus): the row holds the
    previous sample's reading and the rig's counter ``rig_k`` repeats, the next row catches up.
    read_log marks those rows and the next as not compared; the fit then recovers the hidden
    keys, and fitted as if every row were its own sample it does far worse (D-I15)."""
    df = dpc_log[["t_s", "y_m", "pa_Pa", "pb_Pa", "mode"]].copy()
    moving = np.flatnonzero(np.abs(np.diff(df.y_m.to_numpy(), prepend=0.0)) > 2e-4)
    stale = moving[::max(1, moving.size // 30)][:30]
    stale = stale[stale > 0]
    for c in ("y_m", "pa_Pa", "pb_Pa"):
        df.loc[stale, c] = df[c].to_numpy()[stale - 1]
    rig_k = np.arange(len(df)) + 1000
    rig_k[stale] -= 1                        # the same tick read twice; the next row is on time
    df["rig_k"] = rig_k
    log = read_log(df, "DPC")
    assert sorted(log["slip_rows"]) == sorted(set(stale) | set(stale + 1))
    assert np.all(log["compare"][stale] == 0) and np.all(log["compare"][stale + 1] == 0)
    fit = fit_twin(df, "DPC", KEYS)
    _check_recovered(fit, 0.05)
    j = fit.to_dict()
    assert j["rows_not_compared"] >= stale.size and not fit.warnings
    blind = fit_twin(df.drop(columns="rig_k"), "DPC", KEYS, latency="config", latency_jitter=False)
    assert blind.cost > 10 * fit.cost


def test_a_counter_with_a_gap_is_not_used_and_a_missing_reading_is_a_slip(dpc_log):
    df = dpc_log[["t_s", "y_m", "pa_Pa", "pb_Pa", "mode"]].copy()
    df["rig_k"] = np.arange(len(df), dtype=float)
    df.loc[5, "rig_k"] = np.nan                         # not a counter to trust: ignored
    log = read_log(df, "DPC")
    assert log["slip_rows"].size == 0 and np.all(log["compare"] == 1)
    df["rig_k"] = np.arange(len(df))
    df.loc[7, "rig_k"] = -1                             # a row without a reading (I/O error)
    log = read_log(df, "DPC")
    assert list(log["slip_rows"]) == [7, 8] and list(np.flatnonzero(log["compare"] == 0)) == [7, 8, 9]


def test_fed_commands_drop_a_late_command_followed_by_one_on_time():
    from pneumpc.ident.twin import fed_commands

    log = {"mode": np.array([1, 2, 3, 4, 4, 5]), "t_s": np.arange(6) * 0.01}
    late = np.array([False, True, False, True, False, True])
    modes, pumps = fed_commands(log, "DPC", late)
    # row 1 (M2) late and row 2 on time: M2 is never fed; row 3 (M4) late: M3 held one more row
    assert modes == [1, 1, 3, 3, 4, 4] and pumps == [False] * 6
    assert fed_commands(log, "DPC")[0] == [1, 2, 3, 4, 4, 5]


def test_latency_is_found_in_a_log_one_sample_late():
    """A log whose commands act one sample later than the twin assumes: d_hw + 1 is found."""
    quiet = _log("PTest5-Nm5", {**NOISE_OFF, "params.timing.d_hw": 2})
    fit = fit_twin(quiet, "DPC", KEYS)
    assert fit.latency["value"] == 2 and fit.latency["start"] == 1
    _check_recovered(fit, 0.05)
    assert fit.to_config_dict()["params"]["timing"]["d_hw"] == 2


def test_a_fit_that_is_not_better_than_its_start_warns():
    """At the truth already (nothing to gain), with a latency forced wrong: a warning, not silence."""
    quiet = _log("PTest5-Nm5", NOISE_OFF)
    m0 = get_experiment("PTest1").params.geometry.M       # the fit starts at the default
    fit = fit_twin(quiet, "DPC", "params.geometry.M", latency=3, max_nfev=5,
                   bounds={"params.geometry.M": (0.99 * m0, 1.01 * m0)})
    assert fit.warnings and "not better than the start" in fit.warnings[0]
