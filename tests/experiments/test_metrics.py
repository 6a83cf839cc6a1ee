"""Each metric of SPEC 7 on synthetic signals whose answers are known by construction."""

import math

import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.metrics import (
    LONG_KEYS,
    METRICS_KEYS,
    VC_KEYS,
    MetricRules,
    compute_metrics,
    energy_by_cycle_J,
    energy_saving,
    mae_mm,
    mode_switches,
    population_std,
    replenishments,
    rmse_mm,
    settle_index,
    solve_time_stats,
)

from .synthetic import COUNT, TS, lagged_response, series


def step_with_overshoot(t):
    """0 until 0.30 s, ramp to 33 mm at 0.60 s, back to 29 mm at 0.80 s, then still."""
    return np.interp(t, [0.0, 0.30, 0.60, 0.80, 10.0], [0.0, 0.0, 0.033, 0.029, 0.029])


def step_mode(t):
    return np.where((t >= 0.20 - 1e-9) & (t < 0.80 - 1e-9), 2, 1)


def metrics(df, n_patterns=0, circuit="DPC", **kw):
    return compute_metrics(df, experiment="synthetic", circuit=circuit, n_patterns=n_patterns, **kw)


def test_step_with_known_overshoot_and_offset():
    df = series(step_with_overshoot, n_patterns=0, mode=step_mode)
    m = metrics(df)
    # the dwell's window 1.1-1.4 s: yd = 30 mm, y = 29 mm -> SSE = +1 mm
    assert m["sse_mm"] == [pytest.approx(1.0, abs=1e-9)]
    assert m["sse_flags"] == [""]
    assert m["msse_mm"] == pytest.approx(1.0)
    # peak 33 mm, settled at 29 mm -> OS = 4 mm
    assert m["os_mm"] == [pytest.approx(4.0, abs=1e-9)]
    assert m["mos_mm"] == pytest.approx(4.0)
    # mode leaves M1 at 0.20 s; the position is unchanged from 0.80 s on -> 0.60 s
    assert m["start_time_s"] == pytest.approx(0.20)
    assert m["settling_time_s"] == pytest.approx(0.60)
    # RMSE / MAE from the definition, in mm
    e = df.y_m.to_numpy() - df.yd_m.to_numpy()
    assert m["rmse_mm"] == pytest.approx(math.sqrt(np.mean(e**2)) * 1e3)
    assert m["mae_mm"] == pytest.approx(np.mean(np.abs(e)) * 1e3)
    assert m["mode_switches"] == 2
    assert not m["stalled"]


def test_rmse_mae_by_hand():
    # errors +1 mm and -3 mm: RMSE = sqrt((1 + 9)/2) = sqrt(5), MAE = 2
    assert rmse_mm(np.array([0.001, -0.003]), np.zeros(2)) == pytest.approx(math.sqrt(5))
    assert mae_mm(np.array([0.001, -0.003]), np.zeros(2)) == pytest.approx(2.0)


def test_drift_inside_the_sse_window():
    # settles at 30 mm at 0.6 s, then creeps +0.4 um per sample from 1.0 s on, all valves closed
    def y(t):
        base = np.interp(t, [0.0, 0.3, 0.6, 10.0], [0.0, 0.0, 0.030, 0.030])
        return base + np.clip(t - 1.0, 0.0, None) / TS * 0.4e-6

    mode = lambda t: np.where((t >= 0.2) & (t < 0.6), 2, 1)  # noqa: E731
    m = metrics(series(y, mode=mode))
    assert m["sse_flags"] == ["**"]
    # mean creep over 1.1..1.4 s is 0.4 um * (10..40 samples) -> mean 25 samples = 10 um
    assert m["sse_mm"][0] == pytest.approx(-0.010, abs=1e-9)
    # faster, uniform creep (1 um per sample, 0.1 mm/s) never stays within one count for 0.1 s,
    # but with all valves closed it is leakage creep, not motion: settled, flagged "**"
    y_fast = lambda t: np.interp(t, [0.0, 0.3, 0.6, 10.0], [0.0, 0.0, 0.030, 0.030]) + np.clip(t - 0.6, 0.0, None) / TS * 1e-6  # noqa: E731,E501
    m_fast = metrics(series(y_fast, mode=mode))
    assert m_fast["sse_flags"] == ["**"] and m_fast["settled_at_s"][0] == pytest.approx(0.6)
    # ... while the same creep with a valve open is motion: never settled
    m_open = metrics(series(y_fast, mode=lambda t: np.where(t >= 0.2, 2, 1)))
    assert m_open["sse_flags"] == ["#"]
    # the same creep with the controller pulsing a valve inside the window is not leakage drift
    mode2 = lambda t: np.where(((t >= 0.2) & (t < 0.6)) | (np.abs(t - 1.25) < 0.005), 2, 1)  # noqa: E731
    assert metrics(series(y, mode=mode2))["sse_flags"] == [""]


