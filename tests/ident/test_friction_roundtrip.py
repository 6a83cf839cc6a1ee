"""Friction identification round trip (SPEC 8, 2.7).

Data: 300 s of the simulated friction runs (own cylinder simulation with
the published friction and Karnopp stick-slip; pressures 0.3 kPa RMS noise
after a one-sample lag; 3.175 um encoder). Criteria (issue #6, D-I5): the static
envelope is >= the true static friction at 100 % of positions and less
than 2 N above it; the
dynamic surfaces are within 10 % RMS of the true ones where data exist
(the populated (y, |v|) bins).
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.ident import fit_friction
from pneumpc.ident.friction import dynamic_terms
from pneumpc.models import dynamic_friction, friction_force, static_friction


@pytest.fixture(scope="module")
def fit(friction_data):
    return fit_friction(friction_data.frame)


def _holding_force(y, friction):
    """Largest |F_p| a stuck carriage resists: max(F_s, |F_d(y, 0+)|, |F_d(y, 0-)|) [N].

    The simulation's stick rule (``ident._mech``) breaks away only when the
    first sub-step accelerates against the dynamic friction at 0+-, so where
    the published |F_d(y, 0+-)| exceeds F_s (y > 0.076 m, and near y = 0 for
    v < 0; docs/decisions.md D-P3) the carriage holds more than F_s.
    """
    tiny = np.full_like(y, 1e-12)
    return np.maximum(static_friction(y, friction),
                      np.maximum(np.abs(dynamic_friction(y, tiny, friction)),
                                 np.abs(dynamic_friction(y, -tiny, friction))))


def test_static_envelope_never_underestimates(fit, friction_data):
    true = friction_data.truth["friction"]
    y = np.linspace(0.001, 0.119, 500)
    got = np.polyval(fit.params.static, y)
    excess = got - static_friction(y, true)
    # D-I5: the LP quadratic is >= the true F_s at 100 % of positions
    assert np.all(excess >= 0.0)
    # ... and not by much. Bound 2.0 N: the true holding force exceeds F_s by up to
    # 1.86 N near y_max (|F_dp(y, 0+)| > F_s there) and the envelope follows it; at the
    # other positions the excess is bin-maximum noise (0.3 kPa on each pressure is ~0.2 N
    # RMS of force; a bin maximum over hundreds of rest samples adds ~3 sigma). Measured
    # (seed 41): 0.30-1.52 N.
    assert np.all(excess < 2.0)
    # tighter, position by position: within 1.0 N of the holding force (measured -0.34..0.73 N)
    assert np.all(got - _holding_force(y, true) < 1.0)
    # and it lies on or above every envelope point (the LP constraint)
    assert np.all(np.polyval(fit.params.static, fit.envelope["y"]) >= fit.envelope["F"] - 1e-6)


@pytest.mark.parametrize("direction", ["pos", "neg"])
def test_dynamic_surfaces_within_10_percent(fit, friction_data, direction):
    true = friction_data.truth["friction"]
    b = getattr(fit, f"bins_{direction}")
    X = dynamic_terms(b["y"], b["v"])
    got = X @ np.asarray(getattr(fit.params, f"dynamic_{direction}"))
    ref = X @ np.asarray(getattr(true, f"dynamic_{direction}"))
    assert np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)) < 0.10
    assert b["F"].size >= 50


# interior points of the data's (y, v) domain (|v| <= 0.57 m/s in the populated bins)
FEED_POINTS = [(y, v) for y in (0.04, 0.06, 0.08) for v in (-0.3, -0.1, 0.1, 0.3)]


@pytest.mark.parametrize("y,v", FEED_POINTS)
def test_fit_feeds_the_friction_model(fit, friction_data, y, v):
    """identify -> simulate: FrictionParams goes straight into friction_force, and it is right.

    Moving (v != 0): the dynamic branch, within the 10 % criterion of the true
    surface (measured at these points: at most 6.2 %); F_p does not matter.
    """
    true = friction_data.truth["friction"]
    ref = friction_force(y, v, 0.0, true)
    for fp in (0.0, 3.0, -40.0):
        got = friction_force(y, v, fp, fit.params)
        assert got == pytest.approx(ref, rel=0.10)
        assert got == pytest.approx(dynamic_friction(y, v, fit.params))
    assert np.sign(got) == np.sign(v)  # friction opposes the motion


def test_fit_feeds_the_static_branch(fit, friction_data):
    """At v = 0 friction balances F_p up to the fitted F_s, then saturates there."""
    true = friction_data.truth["friction"]
    for y in (0.02, 0.06, 0.10):
        fs_fit = float(static_friction(y, fit.params))
        fs_true = float(static_friction(y, true))
        assert fs_true <= fs_fit < fs_true + 2.0  # see test_static_envelope_never_underestimates
        assert friction_force(y, 0.0, 0.5 * fs_true, fit.params) == pytest.approx(0.5 * fs_true)
        assert friction_force(y, 0.0, 50.0, fit.params) == pytest.approx(fs_fit)
        assert friction_force(y, 0.0, -50.0, fit.params) == pytest.approx(-fs_fit)


def test_spec_variant_runs_and_is_worse(friction_data, fit):
    """The literal SPEC 8 variant (low-pass on the acceleration only) is kept as an option."""
    spec = fit_friction(friction_data.frame, force_estimate="spec")
    assert spec.dynamic_pos_rmse_N > fit.dynamic_pos_rmse_N


@pytest.fixture(scope="module")
def dvmpc_data():
    """SPEC 6.4 friction experiment on the digital twin: eight DVMPC3V runs on VCPlant,
    controller friction 1 N sign(v); 0.3 kPa pressure noise behind the plant's 5 Hz RC filters."""
    from pneumpc.ident.experiments import simulate_friction_runs_dvmpc

    return simulate_friction_runs_dvmpc(seed=3)


