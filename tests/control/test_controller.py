"""DVMPC3P / DVMPC3V: configuration errors, fallbacks, delays, history bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.control import DVMPCConfig, TankSupervisor, layout as L
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.params import DEFAULT_PARAMS, with_overrides
from pneumpc.plant.base import Measurement
from _literal import DVMPC3P, DVMPC3V, preset  # the literal reading (D-WF6)


NO_DELAY = with_overrides(DEFAULT_PARAMS, {"timing.d_sw": 0, "timing.d_hw": 0})


def _meas(**kw):
    base = dict(t=0.0, y=0.05, pa=1.5e5, pb=1.5e5, pt=2e5, n_a=0.0, n_b=0.0)
    base.update(kw)
    return Measurement(**base)


# ------------------------------------------------------------------ config
def test_np_must_equal_nm_times_ndelta():
    with pytest.raises(PneumpcConfigError, match=r"Nm \* Ndelta must equal Np; got Nm=3, Ndelta=2, Np=9"):
        DVMPCConfig(Nm=3, Ndelta=2, Np=9)
    assert DVMPCConfig(Nm=3, Ndelta=2).Np == 6


def test_exhaustive_budget_is_enforced_with_a_hint():
    with pytest.raises(PneumpcConfigError, match=r"5\*\*8 = 390625.*solver='bnb' or a smaller Nm"):
        DVMPCConfig(Nm=8, Ndelta=1, solver="exhaustive")
    DVMPCConfig(Nm=8, Ndelta=1, solver="bnb")          # fine for the tree search


@pytest.mark.parametrize("key", ["w_bi", "w_i", "w_v", "w_p", "w_cv"])
def test_negative_or_nan_weights_rejected(key):
    with pytest.raises(PneumpcConfigError, match=key):
        DVMPCConfig(**{key: -1e-3})
    with pytest.raises(PneumpcConfigError, match=key):
        DVMPCConfig(**{key: math.nan})


def test_unknown_solver_and_keys_rejected():
    with pytest.raises(PneumpcConfigError, match="solver"):
        DVMPCConfig(solver="sphere")
    with pytest.raises(PneumpcConfigError, match="unknown DVMPC config key.*'w_b'"):
        DVMPCConfig.from_dict({"Nm": 3, "w_b": 1.0})
    with pytest.raises(PneumpcConfigError, match="Nm"):
        DVMPCConfig(Nm=0)


def test_weights_of_the_other_controller_rejected():
    with pytest.raises(PneumpcConfigError, match="w_i is not a weight of DVMPC3P"):
        DVMPC3P(DVMPCConfig(w_i=1.0))
    with pytest.raises(PneumpcConfigError, match="w_p is not a weight of DVMPC3V"):
        DVMPC3V(DVMPCConfig(w_p=1.0))


def test_presets_are_the_published_tables():
    c = preset("ptest5")
    assert (c.Np, c.Nm, c.Ndelta, c.w_bi, c.w_v, c.w_p) == (6, 3, 2, 0.45, 1.7e-4, 9.0e-5)
    c = preset("VTest6", Nm=5)
    assert (c.Np, c.Nm, c.Ndelta, c.w_i, c.w_cv) == (15, 5, 3, 1.0, 1.5e-3)
    with pytest.raises(PneumpcConfigError, match="unknown DVMPC preset"):
        preset("PTest9")


# ------------------------------------------------------------------ fallbacks
@pytest.mark.parametrize("field,value,why", [
    ("y", math.nan, "y=nan is not finite"),
    ("pa", math.inf, "pa=inf is not finite"),
    ("pb", -5.0, "pb=-5 outside"),
    ("y", 0.5, "y=0.5 outside"),
    ("pt", math.nan, "pt=nan"),
])
def test_bad_measurement_falls_back_to_m1(field, value, why):
    c = DVMPC3V(preset("VTest6"))
    mode = c.step(_meas(**{field: value}), np.full(c.window_length, 0.08))
    assert mode == 1
    assert why in c.last_solve.fallback
    assert c._cmd[-1] == 0                      # M1 recorded as commanded (D-C8)
    # the next good sample solves normally again
    c.step(_meas(), np.full(c.window_length, 0.08))
    assert c.last_solve.fallback == ""


def test_dpc_ignores_nan_tank_pressure():
    c = DVMPC3P(preset("PTest4"))
    c.step(_meas(pt=math.nan), np.full(c.window_length, 0.08))
    assert c.last_solve.fallback == ""


def test_nan_setpoint_window_falls_back_and_short_window_raises():
    c = DVMPC3P(preset("PTest4"))
    w = np.full(c.window_length, 0.08)
    w[-1] = math.nan
    assert c.step(_meas(), w) == 1 and "setpoint" in c.last_solve.fallback
    with pytest.raises(PneumpcInputError, match="needs exactly 12"):
        c.step(_meas(), w[:5])


def test_last_solve_reports_solver_details():
    c = DVMPC3P(preset("PTest4"))
    c.warmup()
    mode = c.step(_meas(y=0.03), np.full(c.window_length, 0.06))
    info = c.last_solve
    assert info.mode == mode and info.sequence[0] == mode and len(info.sequence) == 3
    assert info.nodes > 0 and info.solve_ms > 0 and info.step_ms >= info.solve_ms
    assert math.isfinite(info.cost) and info.fallback == "" and info.solver == "bnb"


# ------------------------------------------------------------------ delays
def test_no_delay_optimises_from_the_current_sample():
    c = DVMPC3V(preset("VTest6"), NO_DELAY)
    assert c.d == 0 and c.window_length == c.config.Np + 1
    c.step(_meas(), np.full(c.window_length, 0.05))
    assert c.last_solve.fallback == ""


def test_delay_changes_the_choice_as_expected():
    """At rest on the setpoint, after two samples commanding M2 (charge A). Without
    delay those commands are history (already in the measured state): stay (M1).
    With d = 2 they are still to come: counter them by exhausting A (M4)."""
    chosen = {}
    for params in (NO_DELAY, DEFAULT_PARAMS):
        c = DVMPC3V(preset("VTest6"), params)
        c.step(_meas(), np.full(c.window_length, 0.05))     # sample k-2 ...
        c._cmd[-1] = 1                                       # ... commanded M2
        c.step(_meas(), np.full(c.window_length, 0.05))     # sample k-1 ...
        c._cmd[-1] = 1                                       # ... commanded M2
        chosen[params.timing.delay] = c.step(_meas(), np.full(c.window_length, 0.05))
    assert chosen[0] == 1
    assert chosen[2] == 4


def test_reset_forgets_history():
    c = DVMPC3P(preset("PTest4"))
    c.step(_meas(y=0.03), np.full(c.window_length, 0.06))
    c.reset()
    assert list(c._cmd) == [0] * len(c._cmd) and math.isnan(c.estimator.y_prev)


# ------------------------------------------------------------------ supervisor
def test_supervisor_hysteresis():
    s = TankSupervisor()
    assert s.update(2.1e5) is False
    assert s.update(1.6e5) is False       # inside the band: unchanged
    assert s.update(1.49e5) is True       # below 150 kPa: on
    assert s.update(1.9e5) is True        # inside the band: stays on
    assert s.update(2.0e5) is False       # at 200 kPa: off


def test_sensor_lag_compensation_flag():
    with pytest.raises(PneumpcConfigError, match="sensor_lag_compensation"):
        DVMPCConfig(sensor_lag_compensation=1)
    # the inversion arithmetic: test_sensor_lag_inversion_arithmetic


class _Spy:
    """Wraps a solver and keeps the last problem."""

    def __init__(self, inner):
        self.inner, self.prob = inner, None

    def solve(self, prob):
        self.prob = prob
        return self.inner.solve(prob)


@pytest.mark.parametrize("params,d", [(NO_DELAY, 0), (DEFAULT_PARAMS, 2)])
def test_horizon_alignment_with_and_without_delay(params, d):
    """SPEC 5.1: cost step i compares the prediction at t_k + (d+i) Ts with the
    setpoint at that time; the d delay steps use the modes already commanded."""
    c = DVMPC3P(preset("PTest4"), params)
    spy = _Spy(c.solver)
    c.solver = spy
    window = 0.03 + 1e-3 * np.arange(c.window_length)      # yd(t_k + j Ts), all different
    commanded = []
    for _ in range(3):
        commanded.append(c.step(_meas(y=0.03), window) - 1)
    prob = spy.prob
    assert prob.committed.tolist() == commanded[len(commanded) - 1 - d:len(commanded) - 1]
    np.testing.assert_array_equal(prob.yd, window[d + 1:d + 1 + c.config.Np])


# ------------------------------------------------------------------ bad input (clear errors)
def test_numpy_numbers_accepted_as_config_values():
    c = DVMPCConfig(Nm=np.int64(3), Ndelta=np.int32(2), Np=np.int64(6), w_bi=np.float32(0.5),
                    w_v=np.float64(1e-4), delay=np.int64(2))
    assert (c.Nm, c.Ndelta, c.Np, c.delay) == (3, 2, 6, 2)
    assert type(c.Nm) is int and type(c.w_bi) is float and c.w_bi == 0.5
    assert preset("PTest5", Nm=np.int64(5), Ndelta=np.int64(3)).Np == 15
    with pytest.raises(PneumpcConfigError, match="Nm"):
        DVMPCConfig(Nm=3.0)
    with pytest.raises(PneumpcConfigError, match="Nm"):
        DVMPCConfig(Nm=np.bool_(True))


@pytest.mark.parametrize("key", ["w_bi", "w_i", "w_v", "w_p", "w_cv"])
def test_weights_above_the_cap_rejected(key):
    DVMPCConfig(**{key: 1e100})
    with pytest.raises(PneumpcConfigError, match=f"{key} = 1e.*largest accepted weight 1e\\+100.*overflow"):
        DVMPCConfig(**{key: 1e308})


def test_solver_must_be_a_name():
    with pytest.raises(PneumpcConfigError, match=r"solver = \['bnb'\] is unknown.*'bnb', 'exhaustive', 'oracle'"):
        DVMPCConfig(solver=["bnb"])


def test_params_must_be_system_params():
    with pytest.raises(PneumpcConfigError, match="params must be a pneumpc.params.SystemParams.*dict"):
        DVMPC3P(preset("PTest4"), {})


@pytest.mark.parametrize("window,match", [
    (["a"] * 12, "could not read it as numbers"),
    ("0.05", "has 1 values"),
    (np.full(11, 0.05), "has 11 values; DVMPC3P needs exactly 12"),
    (np.full(13, 0.05), "has 13 values; DVMPC3P needs exactly 12"),
    (None, "has 1 values"),
])
def test_bad_setpoint_window_raises(window, match):
    c = DVMPC3P(preset("PTest4"))
    with pytest.raises(PneumpcInputError, match=match):
        c.step(_meas(), window)


@pytest.mark.parametrize("meas", [None, object(), {"y": 0.05}])
def test_missing_measurement_falls_back_to_m1(meas):
    """D-C8 and docs: step() never raises for bad data; no measurement is bad data."""
    c = DVMPC3V(preset("VTest6"))
    assert c.step(meas, np.full(c.window_length, 0.08)) == 1
    assert "bad measurement" in c.last_solve.fallback and "has no" in c.last_solve.fallback
    assert c._cmd[-1] == 0
    c.step(_meas(), np.full(c.window_length, 0.08))
    assert c.last_solve.fallback == ""


# ------------------------------------------------------------------ the state at t_k
def _spied(ctrl):
    spy = _Spy(ctrl.solver)
    ctrl.solver = spy
    return spy


def test_velocity_after_a_rejected_sample_spans_the_elapsed_time():
    """y = 50, 51, NaN, 53 mm: the difference 53 - 51 mm spans 2 Ts, so v = 0.10 m/s
    (it used to be divided by one Ts: 0.20 m/s)."""
    c = DVMPC3P(preset("PTest4"))
    spy = _spied(c)
    w = np.full(c.window_length, 0.05)
    c.step(_meas(y=0.050), w)
    c.step(_meas(y=0.051), w)
    assert spy.prob.x0[L.X_V] == pytest.approx((0.051 - 0.050) / 0.01, rel=1e-12)
    assert c.step(_meas(y=math.nan), w) == 1
    c.step(_meas(y=0.053), w)
    assert spy.prob.x0[L.X_V] == pytest.approx((0.053 - 0.051) / (2 * 0.01), rel=1e-12)
    c.step(_meas(y=0.054), w)
    assert spy.prob.x0[L.X_V] == pytest.approx((0.054 - 0.053) / 0.01, rel=1e-12)


def test_measured_position_beyond_a_stop_is_clamped():
    """D-C3: y = -9 mm is plausible (within the 10 mm margin) but the prediction starts
    at the stop, y = 0, with no velocity into it; V_a = V_a0 > 0, and one M4 step
    (exhaust A) from 150 kPa gives Pa ~ 70 kPa (it used to give V_a ~ 0.9e-6 m^3 and
    Pa = -281 kPa). 70 kPa is below atmosphere: explicit Euler at Ts = 10 ms on the
    5 cm^3 dead volume overshoots (SPEC-conformant, docs/controllers.md section 6)."""
    from pneumpc.control.predict_nb import advance_nb

    c = DVMPC3P(preset("PTest4"))
    spy = _spied(c)
    w = np.full(c.window_length, 0.0)
    c.step(_meas(y=0.001, pa=1.5e5), w)
    c.step(_meas(y=-0.009, pa=1.5e5), w)
    x0 = spy.prob.x0
    assert c.last_solve.fallback == ""
    assert x0[L.X_Y] == 0.0 and x0[L.X_V] == 0.0
    out = np.empty(L.X_SIZE)
    advance_nb(x0, out, 3, L.DPC, c.mp, L.MODE_TABLE)
    assert out[L.X_PA] == pytest.approx(69968.7, abs=1.0)
    c.step(_meas(y=0.121), w)                 # beyond the far stop: clamped to y_max
    assert spy.prob.x0[L.X_Y] == 0.12


def test_sensor_lag_inversion_arithmetic():
    """D-C10 by hand: a = exp(-2 pi 5 Hz 0.01 s) = 0.7304026910486456;
    p = (160000 - a 150000) / (1 - a) = 150000 + 10000 / 0.2695973089513544
    = 187092.36 Pa (chamber A); chamber B unchanged at 150 kPa stays 150 kPa; the tank
    (VC) 200 -> 190 kPa gives 200000 - 10000 / 0.26959730895 = 162907.64 Pa."""
    c = DVMPC3V(preset("VTest6", sensor_lag_compensation=True))
    spy = _spied(c)
    c.step(_meas(pa=1.5e5, pt=2.0e5), np.full(c.window_length, 0.05))
    assert spy.prob.x0[L.X_PA] == 1.5e5                      # first sample: nothing to invert
    c.step(_meas(pa=1.6e5, pt=1.9e5), np.full(c.window_length, 0.05))
    x0 = spy.prob.x0
    assert c.last_solve.fallback == ""
    assert x0[L.X_PA] == pytest.approx(187092.36, abs=0.01)
    assert x0[L.X_PB] == pytest.approx(150000.0, rel=1e-12)
    assert x0[L.X_PT] == pytest.approx(162907.64, abs=0.01)


def test_observe_records_external_commands():
    """observe() (used for the VC pre-charge) updates the memory as step() would have
    had it chosen that mode: commanded history, pump switch, ARX input history."""
    c = DVMPC3V(preset("VTest6"))
    for _ in range(3):
        c.observe(_meas(n_a=4300.0), 1, True)
    assert list(c._cmd)[-3:] == [0, 0, 0] and list(c._pump)[-3:] == [1.0, 1.0, 1.0]
    # the first pump-on command (t_0) is in force from t_2 (d = 2): after three samples
    # only [t_2, t_3] had the pump on, ARX input index -1
    assert c._ua[:3].tolist() == [4300.0, 0.0, 0.0]
    assert c._committed_sp(0.0).tolist() == [1.0, 1.0, 0.0]
    assert c.last_solve.fallback == "" and c.last_solve.nodes == 0
    with pytest.raises(PneumpcInputError, match="mode"):
        c.observe(_meas(), 6)


def _memory(c):
    """Everything DVMPC remembers of past samples but the warm start (``_prev_seq``)."""
    return (list(c._cmd), list(c._pump), c._coil.tolist(), c._ua.tolist(), c._ub.tolist(),
            c._na.tolist(), c._nb.tolist(), c._acc_prev, c._p_prev.tolist(),
            c.estimator.velocity(0.051))


@pytest.mark.parametrize("cls,name,delay", [
    (DVMPC3P, "PTest5", None), (DVMPC3P, "PTest5", 0), (DVMPC3V, "VTest6", None),
    (DVMPC3V, "VTest6", 0)], ids=["DPC", "DPC-d0", "VC", "VC-d0"])
def test_overruled_leaves_the_memory_of_an_observed_m1(cls, name, delay):
    """An overrun (SPEC 13): step() decided, the rig applied M1 with the pumps off instead.
    overruled() leaves every memory as observe(M1) in place of that step() would have
    (d = 0: the coil estimate and ARX inputs the command put in force at once too), and the
    next decisions cost the same."""
    cfg = preset(name) if delay is None else preset(name, delay=delay)
    a, b = cls(cfg), cls(cfg)
    win = np.full(a.window_length, 0.09)           # far above: the controller moves
    replaced = []
    for k in range(8):
        m = _meas(t=k * 0.01, y=0.05 + 0.002 * k, pa=1.5e5 + 4e3 * k, pb=1.5e5 - 2e3 * k,
                  n_a=300.0 * k, n_b=100.0 * k)
        if k in (3, 5):
            replaced.append(a.step(m, win, pump_on=True))
            a.overruled(1, False)
            b.observe(m, 1, False)
        else:
            a.step(m, win, pump_on=True)
            b.step(m, win, pump_on=True)
            assert a.last_solve.cost == b.last_solve.cost, k
        assert _memory(a) == _memory(b), k
    assert any(r != 1 for r in replaced), replaced      # a real command was replaced
    with pytest.raises(PneumpcInputError, match="mode"):
        a.overruled(0)
