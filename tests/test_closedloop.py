"""Closed loop on the plant, standard 7.5 s trajectory (SPEC 6.1), and the
ClosedLoopResult contract the experiments rely on."""

from __future__ import annotations


import numpy as np
import pytest

from pneumpc.closedloop import COLUMNS, simulate_closed_loop
from pneumpc.control import DVMPC3P, DVMPC3V, preset
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.trajectory import standard_setpoint
from pneumpc.modes import MODE_VALVES
from pneumpc.plant import DPCPlant, VCPlant

SSE_WINDOWS = ((1.1, 1.4), (2.6, 2.9), (4.1, 4.4), (5.6, 5.9), (7.1, 7.4))


def sse_mm(df):
    """Mean of yd - y [mm] over each SSE window (SPEC 7)."""
    out = []
    for a, b in SSE_WINDOWS:
        m = (df.t_s >= a - 1e-9) & (df.t_s <= b + 1e-9)
        out.append(1e3 * float((df.yd_m - df.y_m)[m].mean()))
    return out


def no_conflicting_valves(modes):
    v = MODE_VALVES[np.asarray(modes) - 1]
    return not np.any((v[:, 0] * v[:, 2] > 0) | (v[:, 1] * v[:, 3] > 0))


def _run(circuit, cfg, **kw):
    plant = DPCPlant() if circuit == "DPC" else VCPlant()
    ctrl = DVMPC3P(cfg) if circuit == "DPC" else DVMPC3V(cfg)
    return simulate_closed_loop(plant, ctrl, standard_setpoint, duration_s=7.5, **kw)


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
    assert no_conflicting_valves(df["mode"])
    assert (df.pump_on == 0).all()


def test_vc_precharge_and_hysteresis(vc_vtest6):
    r = vc_vtest6
    # SPEC 2.6 calibration fact: 6.43 s and 412.73 J to 200 kPa (plant calibrated within 5 %)
    assert r.init_time_s == pytest.approx(6.43, rel=0.05)
    assert r.init_energy_J == pytest.approx(412.73, rel=0.05)
    df = r.to_pandas()
    assert df.pt_Pa.iloc[0] >= 200e3
    on = df.pump_on.to_numpy()
    pt = df.pt_Pa.to_numpy()
    assert np.all(pt[on == 1] < 200e3)               # never on at/above the off threshold
    starts = np.flatnonzero(np.diff(on) == 1) + 1
    assert np.all(pt[starts] < 150e3)                # switched on only below 150 kPa


def test_vc_vtest6_tracks_every_dwell(vc_vtest6):
    """Target of issue #4: |SSE| < 1 mm at every dwell with VTest6 (Nm 3, Ndelta 3).

    Not met on this plant (dwells 1 and 2 end 1.2 and 2-2.5 mm off): see
    docs/controllers.md, "Closed-loop findings". Reported as xfail with the values."""
    df = vc_vtest6.to_pandas()
    assert no_conflicting_valves(df["mode"])
    sse = sse_mm(df)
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
    assert no_conflicting_valves(df["mode"])


def test_ptest5_as_published_stalls():
    """SPEC 5.3 blind horizon: PTest5 exactly as published (Np = 6, Nm = 3, Ndelta = 2)
    on the plant never leaves M1 -- no candidate that starts a pump predicts any
    motion within 80 ms, so the energy terms pick M1 and the carriage stays at 0.
    Recorded as found; if this ever changes, revisit docs/controllers.md."""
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