def test_spec_experiment_on_the_plant(dvmpc_data):
    """identify on plant data: invert the 5 Hz RC filters (no extra shift); same criteria."""
    true = dvmpc_data.truth["friction"]
    assert dvmpc_data.frame["run"].nunique() == 8
    fit = fit_friction(dvmpc_data.frame, pressure_filter_hz=5.0, shift_samples=0)
    y = np.linspace(0.001, 0.119, 500)
    excess = np.polyval(fit.params.static, y) - static_friction(y, true)
    # 100 % at or above F_s (D-I5); the bound is looser than on the simple simulation (2 N)
    # because inverting the RC filters (p + tau dp/dt) amplifies the pressure noise that the
    # bin maxima pick up. Measured (seed 3): 1.16-1.89 N, the largest at y = 41 mm where the
    # holding force is F_s itself.
    assert np.all(excess >= 0.0) and np.all(excess < 2.5)
    for direction in ("pos", "neg"):
        b = getattr(fit, f"bins_{direction}")
        X = dynamic_terms(b["y"], b["v"])
        got = X @ np.asarray(getattr(fit.params, f"dynamic_{direction}"))
        ref = X @ np.asarray(getattr(true, f"dynamic_{direction}"))
        assert np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)) < 0.10


def test_runs_checked_one_by_one(dvmpc_data):
    """Time restarts at 0 in each run; a bad step inside a run is reported with its run."""
    from pneumpc.errors import PneumpcInputError

    f = dvmpc_data.frame.copy()
    assert (f.groupby("run")["time_s"].first() == 0.0).all()
    i = f.index[f["run"] == 5][100]
    f.loc[i, "time_s"] += 0.005
    with pytest.raises(PneumpcInputError, match="run 5"):
        fit_friction(f)


# --- stacked runs: each run is processed on its own ----------------------------------------