def test_settled_late_narrows_the_window_and_plus_flag():
    # still moving until 1.25 s (inside 1.1-1.4): window narrowed to 1.3-1.4 s
    y = lambda t: np.interp(t, [0.0, 0.3, 1.25, 10.0], [0.0, 0.0, 0.0305, 0.0305])  # noqa: E731
    m = metrics(series(y, mode=lambda t: np.where(t < 1.25, 2, 1)))
    assert m["sse_flags"] == ["*"]
    assert m["sse_windows_s"][0] == pytest.approx([1.3, 1.4])
    assert m["sse_mm"][0] == pytest.approx(-0.5)
    # settled late and creeping in the narrowed window: "+"
    # (stick-slip creep: still from 1.25 s, then one 8 um slip at 1.36 s)
    y2 = lambda t: y(t) + np.where(t > 1.355, 8e-6, 0.0)  # noqa: E731
    m2 = metrics(series(y2, mode=lambda t: np.where(t < 1.25, 2, 1)))
    assert m2["sse_flags"] == ["+"]


def test_settling_after_the_narrowed_window_start_is_never_settled():
    y = lambda t: np.interp(t, [0.0, 0.3, 1.35, 10.0], [0.0, 0.0, 0.030, 0.030])  # noqa: E731
    m = metrics(series(y, mode=lambda t: np.where(t < 1.35, 2, 1)))
    assert m["sse_flags"] == ["#"] and m["sse_mm"] == [None]


def test_signal_that_never_settles():
    # a 5 Hz, 1 mm oscillation around the setpoint never stays within one count for 0.1 s
    y = lambda t: np.where(t < 0.25, 0.0, 0.030 + 0.001 * np.sin(2 * np.pi * 5 * t))  # noqa: E731
    m = metrics(series(y, mode=lambda t: np.where(t > 0.2, 2, 1)))
    assert m["sse_flags"] == ["#"]
    assert m["sse_mm"] == [None]
    assert m["msse_mm"] is None and m["sdsse_mm"] is None
    assert m["settling_time_s"] is None
    assert m["sse_notes"][0].startswith("never settled")
    assert not m["stalled"]


def test_stall_is_reported_as_stall():
    # the carriage never moves and the controller never leaves M1 (blind horizon, SPEC 5.3)
    m = metrics(series(lambda t: np.zeros_like(t), n_patterns=2), n_patterns=2)
    assert m["sse_flags"] == ["#", "#", "#", "#", "#"]
    assert m["stalled"] is True
    assert m["start_time_s"] is None and m["settling_time_s"] is None
    # the carriage at 0 mm is 30 mm from the falls' target: more than 10 % of 70 mm
    assert all(n.startswith("stalled") for n in m["sse_notes"])
    # a stalled move has no overshoot either (not 0, which would look like perfect tracking)
    assert m["os_mm"] == [None] * 5 and m["mos_mm"] is None and m["msse_mm"] is None
    # a 2 mm offset after the step is still "reached" (within 10 % of 30 mm) ...
    y = lambda t: np.where(t < 0.5, 0.0, 0.028)  # noqa: E731
    assert metrics(series(y, mode=lambda t: np.where(t > 0.2, 2, 1)))["sse_flags"] == [""]
    # ... a 4 mm offset is a stall with a constant error
    y = lambda t: np.where(t < 0.5, 0.0, 0.026)  # noqa: E731
    assert metrics(series(y, mode=lambda t: np.where(t > 0.2, 2, 1)))["sse_flags"] == ["#"]


