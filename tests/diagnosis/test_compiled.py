"""The compiled detector equals its Python reference bit for bit (issue 19, D-DG10, SPEC 20).

The per-sample work of :class:`~pneumpc.diagnosis.ResidualGenerator` and
:class:`~pneumpc.diagnosis.FaultDetector` is compiled (``diagnosis/_kernel.py``); the Python
implementation it was ported from stays reachable as ``backend="python"``. The oracle: over
whole runs of the campaign's reference experiments (both circuits, fault-free and with faults,
the detector live in the loop so its reactions act), both backends are fed the same readings and
commands, and every residual, every ``z``, the generator's estimates and candidate choices, the
CUSUM maxima, every substituted reading and every alarm must be identical -- ``np.array_equal``,
not a tolerance. Bit-identity is what keeps the packaged ``thresholds.json`` valid without a
recalibration.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from pneumpc.diagnosis import FaultDetector, ResidualGenerator, load_thresholds, replay_alarms
from pneumpc.diagnosis.residuals import _PythonResidualGenerator, replay_residuals
from pneumpc.diagnosis.detector import _PythonFaultDetector
from pneumpc.errors import PneumpcConfigError
from pneumpc.params import DEFAULT_PARAMS


def _campaign(circuit: str) -> list[str]:
    """Every fault of the standard campaign but the comms faults (they need a link): among them
    stuck-open:EV1, pump-fail:A, spike:y, dropout:pb, and those whose reactions change the run
    (stuck:y: safe, outputs off; stuck:pa, dropout:pb: degrade, the model's estimate)."""
    from pneumpc.rig.campaign import campaign_faults

    return [f.spec for f in campaign_faults(circuit, 7.4 if circuit == "VC" else 1.0, 1.5)
            if not f.kind.startswith("comms")]


def _state(det) -> list[float]:
    """Everything a detector exposes after one update, as one row of floats."""
    g = det.gen
    vr = g.valve_rates
    return [*det.z.tolist(), *g.p_est, *g.exhaust_fraction.values(), *vr["pa"], *vr["pb"],
            g.speed_estimate("n_a"), g.speed_estimate("n_b"), *g.in_force.values(),
            *map(float, g.unambiguous.values()), float(g.gaps), float(g.pump_in_force()),
            *det.g_max.values(), float(det.safe), float(len(det.degraded))]


def _internals(det) -> tuple:
    """The decision tests' state: CUSUM statistics, pending jumps, motor trend, muting, and per
    channel and sign the evidence by context (in insertion order: the isolation takes the first
    maximum) and the valve hypotheses' misfits."""
    if isinstance(det, FaultDetector):       # the compiled one: read its arrays
        from pneumpc.diagnosis import _kernel as K

        DF, DI = det._DF.tolist(), det._DI.tolist()
        ev, hyp = [], []
        for i in range(6):
            ev.append([]), hyp.append([])
            for s in range(2):
                n = DI[K.DI_EVN + 2 * i + s]
                order = DI[K.DI_EVORD + 10 * i + 5 * s:K.DI_EVORD + 10 * i + 5 * s + n]
                ev[i].append([(K.CTX_NAMES[c], DF[K.DF_EV + 10 * i + 5 * s + c]) for c in order])
                o = K.DF_HYP + 20 * i + 10 * s
                hyp[i].append({K.CTX_NAMES[c]: [DF[o + 2 * c], DF[o + 2 * c + 1]] for c in range(5)
                               if DI[K.DI_HYPSET + 10 * i + 5 * s + c]})
        return (DF[K.DF_GP:K.DF_GP + 6], DF[K.DF_GM:K.DF_GM + 6], DF[K.DF_PEND:K.DF_PEND + 6],
                DF[K.DF_MLOW:K.DF_MLOW + 2], DI[K.DI_QUIET], DI[K.DI_YSAME],
                DI[K.DI_SAME:K.DI_SAME + 6], DI[K.DI_K], ev, hyp)
    return (list(det._gp), list(det._gm), list(det._pending), list(det._motor_low), det._quiet,
            det._y_same, list(det._same), det._k,
            [[list(e.items()) for e in ch] for ch in det._ctx],
            [[{k: list(v) for k, v in h.items()} for h in ch] for ch in det._hyp])


class _Tandem:
    """A ``diagnosis`` for :class:`~pneumpc.loop.ControlLoop` that runs both backends on the
    same readings and commands (the compiled one's reactions drive the loop) and records both."""

    def __init__(self, circuit, params, thresholds):
        self.det = {b: FaultDetector(circuit, params, thresholds, backend=b)
                    for b in ("numba", "python")}
        self.gen = {b: ResidualGenerator(circuit, params, backend=b) for b in ("numba", "python")}
        self.rows = {b: [] for b in self.det}
        self.r = {b: [] for b in self.det}
        self.subs = {b: [] for b in self.det}
        self.new = {b: [] for b in self.det}
        self.internals = {b: [] for b in self.det}

    def reset(self):
        for b in self.det:
            self.det[b].reset()
            self.gen[b].reset()

    def update(self, meas, t_s=None):
        for b in self.det:
            self.new[b].append(self.det[b].update(meas, t_s=t_s))
            self.rows[b].append(_state(self.det[b]))
            self.internals[b].append(_internals(self.det[b]))
            self.r[b].append(self.gen[b].update(meas))
        return self.new["numba"][-1]

    def substitute(self, meas):
        out = {b: self.det[b].substitute(meas) for b in self.det}
        for b in self.det:
            o = out[b]
            self.subs[b].append([o.t, o.y, o.pa, o.pb, o.pt, o.n_a, o.n_b])
        return out["numba"]

    def commanded(self, mode, pump_on):
        for b in self.det:
            self.det[b].commanded(mode, pump_on)
            self.gen[b].commanded(mode, pump_on)

    def skip(self):
        for b in self.det:
            self.det[b].skip()
            self.gen[b].skip(1, False)

    @property
    def safe(self):
        return self.det["numba"].safe

    @property
    def alarms(self):
        return self.det["numba"].alarms


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    bad = ~((a == b) | (np.isnan(a) & np.isnan(b)))
    k, j = np.argwhere(bad)[0]
    return f"sample {k}, column {j}: compiled {a[k, j]!r}, python {b[k, j]!r}"


def _run(circuit: str, spec: str | None, duration_s: float = 4.0) -> _Tandem:
    """The campaign's reference experiment on the in-process twin (as benchmarks/faults_offline.py
    and ``rig run --io sim`` step it) with the campaign's fault ``spec`` (its full spec, or
    KIND:TARGET for the first of that kind and target), 1 s into tracking for 1.5 s."""
    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.loop import ControlLoop, n_samples
    from pneumpc.rig.campaign import REFERENCE, campaign_faults
    from pneumpc.rig.twin import TwinRig

    cfg = get_experiment(REFERENCE[circuit])
    Ts = float(cfg.params.timing.Ts)
    t0 = 7.4 if circuit == "VC" else 1.0          # the fault clock runs from the first write
    faults = () if spec is None else tuple(
        f for f in campaign_faults(circuit, t0, 1.5)
        if spec in (f.spec, f"{f.kind}:{f.target}"))[:1]
    assert spec is None or faults, spec
    tw = TwinRig(circuit, cfg.params, cfg.plant, faults=faults, seed=cfg.seed,
                 delay_samples=int(cfg.params.timing.d_hw))
    _, ctrl, sup, sp = make_parts(cfg)
    tandem = _Tandem(circuit, cfg.params, load_thresholds(circuit))
    loop = ControlLoop(ctrl, sp, n_steps=n_samples(duration_s, Ts), Ts=Ts, circuit=circuit,
                       supervisor=sup, diagnosis=tandem)   # type: ignore[arg-type]
    loop.warmup()
    tw.reset()
    loop.start()
    pending = None
    while not loop.done:
        if pending is not None:
            tw.write(pending)
        pending = loop.decide(tw.tick()).outputs
    return tandem


def _assert_identical(t: _Tandem) -> None:
    for what in ("rows", "r", "subs"):
        a, b = (np.asarray(getattr(t, what)[k], float) for k in ("numba", "python"))
        assert a.shape == b.shape and a.shape[0] > 0
        assert np.array_equal(a, b, equal_nan=True), f"{what}: {_first_difference(a, b)}"
    a, b = t.internals["numba"], t.internals["python"]
    assert len(a) == len(b)
    bad = next((k for k in range(len(a)) if a[k] != b[k]), None)
    assert bad is None, f"decision state differs at sample {bad}: {a[bad]} != {b[bad]}"
    assert any(x[8] != [[[], []]] * 6 for x in a)       # the evidence was exercised
    assert t.new["numba"] == t.new["python"]            # every alarm, at the same sample
    assert t.det["numba"].alarms == t.det["python"].alarms
    assert t.det["numba"].degraded == t.det["python"].degraded


@pytest.mark.parametrize("circuit", ["DPC", "VC"])
def test_compiled_detector_equals_the_python_reference_over_whole_runs(circuit):
    base = _run(circuit, None)
    _assert_identical(base)
    assert base.alarms == []
    fired = set()
    faults = _campaign(circuit)
    assert {"stuck-open:EV1", "pump-fail:A", "spike:y", "dropout:pb"} <= {
        ":".join(f.split(":")[:2]) for f in faults}
    for spec in faults:
        t = _run(circuit, spec)
        _assert_identical(t)
        fired |= {(a.test, a.action) for a in t.alarms}
    # the runs exercised every test and every reaction (else the oracle would be weaker than it
    # claims): CUSUM, spike, flat line, missing; alarm, degrade, safe
    assert {tst for tst, _ in fired} == {"cusum", "spike", "flat", "missing"}, fired
    assert {act for _, act in fired} == {"alarm", "degrade", "safe"}, fired


def test_compiled_replay_equals_the_reference_on_the_recorded_modbus_log():
    """The rig log of tests/diagnosis/data (recorded over Modbus TCP): residuals and alarms of
    both backends, at the calibrated delay and at the controller's (where it raises one), with
    the rig's clock (D-DG8) and, made to skip, with a clock gap and a repeated reading."""
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE

    rows = list(csv.DictReader((Path(__file__).parent / "data" / "modbus_baseline_DPC.csv").open()))
    s = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}
    params = get_experiment(REFERENCE["DPC"]).params
    for d in (None, 1):
        a, b = (replay_residuals("DPC", s, params=params, d=d, backend=bk)
                for bk in ("numba", "python"))
        assert np.array_equal(a, b, equal_nan=True), _first_difference(a, b)
        al = [replay_alarms("DPC", s, params=params, d=d, backend=bk) for bk in ("numba", "python")]
        assert al[0] == al[1]
    assert al[0], "the controller's delay raises the recorded alarm (the oracle compares one)"
    ts = np.asarray(s["t_s"], float).copy()
    ts[100] = ts[99]                          # a reading read twice
    ts[200:] += 0.01                          # a lost sample
    al = [replay_alarms("DPC", s, params=params, t_s=ts, clock=True, backend=bk)
          for bk in ("numba", "python")]
    assert al[0] == al[1]


