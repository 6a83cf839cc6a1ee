"""The isolation rules of D-DG6..D-DG8 (SPEC 20): each fault injected into a short synthetic run
names its target, and the fault-free run of the same shape stays quiet.

The runs are built from the model's own rates (``model_rates``, the residual generator's
kernel) at a *true* state that the test controls, while the readings -- passed through the
5 Hz RC filter the generator inverts, with 100 Pa of noise -- and the logged command may
disagree with it the way the fault makes them disagree. Thresholds: calibrated on fault-free
runs of the same shape (``calibrate``), never on a faulty one.
"""

from __future__ import annotations

import math

import numpy as np

from pneumpc.control import layout as L
from pneumpc.diagnosis import ResidualGenerator, calibrate, replay_alarms
from pneumpc.diagnosis._kernel import model_rates
from pneumpc.params import DEFAULT_PARAMS

P = DEFAULT_PARAMS
TS = P.timing.Ts
Y0 = 0.05


def _series(circuit: str, n: int, *, cmd_mode: int, flow, v: float = 0.0,
            freeze_y_at: int | None = None, p0=(2.0e5, 2.0e5, 6.0e5), noise: float = 100.0,
            seed: int = 0, pump: int = 0):
    """``n`` samples whose chamber (and tank) pressures follow ``flow(rates)`` -> dp/dt [Pa/s]
    (3,), ``rates`` the model's ``[mode, pump switch, chamber]`` array at the true state;
    ``cmd_mode`` is logged as the command. The carriage starts at Y0 and the hand of the test
    moves it at ``v`` [m/s] (0: it rests). ``freeze_y_at``: the position reading holds its
    value from that sample on."""
    code = L.VC if circuit == "VC" else L.DPC
    gen = ResidualGenerator(circuit, P)
    a = gen.lag
    rng = np.random.default_rng(seed)
    ptrue = np.array(p0, float)
    pf = ptrue.copy()
    rates = np.zeros((5, 2, 3))
    cols = {c: np.empty(n) for c in ("y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm",
                                     "mode", "pump_on", "t_s")}
    for k in range(n):
        y = Y0 + v * k * TS
        pf = a * pf + (1 - a) * ptrue if k else pf
        meas = pf + noise * rng.standard_normal(3)
        cols["pa_Pa"][k], cols["pb_Pa"][k] = meas[0], meas[1]
        cols["pt_Pa"][k] = meas[2] if circuit == "VC" else math.nan
        cols["y_m"][k] = y if freeze_y_at is None or k < freeze_y_at else cols["y_m"][freeze_y_at - 1]
        cols["n_a_rpm"][k] = cols["n_b_rpm"][k] = 0.0
        cols["mode"][k], cols["pump_on"][k], cols["t_s"][k] = cmd_mode, pump, k * TS
        model_rates(ptrue[0], ptrue[1], ptrue[2], y, v, 0.0, 0.0, code, gen.mp, L.MODE_TABLE, rates)
        dp = np.asarray(flow(rates), float)
        ptrue = ptrue + TS * dp
        if circuit != "VC":
            ptrue[2] = p0[2]
    return cols


def _as_commanded(mode: int, s: int = 0):
    return lambda r: r[mode - 1, s, :]


def _thresholds(circuit: str, runs):
    return calibrate(circuit, runs, params=P, source="test")


def _first(circuit, s, th):
    al = replay_alarms(circuit, s, params=P, thresholds=th)
    return al, (None if not al else (al[0].kind, al[0].target))


# --------------------------------------------------------------- D-DG6: valve hypotheses
def _vc_charge_runs():
    # VC: chamber A charged from the tank (M2), chamber B held; fault-free = as commanded
    return [_series("VC", 200, cmd_mode=2, flow=_as_commanded(2), seed=s) for s in range(3)]


