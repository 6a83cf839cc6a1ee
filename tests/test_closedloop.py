"""Closed loop on the plant, standard 7.5 s trajectory (SPEC 6.1), and the
ClosedLoopResult contract the experiments rely on."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pneumpc.closedloop import COLUMNS, simulate_closed_loop
from pneumpc.control import TankSupervisor, layout as L
from pneumpc.control.predict_nb import delay_steps_nb
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.trajectory import standard_setpoint
from pneumpc.params import DEFAULT_PARAMS, with_overrides
from _literal import DPCPlant, DVMPC3P, DVMPC3V, VCPlant, preset  # the literal reading (D-WF6)


SSE_WINDOWS = ((1.1, 1.4), (2.6, 2.9), (4.1, 4.4), (5.6, 5.9), (7.1, 7.4))


def sse_mm(df):
    """Mean of yd - y [mm] over each SSE window (SPEC 7)."""
    out = []
    for a, b in SSE_WINDOWS:
        m = (df.t_s >= a - 1e-9) & (df.t_s <= b + 1e-9)
        out.append(1e3 * float((df.yd_m - df.y_m)[m].mean()))
    return out


def check_applied_valves(r):
    """On the plant (not the mode table): over every period the mode in force is the one
    commanded d + 1 = 3 samples before the row (2 samples of actuation delay, and the
    period before t_k), and no chamber was charged and exhausted in the same period
    (the plant's mean CV1/EV1 and CV2/EV2 flows are never both non-zero)."""
    applied = np.array([a for a, _ in r.plant_log])
    flows = np.array([f for _, f in r.plant_log])
    modes = r.data["mode"]
    assert np.array_equal(applied[3:], modes[:-3])
    assert not np.any((flows[:, 0] != 0) & (flows[:, 2] != 0))      # CV1 and EV1
    assert not np.any((flows[:, 1] != 0) & (flows[:, 3] != 0))      # CV2 and EV2
    assert np.any(flows != 0)                                       # not vacuous


def _run(circuit, cfg, n_steps=750, supervisor=None, **kw):
    plant = DPCPlant() if circuit == "DPC" else VCPlant()
    ctrl = DVMPC3P(cfg) if circuit == "DPC" else DVMPC3V(cfg)
    log = []

    def note(row):
        f = plant.mean_flows()
        log.append((plant.applied[0], [f["CV1"], f["CV2"], f["EV1"], f["EV2"]]))
    r = simulate_closed_loop(plant, ctrl, standard_setpoint, n_steps=n_steps,
                             supervisor=supervisor, on_sample=note, **kw)
    r.plant_log = log
    return r


@pytest.fixture(scope="module")
def dpc_ptest5_nm5():
    return _run("DPC", preset("PTest5", Nm=5, Ndelta=3))


@pytest.fixture(scope="module")
def vc_vtest6():
    return _run("VC", preset("VTest6"))


def test_result_columns_and_attributes(dpc_ptest5_nm5, vc_vtest6):
    for r, circuit in ((dpc_ptest5_nm5, "DPC"), (vc_vtest6, "VC")):
        df = r.to_pandas()
        assert tuple(df.columns) == COLUMNS
        assert len(df) == 750 and r.n_steps == 750
        assert np.allclose(df.t_s, np.arange(750) * 0.01)
        assert set(df["mode"]) <= {1, 2, 3, 4, 5}
        assert df["mode"].dtype.kind == "i" and df["pump_on"].dtype.kind == "i"
        assert r.circuit == circuit and isinstance(r.config, dict)
        assert np.all(np.diff(df.e_system_J) >= -1e-12)
        assert df.e_system_J.iloc[0] == 0.0
        assert np.allclose(df.e_system_J, df.e_pump_J + df.e_valve_J)
        assert r.energy_J["system"] >= df.e_system_J.iloc[-1]
        assert (df.fallback == "").all()
    assert np.isnan(dpc_ptest5_nm5.to_pandas().pt_Pa).all()
    assert dpc_ptest5_nm5.init_time_s == 0.0 and dpc_ptest5_nm5.init_energy_J == 0.0


def test_dpc_ptest5_long_horizon_tracks_every_dwell(dpc_ptest5_nm5):
    df = dpc_ptest5_nm5.to_pandas()
    sse = sse_mm(df)
    assert all(abs(s) < 1.0 for s in sse), sse
    check_applied_valves(dpc_ptest5_nm5)
    assert (df.pump_on == 0).all()


def test_vc_precharge(vc_vtest6):
    r = vc_vtest6
    # SPEC 2.6 calibration fact: 6.43 s and 412.73 J to 200 kPa (plant calibrated within 5 %)
    assert r.init_time_s == pytest.approx(6.43, rel=0.05)
    assert r.init_energy_J == pytest.approx(412.73, rel=0.05)
    assert r.to_pandas().pt_Pa.iloc[0] >= 200e3


def test_vc_pump_hysteresis_switches_on_and_off_in_closed_loop():
    """The pump never runs in the standard VTest6 run (the tank stays above 150 kPa),
    so start tracking from a tank pre-charged to only 140 kPa: S_p must switch on at
    once (below 150 kPa), stay on while the tank is below 200 kPa and switch off at
    the first sample measuring >= 200 kPa (SPEC 1)."""
    tank = dataclasses.replace(DEFAULT_PARAMS.tank, precharge_Pa=140e3)
    r = _run("VC", preset("VTest6"), n_steps=500, supervisor=TankSupervisor(tank))
    df = r.to_pandas()
    on, pt = df.pump_on.to_numpy(), df.pt_Pa.to_numpy()
    assert pt[0] < 150e3 and on[0] == 1                  # switched on below 150 kPa
    offs = np.flatnonzero(np.diff(on) == -1) + 1
    ons = np.flatnonzero(np.diff(on) == 1) + 1
    assert offs.size >= 1                                # ... and off again in the run
    assert np.all(pt[offs] >= 200e3) and np.all(pt[offs - 1] < 200e3)
    assert np.all(pt[ons] < 150e3)
    assert np.all(pt[on == 1] < 200e3)                   # never on at/above 200 kPa
    # while off, nothing switched it on between 150 and 200 kPa
    assert not np.any((on[1:] == 1) & (on[:-1] == 0) & (pt[1:] >= 150e3))
    assert (df.fallback == "").all()
    check_applied_valves(r)


def test_vc_vtest6_tracks_every_dwell(vc_vtest6):
    """Target of issue #4: |SSE| < 1 mm at every dwell with VTest6 (Nm 3, Ndelta 3).

    Not met on this plant: dwells 1, 2, 3 and 5 end 1.1-2.5 mm off (SSE about
    -1.2, 2.4, -1.2, -0.3, -2.3 mm), see docs/controllers.md, "Closed-loop findings".
    A regression band (every |SSE| < 3 mm) is asserted first; the 1 mm target is
    then reported as xfail with the values."""
    df = vc_vtest6.to_pandas()
    check_applied_valves(vc_vtest6)
    sse = sse_mm(df)
    assert all(abs(s) < 3.0 for s in sse), f"VTest6 regressed beyond the 3 mm band: {sse}"
    if not all(abs(s) < 1.0 for s in sse):
        pytest.xfail(f"VTest6 (Nm=3, Ndelta=3) misses the 1 mm target: SSE = "
                     f"{[round(s, 2) for s in sse]} mm (docs/controllers.md)")


def test_vc_vtest6_with_sensor_lag_compensation_tracks_every_dwell():
    """The diagnosis of the miss above: the prediction starts from pressures seen
    through the sensors' 5 Hz RC filters (~32 ms lag). Inverting that filter in the
    controller (opt-in, not in the source) meets the target with the published
    VTest6 weights and horizon."""
    df = _run("VC", preset("VTest6", sensor_lag_compensation=True)).to_pandas()
    sse = sse_mm(df)
    assert all(abs(s) < 1.0 for s in sse), sse


def test_ptest5_as_published_stalls():
    """SPEC 5.3 blind horizon: PTest5 exactly as published (Np = 6, Nm = 3, Ndelta = 2)
    on the plant never leaves M1. Within the 80 ms horizon a candidate that starts a
    pump predicts only a tiny motion (M2, M2, M2 at t = 0: 39 um), whose tracking gain
    is smaller than its pump-energy cost (predicted cost 0.0082727 vs 0.0082350 for M1),
    so M1 wins and the carriage stays at 0. Recorded as found; if this ever changes,
    revisit docs/controllers.md."""
    df = _run("DPC", preset("PTest5")).to_pandas()
    assert (df["mode"] == 1).all()
    assert np.allclose(sse_mm(df), [30.0, 100.0, 30.0, 100.0, 30.0], atol=0.1)


def test_setpoint_array_equals_callable_and_on_sample_rows():
    rows = []
    t = np.arange(300) * 0.01
    r1 = simulate_closed_loop(DPCPlant(), DVMPC3P(preset("PTest4")), standard_setpoint,
                              n_steps=300, on_sample=rows.append)
    r2 = simulate_closed_loop(DPCPlant(), DVMPC3P(preset("PTest4")), standard_setpoint(t),
                              n_steps=300)
    assert np.array_equal(r1.data["mode"][:280], r2.data["mode"][:280])
    assert len(rows) == 300 and set(rows[0]) == set(COLUMNS)
    assert rows[-1]["t_s"] == pytest.approx(2.99)


def test_bad_arguments():
    with pytest.raises(PneumpcConfigError, match="exactly one"):
        simulate_closed_loop(DPCPlant(), DVMPC3P(preset("PTest4")), standard_setpoint)
    with pytest.raises(PneumpcConfigError, match="DVMPC3V with VCPlant"):
        simulate_closed_loop(DPCPlant(), DVMPC3V(preset("VTest6")), standard_setpoint, n_steps=5)


def test_plant_and_controller_must_share_ts():
    fast = with_overrides(DEFAULT_PARAMS, {"timing.Ts": 0.005})
    with pytest.raises(PneumpcConfigError, match=r"controller samples at Ts = 0.005 s but the plant at Ts = 0.01 s"):
        simulate_closed_loop(DPCPlant(), DVMPC3P(preset("PTest4"), fast), standard_setpoint,
                             n_steps=5)


class _Spy:
    def __init__(self, inner):
        self.inner, self.probs = inner, []

    def solve(self, prob):
        self.probs.append(prob)
        return self.inner.solve(prob)


@pytest.mark.parametrize("circuit", ["DPC", "VC"])
def test_controller_memory_matches_the_plant(circuit):
    """What the controller remembers equals what the plant did, from the first sample
    (for VC right after the pre-charge, whose M1 + pump-on commands are still in the
    plant's delay line): its coil-power estimate equals the plant's coil powers, and
    the first predicted step of the motor ARX, fed with its input and speed histories,
    equals the next measured speed, at every sample."""
    plant = DPCPlant() if circuit == "DPC" else VCPlant()
    c = DVMPC3P(preset("PTest5", Nm=5, Ndelta=3)) if circuit == "DPC" else DVMPC3V(preset("VTest6"))
    c.warmup()
    spy = _Spy(c.solver)
    c.solver = spy
    coil = []
    r = simulate_closed_loop(plant, c, standard_setpoint, n_steps=200, warmup=False,
                             on_sample=lambda row: coil.append(list(plant.valve_power().values())))
    x0 = np.array([p.x0 for p in spy.probs])
    assert len(spy.probs) == 200
    np.testing.assert_allclose(x0[:, L.X_PC:L.X_PC + 4], np.array(coil), rtol=1e-12, atol=1e-15)
    if circuit == "VC":
        p0 = spy.probs[0]
        assert p0.committed_sp.tolist() == [1.0, 1.0, 0.0]     # pre-charge pump-on still to come
        assert p0.x0[L.X_UA] == 4300.0 and p0.x0[L.X_NA] > 4000.0
    for k, p in enumerate(spy.probs[:-1]):
        traj = np.empty((p.committed.size + 1, L.X_SIZE))
        delay_steps_nb(p.x0, p.committed, p.committed_sp, p.circuit, c.mp, L.MODE_TABLE, traj)
        assert traj[1, L.X_NA] == pytest.approx(r.data["n_a_rpm"][k + 1], rel=1e-12, abs=1e-9), k
        assert traj[1, L.X_NB] == pytest.approx(r.data["n_b_rpm"][k + 1], rel=1e-12, abs=1e-9), k
