"""Fault detection and diagnosis (SPEC 20): residual oracles, decision tests, isolation table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.control import layout as L
from pneumpc.diagnosis import (
    CHANNELS, FaultDetector, ResidualGenerator, Thresholds, calibrate, isolate, parse_reactions,
    replay_alarms, replay_residuals,
)
from pneumpc.diagnosis._kernel import model_rates
from pneumpc.errors import PneumpcConfigError
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.signals import Measurement

P = DEFAULT_PARAMS
TS = P.timing.Ts
Y0 = 0.05


def _hold_series(n: int, *, true_mode: int, cmd_mode: int = 1, p0=(3.0e5, 2.5e5), noise=0.0,
                 seed=0, circuit="DPC") -> dict[str, np.ndarray]:
    """A carriage held at Y0 (mid-stroke, by the hand of the test) whose chambers evolve by the
    model's own rates in ``true_mode`` while ``cmd_mode`` is logged as commanded; pressures
    pass the discrete RC filter the residual generator inverts."""
    gen = ResidualGenerator(circuit, P)
    a = gen.lag
    y = Y0
    rng = np.random.default_rng(seed)
    pt, pf = np.array(p0, float), np.array(p0, float)
    rates = np.zeros((5, 2, 3))
    cols = {c: np.empty(n) for c in ("y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm",
                                     "mode", "pump_on", "t_s")}
    for k in range(n):
        pf = a * pf + (1 - a) * pt if k else pf
        cols["pa_Pa"][k], cols["pb_Pa"][k] = pf + noise * rng.standard_normal(2)
        cols["y_m"][k] = y
        cols["pt_Pa"][k] = math.nan
        cols["n_a_rpm"][k] = cols["n_b_rpm"][k] = 0.0
        cols["mode"][k], cols["pump_on"][k], cols["t_s"][k] = cmd_mode, 0, k * TS
        model_rates(pt[0], pt[1], 0.0, y, 0.0, 0.0, 0.0, L.DPC, gen.mp, L.MODE_TABLE, rates)
        pt = pt + TS * rates[true_mode - 1, 0, :2]
    return cols


def test_residuals_vanish_when_the_plant_is_the_model():
    s = _hold_series(60, true_mode=1)
    r = replay_residuals("DPC", s, params=P)
    ia, ib = CHANNELS.index("pa"), CHANNELS.index("pb")
    # chamber pressure rates [Pa/s]: exact up to rounding (the lag inversion is the filter's inverse)
    assert np.nanmax(np.abs(r[5:, ia])) < 1e-3
    assert np.nanmax(np.abs(r[5:, ib])) < 1e-3


def test_an_exhaust_valve_open_while_commanded_closed_shows_its_own_flow():
    """The oracle: EV1 open (M4 in force) while M1 is commanded -> the chamber A residual equals
    the model's M4 rate minus its M1 rate, i.e. exhaust fraction 1; chamber B is untouched."""
    s = _hold_series(8, true_mode=4, cmd_mode=1)
    gen = ResidualGenerator("DPC", P)
    for k in range(8):
        m = Measurement(k * TS, s["y_m"][k], s["pa_Pa"][k], s["pb_Pa"][k], math.nan, 0.0, 0.0)
        r = gen.update(m)
        gen.commanded(1, False)
    assert r[CHANNELS.index("pa")] < -1e4                       # Pa/s: a real loss
    assert gen.exhaust_fraction["pa"] == pytest.approx(1.0, abs=1e-6)
    assert abs(r[CHANNELS.index("pb")]) < 1e-3


def _thresholds(circuit="DPC", seeds=3, n=300):
    runs = [_hold_series(n, true_mode=1, noise=100.0, seed=s) for s in range(seeds)]
    return calibrate(circuit, runs, params=P, source="test"), runs


def test_calibrated_thresholds_raise_no_alarm_on_their_own_runs_and_name_the_design_rate():
    th, runs = _thresholds()
    for s in runs:
        assert replay_alarms("DPC", s, params=P, thresholds=th) == []
    assert th.samples == 900 and th.runs == 3
    # rule of three over 900 samples of 10 ms = 0.0025 h -> 1200 per hour
    assert th.false_alarm_bound_per_hour == pytest.approx(3 / (900 * TS / 3600))
    assert th.flat["pa"] is not None          # noisy pressures: the flat-line test is on
    d = Thresholds.from_dict(th.to_dict())
    assert d == th
    with pytest.raises(PneumpcConfigError, match="unknown keys"):
        Thresholds.from_dict({**th.to_dict(), "bogus": 1})


def test_an_exhaust_valve_stuck_open_is_detected_and_isolated():
    th, _ = _thresholds()
    s = _hold_series(30, true_mode=4, cmd_mode=1, noise=100.0, seed=7)
    al = replay_alarms("DPC", s, params=P, thresholds=th)
    assert al, "no alarm"
    assert (al[0].kind, al[0].target) == ("stuck-open", "EV1")
    assert al[0].t_s <= 0.3


@pytest.mark.parametrize("fault, expect", [("stuck", ("stuck", "pb")), ("dropout", ("dropout", "pb"))])
def test_sensor_faults_are_named(fault, expect):
    th, _ = _thresholds()
    s = _hold_series(100, true_mode=1, noise=100.0, seed=9)
    if fault == "stuck":
        s["pb_Pa"][50:] = s["pb_Pa"][50]
    else:
        s["pb_Pa"][50:] = math.nan
    al = replay_alarms("DPC", s, params=P, thresholds=th)
    assert al and (al[0].kind, al[0].target) == expect
    assert 0.5 <= al[0].t_s <= 0.5 + 0.1


def test_degrade_replaces_the_failed_sensor_by_the_model_estimate():
    th, _ = _thresholds()
    det = FaultDetector("DPC", P, th)
    s = _hold_series(80, true_mode=1, noise=100.0, seed=3)
    for k in range(80):
        pb = s["pb_Pa"][k] if k < 40 else math.nan
        m = Measurement(k * TS, s["y_m"][k], s["pa_Pa"][k], pb, math.nan, 0.0, 0.0)
        det.update(m)
        out = det.substitute(m)
        det.commanded(1, False)
    assert det.alarms[0].action == "degrade" and "pb" in det.degraded
    assert math.isfinite(out.pb) and abs(out.pb - 2.5e5) < 2e3     # the held pressure, estimated


def test_isolation_table():
    assert isolate("pa", -1, "charge", "VC") == ("stuck-closed", "CV1")
    assert isolate("pa", -1, "charge", "DPC", motor_low=True) == ("pump-fail", "A")
    assert isolate("pb", +1, "exhaust", "DPC") == ("stuck-closed", "EV2")
    assert isolate("pa", -1, "hold", "DPC", fraction=0.9) == ("stuck-open", "EV1")
    assert isolate("pb", -1, "hold", "DPC", fraction=0.1) == ("leak", "rod")
    assert isolate("pb", +1, "hold", "VC") == ("stuck-open", "CV2")
    assert isolate("n_b", -1, "-", "DPC") == ("pump-fail", "B")
    assert isolate("pt", -1, "pump", "VC") == ("pump-fail", "A")


def test_reactions_parse_and_reject_bad_actions():
    r = parse_reactions(["stuck-open:EV1=safe", "leak=degrade"])
    assert r["stuck-open:EV1"] == "safe" and r["leak"] == "degrade"
    with pytest.raises(PneumpcConfigError, match="KIND\\[:TARGET\\]=ACTION"):
        parse_reactions(["stuck-open=explode"])
