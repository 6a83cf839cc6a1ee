"""Bad identification input -> a clear PneumpcInputError (API) / exit code 2 (CLI), no traceback."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcInputError
from pneumpc.ident import fit_arx, fit_friction, fit_pump, fit_valve_pair
from pneumpc.ident import experiments as ex


@pytest.fixture(scope="module")
def pump_frame():
    return ex.simulate_pump_prbs("A", seed=5, duration_s=30.0).frame


def test_missing_and_misnamed_columns(pump_frame):
    bad = pump_frame.rename(columns={"p_tank_Pa": "p_tank_kPa"}).drop(columns=["power_W"])
    with pytest.raises(PneumpcInputError) as exc:
        fit_pump(bad)
    msg = str(exc.value)
    assert "time_s, speed_rpm, p_tank_Pa, power_W" in msg  # what was expected
    assert "'p_tank_kPa'" in msg and "rename" in msg        # the near miss
    assert "'power_W'" in msg


def test_non_increasing_time(pump_frame):
    bad = pump_frame.copy()
    bad.loc[10, "time_s"] = bad.loc[8, "time_s"]
    with pytest.raises(PneumpcInputError, match="strictly increasing; at data row 10"):
        fit_pump(bad)


def test_non_uniform_time(pump_frame):
    bad = pump_frame.copy()
    bad.loc[100:, "time_s"] += 0.004
    with pytest.raises(PneumpcInputError, match="not uniformly sampled.*row 100"):
        fit_pump(bad)


def test_nan_says_where(pump_frame):
    bad = pump_frame.copy()
    bad.loc[17, "speed_rpm"] = np.nan
    bad.loc[23, "speed_rpm"] = np.nan
    with pytest.raises(PneumpcInputError, match=r"'speed_rpm' has 2 .* row\(s\) 17, 23"):
        fit_pump(bad)


def test_not_a_file(tmp_path):
    with pytest.raises(PneumpcInputError, match="does not exist"):
        fit_arx(tmp_path / "nope.csv")
    (tmp_path / "x.xlsx").write_text("a")
    with pytest.raises(PneumpcInputError, match="use .csv or .parquet"):
        fit_arx(tmp_path / "x.xlsx")


def test_valve_flags_must_be_binary():
    d = ex.simulate_valve_test(charge_s=1.0, exhaust_s=1.0, seed=1).frame
    d.loc[5, "charge"] = 2
    with pytest.raises(PneumpcInputError, match="'charge' must hold 0 .* or 1"):
        fit_valve_pair(d)


def test_valve_never_leaves_choked_regime():
    """Short charges from a high supply: p_receiver/p_supply stays below 0.2."""
    d = ex.simulate_valve_test(inlet_pressures=(900e3, 900e3, 900e3), charge_s=0.1, seed=2).frame
    with pytest.raises(PneumpcInputError, match="never leave the choked regime.*C_unchoked cannot be identified"):
        fit_valve_pair(d)


def test_valve_choked_only_data_is_not_given_a_number():
    """Charges that end at r ~ 0.35: every b above 0.35 explains the data; say so."""
    d = ex.simulate_valve_test(inlet_pressures=(600e3, 600e3, 600e3), charge_s=0.3, seed=3).frame
    with pytest.raises(PneumpcInputError, match="C_unchoked cannot be identified"):
        fit_valve_pair(d)


def test_valve_cycles_out_of_range():
    d = ex.simulate_valve_test(inlet_pressures=(600e3, 400e3), charge_s=2.0, exhaust_s=2.0, seed=4).frame
    with pytest.raises(PneumpcInputError, match="cycle 3 was requested but the data has 2 charge phase"):
        fit_valve_pair(d)


def test_friction_without_motion():
    n = 1000
    d = {"time_s": np.arange(n) * 0.01, "y_m": np.full(n, 0.05), "pa_Pa": np.full(n, 2e5),
         "pb_Pa": np.full(n, 2e5)}
    with pytest.raises(PneumpcInputError, match="moves over only"):
        fit_friction(d)


def test_gauge_pressure_rejected(pump_frame):
    bad = pump_frame.copy()
    bad["p_tank_Pa"] -= 101325.0 + 1.0
    with pytest.raises(PneumpcInputError, match="absolute"):
        fit_pump(bad)


@pytest.mark.parametrize("kind,columns", [
    ("valve", "time_s, p_supply_Pa, p_receiver_Pa, charge, exhaust"),
    ("arx", "time_s, setpoint_rpm, speed_rpm"),
    ("pump", "time_s, speed_rpm, p_tank_Pa, power_W"),
    ("friction", "time_s, y_m, pa_Pa, pb_Pa"),
])
def test_cli_exit_2_without_traceback(tmp_path, capsys, kind, columns):
    path = tmp_path / "bad.csv"
    pd.DataFrame({"t": [0.0, 0.01], "x": [1.0, 2.0]}).to_csv(path, index=False)
    with pytest.raises(SystemExit) as exc:
        main(["identify", kind, str(path), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and columns in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_cli_nan_exit_2(tmp_path, capsys, pump_frame):
    bad = pump_frame.copy()
    bad.loc[3, "power_W"] = np.nan
    path = tmp_path / "bad.parquet"
    bad.to_parquet(path)
    with pytest.raises(SystemExit) as exc:
        main(["identify", "pump", str(path), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "row(s) 3" in capsys.readouterr().err


@pytest.mark.parametrize("kappa", [0.0, -1.0, 0.99, 1.5, float("nan"), float("inf"), "x"])
def test_pump_kappa_checked(pump_frame, kappa):
    """kappa = 0 used to crash with a raw ValueError, kappa = -1 to return a zero-flow 'fit'."""
    with pytest.raises(PneumpcInputError, match=r"kappa .* \[1, K = 1.4\]"):
        fit_pump(pump_frame, kappa=kappa)


@pytest.mark.parametrize("kappa", [1.0, 1.4])
def test_pump_kappa_range_ends_accepted(pump_frame, kappa):
    assert np.isfinite(fit_pump(pump_frame, kappa=kappa).meanae_kPa)


@pytest.mark.parametrize("volume", [0.0, -2e-3, float("inf"), float("nan")])
def test_pump_volume_checked(pump_frame, volume):
    with pytest.raises(PneumpcInputError, match="tank volume must be a finite number > 0"):
        fit_pump(pump_frame, tank_volume=volume)


@pytest.fixture(scope="module")
def valve_frame():
    return ex.simulate_valve_test(seed=11).frame


@pytest.mark.parametrize("kappa", [0.0, -1.0, 1.5, float("nan")])
def test_valve_kappa_checked(valve_frame, kappa):
    """fit_valve_pair(kappa=0) used to say the data 'never reach the choked regime'."""
    with pytest.raises(PneumpcInputError, match=r"kappa .* \[1, K = 1.4\]"):
        fit_valve_pair(valve_frame, kappa=kappa)


@pytest.mark.parametrize("volume", [0.0, float("inf"), float("nan")])
def test_valve_volume_checked(valve_frame, volume):
    with pytest.raises(PneumpcInputError, match="receiver volume must be a finite number > 0"):
        fit_valve_pair(valve_frame, volume=volume)


@pytest.mark.parametrize("kw,match", [
    ({"charge_name": "EV1"}, "charge_name must name a charge valve, one of CV1, CV2; got 'EV1'"),
    ({"charge_name": "CV3"}, "charge_name"),
    ({"exhaust_name": "CV2"}, "exhaust_name must name an exhaust valve, one of EV1, EV2; got 'CV2'"),
    ({"exhaust_name": None}, "exhaust_name"),
])
def test_valve_names_checked(valve_frame, kw, match):
    with pytest.raises(PneumpcInputError, match=match):
        fit_valve_pair(valve_frame, **kw)


def test_valve_uses_the_checked_sample_period(valve_frame):
    """fit_valve and predict_receiver use the median period, not t[1] - t[0].

    The first step is made 0.9 % long (within the 1 % uniformity tolerance):
    the results must not change at all.
    """
    from pneumpc.ident.valve import fit_valve, predict_receiver

    f = valve_frame
    t = f.time_s.to_numpy().copy()
    t_bad = t.copy()
    t_bad[0] -= 0.009 * (t[1] - t[0])
    args = (f.p_supply_Pa.to_numpy(), f.p_receiver_Pa.to_numpy(), f.charge.to_numpy(), "charge")
    grid = np.array([0.49, 0.50, 0.51])  # a short b grid keeps this fast
    good, pred_good = fit_valve(t, *args, volume=574e-6, b_grid=grid)
    bad, pred_bad = fit_valve(t_bad, *args, volume=574e-6, b_grid=grid)
    assert bad.params == good.params
    np.testing.assert_array_equal(pred_bad, pred_good)
    np.testing.assert_array_equal(predict_receiver(t_bad, *args[:3], good.params, "charge", volume=574e-6),
                                  predict_receiver(t, *args[:3], good.params, "charge", volume=574e-6))


@pytest.mark.parametrize("args,match", [
    (["identify", "pump", "{pump}", "--kappa", "0"], "kappa"),
    (["identify", "pump", "{pump}", "--kappa", "-1"], "kappa"),
    (["identify", "pump", "{pump}", "--tank-volume", "inf"], "tank volume"),
    (["identify", "valve", "{valve}", "--volume", "inf"], "receiver volume"),
])
def test_cli_bad_kappa_and_volume_exit_2(tmp_path, capsys, pump_frame, valve_frame, args, match):
    """--kappa 0 used to end with a raw ValueError (exit code 1)."""
    paths = {"pump": tmp_path / "pump.csv", "valve": tmp_path / "valve.csv"}
    pump_frame.to_csv(paths["pump"], index=False)
    valve_frame.to_csv(paths["valve"], index=False)
    argv = [a.format(**paths) for a in args] + ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and match in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_unstable_arx_fit_is_reported_not_returned():
    # a divergent record: n[k] = 1.05 n[k-1] + 0.01 u[k-1] fits a pole at 1.05 exactly
    import numpy as np

    from pneumpc.ident.arx import UnstableARXError, fit_arx_orders

    rng = np.random.default_rng(0)
    u = rng.choice([0.0, 4300.0], size=200)
    y = np.zeros(200)
    for k in range(1, 200):
        y[k] = 1.05 * y[k - 1] + 0.01 * u[k - 1]
    with pytest.raises(UnstableARXError, match="unstable"):
        fit_arx_orders(y, u, 1, 1, 1)