def test_settle_index_rule():
    rules = MetricRules(settle_samples=5)
    y = np.array([0, 1, 2, 3, 3, 3, 3, 3, 3], float) * COUNT * 2
    assert settle_index(y, 0, len(y) - 1, rules) == 3
    # a one-count flicker still counts as unchanged
    y2 = np.array([0, 5, 10, 10, 11, 10, 11, 10, 10], float) * COUNT
    assert settle_index(y2, 0, len(y2) - 1, rules) == 2
    # not enough samples left
    assert settle_index(y, 6, 8, rules) is None


def test_known_energy_trace_and_init_in_totals():
    # pump 10 W and valves 2 W from t = 0: E(t) = P t
    df = series(lambda t: np.zeros_like(t), n_patterns=2)
    t = df.t_s.to_numpy()
    df["e_pump_J"] = 10.0 * t
    df["e_valve_J"] = 2.0 * t
    df["e_system_J"] = 12.0 * t
    df["pt_Pa"] = np.linspace(200e3, 170e3, t.size)
    m = metrics(df, n_patterns=2, circuit="VC", init_energy_J=400.0, init_time_s=6.4, init_in_totals=True)
    assert m["energy_J"]["pump"] == pytest.approx(75.0 + 400.0)
    assert m["energy_J"]["valve"] == pytest.approx(15.0)
    assert m["energy_J"]["system"] == pytest.approx(90.0 + 400.0)
    assert m["energy_tracking_J"]["system"] == pytest.approx(90.0)
    assert m["tank_pressure_drop_kPa"] == pytest.approx(30.0)
    # cumulative energy after cycles ending at 4.5 and 7.5 s, VC incl. the pre-charge
    assert m["energy_by_cycle_J"] == pytest.approx([12 * 4.5 + 400, 12 * 7.5 + 400])
    assert m["init_time_s"] == 6.4 and m["init_energy_J"] == 400.0
    m2 = metrics(df, n_patterns=2, circuit="VC", init_energy_J=400.0, init_in_totals=False)
    assert m2["energy_J"]["system"] == pytest.approx(90.0)
    assert m2["energy_by_cycle_J"] == pytest.approx([12 * 4.5 + 400, 12 * 7.5 + 400])


def test_replenishment_detection():
    t = np.round(np.arange(0, 10.0, TS), 10)
    on = ((t >= 2.0) & (t < 2.5)) | ((t >= 5.0) & (t < 5.8))
    # 100 W while on, plus a 0.1 s spin-down tail at 50 W after each run
    tail = ((t >= 2.5) & (t < 2.6)) | ((t >= 5.8) & (t < 5.9))
    p = np.where(on, 100.0, 0.0) + np.where(tail, 50.0, 0.0)
    e = np.cumsum(p * TS)
    r = replenishments(t, on.astype(int), e, TS)
    assert len(r) == 2
    assert r[0]["start_s"] == pytest.approx(2.0) and r[1]["start_s"] == pytest.approx(5.0)
    assert r[0]["duration_s"] == pytest.approx(0.5) and r[1]["duration_s"] == pytest.approx(0.8)
    assert r[0]["energy_J"] == pytest.approx(50.0 + 5.0)
    assert r[1]["energy_J"] == pytest.approx(80.0 + 5.0)
    assert replenishments(t, np.zeros(t.size), e, TS) == []
    # a run that is still on at the end of the record
    on2 = t >= 9.5
    r2 = replenishments(t, on2.astype(int), np.cumsum(np.where(on2, 100.0, 0.0) * TS), TS)
    assert r2 == [{"start_s": pytest.approx(9.5), "duration_s": pytest.approx(0.5), "energy_J": pytest.approx(50.0)}]


