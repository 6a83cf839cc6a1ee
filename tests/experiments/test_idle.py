"""Idle gaps between working cycles (``idle_s``, SPEC 9 "idle time between cycles").

A working cycle is the 3 s pattern plus the gap after it, so with
``idle_s = I`` cycle ``i`` ends at ``1.5 + i (3 + I)`` s; the moves of
pattern ``p`` start ``p I`` later and keep their dwells (and SSE windows).
The answers below are worked by hand from that definition.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import apply_overrides, config_to_toml, load_config_file
from pneumpc.experiments.metrics import compute_metrics, energy_by_cycle_J
from pneumpc.experiments.registry import get_experiment
from pneumpc.experiments.trajectory import (
    cycle_end_times,
    moves,
    standard_setpoint,
    trajectory_duration,
)

from .synthetic import TS, series

IDLE = 10.0


def test_trajectory_holds_the_low_level_during_each_gap_and_shifts_the_patterns():
    assert trajectory_duration(2, IDLE) == 27.5          # 1.5 + 2 * (3 + 10)
    assert list(cycle_end_times(3, IDLE)) == [14.5, 27.5, 40.5]
    # pattern p, phase phi < 3 s: the no-gap setpoint at 1.5 + 3 p + phi
    phi = np.round(np.arange(0.0, 3.0, TS), 10)
    for p in range(3):
        with_gap = standard_setpoint(1.5 + p * (3.0 + IDLE) + phi, 3, IDLE)
        without = standard_setpoint(1.5 + p * 3.0 + phi, 3)
        np.testing.assert_allclose(with_gap, without, rtol=0, atol=1e-15)
        gap = standard_setpoint(1.5 + p * (3.0 + IDLE) + 3.0 + np.linspace(0, IDLE, 50), 3, IDLE)
        np.testing.assert_allclose(gap, 0.030, rtol=0, atol=1e-15)
    assert standard_setpoint(1.75, 2, IDLE) == pytest.approx(0.065)  # mid-rise of the first cycloid
    assert standard_setpoint(14.75, 2, IDLE) == pytest.approx(0.065)  # ... and of the second


def test_moves_and_sse_windows_follow_the_gaps():
    mv = moves(2, IDLE)
    assert [m.start_s for m in mv] == [0.25, 1.5, 3.0, 14.5, 16.0]
    assert [m.dwell_end_s for m in mv] == [1.5, 3.0, 4.5, 16.0, 17.5]
    windows = [tuple(round(x, 9) for x in m.sse_window) for m in mv]
    assert windows == [(1.1, 1.4), (2.6, 2.9), (4.1, 4.4), (15.6, 15.9), (17.1, 17.4)]
    # no gap: exactly the standard moves (SPEC 7 windows)
    assert moves(2, 0.0) == moves(2)
    assert [m.sse_window[1] for m in moves(2)] == pytest.approx([1.4, 2.9, 4.4, 5.9, 7.4])


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), True, "10"])
def test_bad_idle_time_is_a_clear_error(bad):
    with pytest.raises(PneumpcConfigError, match="idle_s"):
        trajectory_duration(2, bad)
    with pytest.raises(PneumpcConfigError, match="idle_s"):
        standard_setpoint(1.0, 2, bad)


def _lag(n, idle, tau=0.05, offset=0.4e-3):
    """A first-order lag of the setpoint (no quantisation), 0.4 mm short of it."""
    t = np.round(np.arange(0.0, trajectory_duration(n, idle) + TS / 2, TS), 10)
    yd = standard_setpoint(t, n, idle)
    y = np.zeros_like(t)
    for k in range(1, t.size):
        y[k] = y[k - 1] + (TS / tau) * (yd[k] - offset * (yd[k] > 0) - y[k - 1])
    return t, y


def _record(n, idle):
    t, y = _lag(n, idle)
    df = series(y, n_patterns=0, t_end=t[-1], e_pump=2.0 * t)  # 2 W of pump power
    df["yd_m"] = standard_setpoint(t, n, idle)
    return df


def test_metrics_of_a_record_with_gaps_equal_those_without():
    m0 = compute_metrics(_record(3, 0.0), experiment="x", circuit="DPC", n_patterns=3)
    mi = compute_metrics(_record(3, IDLE), experiment="x", circuit="DPC", n_patterns=3,
                         idle_s=IDLE)
    assert len(mi["sse_mm"]) == 7 and mi["sse_flags"] == m0["sse_flags"]
    assert mi["sse_mm"] == pytest.approx(m0["sse_mm"], abs=1e-9)
    assert mi["sse_mm"][1] == pytest.approx(0.4, abs=1e-6)   # the 0.4 mm offset, mm
    assert mi["os_mm"] == pytest.approx(m0["os_mm"], abs=1e-9)
    assert not mi["stalled"] and mi["idle_s"] == IDLE
    # energy after each cycle (pattern + gap): 2 W x (1.5 + i * 13 s)
    assert mi["energy_by_cycle_J"] == pytest.approx([29.0, 55.0, 81.0], abs=1e-9)
    assert m0["energy_by_cycle_J"] == pytest.approx([9.0, 15.0, 21.0], abs=1e-9)
    # evaluating the gapped record as if it had none puts the windows in the gaps
    wrong = compute_metrics(_record(3, IDLE), experiment="x", circuit="DPC", n_patterns=3)
    assert wrong["stalled"]


def test_upto_cycles_and_energy_by_cycle_cut_at_the_gapped_cycle_ends():
    df = _record(3, IDLE)
    df["pt_Pa"] = 2e5
    m = compute_metrics(df, experiment="x", circuit="VC", n_patterns=3, idle_s=IDLE,
                        upto_cycles=2, init_energy_J=100.0, init_in_totals=False)
    assert m["duration_s"] == pytest.approx(27.5)
    assert m["energy_by_cycle_J"] == pytest.approx([129.0, 155.0])  # + the VC pre-charge
    assert energy_by_cycle_J(df.t_s, df.e_system_J, 3, 0.0, IDLE) == pytest.approx([29.0, 55.0, 81.0])


def test_idle_key_in_configurations():
    cfg = apply_overrides(get_experiment("PTest5"), {"idle_s": "10"})
    assert cfg.idle_s == 10.0 and cfg.duration_s == 27.5 and cfg.n_steps == 2751
    assert get_experiment("PTest5").idle_s == 0.0
    for bad in ("-1", "4000", "true", "\"x\""):
        with pytest.raises(PneumpcConfigError, match="idle_s"):
            apply_overrides(cfg, {"idle_s": bad})


def test_idle_key_round_trips_through_a_config_file(tmp_path):
    cfg = apply_overrides(get_experiment("VTest6"), {"idle_s": 20, "n_patterns": 3})
    p = tmp_path / "c.toml"
    p.write_text(config_to_toml(cfg))
    back = load_config_file(get_experiment("VTest6"), p)
    assert back.idle_s == 20.0 and back.duration_s == cfg.duration_s


def test_closed_loop_with_a_gap_matches_the_run_without_it_until_the_gap():
    """One pattern: the setpoint with and without a trailing gap is the same function
    (both hold 30 mm after the pattern), so the two runs agree sample for sample up
    to 4.5 s; the gapped run goes on holding for 2 s and its cycle energy includes it."""
    from pneumpc.runs.runner import run_metrics, simulate_experiment

    base = apply_overrides(get_experiment("PTest5"), {"n_patterns": 1})
    gap = apply_overrides(base, {"idle_s": 2.0})
    d0 = simulate_experiment(base).to_pandas()
    r1 = simulate_experiment(gap)
    d1 = r1.to_pandas()
    assert len(d0) == 451 and len(d1) == 651
    for col in ("y_m", "mode", "e_system_J", "yd_m"):
        np.testing.assert_array_equal(d1[col].to_numpy()[:451], d0[col].to_numpy())
    m0, m1 = run_metrics(base, d0), run_metrics(gap, d1, r1)
    assert m1["sse_mm"] == m0["sse_mm"] and m1["sse_flags"] == m0["sse_flags"]
    assert m1["energy_by_cycle_J"] == [pytest.approx(float(d1["e_system_J"].iloc[-1]))]
    assert m1["energy_by_cycle_J"][0] >= m0["energy_by_cycle_J"][0]
    assert isinstance(d1, pd.DataFrame)