def test_charge_valve_stuck_closed_while_charging_is_named_cv1():
    th = _thresholds("VC", _vc_charge_runs())
    s = _series("VC", 60, cmd_mode=2, flow=_as_commanded(1), seed=11)       # CV1 never opens
    al, first = _first("VC", s, th)
    assert first == ("stuck-closed", "CV1"), al
    assert al[0].t_s <= 0.3


def test_exhaust_valve_stuck_open_while_charging_is_named_ev1_not_cv1():
    """The chamber loses more than its whole charge flow: both valves open (charge + exhaust -
    hold), the hypothesis that fits better than 'charge valve closed'."""
    th = _thresholds("VC", _vc_charge_runs())
    both = lambda r: r[1, 0, :] + r[3, 0, :] - r[0, 0, :]               # noqa: E731
    s = _series("VC", 60, cmd_mode=2, flow=both, seed=12)
    al, first = _first("VC", s, th)
    assert first == ("stuck-open", "EV1"), al
    assert al[0].t_s <= 0.3


def test_charge_valve_stuck_open_while_exhausting_is_named_cv1_not_ev1():
    runs = [_series("VC", 200, cmd_mode=4, flow=_as_commanded(4), p0=(3e5, 2.5e5, 6e5), seed=s)
            for s in range(3)]
    th = _thresholds("VC", runs)
    closed = _series("VC", 60, cmd_mode=4, flow=_as_commanded(1), p0=(3e5, 2.5e5, 6e5), seed=13)
    both = lambda r: r[1, 0, :] + r[3, 0, :] - r[0, 0, :]               # noqa: E731
    opened = _series("VC", 60, cmd_mode=4, flow=both, p0=(3e5, 2.5e5, 6e5), seed=14)
    assert _first("VC", closed, th)[1] == ("stuck-closed", "EV1")
    assert _first("VC", opened, th)[1] == ("stuck-open", "CV1")


def test_valve_hypotheses_stay_quiet_without_a_fault():
    th = _thresholds("VC", _vc_charge_runs())
    for seed in (21, 22):
        s = _series("VC", 300, cmd_mode=2, flow=_as_commanded(2), seed=seed)
        assert _first("VC", s, th)[0] == []


# --------------------------------------------------------------- D-DG7: frozen position
# 50 mm/s for 0.7 s from 50 mm: the chambers hold, one expands while the other is compressed
MOVE = dict(cmd_mode=1, flow=_as_commanded(1), v=0.05, p0=(2.0e5, 2.0e5, 0.0))


def test_a_frozen_position_reading_of_a_moving_carriage_is_named_stuck_y():
    """The reading froze at sample 20 while the carriage kept moving: the pressure residuals of
    both chambers grow with opposite signs while the reading does not change."""
    th = _thresholds("DPC", [_series("DPC", 70, **MOVE, seed=s) for s in range(3)])
    s = _series("DPC", 70, **MOVE, freeze_y_at=20, seed=31)
    assert np.ptp(s["y_m"][20:]) == 0.0
    al, first = _first("DPC", s, th)
    assert first == ("stuck", "y"), al
    assert 0.2 <= al[0].t_s <= 0.2 + 0.3


def test_the_moving_carriage_with_a_healthy_reading_raises_nothing():
    th = _thresholds("DPC", [_series("DPC", 70, **MOVE, seed=s) for s in range(3)])
    for seed in (32, 33):
        s = _series("DPC", 70, **MOVE, seed=seed)
        assert np.ptp(s["y_m"]) > 1e-3                     # it did move
        assert _first("DPC", s, th)[0] == []


def test_a_valve_fault_at_rest_is_not_taken_for_a_frozen_position():
    """At rest the reading does not change either, but only one chamber's residual grows:
    an exhaust valve stuck open stays stuck-open:EV1."""
    runs = [_series("DPC", 200, cmd_mode=1, flow=_as_commanded(1), p0=(3e5, 2.5e5, 0), seed=s)
            for s in range(3)]
    th = _thresholds("DPC", runs)
    s = _series("DPC", 60, cmd_mode=1, flow=_as_commanded(4), p0=(3e5, 2.5e5, 0), seed=33)
    assert _first("DPC", s, th)[1] == ("stuck-open", "EV1")


