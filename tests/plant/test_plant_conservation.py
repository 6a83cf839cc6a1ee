"""Mass conservation, the exact tank, and the thermal option (SPEC 2.2, 2.3, 4).

Conserved quantity. The chamber equations of SPEC 2.2 use K at a fixed
temperature T (an adiabatic-type law), so ``P V / (R T)`` is *not* the air
mass in a chamber while it is compressed or expanded:
``d(PV)/dt = K R T mdot - (K - 1) P dV/dt``. The plant therefore integrates
each volume's air mass as its own state (``dm/dt`` = the same flows that
drive the pressures, integrated by the same RK4 stages), and the test is
that the integrated flows balance:
``Delta(m_a + m_b + m_t) = pumped_in - exhausted - leaked`` (to round-off).
The tank with ``n_tank = 1`` is isothermal, so there ``m_t = P_t V_t/(R T)``
holds exactly; with the thermal option ``P V = m R T_gas`` holds by
construction and T_gas -> T_wall as the heat transfer grows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.params import DEFAULT_PARAMS
from pneumpc.plant import PlantOptions
from _literal import DPCPlant, VCPlant  # the literal reading (D-WF6)


G = DEFAULT_PARAMS.geometry
GAS = DEFAULT_PARAMS.gas
V_TANK = G.V_t + G.V_t0


def _schedule(seed, n=400):
    rng = np.random.default_rng(seed)
    modes, pumps = [], []
    m = 1
    for k in range(n):
        if k % 6 == 0:
            m = int(rng.integers(1, 6))
        modes.append(m)
        pumps.append(bool((k // 80) % 2 == 0))
    return modes, pumps


def _balance(p):
    m = p.masses()
    total = m["chamber_a"] + m["chamber_b"] + m["tank"]
    lhs = total - m["initial"]
    rhs = m["pumped_in"] - m["exhausted"] - m["leaked"]
    scale = max(m["pumped_in"], m["exhausted"], m["initial"])
    return lhs, rhs, scale


@pytest.mark.parametrize("cls", [DPCPlant, VCPlant])
@pytest.mark.parametrize("opts", [
    PlantOptions(),
    PlantOptions(piston_leak_conductance=2e-11, rod_leak_conductance=5e-12),
    PlantOptions(thermal=True),
])
def test_mass_balance_over_an_open_loop_run(cls, opts):
    p = cls(options=opts)
    p.reset(y=0.05, pt=250e3) if cls is VCPlant else p.reset(y=0.05)
    for m, s in zip(*_schedule(3)):
        p.step(m, s)
    lhs, rhs, scale = _balance(p)
    ms = p.masses()
    assert ms["exhausted"] > 0 and ms["pumped_in"] > 0 and ms["leaked"] > 0
    assert abs(lhs - rhs) <= 1e-6 * scale
    assert abs(lhs - rhs) <= 1e-12 * scale  # in fact it holds to round-off


def test_isothermal_tank_mass_equals_pv_over_rt_exactly():
    p = VCPlant()  # n_tank = 1 (isothermal)
    p.reset(y=0.05)
    for m, s in zip(*_schedule(5, 600)):
        p.step(m, s)
        st = p.true_state()
        assert st["mt"] == pytest.approx(st["pt"] * V_TANK / (GAS.R * GAS.T), rel=1e-12)
    assert p.masses()["through_CV1"] != 0.0


def test_chamber_pv_is_not_mass_under_the_spec_k_law():
    # documents why mass is integrated separately: compression at fixed T with K
    p = DPCPlant()
    p.reset(y=0.05)
    for _ in range(40):
        p.step(2)
    s = p.true_state()
    V_b = G.A_b * (G.L - s["y"]) + G.V_b0
    pv_mass = s["pb"] * V_b / (GAS.R * GAS.T)
    assert pv_mass > s["mb"] * 1.01  # adiabatic-type compression: PV/(RT) overstates m


def test_thermal_with_infinite_heat_transfer_is_isothermal():
    opts = PlantOptions(thermal=True, chamber_heat_transfer=math.inf, tank_heat_transfer=math.inf)
    p = VCPlant(options=opts)
    p.reset(y=0.05, pt=300e3)
    for m, s in zip(*_schedule(9, 200)):
        p.step(m, s)
        st = p.true_state()
        for key in ("ta", "tb", "tt"):
            assert st[key] == pytest.approx(GAS.T, rel=1e-12)
        V_a = G.A_a * st["y"] + G.V_a0
        assert st["pa"] * V_a == pytest.approx(st["ma"] * GAS.R * GAS.T, rel=1e-12)


def test_thermal_compression_heats_then_cools_to_the_wall():
    p = DPCPlant(options=PlantOptions(thermal=True, chamber_heat_transfer=0.05))
    p.reset(y=0.05)
    for _ in range(30):
        p.step(2)
    hot = p.true_state()["tb"]  # B was compressed by the moving piston
    assert hot > GAS.T + 2.0
    for _ in range(500):
        p.step(1)
    assert abs(p.true_state()["tb"] - GAS.T) < 0.2 * (hot - GAS.T)


def test_thermal_with_no_heat_transfer_matches_the_spec_law_for_small_moves():
    # hA = 0 is adiabatic with the gas temperature as a state; SPEC 2.2 (fixed-T K law)
    # differs only through T_gas != T in the outflow, negligible for a sealed chamber
    base = DPCPlant()
    th = DPCPlant(options=PlantOptions(thermal=True, chamber_heat_transfer=0.0,
                                       rod_leak_conductance=0.0))
    base = DPCPlant(options=PlantOptions(rod_leak_conductance=0.0))
    for p in (base, th):
        p.reset(y=0.05, pa=150e3, pb=140e3)
        for _ in range(20):
            p.step(1)
    a, b = base.true_state(), th.true_state()
    assert b["y"] == pytest.approx(a["y"], abs=1e-9)
    assert b["pa"] == pytest.approx(a["pa"], rel=1e-9)
