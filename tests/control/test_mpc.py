"""Conventional linear MPC baseline (SPEC 19): model, QP, modulator, safety, end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.sparse

from pneumpc.control.mpc import (
    ACTIVE_MODES,
    STATE_SCALE,
    MPCConfig,
    MPCController,
    QPProblem,
    continuous_dynamics,
    discretise,
    expm_small,
    input_bounds,
    jacobians,
    mode_energy,
    pwm_schedule,
)
from pneumpc.control.pid import PIDConfig, PIDPWMController
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.models import acceleration, dpa_dt, dpb_dt, friction_force, pneumatic_force
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.signals import Measurement

pytest.importorskip("osqp")

P = DEFAULT_PARAMS


def _reference_f(x, u):
    """dx/dt from the package's component models (SPEC 2.2, 2.7), not from mpc.py."""
    g, gas = P.geometry, P.gas
    y, v, pa, pb = x
    fp = float(pneumatic_force(pa, pb, g.A_a, g.A_b, gas.P_atm))
    ff = float(friction_force(y, v, fp, P.friction))
    return np.array([
        v, float(acceleration(fp, ff, g.M)),
        float(dpa_dt(pa, y, v, u[0], gas.K, gas.R, gas.T, g.A_a, g.V_a0)),
        float(dpb_dt(pb, y, v, u[1], gas.K, gas.R, gas.T, g.A_b, g.L, g.V_b0)),
    ])


STATES = [
    (0.02, 0.15, 2.1e5, 1.4e5), (0.06, -0.08, 1.5e5, 1.9e5), (0.11, 0.3, 3.0e5, 2.2e5),
    (0.005, -0.02, 1.2e5, 1.1e5), (0.09, 0.01, 1.8e5, 1.8e5),
]


