"""Friction identification round trip (SPEC 8, 2.7).

Data: 300 s of the simulated friction runs (own cylinder simulation with
the published friction and Karnopp stick-slip; pressures 0.3 kPa RMS noise
after a one-sample lag; 3.175 um encoder). Criteria (issue #6): the static
envelope is >= the true static friction at >= 95 % of positions; the
dynamic surfaces are within 10 % RMS of the true ones where data exist
(the populated (y, |v|) bins).
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.ident import fit_friction
from pneumpc.ident.friction import dynamic_terms
from pneumpc.models import friction_force, static_friction


@pytest.fixture(scope="module")
def fit(friction_data):
    return fit_friction(friction_data.frame)


def test_static_envelope_never_underestimates(fit, friction_data):
    true = friction_data.truth["friction"]
    y = np.linspace(0.001, 0.119, 500)
    above = np.polyval(fit.params.static, y) >= static_friction(y, true)
    assert above.mean() >= 0.95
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


def test_fit_feeds_the_friction_model(fit):
    """identify -> simulate: FrictionParams goes straight into friction_force."""
    f = friction_force(0.06, 0.2, 0.0, fit.params)
    assert np.isfinite(f) and f > 0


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
    assert (np.polyval(fit.params.static, y) >= static_friction(y, true)).mean() >= 0.95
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