# --------------------------------------------------------------- D-DG8: clock gaps
def test_a_reading_read_twice_is_not_judged():
    """A Modbus loop that reads the same twin sample twice (the twin's clock t repeats, then
    jumps 2 Ts) must not take the rate over the wrong span for a fault."""
    kw = dict(cmd_mode=4, flow=_as_commanded(4), p0=(3e5, 2.5e5, 0))
    th = _thresholds("DPC", [_series("DPC", 200, **kw, seed=s) for s in range(3)])
    s = _series("DPC", 200, **kw, seed=41)
    assert _first("DPC", s, th)[0] == []
    # rows 15..17 are the reading of sample 14 (the loop read faster than the twin stepped)
    dup = {k: v.copy() for k, v in s.items()}
    for c in ("y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm", "t_s"):
        dup[c][15:18] = dup[c][14]
    naive = replay_alarms("DPC", dup, params=P, thresholds=th)
    assert naive, "the repeated reading should look like a fault when its clock is ignored"
    assert replay_alarms("DPC", dup, params=P, thresholds=th, clock=True) == []


def test_isolation_table_rows_of_the_new_rules():
    from pneumpc.diagnosis import isolate
    # D-DG6: the valve commanded closed is open, not the one commanded open closed
    assert isolate("pa", -1, "charge", "VC", other_valve=True) == ("stuck-open", "EV1")
    assert isolate("pb", +1, "exhaust", "DPC", other_valve=True) == ("stuck-open", "CV2")
    assert isolate("pb", +1, "exhaust", "DPC") == ("stuck-closed", "EV2")
    # the DPC pump rule comes first
    assert isolate("pa", -1, "charge", "DPC", motor_low=True, other_valve=True) == ("pump-fail", "A")
    # D-DG7
    assert isolate("pa", -1, "charge", "DPC", position_frozen=True) == ("stuck", "y")
    assert isolate("n_a", -1, "-", "DPC", position_frozen=True) == ("pump-fail", "A")


# --------------------------------------------------------------- D-DG9: the detector's delay
def test_the_recorded_modbus_baseline_raises_no_alarm_at_the_calibrated_delay():
    """A fault-free `rig faults` baseline recorded over Modbus TCP (tests/rig/test_campaign.py,
    2026-12-17, PTest5-Nm5, 2.5 s; the twin's counter advanced by one at every sample). With
    the controller's prediction delay (DVMPC `delay = 1`, what the rig loop used to give the
    detector) it raised stuck-closed:EV2 at 1.92 s; with the rig's actuation delay
    (timing.delay = 2, what the thresholds were calibrated with) it raises nothing."""
    import csv
    from pathlib import Path

    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE

    rows = list(csv.DictReader((Path(__file__).parent / "data" / "modbus_baseline_DPC.csv").open()))
    s = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}
    assert set(np.diff(s["rig_k"])) == {1.0}
    cfg = get_experiment(REFERENCE["DPC"])
    assert cfg.params.timing.delay == 2
    assert replay_alarms("DPC", s, params=cfg.params, clock=True) == []
    old = replay_alarms("DPC", s, params=cfg.params, d=1)
    assert old and old[0].t_s == 1.92 and old[0].residual == "pb"


def test_the_rig_loop_gives_the_detector_the_rigs_actuation_delay(tmp_path):
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.io import SimIO
    from pneumpc.rig.runner import RigLoop

    cfg = get_experiment("PTest5-Nm5")
    io = SimIO("DPC", cfg.params, cfg.plant, seed=cfg.seed)
    rl = RigLoop(cfg, io, tmp_path / "a", duration_s=0.05, realtime=False, figures=False)
    assert rl.controller.d != cfg.params.timing.delay          # the case the rule is about
    assert rl.diagnosis.gen.d == cfg.params.timing.delay