@pytest.mark.parametrize("x", STATES)
def test_linearisation_matches_finite_differences_of_the_nonlinear_model(x):
    x = np.array(x)
    u = np.array([2e-4, -1e-4])
    f, jx, ju = jacobians(x, u, P)
    np.testing.assert_allclose(f, _reference_f(x, u), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(continuous_dynamics(x, u, P), f, rtol=1e-12)
    h = np.array([1e-7, 1e-7, 1.0, 1.0])     # away from v = 0: the dynamic friction is smooth
    for i in range(4):
        e = np.zeros(4)
        e[i] = h[i]
        fd = (_reference_f(x + e, u) - _reference_f(x - e, u)) / (2 * h[i])
        np.testing.assert_allclose(jx[:, i], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max() + 1e-9)
    for i in range(2):
        e = np.zeros(2)
        e[i] = 1e-7
        fd = (_reference_f(x, u + e) - _reference_f(x, u - e)) / 2e-7
        np.testing.assert_allclose(ju[:, i], fd, rtol=1e-6, atol=1e-3)


def test_at_rest_the_model_holds_where_static_friction_holds():
    # |F_p| below F_s(y): the nonlinear model (static branch) has no acceleration; so has the linear one
    x = np.array([0.06, 0.0, 1.5e5, 1.5e5 * P.geometry.A_a / P.geometry.A_b - 8e3])
    f, jx, _ = jacobians(x, np.zeros(2), P)
    np.testing.assert_allclose(f, _reference_f(x, np.zeros(2)), atol=1e-9)
    assert jx[1, 2] == pytest.approx(P.geometry.A_a / P.geometry.M)   # pressures still push


def test_discretisation_is_the_exact_zero_order_hold():
    meas = Measurement(0.0, 0.04, 2.0e5, 1.6e5, math.nan, 0.0, 0.0)
    ub = input_bounds(meas, "DPC", P)
    x0 = np.array([0.04, 0.05, 2.0e5, 1.6e5])
    m = discretise(x0, ub, 0.01, P)
    f0, jx, ju = jacobians(x0, np.zeros(2), P)
    G = np.array([[ub[0], 0, -ub[2], 0], [0, ub[1], 0, -ub[3]]])
    big = np.zeros((9, 9))
    big[:4, :4], big[:4, 4:8], big[:4, 8] = jx, ju @ G, f0
    E = scipy.linalg.expm(big * 0.01)          # unscaled, SciPy's Pade: an independent route
    np.testing.assert_allclose(m.Ad, E[:4, :4], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(m.Bd, E[:4, 4:8], rtol=1e-8, atol=1e-8 * np.abs(E[:4, 4:8]).max())
    np.testing.assert_allclose(m.g, E[:4, 8], rtol=1e-8, atol=1e-12)
    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.3, 4.0, 60.0):
        A = rng.normal(size=(9, 9)) * scale
        ref = scipy.linalg.expm(A)
        assert np.abs(expm_small(A) - ref).max() <= 1e-10 * np.abs(ref).max()


def test_bounds_follow_the_circuit_and_the_pressures():
    atm = P.gas.P_atm
    dpc = input_bounds(Measurement(0, 0.05, 2e5, 1.5e5, math.nan, 0, 0), "DPC", P)
    assert np.all(dpc > 0)
    # a pump at or above its stall pressure cannot charge; a chamber at atmosphere cannot exhaust
    stalled = input_bounds(Measurement(0, 0.05, 5.4e5, atm, math.nan, 0, 0), "DPC", P)
    assert stalled[0] == 0.0 and stalled[3] == 0.0 and stalled[1] > 0 and stalled[2] > 0
    # VC: a charge only from a tank above the chamber
    vc = input_bounds(Measurement(0, 0.05, 2.2e5, 1.5e5, 2.0e5, 0, 0), "VC", P)
    assert vc[0] == 0.0 and vc[1] > 0
    e = mode_energy(Measurement(0, 0.05, 2e5, 1.5e5, math.nan, 0, 0), "DPC", dpc, P)
    # DPC charge: pump (~100 W) + coil for 10 ms; exhaust: the coil only (SPEC 2.5)
    assert e[2] == pytest.approx(P.valves.EV1.power_W * 0.01) and e[0] > 0.3


# --------------------------------------------------------------------------
# the QP against an independent solve
# --------------------------------------------------------------------------


def _condensed_cost(duties, model, dx0, r, rdot, d_prev, energy, c):
    """The cost of the module docstring, in SI, by forward simulation of the model."""
    dx = dx0.copy()
    J = 0.0
    prev = d_prev
    for j in range(len(r)):
        d = duties[4 * j:4 * j + 4]
        dx = model.Ad @ dx + model.Bd @ d + model.g
        y, v = model.x0[0] + dx[0], model.x0[1] + dx[1]
        J += c.w_y * (r[j] - y) ** 2 + c.w_v * (rdot[j] - v) ** 2
        J += c.w_u * d @ d + c.w_du * (d - prev) @ (d - prev) + c.w_e * energy @ d
        prev = d
    return J


@pytest.mark.parametrize("seed", range(6))
def test_qp_solution_equals_an_independent_scipy_solve(seed):
    rng = np.random.default_rng(seed)
    N = 6
    cfg = MPCConfig(horizon=N, w_y=10 ** rng.uniform(5, 6.5), w_v=rng.choice([0.0, 50.0]),
                    w_u=10 ** rng.uniform(0, 2.5), w_du=10 ** rng.uniform(-1, 1),
                    w_e=rng.choice([0.0, 2.0]), qp_eps=1e-7, qp_max_iter=100000)
    circuit = ["DPC", "VC"][seed % 2]
    y = rng.uniform(0.01, 0.11)
    pa, pb = rng.uniform(1.2e5, 2.5e5, size=2)
    meas = Measurement(0.0, y, pa, pb, 2.0e5 if circuit == "VC" else math.nan, 0.0, 0.0)
    x0 = np.array([y, rng.uniform(-0.1, 0.1), pa, pb])
    ub = input_bounds(meas, circuit, P)
    model = discretise(x0, ub, 0.01, P)
    dx0 = np.array([rng.normal() * 1e-3, rng.normal() * 1e-2, rng.normal() * 3e3, rng.normal() * 3e3])
    r = y + rng.uniform(-0.03, 0.03) + np.cumsum(rng.normal(size=N)) * 1e-3
    rdot = np.gradient(r) / 0.01
    d_prev = rng.uniform(0, 0.25, size=4)
    energy = mode_energy(meas, circuit, ub, P)
    qp = QPProblem(N, cfg, polishing=True)
    qp.update(model, dx0 / STATE_SCALE, r, rdot, d_prev, energy)
    ok, duties, status, _, _ = qp.solve()
    assert ok and status == "solved", status
    z = duties.ravel()

    def cost(d):
        return _condensed_cost(d, model, dx0, r, rdot, d_prev, energy, cfg)

    def grad(d):  # central differences are exact for a quadratic (up to rounding)
        h = 1e-2
        eye = np.eye(d.size) * h
        return np.array([(cost(d + e) - cost(d - e)) / (2 * h) for e in eye])

    cons = [{"type": "ineq", "fun": (lambda d, j=j: 1.0 - d[4 * j:4 * j + 4].sum()),
             "jac": (lambda d, j=j: -np.eye(4 * N)[4 * j:4 * j + 4].sum(axis=0))} for j in range(N)]
    ref = scipy.optimize.minimize(cost, np.full(4 * N, 0.1), jac=grad, method="SLSQP",
                                  bounds=[(0, 1)] * (4 * N), constraints=cons,
                                  options={"ftol": 1e-10, "maxiter": 2000})
    assert ref.success, ref.message
    # same optimum: equal cost (the QP's duties feasible to its tolerance) and the same duties
    assert np.all(z >= -1e-6) and np.all(z <= 1 + 1e-6)
    assert np.all(duties.sum(axis=1) <= 1 + 1e-6)
    assert cost(np.clip(z, 0, 1)) == pytest.approx(ref.fun, rel=1e-5, abs=1e-6)
    np.testing.assert_allclose(z, ref.x, atol=2e-3)
    # and the QP's constraint rows reproduce the model (states = forward simulation)
    s = qp.last_x[:4 * N].reshape(N, 4) * STATE_SCALE
    dx = dx0.copy()
    for j in range(N):
        dx = model.Ad @ dx + model.Bd @ duties[j] + model.g
        np.testing.assert_allclose(s[j] / STATE_SCALE, dx / STATE_SCALE, rtol=1e-4, atol=1e-5)


def test_the_default_tolerance_is_close_to_the_exact_optimum():
    meas = Measurement(0.0, 0.05, 1.6e5, 1.7e5, math.nan, 0.0, 0.0)
    x0 = np.array([0.05, 0.0, 1.6e5, 1.7e5])
    model = discretise(x0, input_bounds(meas, "DPC", P), 0.01, P)
    r = np.full(20, 0.06)
    args = (model, np.zeros(4), r, np.zeros(20), np.zeros(4), np.zeros(4))
    exact = QPProblem(20, MPCConfig(qp_eps=1e-7, qp_max_iter=100000), polishing=True)
    exact.update(*args)
    default = QPProblem(20, MPCConfig())
    default.update(*args)
    (ok1, d1, *_), (ok2, d2, *_) = exact.solve(), default.solve()
    assert ok1 and ok2 and np.abs(d1 - d2).max() < 0.05


def test_shifted_primal_dual_warm_starts_reach_the_cold_exact_optimum():
    """D-B12: a sequence of related QPs (a drifting state and reference), each warm started from
    the previous solution shifted one step (primal and dual), solved with the controller's
    settings, gives the duties of a cold, polished 1e-6 solve of the same QP."""
    rng = np.random.default_rng(7)
    N = 20
    cfg = MPCConfig(w_u=30.0, pwm_period_s=0.05, w_du=0.1, w_e=30.0)       # the DPC-MPC weights
    warm = QPProblem(N, cfg)
    x0 = np.array([0.03, 0.0, 1.5e5, 1.5e5])
    target = 0.07
    prev_x0 = None
    for k in range(25):
        meas = Measurement(0.01 * k, x0[0], x0[2], x0[3], math.nan, 0.0, 0.0)
        ub = input_bounds(meas, "DPC", P)
        model = discretise(x0, ub, 0.01, P)
        r = np.full(N, target) if k < 12 else np.full(N, 0.02)            # a setpoint step at k = 12
        energy = mode_energy(meas, "DPC", ub, P)
        s0 = np.zeros(4)
        args = (model, s0, r, np.zeros(N), np.zeros(4), energy)
        warm.update(*args)                  # the controller's order: data, then the warm start
        if prev_x0 is not None:
            warm.warm_start_shifted((prev_x0 - x0) / STATE_SCALE, model, s0)
            assert warm.warm_y is not None and warm.warm_y.size == warm.m
            y = warm.last_y      # the shift: step j+1's multipliers become step j's, the last kept
            np.testing.assert_array_equal(warm.warm_y[:4 * (N - 1)], y[4:4 * N])
            np.testing.assert_array_equal(warm.warm_y[4 * (N - 1):4 * N], y[4 * (N - 1):4 * N])
            np.testing.assert_array_equal(warm.warm_y[8 * N:9 * N - 1], y[8 * N + 1:])
            # the warm start's states satisfy the new model rows exactly (A z = l = u there)
            A = scipy.sparse.csc_matrix((warm.Ax, warm.A.indices, warm.A.indptr), shape=warm.A.shape)
            resid = A @ warm.warm_x - warm.l
            assert np.abs(resid[:4 * N]).max() < 1e-9
            dw = warm.warm_x[4 * N:].reshape(N, 4)
            np.testing.assert_array_equal(dw[:-1], warm.last_x[4 * N:].reshape(N, 4)[1:])
        ok, d, status, _, _ = warm.solve()
        exact = QPProblem(N, cfg.replace(qp_eps=1e-6, qp_max_iter=100000), polishing=True)
        exact.update(*args)
        ok2, d2, status2, *_ = exact.solve()
        assert ok and ok2, (k, status, status2, x0)
        assert np.abs(d - d2).max() < 0.02, (k, np.abs(d - d2).max())
        # move the state a little along the first step's prediction (a plausible next sample)
        prev_x0 = x0
        x0 = x0 + model.Ad @ np.zeros(4) + model.Bd @ d[0] + model.g
        x0 = x0 + np.array([rng.normal() * 1e-4, rng.normal() * 1e-3, rng.normal() * 500, rng.normal() * 500])
        x0[0] = min(max(x0[0], 0.002), 0.118)


# --------------------------------------------------------------------------
# the modulator (the PID-PWM rule) and the controller
# --------------------------------------------------------------------------


def test_the_modulator_is_the_pid_pwm_rule_for_one_duty():
    for period, N in ((0.02, 2), (0.03, 3), (0.05, 5)):
        pid = PIDPWMController(PIDConfig(pwm_period_s=period), P, "DPC")
        for u in np.linspace(0, 1, 41):
            for i, mode in enumerate(ACTIVE_MODES):
                d = np.zeros(4)
                d[i] = u
                sched = pwm_schedule(d, N, 1)
                assert len(sched) == N
                assert sched.count(mode) == pid.pulse_samples(u)
                assert sched[:sched.count(mode)] == [mode] * sched.count(mode)  # on first, then M1


def test_the_modulator_shares_a_period_and_never_overruns_it():
    rng = np.random.default_rng(0)
    for _ in range(500):
        d = rng.dirichlet(np.ones(5))[:4]
        N = int(rng.integers(1, 8))
        s = pwm_schedule(d, N, int(rng.integers(1, N + 1)))
        assert len(s) == N and set(s) <= {1, 2, 3, 4, 5}
    assert pwm_schedule(np.array([0.5, 0, 0, 0.5]), 4, 1) == [2, 2, 5, 5]
    assert pwm_schedule(np.array([0.1, 0, 0, 0.0]), 3, 1) == [1, 1, 1]   # below half a sample


def _meas(t=0.0, y=0.03, pa=1.5e5, pb=1.5e5, pt=math.nan):
    return Measurement(t, y, pa, pb, pt, 0.0, 0.0)


def test_controller_pushes_towards_the_setpoint_and_records_the_qp():
    c = MPCController(MPCConfig(), P, "DPC")
    win = np.full(c.window_length, 0.06)
    modes = [c.step(_meas(t=0.01 * k), win) for k in range(3)]
    assert c.window_length == 2 + 20 + 1
    assert modes[0] in (2, 5)                       # +y: charge A or exhaust B
    info = c.last_solve
    assert info.qp_status == "solved" and info.qp_iter > 0 and info.qp_ms > 0 and info.fallback == ""
    assert info.solver == "mpc" and info.error_m == pytest.approx(0.03)
    c2 = MPCController(MPCConfig(), P, "DPC")
    assert c2.step(_meas(), np.full(c2.window_length, 0.0)) in (3, 4)


def test_overruled_mode_is_what_the_delay_compensation_replays():
    """An overrun (SPEC 13): the rig applied M1 instead of the chosen mode; the modes the
    prediction starts from (``_past``, ``predict_start``) are then the applied ones."""
    c = MPCController(MPCConfig(), P, "DPC")
    win = np.full(c.window_length, 0.06)
    chosen = c.step(_meas(), win)
    assert chosen in (2, 5) and list(c._past)[-1] == chosen
    c.overruled(1, False)
    assert list(c._past)[-1] == 1
    assert c.lookahead >= 1 and c._past.maxlen == c.lookahead
    pid = PIDPWMController(PIDConfig(), P, "DPC")        # a law that keeps no such record
    pid.step(_meas(), np.full(pid.window_length, 0.06))
    before = dict(vars(pid))
    pid.overruled(1, False)
    assert set(vars(pid)) == set(before) and pid._n_on == before["_n_on"]
    with pytest.raises(PneumpcInputError, match="mode"):
        c.overruled(7)


def test_qp_failure_gives_m1_and_is_recorded():
    c = MPCController(MPCConfig(qp_max_iter=10, qp_eps=1e-12), P, "VC")
    win = np.full(c.window_length, 0.09)
    mode = c.step(_meas(pt=2.0e5), win)
    assert mode == 1
    assert "QP not solved" in c.last_solve.fallback and "maximum iterations" in c.last_solve.qp_status
    # a bad measurement: M1 with the shared plausibility check's reason, no QP
    c2 = MPCController(MPCConfig(), P, "DPC")
    assert c2.step(_meas(y=float("nan")), np.full(c2.window_length, 0.05)) == 1
    assert c2.last_solve.fallback and c2.last_solve.qp_status == ""


@pytest.mark.parametrize("key, value, words", [
    ("horizon", 0, "horizon"), ("horizon", 500, "1..200"), ("w_y", 0.0, "w_y"), ("w_u", -1.0, "w_u"),
    ("w_e", float("nan"), "w_e"), ("pwm_period_s", 0.025, "whole number"), ("qp_max_iter", 5, "qp_max_iter"),
    ("sensor_lag_compensation", "yes", "true or false"),
])
def test_bad_settings_are_clear_errors(key, value, words):
    with pytest.raises(PneumpcConfigError, match=words):
        cfg = MPCConfig(**{key: value})
        MPCController(cfg, P, "DPC")


def test_controller_kind_mpc_in_experiments():
    cfg = apply_overrides(get_experiment("PTest5"), {"controller.kind": "mpc", "controller.horizon": 10})
    assert isinstance(cfg.controller, MPCConfig) and cfg.controller.horizon == 10
    with pytest.raises(PneumpcConfigError, match="unknown key 'controller.lam'.*horizon"):
        apply_overrides(cfg, {"controller.lam": 3.0})
    with pytest.raises(PneumpcConfigError, match="horizon"):
        apply_overrides(cfg, {"controller.horizon": -3})


@pytest.mark.parametrize("name", ["DPC-MPC", "VC-MPC"])
def test_pneumpc_run_makes_every_move_with_msse_at_most_2mm(name, tmp_path):
    """The issue's acceptance criterion through the command line, read from metrics.json."""
    from click.testing import CliRunner

    from pneumpc.cli import cli

    out = tmp_path / name
    res = CliRunner().invoke(cli, ["run", name, "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["controller"]["kind"] == "mpc"
    assert not m["stalled"] and "#" not in m["sse_flags"], m["sse_flags"]
    assert m["msse_mm"] is not None and m["msse_mm"] <= 2.0
    assert m["fallbacks"] == 0