def test_energy_by_cycle_and_saving():
    t = np.round(np.arange(0, 88.5 + TS / 2, TS), 10)
    e = 2.0 * t  # 2 W
    by_cycle = energy_by_cycle_J(t, e, 29)
    assert len(by_cycle) == 29
    assert by_cycle[0] == pytest.approx(9.0) and by_cycle[-1] == pytest.approx(177.0)
    # a record that stops inside cycle 3 only has two completed cycles
    assert len(energy_by_cycle_J(t[t < 10.0], e[t < 10.0], 29)) == 2
    assert energy_saving([100.0, 200.0], [400.0, 500.0, 600.0]) == pytest.approx([0.75, 0.6])


def test_mode_switches_sdsse_solve_stats():
    assert mode_switches(np.array([1, 1, 2, 2, 1, 3])) == 3
    assert mode_switches(np.array([1])) == 0
    assert population_std([1.0, -1.0, None, 1.0, -1.0]) == pytest.approx(1.0)
    assert population_std([None]) is None
    df = series(lambda t: np.zeros_like(t))
    df.loc[5:9, "fallback"] = "bad sensor"
    df.loc[5:9, "solve_ms"] = 99.0
    m = metrics(df)
    assert m["fallbacks"] == 5 and m["solve_time_ms"]["max"] == 0.5  # fallback samples not timed
    s = solve_time_stats(np.r_[np.ones(99), 10.0, np.nan])
    assert s["median"] == 1.0 and s["max"] == 10.0
    assert s["p99"] == pytest.approx(1.0 + 0.01 * 9.0)


def test_full_synthetic_vc_run_has_every_key():
    t, y, mode = lagged_response(2)
    df = series(y, n_patterns=2, mode=mode, pt=np.full(t.size, 2e5))
    m = metrics(df, n_patterns=2, circuit="VC")
    for key in METRICS_KEYS + VC_KEYS + LONG_KEYS:
        assert key in m
    assert len(m["sse_mm"]) == 5 and len(m["os_mm"]) == 5
    assert all(f in ("", "*", "**", "+", "#") for f in m["sse_flags"])
    assert m["msse_mm"] < 0.1 and m["rmse_mm"] > 0.5
    # upto_cycles keeps the first cycles only
    m1 = metrics(df, n_patterns=2, circuit="VC", upto_cycles=1)
    # the record ends at 4.5 s (D-E2): duration = (samples - 1) * Ts, exactly
    assert len(m1["sse_mm"]) == 3 and m1["duration_s"] == 4.5
    assert m["duration_s"] == 7.5 and m["switches_per_s"] == m["mode_switches"] / 7.5


def test_bad_inputs():
    with pytest.raises(PneumpcConfigError, match="settle_samples"):
        MetricRules(settle_samples=1)
    with pytest.raises(PneumpcConfigError, match="reach_fraction"):
        MetricRules(reach_fraction=1.5)
    df = series(lambda t: np.zeros_like(t)).drop(columns=["mode"])
    with pytest.raises(PneumpcInputError, match="'mode'"):
        metrics(df)


def test_perfect_tracking_gives_zero_errors():
    # y = yd exactly: every SSE and OS is 0, nothing flagged, RMSE 0
    from pneumpc.experiments.trajectory import standard_setpoint

    df = series(lambda t: standard_setpoint(t, 2), n_patterns=2,
                mode=lambda t: np.where(np.abs(np.gradient(standard_setpoint(t, 2))) > 0, 2, 1))
    m = metrics(df, n_patterns=2)
    assert m["sse_mm"] == pytest.approx([0.0] * 5) and m["sse_flags"] == [""] * 5
    assert m["os_mm"] == [0.0] * 5 and m["rmse_mm"] == 0.0 and m["mae_mm"] == 0.0
    # each move settles when its setpoint stops: the step at once, a cycloid after its 0.5 s
    assert m["settled_at_s"] == pytest.approx([0.25, 2.0, 3.5, 5.0, 6.5], abs=0.011)


