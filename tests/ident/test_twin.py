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
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.config import apply_overrides, load_config_file
from pneumpc.experiments.registry import get_experiment
from pneumpc.ident.twin import fit_twin, noise_floor, read_log, replay
from pneumpc.params import load_params

from ._twin_logs import HIDDEN, KEYS, NOISE_OFF, _check_recovered, _log, dpc_log  # noqa: F401 (fixture)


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
    # what is left is the sensor noise the log shows (its estimate: an upper bound, D-I16)
    for ch in ("pa_Pa", "pb_Pa"):
        r = j["residuals"][ch]
        assert 100.0 <= r["noise"] <= 160.0 and r["rms_over_noise"] < 1.2, (ch, r)
    assert not fit.warnings, fit.warnings


def test_noise_floor_reads_white_noise_under_a_smooth_signal():
    rng = np.random.default_rng(3)
    t = np.arange(2000) * 0.01
    smooth = 2e5 + 5e4 * np.sin(2 * np.pi * 0.5 * t)
    assert noise_floor(smooth + rng.normal(0.0, 100.0, t.size)) == pytest.approx(100.0, rel=0.1)
    assert noise_floor(np.full(50, 1.0e5)) == 0.0                    # noise-free or quantised
    assert np.isnan(noise_floor([1.0, np.nan]))


def test_a_fit_that_leaves_far_more_than_the_noise_is_warned_about(dpc_log):
    """Only the mass fitted on the hidden rig (friction and dead volume left at the defaults):
    the pressures' residual is many times the log's sensor noise, and the fit says so."""
    fit = fit_twin(dpc_log, "DPC", "params.geometry.M")
    r = fit.residuals["pa_Pa"]
    assert r["rms_over_noise"] > 10.0, r
    assert any("times the log's own sensor noise" in w for w in fit.warnings), fit.warnings


def test_noisy_log(tmp_path):
    """Pressure noise 300 Pa (3x the default) and position noise 2 um before the encoder."""
    log = _log("PTest5-Nm5", {"plant.noise_p": 300.0, "plant.noise_y": 2e-6, "seed": 5})
    fit = fit_twin(log, "DPC", KEYS)
    _check_recovered(fit, 0.05)
    for ch in ("pa_Pa", "pb_Pa"):                  # the log's own noise, the fit's residual
        r = fit.residuals[ch]
        assert 300.0 <= r["noise"] <= 400.0 and r["rms_over_noise"] < 1.2, (ch, r)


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


def test_a_log_without_motion_says_the_mass_is_unknown_not_known_exactly():
    """Every valve closed for 1 s at rest: the replay matches the log whatever the mass, so the
    fit cannot tell it (uncertainty inf, not the pseudo-inverse's 0), and a residual of 0 at
    the start and at the end is no reason to warn."""
    import pandas as pd

    n = 100
    p0 = 101325.0
    df = pd.DataFrame({"t_s": np.arange(n) * 0.01, "y_m": np.full(n, 0.05), "pa_Pa": np.full(n, p0),
                       "pb_Pa": np.full(n, p0), "mode": np.ones(n, dtype=int)})
    fit = fit_twin(df, "DPC", "params.geometry.M", latency="config", latency_jitter=False)
    assert fit.cost == 0.0 and fit.std["params.geometry.M"] == np.inf
    assert not fit.warnings, fit.warnings
