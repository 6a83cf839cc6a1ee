"""Shared simulated data sets for the identification round trips (built once per session).

Noise levels are those of :mod:`pneumpc.ident.experiments` (its defaults):
valve rig pressures 0.5 kPa RMS; pump test tank pressure 0.2 kPa, power
0.5 W, motor ARX equation noise 5 RPM RMS; friction runs pressures
0.3 kPa RMS after a one-sample sensor lag, 3.175 um encoder.
"""

from __future__ import annotations

import pytest

from pneumpc.ident import experiments as ex


@pytest.fixture(scope="session")
def valve_data():
    """Valve rig data for pair A (CV1/EV1) and pair B (CV2/EV2), published parameters."""
    return {pair: ex.simulate_valve_test(*names, seed=11 + i)
            for i, (pair, names) in enumerate(ex.VALVE_PAIRS.items())}


@pytest.fixture(scope="session")
def valve_fits(valve_data):
    from pneumpc.ident import fit_valve_pair

    return {pair: fit_valve_pair(d.frame, charge_name=ex.VALVE_PAIRS[pair][0],
                                 exhaust_name=ex.VALVE_PAIRS[pair][1])
            for pair, d in valve_data.items()}


@pytest.fixture(scope="session")
def pump_data():
    """PRBS tank-filling tests of pumps A and B (stop at 450 kPa)."""
    return {p: ex.simulate_pump_prbs(p, seed=21 + i) for i, p in enumerate("AB")}


@pytest.fixture(scope="session")
def arx_data():
    """80 s PRBS speed records of motors A and B (no pressure stop)."""
    return {p: ex.simulate_pump_prbs(p, seed=31 + i, stop_pressure=float("inf"))
            for i, p in enumerate("AB")}


@pytest.fixture(scope="session")
def friction_data():
    """300 s of simulated friction runs with the published friction."""
    return ex.simulate_friction_runs(seed=41)