@pytest.fixture(scope="module")
def two_runs():
    """Run A and a very different run B (higher supply, other setpoints)."""
    from pneumpc.ident.experiments import simulate_friction_runs

    cols = ["time_s", "y_m", "pa_Pa", "pb_Pa"]
    a = simulate_friction_runs(duration_s=20.0, seed=1).frame[cols]
    b = simulate_friction_runs(duration_s=20.0, seed=2, supply_pressure=600e3).frame[cols]
    return a, b


@pytest.mark.parametrize("force_estimate", ["triangular", "lowpass", "spec"])
@pytest.mark.parametrize("shift,filter_hz", [(0, 5.0), (1, None), (4, None), (5, None), (5, 5.0)])
def test_runs_are_independent(two_runs, force_estimate, shift, filter_hz):
    """A's per-sample estimates are the same alone, stacked before B and stacked after B.

    Before the per-run processing, a shift of 4-5 samples took the last samples'
    pressures from the next run (the boundary mask covered only 3 samples), the
    pressure-filter inversion and the low-pass reached across the boundary.
    """
    import pandas as pd

    from pneumpc.ident.friction import friction_samples

    a, b = two_runs
    kw = dict(force_estimate=force_estimate, shift_samples=shift, pressure_filter_hz=filter_hz)
    alone = friction_samples(a, **kw)
    ab = friction_samples(pd.concat([a.assign(run=0), b.assign(run=1)], ignore_index=True), **kw)
    ba = friction_samples(pd.concat([b.assign(run=0), a.assign(run=1)], ignore_index=True), **kw)
    n = len(a)
    for col in ("fp_N", "ff_N", "v_m_s", "rest"):
        np.testing.assert_array_equal(ab[col].to_numpy()[:n], alone[col].to_numpy(), err_msg=col)
        np.testing.assert_array_equal(ba[col].to_numpy()[-n:], alone[col].to_numpy(), err_msg=col)
    # the last `shift` samples of a run have no force: no pressure from the next run fills them
    assert np.all(np.isnan(ab["fp_N"].to_numpy()[n - shift:n]))
    assert np.isfinite(ab["fp_N"].to_numpy()[n - shift - 1])


@pytest.mark.parametrize("shift", [0, 1, 2, 5])
def test_triangular_estimate_by_hand(two_runs, shift):
    """ff[k] = fp[k-1]/6 + 2 fp[k]/3 + fp[k+1]/6 - M (y[k+1] - 2 y[k] + y[k-1])/Ts^2, and NaN
    wherever one of the three forces is missing (it used to count a missing one as 0 N)."""
    from pneumpc.ident.friction import friction_samples

    a, _ = two_runs
    s = friction_samples(a, shift_samples=shift)
    fp, ff, y = s["fp_N"].to_numpy(), s["ff_N"].to_numpy(), a["y_m"].to_numpy()
    n = y.size
    k = np.arange(1, n - 1)
    want = fp[k - 1] / 6 + 2 * fp[k] / 3 + fp[k + 1] / 6 - 1.0 * (y[k + 1] - 2 * y[k] + y[k - 1]) / 0.01**2
    np.testing.assert_allclose(ff[k], want, rtol=1e-9, atol=1e-6, equal_nan=True)
    assert np.isnan(ff[0]) and np.isnan(ff[-1])
    assert np.isnan(ff[n - shift - 1 : n]).all() if shift >= 1 else np.isfinite(ff[n - 2])
    assert np.isfinite(ff[n - shift - 2])


def test_stacked_fit_with_the_largest_shift(two_runs):
    """A stacked table fits with shift 5; validation windows skip the samples without a force."""
    import pandas as pd

    a, b = two_runs
    stacked = pd.concat([a.assign(run=0), b.assign(run=1)], ignore_index=True)
    fit = fit_friction(stacked, shift_samples=5)
    assert np.isfinite(fit.validation_rmse_mm) and fit.n_moving > 0