def test_backend_selects_the_implementation_and_rejects_unknown_names():
    P = DEFAULT_PARAMS
    assert type(ResidualGenerator("DPC", P)) is ResidualGenerator
    assert type(ResidualGenerator("DPC", P, backend="python")) is _PythonResidualGenerator
    assert type(FaultDetector("VC", P)) is FaultDetector
    assert type(FaultDetector("VC", P, backend="python")) is _PythonFaultDetector
    with pytest.raises(PneumpcConfigError, match="backend = 'cuda'"):
        FaultDetector("DPC", P, backend="cuda")
    with pytest.raises(PneumpcConfigError, match="backend = 'c'"):
        ResidualGenerator("DPC", P, backend="c")


def test_state_layouts_do_not_overlap():
    """The named slots of the kernels' flat state arrays are disjoint and inside their arrays."""
    from pneumpc.diagnosis import _kernel as K

    layouts = {
        "DF": ([(K.DF_GP, 6), (K.DF_GM, 6), (K.DF_EV, 60), (K.DF_HYP, 120), (K.DF_YLAST, 1),
                (K.DF_LAST, 6), (K.DF_MLOW, 2), (K.DF_PEND, 6), (K.DF_GMAX, 6), (K.DF_Z, 6)],
               K.DF_SIZE),
        "DI": ([(K.DI_EVN, 12), (K.DI_EVORD, 60), (K.DI_HYPSET, 60), (K.DI_SINCE, 12),
                (K.DI_YSAME, 1), (K.DI_SAME, 6), (K.DI_QUIET, 1), (K.DI_K, 1), (K.DI_DEG, 6),
                (K.DI_EMIT, 18), (K.DI_DEGR, 18), (K.DI_LIVE, 6)], K.DI_SIZE),
        "DP": ([(K.DP_SCALE, 6), (K.DP_H, 6), (K.DP_SPIKE, 6), (K.DP_FLAT, 6), (K.DP_NU, 1),
                (K.DP_TWO, 1)], K.DP_SIZE),
        "F": ([(K.F_PREV, 6), (K.F_PINV, 3), (K.F_ACC, 1), (K.F_Y2, 1), (K.F_TPREV, 1),
               (K.F_ESTY, 1), (K.F_PEST, 3), (K.F_EXF, 2), (K.F_VR, 8), (K.F_NPRED, 2),
               (K.F_RP, 30), (K.F_NOBS, 24)], K.F_U),
        "I": ([(K.I_HASPREV, 1), (K.I_HASRATES, 1), (K.I_SAMEPREV, 1), (K.I_NINIT, 2),
               (K.I_SP, 1), (K.I_INF, 3), (K.I_UNAMB, 3), (K.I_TRUST, 3), (K.I_GAPS, 1),
               (K.I_HEAD, 1), (K.I_ESTGAP, 1)], K.I_CMD),
    }
    for name, (slots, size) in layouts.items():
        slots = sorted(slots)
        for (a, n), (b, _) in zip(slots, slots[1:]):
            assert a + n <= b, (name, a, n, b)
        assert slots[-1][0] + slots[-1][1] <= size, name


