"""Valve identification round trip (SPEC 8): recover the published valves from simulated rig data.

Tolerances (issue #6): C_choked and C_unchoked within 3 %, b within
+-0.02 for each of the four valves, from data with 0.5 kPa RMS pressure
noise. RMSPE must come out near the noise level (the model is exact),
well under the 1.5-2.7 kPa the source reports for its real rig.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.ident.valve import B_GRID, _runs, predict_receiver
from pneumpc.models import valve_mass_flow

CASES = [("A", "charge"), ("A", "exhaust"), ("B", "charge"), ("B", "exhaust")]


@pytest.mark.parametrize("pair,role", CASES)
def test_conductances_and_b_recovered(valve_fits, valve_data, pair, role):
    fit = getattr(valve_fits[pair], role)
    true = valve_data[pair].truth[role]
    assert fit.params.c_choked == pytest.approx(true.c_choked, rel=0.03)
    assert fit.params.c_unchoked == pytest.approx(true.c_unchoked, rel=0.03)
    assert abs(fit.params.b - true.b) <= 0.02 + 1e-12


@pytest.mark.parametrize("pair,role", CASES)
def test_rmspe_at_noise_level(valve_fits, pair, role):
    fit = getattr(valve_fits[pair], role)
    # 0.5 kPa white noise on the measured receiver pressure: RMSPE ~ 0.5 kPa
    assert 0.4 < fit.rmspe_train_kPa < 0.8
    assert 0.4 < fit.rmspe_val_kPa < 0.8


@pytest.mark.parametrize("pair,role", CASES)
def test_rmspe_curve_has_a_real_minimum(valve_fits, valve_data, pair, role):
    """The RMSPE-versus-b curve has an interior minimum that the data pin down.

    (b within +-0.02 of the truth is checked in test_conductances_and_b_recovered.)
    Measured: the curve 0.05 either side of its minimum is 1.8-6 % (charge) and
    80-94 % (exhaust) higher; the charge curves are shallow, so 1 % is required.
    """
    fit = getattr(valve_fits[pair], role)
    r = fit.rmspe_by_b_kPa
    j = int(np.nanargmin(r))
    assert 5 <= j < r.size - 5  # interior, with room on both sides
    assert np.isfinite(r[j - 5:j + 6]).all()
    assert r[j - 1] > r[j] and r[j + 1] > r[j]  # neighbours higher
    assert min(r[j - 5], r[j + 5]) > 1.01 * r[j]
    # the minimum is the fit the result reports, at the b it reports
    assert B_GRID[j] == fit.params.b and r[j] == pytest.approx(fit.rmspe_train_kPa, rel=1e-9)
    # and the optimiser got at least as close as the true valve does (measured: 0.3-4 Pa closer)
    d = valve_data[pair]
    f = d.frame
    flag = f[role].to_numpy()
    pred = predict_receiver(f.time_s.to_numpy(), f.p_supply_Pa.to_numpy(), f.p_receiver_Pa.to_numpy(),
                            flag, d.truth[role], role, volume=574e-6)
    train = np.zeros(len(f), dtype=bool)
    for a, z in _runs(flag > 0.5)[:2]:  # training cycles 1, 2; the phase's first sample is given
        train[a + 1:min(z + 1, len(f) - 1) + 1] = True
    rms_true_kPa = np.sqrt(np.mean((pred[train] - f.p_receiver_Pa.to_numpy()[train]) ** 2)) / 1e3
    assert r[j] <= rms_true_kPa + 1e-3


def test_fit_feeds_the_flow_model(valve_fits):
    """identify -> simulate: the fitted ValveParams go straight into valve_mass_flow."""
    fit = valve_fits["A"]
    got = valve_mass_flow(500e3, 200e3, fit.charge.params)
    ref = valve_mass_flow(500e3, 200e3, "CV1")
    assert got == pytest.approx(ref, rel=0.03)
    assert fit.charge.params.power_W == 2.88  # not identified: carried over


def test_names_and_params_dict(valve_fits):
    d = valve_fits["B"].to_params_dict()
    assert set(d["valves"]) == {"CV2", "EV2"}
    j = valve_fits["B"].to_dict()
    assert set(j["charge"]) >= {"c_choked", "c_unchoked", "b", "rmspe_train_kPa", "rmspe_val_kPa"}


def test_prediction_helper_matches_fit(valve_data, valve_fits):
    d = valve_data["A"].frame
    pred = predict_receiver(d.time_s.to_numpy(), d.p_supply_Pa.to_numpy(), d.p_receiver_Pa.to_numpy(),
                            d.charge.to_numpy(), valve_fits["A"].charge.params, "charge", volume=574e-6)
    m = np.isfinite(pred)
    rms = np.sqrt(np.mean((pred[m] - d.p_receiver_Pa.to_numpy()[m]) ** 2))
    assert rms < 800.0
