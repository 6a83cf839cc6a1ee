"""Convergence of the fixed-step RK4 integrator (SPEC 4; STYLE: measure the order).

A smooth run: VC, tank at 200 kPa, charging A from rest so the carriage
breaks away at t = 0 and keeps moving toward +y (no stick, no stop, every
valve pressure ratio stays above its b so the ISO 6358 branch never
switches, no laminar end-zone). On such a run the error against a fine
reference must fall like h^4.
"""

from __future__ import annotations

import numpy as np

from pneumpc.params import DEFAULT_PARAMS, with_overrides
from pneumpc.plant import PlantOptions, VCPlant

H = (1e-3, 0.5e-3, 0.25e-3)
H_REF = 0.0625e-3
INIT = dict(y=0.02, pa=130e3, pb=120e3, pt=200e3)


def _run(h):
    p = VCPlant(options=PlantOptions(sub_step_s=h))
    p.reset(**INIT)
    out = []
    for _ in range(15):
        p.step(2)
        s = p.true_state()
        assert not s["stuck"]
        out.append((s["y"], s["v"], s["pa"], s["pb"], s["pt"]))
    return np.array(out)


def test_rk4_order_on_a_smooth_run():
    ref = _run(H_REF)
    assert np.all(np.diff(ref[:, 0]) > 0)            # moved toward +y all along
    assert ref[-1, 0] - INIT["y"] > 0.02
    errs = np.array([np.abs(_run(h) - ref).max(axis=0) for h in H])
    orders = np.log2(errs[:-1] / errs[1:])
    # y, v, pa, pb, pt: each error shrinks ~16x per halving (order 4; 3.5..4.5 allowed
    # because the reference itself is only 16x finer than the finest step)
    assert np.all((orders > 3.5) & (orders < 4.5)), orders
    # at the default sub-step 0.5 ms the smooth-run error is far below the sensor
    # resolution: < 1e-9 m (encoder 3.2e-6 m) and < 0.01 Pa
    default = errs[1]
    assert default[0] < 1e-9 and np.all(default[2:] < 0.01)


def test_halving_the_default_sub_step_changes_little_on_a_run_with_events():
    # a violent run with every kind of event: breakaways, friction reversals, sticking,
    # exhausts held at the ISO 6358 choked/unchoked switch (smoothed by choke_blend).
    # Events are located inside the sub-step (regula falsi) with the discontinuous
    # branch pinned on each side; measured: halving 0.5 ms changes y by 0.77 um (1/4 encoder count) and the
    # pressures by < 5.1 Pa (docs/plant.md, convergence study)
    modes = ([2] * 8 + [1] * 8 + [5] * 6 + [3] * 10 + [4] * 6 + [1] * 12) * 3

    def run(h):
        p = VCPlant(options=PlantOptions(sub_step_s=h))
        p.reset(y=0.03, pt=300e3)
        rows = []
        for m in modes:
            p.step(m)
            s = p.true_state()
            rows.append((s["y"], s["pa"], s["pb"], s["pt"]))
        return np.array(rows)

    a, b = run(0.5e-3), run(0.25e-3)
    d = np.abs(a - b).max(axis=0)
    assert d[0] < 3.175e-6                 # below one encoder count
    assert np.all(d[1:3] < 20.0) and d[3] < 0.5


def test_order_is_kept_through_the_iso6358_jump_when_it_is_located():
    # choke_blend = 0 keeps SPEC 2.4's flow jump at r = b (C_choked != C_unchoked);
    # charging A from the 300 kPa tank crosses it at Pa = 150 kPa inside the first
    # period. The crossing is located as an event with the branch pinned on each side,
    # so the error still falls like h^4 (without that it would be first order).
    params = with_overrides(DEFAULT_PARAMS, {"timing.d_sw": 0, "timing.d_hw": 0})

    def run(h):
        p = VCPlant(params, PlantOptions(sub_step_s=h, choke_blend=0.0, friction_scale=0.0,
                                         rod_leak_conductance=0.0))
        p.reset(y=0.03, pt=300e3)
        rows = []
        for _ in range(3):
            p.step(2)
            s = p.true_state()
            rows.append((s["pa"], s["pb"], s["pt"]))
        return np.array(rows)

    ref = run(H_REF)
    assert ref[0, 0] > 150e3 > INIT["pa"]  # the switch was crossed
    errs = np.array([np.abs(run(h) - ref).max() for h in H])
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all(orders > 3.5), orders
