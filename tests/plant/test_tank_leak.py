"""The VC tank leak (``plant.tank_leak_conductance``, SPEC 4, 9 "idle time").

Oracle: a closed, isothermal tank (``n_tank = 1``, pump off, every valve
closed) leaking through a choked ISO 6358 orifice (``P_atm / P_t <= b``)
loses mass at ``C P_t rho0 sqrt(T0/T1)``, so

    dP_t/dt = -(R T C rho0 / V) P_t   =>   P_t(t) = P_0 exp(-t / tau),
    tau = V / (R T C rho0),  V = V_t + V_t0.

With C = 1e-10 m^3/(s Pa): tau = 2.01e-3 / (287 * 293.15 * 1e-10 * 1.185)
= 201.6 s, so from 300 kPa the tank holds 298.515 kPa after 1 s (worked by
hand, and the exponential evaluated in the test).
"""

from __future__ import annotations

import math

import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.plant import DPCPlant, PlantOptions, VCPlant
from pneumpc.plant.options import TANK_LEAK_CONDUCTANCE_STUDY

G = DEFAULT_PARAMS.geometry
GAS = DEFAULT_PARAMS.gas
V = G.V_t + G.V_t0


def _closed(c: float, p0: float, steps: int) -> VCPlant:
    p = VCPlant(options=PlantOptions(tank_leak_conductance=c))
    p.reset(y=0.05, pt=p0)
    for _ in range(steps):
        p.step(1, False)
    return p


def test_choked_tank_leak_decays_exponentially_as_worked_by_hand():
    c = 1e-10
    assert GAS.n_tank == 1.0 and GAS.T0 == GAS.T1  # isothermal tank, sqrt(T0/T1) = 1
    tau = V / (GAS.R * GAS.T * c * GAS.rho0)
    assert tau == pytest.approx(201.6, abs=0.1)  # by hand: 2.01e-3 / (287*293.15*1e-10*1.185)
    p = _closed(c, 300e3, 100)  # 1 s at Ts = 0.01 s; stays choked (P_t > P_atm / 0.5)
    pt = p.true_state()["pt"]
    assert pt == pytest.approx(300e3 * math.exp(-1.0 / tau), rel=1e-9)
    assert pt == pytest.approx(298.515e3, abs=5.0)
    m = p.masses()
    lost = (300e3 - pt) * V / (GAS.R * GAS.T)  # isothermal: m = P V / (R T)
    assert m["tank_leaked"] == pytest.approx(lost, rel=1e-9)
    assert m["tank"] == pytest.approx(m["initial"] - m["chamber_a"] - m["chamber_b"] - lost,
                                      rel=1e-12)


def test_tank_leak_closes_the_mass_balance_with_the_pump_and_valves_working():
    p = VCPlant(options=PlantOptions(tank_leak_conductance=5e-11))
    p.reset(y=0.05, pt=180e3)
    for k in range(300):
        p.step((1, 2, 1, 4, 3, 5)[(k // 15) % 6], (k // 60) % 2 == 0)
    m = p.masses()
    total = m["chamber_a"] + m["chamber_b"] + m["tank"]
    rhs = m["pumped_in"] - m["exhausted"] - m["leaked"] - m["tank_leaked"]
    assert m["tank_leaked"] > 0.0 and m["pumped_in"] > 0.0
    assert abs(total - m["initial"] - rhs) <= 1e-12 * max(m["pumped_in"], m["initial"])


def test_no_tank_leak_by_default_and_none_in_dpc():
    assert PlantOptions().tank_leak_conductance == 0.0
    p = _closed(0.0, 200e3, 50)
    assert p.true_state()["pt"] == 200e3 and p.masses()["tank_leaked"] == 0.0
    d = DPCPlant(options=PlantOptions(tank_leak_conductance=1e-10))
    d.reset(y=0.05)
    for _ in range(20):
        d.step(2)
    assert d.masses()["tank_leaked"] == 0.0  # DPC has no tank


def test_study_value_loses_about_a_kilopascal_a_minute_at_200_kPa():
    # D-S entry of docs/decisions.md: ~1.2 kPa/min at 200 kPa (unchoked, r = 0.507)
    p = _closed(TANK_LEAK_CONDUCTANCE_STUDY, 200e3, 6000)
    drop = 200e3 - p.true_state()["pt"]
    assert 1.0e3 < drop < 1.4e3


@pytest.mark.parametrize("bad", [-1e-12, float("nan")])
def test_bad_tank_leak_is_a_clear_error(bad):
    with pytest.raises(PneumpcConfigError, match="tank_leak_conductance"):
        PlantOptions(tank_leak_conductance=bad)
    with pytest.raises(PneumpcConfigError, match="tank_leak_b"):
        PlantOptions(tank_leak_b=1.5)
