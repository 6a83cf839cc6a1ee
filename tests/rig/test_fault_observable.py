"""observable_from: when an injected fault can first show in a residual (issue 19, D-DG5)."""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.rig.faults import observable_from, parse_fault

TS = 0.01
T = np.arange(300) * TS


def _modes(*spans):
    """Mode per sample: M1 except (mode, from_s, to_s) spans."""
    m = np.ones(T.size, dtype=int)
    for mode, a, b in spans:
        m[(T >= a - 1e-9) & (T < b - 1e-9)] = mode
    return m


def _obs(spec, circuit, mode, pump=None, y=None):
    f = parse_fault(spec, circuit)
    pump = np.zeros(T.size, dtype=bool) if pump is None else pump
    y = np.zeros(T.size) if y is None else y
    return observable_from(f, circuit, T, mode, pump, y, f.start_s, f.start_s + f.duration_s)


def test_a_stuck_closed_valve_shows_when_asked_to_open():
    m = _modes((2, 1.6, 1.7), (4, 2.0, 2.1))
    assert _obs("stuck-closed:CV1:1:1.5", "DPC", m) == pytest.approx(0.6)
    assert _obs("stuck-closed:EV1:1:1.5", "DPC", m) == pytest.approx(1.0)
    assert _obs("stuck-closed:CV2:1:1.5", "DPC", m) is None              # never asked: latent
    assert _obs("stuck-closed:EV1:1:0.5", "DPC", m) is None              # asked after the window


def test_a_failed_pump_shows_when_asked_to_run():
    m = _modes((3, 1.25, 1.3))
    assert _obs("pump-fail:B:1:1.5", "DPC", m) == pytest.approx(0.25)
    assert _obs("pump-fail:A:1:1.5", "DPC", m) is None
    pump = (T >= 1.4) & (T < 1.5)                                         # VC: the pump switch
    assert _obs("pump-fail:A:1:1.5", "VC", _modes(), pump) == pytest.approx(0.4)


def test_dpc_charge_valve_stuck_open_shows_while_its_pump_spins_down():
    m = _modes((2, 0.5, 0.6), (2, 1.5, 1.55))
    # CV1 closes at 1.55 s with pump A still turning: from there; before, the last use (0.6 s)
    # was more than the spin-down ago
    assert _obs("stuck-open:CV1:1:1.5", "DPC", m) == pytest.approx(0.55)
    assert _obs("stuck-open:CV2:1:1.5", "DPC", m) is None
    # VC: the tank is behind a charge valve, an exhaust valve vents: at once
    assert _obs("stuck-open:CV1:1:1.5", "VC", m) == 0.0
    assert _obs("stuck-open:EV1:1:1.5", "DPC", m) == 0.0                # pressures not given
    # given the pressures: an exhaust valve stuck open vents only a chamber above atmosphere
    f = parse_fault("stuck-open:EV2:1:1.5", "VC")
    pb = np.where(T < 1.3, 101325.0 + 1000.0, 101325.0 + 50_000.0)
    ones = np.zeros(T.size)
    assert observable_from(f, "VC", T, m, ones, ones, 1.0, 2.5, pb, pb) == pytest.approx(0.3)
    assert observable_from(f, "VC", T, m, ones, ones, 1.0, 2.5, pb, np.full(T.size, 101325.0)) is None


def test_a_frozen_position_shows_when_the_carriage_moves():
    y = np.where(T < 1.8, 0.05, 0.05 + (T - 1.8) * 0.01)
    assert _obs("stuck:y:1:1.5", "DPC", _modes(), y=y) == pytest.approx(0.82, abs=0.011)
    assert _obs("stuck:y:1:0.5", "DPC", _modes(), y=y) is None
    # other sensor faults and leaks act at once; a link fault is not judged here
    for spec in ("stuck:pa:1:1.5", "drift:y:1:1.5:0.004", "dropout:pb:1:1.5", "leak:rod:1:1.5:10"):
        assert _obs(spec, "DPC", _modes()) == 0.0, spec
    assert _obs("comms-loss:link:1:0.5", "DPC", _modes()) is None
