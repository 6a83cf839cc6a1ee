"""The ControlLoop (DESIGN 1): the simulated closed loop driven by it is bit-identical to the
loop it replaced, the state machine and the stuck-sensor detector behave as documented."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _legacy_closedloop import legacy_simulate_closed_loop
from pneumpc.closedloop import simulate_closed_loop
from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.build import make_parts
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.loop import Command, ControlLoop, Controller, StuckSensorDetector, setpoint_windows
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.signals import OUTPUTS_OFF, Measurement, Outputs, check_measurement, outputs_for_mode

CASES = [
    ("PTest5", {"n_patterns": 1}),
    ("VTest6", {"n_patterns": 1}),
    ("PTest2", {"n_patterns": 1, "plant.noise_y": 2e-6, "plant.noise_p": 200.0}),
]


@pytest.mark.parametrize("name,sets", CASES, ids=[c[0] for c in CASES])
def test_simulate_closed_loop_is_bit_identical_to_the_legacy_loop(name, sets):
    cfg = apply_overrides(get_experiment(name), sets)
    results = []
    pre_calls = []
    for sim in (legacy_simulate_closed_loop, simulate_closed_loop):
        plant, ctrl, sup, sp = make_parts(cfg)
        kw = {}
        if sim is simulate_closed_loop and sup is not None:
            kw["on_precharge"] = lambda t, e: pre_calls.append((t, e))
        results.append(sim(plant, ctrl, sp, n_steps=60 if name == "PTest2" else cfg.n_steps,
                           supervisor=sup, **kw))
    old, new = results
    assert set(old.data) <= set(new.data)
    # no time budget: every solve is proven optimal, gap 0 (NaN where nothing was solved)
    solved = new.data["fallback"] == ""
    assert np.all(new.data["proven_optimal"][solved] == 1.0)
    assert np.all(new.data["solve_gap"][solved] == 0.0)
    assert np.all(np.isnan(new.data["proven_optimal"][~solved]))
    for c in old.data:
        if c == "solve_ms":          # wall time, not a result
            assert np.isnan(old.data[c]).sum() == np.isnan(new.data[c]).sum()
            continue
        assert old.data[c].dtype == new.data[c].dtype, c
        assert np.array_equal(old.data[c], new.data[c], equal_nan=old.data[c].dtype.kind == "f"), c
    assert (old.init_time_s, old.init_energy_J) == (new.init_time_s, new.init_energy_J)
    assert old.energy_J == new.energy_J
    assert old.config == new.config
    if name == "VTest6":
        assert old.init_time_s > 1.0           # a real pre-charge was compared
        assert pre_calls == [(new.init_time_s, new.init_energy_J)]
    assert np.any(old.data["mode"] != 1)       # the controller did something


def test_dvmpc_satisfies_the_controller_protocol():
    _, ctrl, _, _ = make_parts(get_experiment("PTest5"))
    assert isinstance(ctrl, Controller)
    assert not isinstance(object(), Controller)


def test_outputs_map_modes_both_ways():
    for m in range(1, 6):
        o = outputs_for_mode("DPC", m)
        assert o.mode() == m
        assert o.pump_a == (m == 2) and o.pump_b == (m == 3)
        v = outputs_for_mode("VC", m, pump_on=True)
        assert v.mode() == m and v.pump_a and not v.pump_b
    assert OUTPUTS_OFF.off and OUTPUTS_OFF.mode() == 1
    assert Outputs(cv1=True, ev1=True).mode() is None          # no mode opens both on A
    assert Outputs.from_bits([1, 0, 0, 0, 1, 0]) == outputs_for_mode("DPC", 2)


def test_check_measurement_names_the_bad_field():
    g = DEFAULT_PARAMS.geometry
    good = Measurement(0.0, 0.05, 2e5, 2e5, math.nan, 0.0, 0.0)
    assert check_measurement(good, y_min=g.y_min, y_max=g.y_max, has_tank=False) == ""
    assert "pt" in check_measurement(good, y_min=g.y_min, y_max=g.y_max, has_tank=True)
    bad = Measurement(0.0, 0.05, 5e6, 2e5, math.nan, 0.0, 0.0)
    assert "pa=5e+06" in check_measurement(bad, y_min=g.y_min, y_max=g.y_max, has_tank=False)
    assert "has no" in check_measurement(object(), y_min=0, y_max=1, has_tank=False)


def test_setpoint_windows_rows_equal_the_per_sample_evaluation():
    from pneumpc.experiments.trajectory import standard_setpoint

    Ts, W = 0.01, 12
    tab = setpoint_windows(lambda t: standard_setpoint(t, 1), 50, W, Ts)
    for k in (0, 7, 49):
        assert np.array_equal(tab[k], standard_setpoint(k * Ts + np.arange(W) * Ts, 1))
    arr = setpoint_windows([0.0, 0.01, 0.02], 4, 3, Ts)   # last value holds
    assert arr[3].tolist() == [0.02, 0.02, 0.02]
    with pytest.raises(PneumpcInputError, match="empty"):
        setpoint_windows([], 4, 3, Ts)


class _Fixed:
    """A minimal protocol controller: always M2; records what it was shown."""

    window_length = 3
    circuit = "VC"

    def __init__(self):
        self.observed = []
        self.last_solve = None

    def reset(self):
        self.observed.clear()

    def step(self, meas, window, pump_on=False):
        return 2

    def observe(self, meas, mode, pump_on=False):
        self.observed.append((mode, pump_on))


def test_state_machine_precharge_then_track_then_done():
    ctrl = _Fixed()
    loop = ControlLoop(ctrl, lambda t: 0.01 + 0 * t, n_steps=3, Ts=0.01, circuit="VC")
    loop.start()
    low = Measurement(0.0, 0.0, 1e5, 1e5, 1.5e5, 0.0, 0.0)
    high = Measurement(0.0, 0.0, 1e5, 1e5, 2.1e5, 0.0, 0.0)
    c = loop.decide(low)
    assert (c.phase, c.mode, c.pump_on, c.outputs.pump_a) == ("precharge", 1, True, True)
    assert ctrl.observed == [(1, True)]
    c = loop.decide(high)                    # target reached: tracking starts at this sample
    assert (c.phase, c.k, c.mode, c.yd) == ("track", 0, 2, 0.01)
    assert loop.precharge_time_s == 0.01
    s = loop.safe_command(high, "overrun")   # a rig-commanded safe sample counts as a sample
    assert s.outputs == OUTPUTS_OFF and s.k == 1 and s.fallback == "overrun"
    assert ctrl.observed[-1] == (1, False)
    loop.decide(high)
    assert loop.done
    with pytest.raises(PneumpcInputError, match="phase 'done'"):
        loop.decide(high)


def test_tracking_started_marks_only_the_first_tracking_sample():
    ctrl = _Fixed()
    loop = ControlLoop(ctrl, lambda t: 0.01 + 0 * t, n_steps=3, Ts=0.01, circuit="VC")
    loop.start()
    low = Measurement(0.0, 0.0, 1e5, 1e5, 1.5e5, 0.0, 0.0)
    high = Measurement(0.0, 0.0, 1e5, 1e5, 2.1e5, 0.0, 0.0)
    flags = [loop.decide(low).tracking_started, loop.decide(low).tracking_started]
    flags += [loop.decide(high).tracking_started, loop.decide(high).tracking_started]
    assert flags == [False, False, True, False]
    # a safe sample at the first tracking sample is the start of tracking too (rig loop)
    dpc = ControlLoop(_Fixed(), lambda t: 0.0 * t, n_steps=2, Ts=0.01, circuit="DPC")
    dpc.start()
    s = dpc.safe_command(None, "I/O error")
    assert s.tracking_started and s.k == 0
    assert not dpc.decide(high).tracking_started


def test_run_precharge_is_the_decide_rule_in_virtual_time():
    """run_precharge steps until the tank reads its target and leaves the loop tracking;
    the same measurements through decide() give the same pre-charge samples."""
    pts = iter([1.0e5, 1.4e5, 1.9e5, 2.0e5, 2.3e5])
    loop = ControlLoop(_Fixed(), lambda t: 0.0 * t, n_steps=2, Ts=0.01, circuit="VC")
    loop.start()
    applied = []

    def step(mode, pump_on):
        applied.append((mode, pump_on))
        return Measurement(0.0, 0.0, 1e5, 1e5, next(pts), 0.0, 0.0)

    m = loop.run_precharge(Measurement(0.0, 0.0, 1e5, 1e5, 0.9e5, 0.0, 0.0), step)
    assert m.pt == 2.0e5 and applied == [(1, True)] * 4
    assert loop.phase == "track" and loop.precharge_steps == 4 and loop.precharge_time_s == 0.04
    assert loop.supervisor.pump_on is False
    assert loop.run_precharge(m, step) is m and len(applied) == 4   # nothing left to pre-charge
    # the same readings through decide(): four pre-charge commands, then tracking
    ref = ControlLoop(_Fixed(), lambda t: 0.0 * t, n_steps=2, Ts=0.01, circuit="VC")
    ref.start()
    phases = [ref.decide(Measurement(0.0, 0.0, 1e5, 1e5, pt, 0.0, 0.0)).phase
              for pt in (0.9e5, 1.0e5, 1.4e5, 1.9e5, 2.0e5)]
    assert phases == ["precharge"] * 4 + ["track"]


def test_run_precharge_gives_up_after_max_precharge_s():
    from pneumpc.control import TankSupervisor
    from pneumpc.errors import SimulationError

    loop = ControlLoop(_Fixed(), lambda t: 0.0 * t, n_steps=2, Ts=0.01, circuit="VC",
                       supervisor=TankSupervisor(max_precharge_s=0.05))
    loop.start()
    m = Measurement(0.0, 0.0, 1e5, 1e5, 1e5, 0.0, 0.0)
    with pytest.raises(SimulationError, match="within 0.05 s"):
        loop.run_precharge(m, lambda mode, pump: m)
    assert loop.precharge_steps == 5


def test_default_supervisor_uses_the_given_thresholds():
    import dataclasses

    tank = dataclasses.replace(DEFAULT_PARAMS.tank, precharge_Pa=140e3)
    loop = ControlLoop(_Fixed(), lambda t: 0.0 * t, n_steps=2, Ts=0.01, circuit="VC", tank=tank)
    assert loop.supervisor.tank.precharge_Pa == 140e3
    assert ControlLoop(_Fixed(), [0.0], n_steps=1, Ts=0.01,
                       circuit="VC").supervisor.tank == DEFAULT_PARAMS.tank


def test_one_sample_count_rule():
    from pneumpc.errors import PneumpcConfigError
    from pneumpc.loop import n_samples

    assert n_samples(7.5, 0.01) == 751 and n_samples(88.5, 0.01) == 8851
    assert get_experiment("PTest5").n_steps == n_samples(7.5, 0.01)
    for bad in (0.0, -1.0, math.nan, math.inf, True, "7.5"):
        with pytest.raises(PneumpcConfigError, match="duration_s"):
            n_samples(bad, 0.01)


def test_stuck_position_is_detected_and_clears_when_the_reading_moves():
    det = StuckSensorDetector("DPC", DEFAULT_PARAMS, d=2)
    det.reset()
    y = 0.05
    reason = ""
    for k in range(40):   # y frozen while chamber A is charged to 6 bar: the force sweeps far
        m = Measurement(k * 0.01, y, 1e5 + k * 1.2e4, 1.0e5, math.nan, 0.0, 0.0)
        reason = det.update(m)
        det.commanded(2, False)
    assert reason.startswith("stuck sensor: y frozen at 50.0000 mm")
    m = Measurement(0.41, y + 3.175e-6, 6e5, 1.0e5, math.nan, 0.0, 0.0)
    assert det.update(m) == ""


def test_stiction_is_not_a_stuck_sensor():
    """A carriage held by stiction: y frozen, force changes less than the static friction
    band, mode M1 (pressures frozen too, but no valve in force moves them)."""
    det = StuckSensorDetector("DPC", DEFAULT_PARAMS, d=2)
    for k in range(200):
        m = Measurement(k * 0.01, 0.05, 2e5 + (k % 3), 2e5, math.nan, 0.0, 0.0)
        assert det.update(m) == ""
        det.commanded(1, False)
    # a frozen pa while M2 is in force (charging A) is stuck after n_pressure samples
    out = ""
    for k in range(15):
        out = det.update(Measurement(k * 0.01, 0.05 + k * 1e-5, 2.5e5, 2e5, math.nan, 0, 0))
        det.commanded(2, False)
    assert out.startswith("stuck sensor: pa frozen")


def test_loop_with_detector_commands_m1_on_a_stuck_sensor():
    _, ctrl, _, sp = make_parts(get_experiment("PTest5"))
    det = StuckSensorDetector("DPC", DEFAULT_PARAMS, d=ctrl.d)
    loop = ControlLoop(ctrl, sp, n_steps=100, Ts=0.01, circuit="DPC", detector=det)
    loop.start()
    cmds: list[Command] = []
    for k in range(80):   # y freezes at 4 mm from k = 30 while pa keeps rising (~135 N sweep)
        m = Measurement(k * 0.01, 4e-3 if k >= 30 else k * 1e-4, 1.2e5 + 1e4 * k, 1.1e5 + 7.0 * k,
                        math.nan, 0.0, 0.0)   # live pressures; only the encoder freezes
        cmds.append(loop.decide(m))
    assert all(c.fallback == "" for c in cmds[:55])
    assert cmds[-1].fallback.startswith("stuck sensor: y frozen")
    assert cmds[-1].mode == 1 and cmds[-1].info is None and cmds[-1].outputs.off


def test_simulate_closed_loop_counts_samples_by_the_one_rule():
    from pneumpc.loop import HoldController, n_samples
    from pneumpc.plant import make_plant

    plant = make_plant("DPC", DEFAULT_PARAMS)
    r = simulate_closed_loop(plant, HoldController("DPC", 0.01), [0.05], duration_s=0.05,
                             warmup=False)
    assert r.n_steps == n_samples(0.05, 0.01) == 6
    assert r.data["t_s"][-1] == pytest.approx(0.05)
    assert set(r.data["mode"]) == {1} and np.all(r.data["fallback"] == "")


class _Told(_Fixed):
    def __init__(self):
        super().__init__()
        self.overruled_with = []

    def overruled(self, mode, pump_on=False):
        self.overruled_with.append((mode, pump_on))


class _Memory:
    def __init__(self):
        self.log = []

    def update(self, meas, t_s=None):
        return [] if t_s is not None else ""

    def commanded(self, mode, pump_on):
        self.log.append(("commanded", mode, pump_on))

    def overruled(self, mode, pump_on):
        self.log.append(("overruled", mode, pump_on))

    def skip(self):
        self.log.append(("skip",))

    def reset(self):
        self.log.clear()

    def substitute(self, meas):
        return meas

    safe = False
    alarms = ()


def test_overruled_tells_what_was_told_the_command_and_nothing_after_a_safe_sample():
    ctrl, stuck, diag = _Told(), _Memory(), _Memory()
    loop = ControlLoop(ctrl, lambda t: 0.01 + 0 * t, n_steps=5, Ts=0.01, circuit="VC",
                       detector=stuck, diagnosis=diag)
    loop.start()
    low = Measurement(0.0, 0.0, 1e5, 1e5, 1.5e5, 0.0, 0.0)
    high = Measurement(0.0, 0.0, 1e5, 1e5, 2.1e5, 0.0, 0.0)
    loop.overruled()                                 # nothing decided yet: nothing to tell
    assert ctrl.overruled_with == [] and stuck.log == [] and diag.log == []
    loop.decide(low)                                 # pre-charge: M1 with the pump on
    loop.overruled(1, False)
    assert ctrl.overruled_with == [(1, False)]
    assert stuck.log[-1] == ("overruled", 1, False) and diag.log == []   # no residuals yet
    loop.decide(high)                                # tracking: the controller's M2
    assert diag.log == [("commanded", 2, False)]
    loop.overruled(1, False)
    assert ctrl.overruled_with[-1] == (1, False) and stuck.log[-1] == ("overruled", 1, False)
    assert diag.log[-1] == ("overruled", 1, False)
    loop.overruled(1, False)                         # told once per decision
    assert len(ctrl.overruled_with) == 2 and len(diag.log) == 2
    loop.safe_command(high, "overrun")               # already M1, outputs off: nothing to replace
    n = (len(ctrl.overruled_with), len(stuck.log), len(diag.log))
    loop.overruled(1, False)
    assert (len(ctrl.overruled_with), len(stuck.log), len(diag.log)) == n
    # a controller without the method (only the protocol's required part) is skipped
    loop2 = ControlLoop(_Fixed(), lambda t: 0.01 + 0 * t, n_steps=2, Ts=0.01, circuit="DPC")
    loop2.start()
    loop2.decide(high)
    loop2.overruled(1, False)
    assert loop2.k == 1


def test_stuck_sensor_detector_overruled_replaces_the_last_command():
    a, b = (StuckSensorDetector("DPC", DEFAULT_PARAMS, 2) for _ in range(2))
    for det, cmds in ((a, [(2, False), (4, False)]), (b, [(2, False), (1, False)])):
        for m, p in cmds:
            det.commanded(m, p)
    a.overruled(1, False)
    assert a._modes == b._modes