def test_long_test_windows_every_1_5_s():
    t, y, mode = lagged_response(29)
    m = metrics(series(y, n_patterns=29, mode=mode), n_patterns=29)
    assert len(m["sse_mm"]) == 59 and len(m["os_mm"]) == 59
    assert m["sse_windows_s"][-1] == pytest.approx([88.1, 88.4])
    assert len(m["energy_by_cycle_J"]) == 29
    assert m["sdsse_mm"] == pytest.approx(float(np.std([v for v in m["sse_mm"] if v is not None])))


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(offset_mm=st.floats(-2.0, 2.0), overshoot_mm=st.floats(0.0, 5.0))
def test_sse_and_os_of_a_step_follow_their_definitions(offset_mm, overshoot_mm):
    # ramp to 30 + offset + overshoot mm at 0.6 s, back to 30 + offset at 0.8 s, then still
    final = 0.030 + offset_mm * 1e-3
    peak = final + overshoot_mm * 1e-3

    def y(t):
        return np.interp(t, [0.0, 0.3, 0.6, 0.8, 10.0], [0.0, 0.0, peak, final, final])

    m = metrics(series(y, mode=step_mode))
    assert m["sse_flags"] == [""]
    assert m["sse_mm"][0] == pytest.approx(-offset_mm, abs=1e-9)  # SSE = yd - y
    assert m["os_mm"][0] == pytest.approx(overshoot_mm, abs=1e-9)  # measured from the settled position


def test_move_after_a_stall_is_not_reached():
    # the step reaches 29.79 mm and the carriage stays there: the first rise stalls, so the
    # carriage already sits at the target of the following fall (30 mm) without moving
    y = lambda t: np.interp(t, [0.0, 0.3, 0.6, 10.0], [0.0, 0.0, 0.02979, 0.02979])  # noqa: E731
    mode = lambda t: np.where((t >= 0.2) & (t < 0.6), 2, 1)  # noqa: E731
    m = metrics(series(y, n_patterns=2, mode=mode), n_patterns=2)
    assert m["sse_flags"] == ["", "#", "#", "#", "#"]
    assert m["sse_mm"][0] == pytest.approx(0.21, abs=1e-9) and m["sse_mm"][1:] == [None] * 4
    assert m["sse_notes"][1] == "stalled: the move was never reached"
    for j in (2, 4):  # the falls back to 30 mm: no travel, so not "reached"
        assert "did not move (previous move stalled)" in m["sse_notes"][j]
    assert m["msse_mm"] == pytest.approx(0.21, abs=1e-9)  # only the real dwell
    assert m["os_mm"][1:] == [None] * 4 and m["mos_mm"] == pytest.approx(m["os_mm"][0])
    assert m["stalled"] is True
    # the MPC previews the setpoint: a carriage that arrives before the move starts still made it
    early = lambda t: np.interp(t, [0.0, 0.10, 0.24, 10.0], [0.0, 0.0, 0.030, 0.030])  # noqa: E731
    m = metrics(series(early, mode=lambda t: np.where((t >= 0.05) & (t < 0.24), 2, 1)))
    assert m["sse_flags"] == [""] and m["os_mm"] == [0.0] and not m["stalled"]
    # a move that does travel from where the carriage was is reached as before
    t, yq, md = lagged_response(2)
    ok = metrics(series(yq, n_patterns=2, mode=md), n_patterns=2)
    assert "#" not in ok["sse_flags"] and None not in ok["os_mm"]


def test_replenishment_duration_has_no_float_noise():
    t = np.round(np.arange(0.0, 10.0 + TS / 2, TS), 10)
    on = ((t >= 1.0 - 1e-9) & (t < 4.68 - 1e-9)).astype(int)  # 368 samples
    r = replenishments(t, on, np.cumsum(on * 1.0), TS)
    assert r[0]["duration_s"] == 3.68  # exactly, not 3.6799999999999216
    df = series(np.zeros(t.size), n_patterns=2, pt=np.full(t.size, 2e5), pump_on=on, t_end=10.0)
    assert metrics(df, n_patterns=2, circuit="VC")["replenishments"][0]["duration_s"] == 3.68