def test_a_valve_alarm_waits_until_its_two_hypotheses_separate(monkeypatch):
    """D-DG11, on the rig log of the CI run of 2026-12-17 that failed: EV1 stuck open from 1.0 s
    while an overrun had left both chambers vented, so it showed only when pump A charged at
    1.57 s. At the CUSUM's crossing (1.67 s) "both valves open" fitted 60 times better than
    "both closed" but led by less than h (3.0 against 4.7), and D-DG6's rule named
    stuck-closed:CV1; waiting two more samples names stuck-open:EV1, on both backends."""
    import csv
    from pathlib import Path

    import pneumpc.diagnosis.detector as D
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE

    f = Path(__file__).parent / "data" / "modbus_stuck_open_EV1_vented_DPC.csv"
    rows = list(csv.DictReader(f.open()))
    s = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}
    ts = (s["rig_k"] - s["rig_k"][0]) * TS           # the rig's clock (the log has clock slips)
    params = get_experiment(REFERENCE["DPC"]).params

    def first(backend: str):
        al = replay_alarms("DPC", s, params=params, t_s=ts, clock=True, backend=backend)
        return [(round(a.t_s, 6), a.kind, a.target) for a in al]

    new = [first(bk) for bk in ("numba", "python")]
    assert new[0] == new[1]
    assert new[0][0] == (1.69, "stuck-open", "EV1"), new[0]
    monkeypatch.setattr(D, "ISOLATION_WAIT", 0)       # D-DG6 alone: decided at the crossing
    old = [first(bk) for bk in ("numba", "python")]
    assert old[0] == old[1]
    assert old[0][:2] == [(1.67, "stuck-closed", "CV1"), (1.7, "stuck-open", "EV1")], old[0]


def test_an_alarm_still_waiting_when_the_run_ends_is_raised_not_lost():
    """D-DG11: the log above cut one sample after the crossing at 1.67 s, when the two valve
    hypotheses have not yet separated: the replay's end (``finish``) raises the waiting alarm
    with D-DG6's rule, at the last sample, on both backends; without ``finish`` it waits."""
    import csv
    from pathlib import Path

    from pneumpc.diagnosis import FaultDetector
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE
    from pneumpc.signals import Measurement

    f = Path(__file__).parent / "data" / "modbus_stuck_open_EV1_vented_DPC.csv"
    rows = list(csv.DictReader(f.open()))
    s = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}
    ts = np.round((s["rig_k"] - s["rig_k"][0]) * TS, 9)
    n = int(np.flatnonzero(ts >= 1.68 - 1e-9)[0]) + 1          # rows up to 1.68 s
    cut = {k: v[:n] for k, v in s.items()}
    params = get_experiment(REFERENCE["DPC"]).params
    for bk in ("numba", "python"):
        al = replay_alarms("DPC", cut, params=params, t_s=ts[:n], clock=True, backend=bk)
        assert [(round(a.t_s, 6), a.kind, a.target) for a in al] == [
            (1.68, "stuck-closed", "CV1")], (bk, al)
        det = FaultDetector("DPC", params, backend=bk)
        for k in range(n):
            det.update(Measurement(float(ts[k]), s["y_m"][k], s["pa_Pa"][k], s["pb_Pa"][k],
                                   math.nan, s["n_a_rpm"][k], s["n_b_rpm"][k]), float(ts[k]))
            det.commanded(int(s["mode"][k]), bool(s["pump_on"][k]))
        assert det.alarms == []                                  # waiting
        assert [a.target for a in det.finish(float(ts[n - 1]))] == ["CV1"]
        assert det.finish(float(ts[n - 1])) == [] and len(det.alarms) == 1