@pytest.mark.parametrize("circuit", ["DPC", "VC"])
def test_overruled_equals_having_recorded_the_applied_command(circuit):
    """An overrun (SPEC 13): the detector was told the decided mode, the rig applied M1 with
    the pumps off. ``overruled`` then equals having been told M1 (residuals, statistics and
    every state array, bit for bit), on both backends, over a recorded rig log."""
    from pneumpc.diagnosis.residuals import _meas_rows
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE
    from pneumpc.signals import Measurement

    rows = list(csv.DictReader((Path(__file__).parent / "data" / "modbus_baseline_DPC.csv").open()))
    s = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}
    if circuit == "VC":                      # the same readings, a tank at 5 bar, the pump's
        s["pt_Pa"] = np.full(s["y_m"].size, 5.0e5)
        s["pump_on"] = (np.arange(s["y_m"].size) % 7 == 0).astype(float)
    y, pa, pb, pt, na, nb, mode, pump = _meas_rows(s)
    over: list[int] = []                     # up to 5 overruns, 30 samples apart at least
    for k in np.flatnonzero((mode != 1) | (pump != 0)).tolist():
        if k >= 30 and (not over or k - over[-1] >= 30) and len(over) < 5:
            over.append(k)
    assert len(over) >= 3, over
    params = get_experiment(REFERENCE[circuit]).params
    runs = {}
    for bk in ("numba", "python"):
        for how in ("overruled", "told M1"):
            det = FaultDetector(circuit, params, backend=bk)
            z = []
            for k in range(y.size):
                det.update(Measurement(k * det.Ts, y[k], pa[k], pb[k], pt[k], na[k], nb[k]))
                if k in over and how == "told M1":
                    det.commanded(1, False)
                else:
                    det.commanded(int(mode[k]), bool(pump[k]))
                    if k in over:
                        det.overruled(1, False)
                z.append(det.z.copy())
            runs[bk, how] = (np.array(z), np.array(_state(det)), _internals(det),
                             [a.to_dict() for a in det.alarms])
    for bk in ("numba", "python"):
        a, b = runs[bk, "overruled"], runs[bk, "told M1"]
        assert np.array_equal(a[0], b[0], equal_nan=True), bk
        assert np.array_equal(a[1], b[1], equal_nan=True) and a[2:] == b[2:], bk
    a, b = runs["numba", "overruled"], runs["python", "overruled"]
    assert np.array_equal(a[0], b[0], equal_nan=True) and a[3] == b[3]
    # and the replaced commands mattered: being told the decided modes gives other residuals
    det = FaultDetector(circuit, params)
    z = []
    for k in range(y.size):
        det.update(Measurement(k * det.Ts, y[k], pa[k], pb[k], pt[k], na[k], nb[k]))
        det.commanded(int(mode[k]), bool(pump[k]))
        z.append(det.z.copy())
    assert not np.array_equal(np.array(z), runs["numba", "overruled"][0], equal_nan=True)
