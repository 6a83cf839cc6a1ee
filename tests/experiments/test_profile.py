"""User setpoint profiles (SPEC 17.1): each segment kind against its formula, CSV interpolation,
dwells and moves, and the errors that name the file and the row."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.metrics import compute_metrics
from pneumpc.experiments.profile import (
    DWELL_MIN_S, EXAMPLES_DIR, check_trajectory, load_profile, parse_profile, shape)
from pneumpc.experiments.trajectory import moves, standard_setpoint

ROOT = Path(__file__).resolve().parents[2]


def _toml(segments: str, start: float = 0.0, repeat: int = 1) -> str:
    return f"[trajectory]\nstart_m = {start}\nrepeat = {repeat}\nsegments = [\n{segments}\n]\n"


def _one(kind: str, to: float = 0.08, dur: float = 0.8, start: float = 0.02):
    seg = {"hold": f'{{kind = "hold", duration_s = {dur}}}',
           "step": f'{{kind = "step", to_m = {to}}}, {{kind = "hold", duration_s = {dur}}}'}.get(
        kind, f'{{kind = "{kind}", to_m = {to}, duration_s = {dur}}}')
    return parse_profile(_toml(seg, start), "seg.toml")


# ------------------------------------------------------------------ segment formulas

@pytest.mark.parametrize("kind,formula", [
    ("ramp", lambda x: x),
    ("cycloid", lambda x: x - np.sin(2 * np.pi * x) / (2 * np.pi)),
    ("scurve", lambda x: 35 * x**4 - 84 * x**5 + 70 * x**6 - 20 * x**7),
])
def test_moving_segment_matches_its_formula(kind, formula):
    y0, y1, T = 0.02, 0.08, 0.8
    p = _one(kind, y1, T, y0)
    t = np.linspace(0.0, T, 401)
    expect = y0 + (y1 - y0) * formula(t / T)
    assert np.max(np.abs(p.setpoint(t) - expect)) < 1e-14   # [m]: round-off only
    assert p.setpoint(0.0) == pytest.approx(y0, abs=1e-15) and p.setpoint(T) == pytest.approx(y1, abs=1e-15)
    assert p.setpoint(T + 5.0) == pytest.approx(y1, abs=1e-15)     # held after the end
    assert np.all(np.diff(p.setpoint(t)) >= -1e-15)                 # monotone
    assert p.duration_s == T
    # continuity: no jump anywhere (the largest change per 2 ms is far below a step)
    fine = p.setpoint(np.linspace(0, T, 4001))
    assert np.max(np.abs(np.diff(fine))) < 2.5 * (y1 - y0) / 4000 * 2.19 + 1e-12


def test_cycloid_is_the_spec_6_1_cycloid():
    # SPEC 6.1: s(tau) = h (tau/T - sin(2 pi tau/T) / (2 pi)); the standard's first rise
    p = _one("cycloid", 0.10, 0.5, 0.03)
    tau = np.linspace(0, 0.5, 51)
    assert np.max(np.abs(p.setpoint(tau) - standard_setpoint(1.5 + tau))) < 1e-15


def test_scurve_velocity_acceleration_and_jerk_vanish_at_the_ends():
    # analytic derivatives of s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7
    def d1(x): return 140 * x**3 - 420 * x**4 + 420 * x**5 - 140 * x**6
    def d2(x): return 420 * x**2 - 1680 * x**3 + 2100 * x**4 - 840 * x**5
    def d3(x): return 840 * x - 5040 * x**2 + 8400 * x**3 - 4200 * x**4
    for f in (d1, d2, d3):
        assert f(0.0) == 0.0 and f(1.0) == pytest.approx(0.0, abs=1e-9)
    assert d1(0.5) == pytest.approx(35 / 16)                         # peak speed 35/16 h/T
    # and numerically on the profile: velocity and acceleration ~0 at both ends
    h, T = 0.06, 0.6
    p = _one("scurve", 0.02 + h, T, 0.02)
    dt = 1e-4
    for t_end in (0.0, T):
        v = (p.setpoint(t_end + dt) - p.setpoint(t_end - dt)) / (2 * dt)
        a = (p.setpoint(t_end + dt) - 2 * p.setpoint(t_end) + p.setpoint(t_end - dt)) / dt**2
        assert abs(v) < 1e-6 and abs(a) < 1e-2
    v_mid = (p.setpoint(T / 2 + dt) - p.setpoint(T / 2 - dt)) / (2 * dt)
    assert v_mid == pytest.approx(35 / 16 * h / T, rel=1e-6)
    # the cycloid and the ramp: velocity at the ends is 0 and h/T
    c = _one("cycloid", 0.02 + h, T, 0.02)
    assert abs((c.setpoint(dt) - c.setpoint(0.0)) / dt) < 1e-3
    r = _one("ramp", 0.02 + h, T, 0.02)
    assert (r.setpoint(dt) - r.setpoint(0.0)) / dt == pytest.approx(h / T)


def test_step_and_hold():
    p = _one("step", 0.07, 1.0, 0.02)        # step at t = 0 to 70 mm, then hold 1 s
    assert p.setpoint(-1e-3) == 0.02 and p.setpoint(0.0) == 0.07 and p.setpoint(0.9) == 0.07
    q = _one("hold", dur=1.5, start=0.04)
    assert np.all(q.setpoint(np.linspace(0, 3, 31)) == 0.04) and q.duration_s == 1.5
    for kind in ("hold", "step", "ramp", "cycloid", "scurve"):
        s = shape(kind, np.linspace(0, 1, 11))
        assert np.all(np.diff(s) >= 0)
        assert s[-1] == (0.0 if kind == "hold" else 1.0)
        assert s[0] == (1.0 if kind == "step" else 0.0)


def test_repeat_continues_from_where_the_last_repetition_ended():
    seg = '{kind = "ramp", to_m = 0.05, duration_s = 1.0}, {kind = "hold", duration_s = 1.0}'
    p = parse_profile(_toml(seg, 0.01, repeat=3), "r.toml")
    assert p.duration_s == 6.0 and p.n_cycles == 3 and list(p.cycle_end_times()) == [2.0, 4.0, 6.0]
    # the second ramp starts at 0.05 and goes nowhere: a 5 s dwell from t = 1
    assert p.setpoint(2.5) == 0.05 and p.dwells() == [(1.0, 6.0, 0.05)]


def test_csv_linear_interpolation_and_holds(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("# comment\nt_s,y_m,note\n0.5,0.01,a\n1.5,0.03,b\n\n2.0,0.03,c\n")
    p = load_profile(f)
    assert p.setpoint(0.0) == 0.01 and p.setpoint(0.5) == 0.01       # held before the first row
    assert p.setpoint(1.0) == pytest.approx(0.02, abs=1e-15)         # linear between rows
    assert p.setpoint(10.0) == 0.03                                   # held after the last row
    assert p.duration_s == 2.0 and p.n_cycles == 1 and p.sha256 and p.source == str(f)


# ------------------------------------------------------------------ dwells and moves

def test_the_standard_trajectory_as_a_profile_is_the_standard():
    p = load_profile(ROOT / "trajectories" / "standard.toml")
    t = np.arange(0, 800)[:, None] * 0.01 + np.arange(7)[None, :] * 0.01
    assert np.array_equal(p.setpoint(t), standard_setpoint(t))
    assert p.moves() == moves(2) and p.duration_s == 7.5


@pytest.mark.parametrize("n,idle", [(2, 0.0), (0, 0.0), (5, 0.0), (3, 2.0)])
def test_standard_profile_is_the_standard_trajectory(n, idle):
    from pneumpc.experiments.profile import standard_profile
    from pneumpc.experiments.trajectory import trajectory_duration

    p = standard_profile(n, idle)
    t = np.arange(0, int(trajectory_duration(n, idle) / 0.01) + 20) * 0.01
    diff = np.max(np.abs(p.setpoint(t) - standard_setpoint(t, n, idle)))
    assert diff == 0.0 if idle == 0.0 else diff < 1e-12
    assert p.duration_s == pytest.approx(trajectory_duration(n, idle))
    got, want = p.moves(), moves(n, idle)
    assert [(m.kind, m.from_m, m.to_m) for m in got] == [(m.kind, m.from_m, m.to_m) for m in want]
    assert np.allclose([[m.start_s, m.motion_end_s] for m in got],
                       [[m.start_s, m.motion_end_s] for m in want], atol=1e-9)
    # with idle gaps a fall's dwell runs on through the gap (constant setpoint, D-T3), so only
    # the standard test without gaps has the same dwell ends
    if idle == 0.0:
        assert got == want
    if n:  # the cycloids reach 100 mm
        with pytest.raises(PneumpcConfigError, match="stroke"):
            check_trajectory(p, 0.0, 0.09)


def test_dwells_need_half_a_second_and_moves_join_them():
    seg = ('{kind = "hold", duration_s = 0.3}, {kind = "step", to_m = 0.04}, '
           '{kind = "hold", duration_s = 0.4}, '            # too short: no dwell, no move
           '{kind = "scurve", to_m = 0.08, duration_s = 0.5}, {kind = "hold", duration_s = 0.5}, '
           '{kind = "ramp", to_m = 0.06, duration_s = 0.2}, {kind = "ramp", to_m = 0.08, '
           'duration_s = 0.2}, {kind = "hold", duration_s = 1.0}, '   # excursion: same level
           '{kind = "cycloid", to_m = 0.02, duration_s = 0.5}, {kind = "hold", duration_s = 0.8}')
    p = parse_profile(_toml(seg), "d.toml")
    assert [round(b - a, 9) for a, b, _ in p.dwells()] == [0.5, 1.0, 0.8]
    assert all(b - a >= DWELL_MIN_S for a, b, _ in p.dwells())
    mv = p.moves()
    # the first dwell (80 mm) is reached from the start level 0 after the initial 0.3 s stretch;
    # the 1 s dwell at 80 mm again is no move; the cycloid down is
    assert [(m.kind, m.from_m, m.to_m) for m in mv] == [("rise", 0.0, 0.08), ("fall", 0.08, 0.02)]
    assert mv[0].start_s == pytest.approx(0.3) and mv[0].dwell_end_s == pytest.approx(1.7)
    assert mv[1].start_s == pytest.approx(3.1) and mv[1].motion_end_s == pytest.approx(3.6)
    assert mv[1].sse_window == pytest.approx((4.0, 4.3))              # SPEC 7: 0.3 s, 0.1 s early


def test_metrics_of_perfect_tracking_use_the_profile_dwells():
    seg = ('{kind = "hold", duration_s = 0.25}, {kind = "scurve", to_m = 0.06, duration_s = 0.5}, '
           '{kind = "hold", duration_s = 1.0}, {kind = "ramp", to_m = 0.02, duration_s = 0.5}, '
           '{kind = "hold", duration_s = 0.75}')
    p = parse_profile(_toml(seg, repeat=2), "m.toml")
    t = np.round(np.arange(0, int(round(p.duration_s / 0.01)) + 1) * 0.01, 10)
    yd = p.setpoint(t)
    y = np.round(yd / 3.175e-6) * 3.175e-6   # an encoder's reading of perfect tracking
    e = np.linspace(0, 10.0, t.size)
    data = {"t_s": t, "yd_m": yd, "y_m": y, "mode": np.where(np.diff(yd, append=yd[-1]) != 0, 2, 1),
            "e_pump_J": e, "e_valve_J": 0 * e, "e_system_J": e}
    m = compute_metrics(data, experiment="X", circuit="DPC", n_patterns=99, profile=p)
    assert m["sse_windows_s"] == [list(mv.sse_window) for mv in p.moves()]
    assert len(m["sse_mm"]) == 4 and all(abs(v) < 0.002 for v in m["sse_mm"])
    assert m["sse_flags"] == ["", "", "", ""] and not m["stalled"]
    assert m["n_patterns"] == 2 and len(m["energy_by_cycle_J"]) == 2
    assert m["energy_by_cycle_J"][0] == pytest.approx(5.0, abs=0.01)
    assert m["trajectory"]["cycles"] == 2 and len(m["trajectory"]["dwells_s"]) == 4
    half = compute_metrics(data, experiment="X", circuit="DPC", n_patterns=99, profile=p,
                           upto_cycles=1)
    # the first cycle ends at 3.0 s, inside the 0.02 m dwell that runs on into the next
    # repetition's opening hold (2.25..3.25 s: constant setpoint is one dwell), so that dwell
    # is left out with the second cycle
    assert p.dwells()[1][:2] == pytest.approx((2.25, 3.25))
    assert half["sse_mm"] == m["sse_mm"][:1] and half["energy_by_cycle_J"] == m["energy_by_cycle_J"][:1]


# ------------------------------------------------------------------ errors name file and row

def _err(tmp_path, name: str, text: str) -> str:
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(PneumpcConfigError) as ei:
        load_profile(f)
    msg = str(ei.value)
    assert str(f) in msg
    return msg


def test_csv_errors_name_the_row(tmp_path):
    msg = _err(tmp_path, "a.csv", "t_s,y_m\n0,0\n1,0.01\n1,0.02\n")
    assert "row 3 (line 4)" in msg and "strictly increasing" in msg
    msg = _err(tmp_path, "b.csv", "t_s,y_m\n0,0\n1,nan\n")
    assert "row 2 (line 3)" in msg and "NaN" in msg
    msg = _err(tmp_path, "c.csv", "time,y_m\n0,0\n1,0.01\n")
    assert "t_s" in msg and "header" in msg
    assert "not a number" in _err(tmp_path, "d.csv", "t_s,y_m\n0,0\n1,abc\n")
    assert "negative" in _err(tmp_path, "e.csv", "t_s,y_m\n-1,0\n1,0\n")
    assert "at least two" in _err(tmp_path, "f.csv", "t_s,y_m\n0,0\n")
    assert "empty" in _err(tmp_path, "h.csv", "\n# only a comment\n")


def test_toml_errors_name_the_segment(tmp_path):
    msg = _err(tmp_path, "a.toml", _toml('{kind = "hold", duration_s = 1}, {kind = "jump", to_m = 1}'))
    assert "segment 2" in msg and "unknown kind 'jump'" in msg and "scurve" in msg
    msg = _err(tmp_path, "b.toml", _toml('{kind = "ramp", to_m = 0.05, duration_s = -0.5}'))
    assert "segment 1" in msg and "negative" in msg
    msg = _err(tmp_path, "c.toml", _toml('{kind = "ramp", duration_s = 0.5}'))
    assert "missing to_m" in msg
    msg = _err(tmp_path, "d.toml", _toml('{kind = "step", to_m = 0.05, duration_s = 1}'))
    assert "duration_s" in msg and "follow it with a hold" in msg
    assert "[trajectory]" in _err(tmp_path, "e.toml", "start_m = 0\n")
    assert "repeat" in _err(tmp_path, "f.toml", _toml('{kind = "hold", duration_s = 1}', repeat=0))
    msg = _err(tmp_path, "g.toml", _toml('{kind = "hold", duration_s = nan}'))
    assert "finite" in msg


def test_setpoints_outside_the_stroke_or_soft_limits_name_the_row(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text("t_s,y_m\n0,0\n1,0.05\n2,0.13\n3,0.05\n")
    p = load_profile(f)
    with pytest.raises(PneumpcConfigError, match=r"row 3 \(line 4\): setpoint 0.13 m lies outside "
                                                 r"the stroke"):
        check_trajectory(p, 0.0, 0.12)
    check_trajectory(p, 0.0, 0.2)
    with pytest.raises(PneumpcConfigError, match=r"row 2 \(line 3\).*soft limits \[0, 0.04\] m \(rig.soft_limits_m\)"):
        check_trajectory(p, 0.0, 0.2, soft_limits_m=[0.0, 0.04])
    q = parse_profile(_toml('{kind = "hold", duration_s = 1}, {kind = "cycloid", to_m = -0.01, '
                            'duration_s = 0.5}'), "q.toml")
    with pytest.raises(PneumpcConfigError, match=r"segment 2 \(kind = 'cycloid'\)"):
        check_trajectory(q, 0.0, 0.12)
    r = parse_profile(_toml('{kind = "hold", duration_s = 1}', start=0.2), "r.toml")
    with pytest.raises(PneumpcConfigError, match=r"start_m"):
        check_trajectory(r, 0.0, 0.12)


def test_examples_are_packaged_unchanged():
    repo = sorted(p.name for p in (ROOT / "trajectories").iterdir() if p.suffix in (".csv", ".toml"))
    assert repo and repo == sorted(p.name for p in EXAMPLES_DIR.iterdir() if p.suffix in (".csv", ".toml"))
    for name in repo:
        assert (ROOT / "trajectories" / name).read_bytes() == (EXAMPLES_DIR / name).read_bytes(), name
        p = load_profile(EXAMPLES_DIR / name)
        check_trajectory(p, 0.0, 0.12)
        assert p.moves() and math.isfinite(p.duration_s)


def test_a_trajectory_outside_the_rigs_soft_limits_is_refused_naming_the_row(tmp_path):
    """SPEC 17.1 / 17.2: with ``rig.soft_limits_m`` set, a trajectory file is checked against it
    (inside the stroke is not enough), in either order of the keys."""
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    f = tmp_path / "p.csv"
    f.write_text("t_s,y_m\n0,0.01\n1,0.01\n2,0.09\n3,0.09\n")   # 90 mm: inside the stroke
    base = get_experiment("PTest5")
    ok = apply_overrides(base, {"trajectory.file": str(f)})     # no soft limits: accepted
    assert ok.trajectory.file == str(f.resolve())
    for order in ({"rig.soft_limits_m": [0.0, 0.05], "trajectory.file": str(f)},
                  {"trajectory.file": str(f), "rig.soft_limits_m": [0.0, 0.05]}):
        with pytest.raises(PneumpcConfigError, match=r"row 3.*rig\.soft_limits_m"):
            apply_overrides(base, order)
    with pytest.raises(PneumpcConfigError, match=r"rig\.soft_limits_m"):
        apply_overrides(ok, {"rig.soft_limits_m": [0.0, 0.05]})      # limits set afterwards
