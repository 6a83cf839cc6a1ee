"""Plant interface, physics signs, stops, stick-slip, delays, sensors, bad input (SPEC 3, 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError, PneumpcInputError, SimulationError
from pneumpc.params import DEFAULT_PARAMS, with_overrides
from pneumpc.plant import Measurement, Plant, PlantOptions
from _literal import DPCPlant, VCPlant  # the literal reading (D-WF6)
from pneumpc.plant import _kernel as kn


G = DEFAULT_PARAMS.geometry
P_ATM = DEFAULT_PARAMS.gas.P_atm
RES = DEFAULT_PARAMS.timing.encoder_resolution


@pytest.mark.parametrize("cls", [DPCPlant, VCPlant])
def test_implements_plant_interface(cls):
    p = cls()
    assert isinstance(p, Plant)
    assert p.circuit == cls.__name__[:-5]
    m = p.reset()
    assert isinstance(m, Measurement) and m.t == 0.0 and m.y == G.y_min
    assert m.pa == P_ATM and m.pb == P_ATM
    assert math.isnan(m.pt) if cls is DPCPlant else m.pt == P_ATM
    m = p.step(1)
    assert m.t == pytest.approx(0.01) and p.time == pytest.approx(0.01)
    s = p.true_state()
    for key in ("t", "y", "v", "pa", "pb", "pt", "n_a", "n_b"):
        assert key in s
    e = p.energy()
    assert set(e) >= {"pump_A", "pump_B", "CV1", "CV2", "EV1", "EV2", "pump", "valve", "system"}
    assert p.n_sub * p.sub_step == pytest.approx(p.Ts)


def _run(p, modes, pump_on=False):
    ys, states = [], []
    for m in modes:
        meas = p.step(m, pump_on)
        ys.append(meas.y)
        states.append(p.true_state())
    return np.array(ys), states


@pytest.mark.parametrize("cls,init", [(DPCPlant, {}), (VCPlant, {"pt": 300e3})])
def test_charge_a_moves_positive_charge_b_moves_negative(cls, init):
    p = cls()
    p.reset(y=0.05, **init)
    ys, _ = _run(p, [2] * 40)
    assert ys[-1] > 0.05 + 1e-3          # M2 pushes toward +y
    p.reset(y=0.05, **init)
    ys, _ = _run(p, [3] * 40)
    assert ys[-1] < 0.05 - 1e-3          # M3 pushes toward -y


@pytest.mark.parametrize("pa,pb", [(P_ATM, P_ATM), (110e3, 110e3)])
def test_m1_below_static_friction_stays_exactly_still(pa, pb):
    # F_p = pa A_a - pb A_b - P_atm A_rod: 0 N and 0.28 N, both < F_s(0.06) = 1.95 N;
    # the rod leak lowers pb by ~0.2 kPa in 1 s (+0.07 N): still stuck
    p = DPCPlant()
    p.reset(y=0.06, pa=pa, pb=pb)
    y0 = p.true_state()["y"]
    _, states = _run(p, [1] * 100)
    assert all(s["y"] == y0 and s["v"] == 0.0 and s["stuck"] for s in states)


@pytest.mark.parametrize("cls,init", [(DPCPlant, {}), (VCPlant, {"pt": 400e3})])
def test_never_passes_the_hard_stops(cls, init):
    p = cls()
    p.reset(y=0.06, **init)
    ys, st = _run(p, ([2] * 5 + [5] * 5) * 20 + ([4] * 5 + [3] * 5) * 25)
    yt = np.array([s["y"] for s in st])
    assert yt.max() == G.y_max and yt.min() == G.y_min  # both stops reached, exactly
    assert np.all((yt >= G.y_min) & (yt <= G.y_max))
    assert np.all((ys >= G.y_min - RES) & (ys <= G.y_max + RES))
    # at the stop the velocity is zero
    assert all(s["v"] == 0.0 for s in st if s["y"] in (G.y_min, G.y_max))


@pytest.mark.parametrize("cls", [DPCPlant, VCPlant])
def test_energies_never_decrease(cls):
    rng = np.random.default_rng(1)
    p = cls()
    p.reset(y=0.05, pt=300e3) if cls is VCPlant else p.reset(y=0.05)
    prev = p.energy()
    for k in range(300):
        m = int(rng.integers(1, 6)) if k % 7 == 0 else m if k else 1
        p.step(m, bool(k % 50 < 25))
        e = p.energy()
        for key in e:
            assert e[key] >= prev[key], key
        prev = e
    assert prev["system"] > 0 and prev["valve"] > 0


@pytest.mark.parametrize("d_sw,d_hw", [(1, 1), (0, 0)])
def test_mode_acts_exactly_after_the_delay(d_sw, d_hw):
    params = with_overrides(DEFAULT_PARAMS, {"timing.d_sw": d_sw, "timing.d_hw": d_hw})
    d = d_sw + d_hw
    p = VCPlant(params)
    p.reset(y=0.05, pt=300e3)
    flows = []
    for k in range(6):
        p.step(2 if k == 0 else 1)
        flows.append(p.mean_flows()["CV1"])
    # CV1 flows only during [t_d, t_{d+1}): the period the mode commanded at t_0 is in force
    assert [f > 0 for f in flows] == [k == d for k in range(6)]
    # DPC: the pump flow appears the same way
    p = DPCPlant(params)
    p.reset()
    states = []
    for k in range(4):
        p.step(5 if k == 0 else 1)
        states.append(p.applied)
    assert [s[0] for s in states] == [5 if k == d else 1 for k in range(4)]


def test_vc_pump_switch_passes_the_same_delay():
    p = VCPlant()
    p.reset()
    speeds = [p.step(1, True).n_a for _ in range(5)]
    # S_p commanded at t_0 is applied from t_2 (u[2] = 4300); the ARX input delay of 2
    # samples puts it into n[4] = b0 * u[2] = 0.0143 * 4300 RPM (SPEC 2.6)
    assert speeds[:3] == [0.0] * 3
    assert speeds[3] == pytest.approx(0.0143 * 4300, rel=1e-12)


def test_pressure_sensor_is_a_5hz_first_order_lag():
    # chamber A closed and the carriage pressed against the extended stop: Pa is constant,
    # so the measured Pa is exactly 1 - exp(-t/tau) of the step, tau = 1/(2 pi 5 Hz)
    p = DPCPlant()
    p.reset(y=G.y_max, pa=300e3, pb=300e3, pa_meas=P_ATM, pb_meas=300e3)
    tau = 1.0 / (2 * math.pi * 5.0)
    t, frac = [0.0], [0.0]
    for _ in range(10):
        m = p.step(1)
        t.append(m.t)
        frac.append((m.pa - P_ATM) / (300e3 - P_ATM))
    expected = 1 - np.exp(-np.array(t) / tau)
    np.testing.assert_allclose(frac, expected, rtol=1e-9, atol=1e-12)
    assert np.interp(tau, t, frac) == pytest.approx(1 - math.exp(-1), abs=0.01)  # ~63 %
    assert p.true_state()["pa"] == 300e3


def test_measured_position_is_a_multiple_of_the_encoder_resolution():
    p = DPCPlant()
    p.reset(y=0.01)
    ys, st = _run(p, [2] * 40)
    counts = ys / RES
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert len(set(ys)) > 10
    assert np.max(np.abs(ys - np.array([s["y"] for s in st]))) <= RES / 2 * (1 + 1e-9)


def test_same_seed_same_noisy_run_bit_identical():
    opt = PlantOptions(noise_y=5e-6, noise_p=300.0, noise_n=5.0)

    def run(seed):
        p = VCPlant(options=opt)
        p.reset(seed=seed, pt=250e3, y=0.03)
        return np.array([list(p.step(m, True).__getattribute__(f) for f in ("y", "pa", "pb", "pt", "n_a"))
                         for m in [2] * 20 + [5] * 20])

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("mode", [0, 6, "M7", 2.5, math.nan, None, True])
def test_unknown_mode_is_rejected(mode):
    p = DPCPlant()
    with pytest.raises(PneumpcInputError, match="mode"):
        p.step(mode)


@pytest.mark.parametrize("flag", [math.nan, 2, "yes"])
def test_bad_pump_command_is_rejected(flag):
    with pytest.raises(PneumpcInputError, match="pump_on"):
        VCPlant().step(1, flag)


@pytest.mark.parametrize("kw,word", [
    ({"pa": -1.0}, "pa"), ({"pb": 0.0}, "pb"), ({"pt": math.nan}, "pt"),
    ({"y": -0.001}, "y"), ({"y": 0.121}, "y"), ({"speed": 3.0}, "speed"),
])
def test_invalid_initial_state_is_rejected(kw, word):
    with pytest.raises(PneumpcInputError, match=word):
        VCPlant().reset(**kw)


def test_dpc_has_no_tank():
    with pytest.raises(PneumpcInputError, match="tank"):
        DPCPlant().reset(pt=2e5)


def test_sub_step_must_fit_the_control_period():
    with pytest.raises(PneumpcConfigError, match="0.02"):
        PlantOptions(sub_step_s=0.02)
    params = with_overrides(DEFAULT_PARAMS, {"timing.Ts": 0.0005})
    with pytest.raises(PneumpcConfigError, match="0.001"):
        DPCPlant(params, PlantOptions(sub_step_s=0.001))
    with pytest.raises(PneumpcConfigError, match="0.0003"):
        DPCPlant(options=PlantOptions(sub_step_s=0.0003))


def test_blow_up_raises_simulation_error_with_last_good_state():
    # a 10^4-fold exhaust conductance on a 5 mL chamber: explicit RK overshoots below 0 Pa
    p = DPCPlant(options=PlantOptions(valve_conductance_scale=1e4, laminar_ratio=1.0))
    p.reset(pa=300e3)
    with pytest.raises(SimulationError) as info:
        for _ in range(5):
            p.step(4)
    good = info.value.last_good_state
    assert isinstance(good, dict) and all(math.isfinite(good[k]) for k in ("y", "pa", "pb"))
    assert good["pa"] > 0
    with pytest.raises(SimulationError):
        p.step(1)  # a failed plant must be reset
    p.reset()
    p.step(1)


def test_nan_in_state_is_caught_not_propagated():
    p = VCPlant()
    p.reset()
    p._x[kn.X_PT] = math.nan
    with pytest.raises(SimulationError, match="non-finite"):
        p.step(1, True)


def _held_at_friction_limit(leak):
    # VC, all valves closed, chambers elevated and balanced with F_p = 0.99 F_s(y)
    from pneumpc.models import static_friction

    y0, pb = 0.06, 300e3
    pa = (pb * G.A_b + P_ATM * G.A_rod + 0.99 * static_friction(y0)) / G.A_a
    p = VCPlant(options=PlantOptions(rod_leak_conductance=leak))
    p.reset(y=y0, pa=pa, pb=pb, pt=200e3)
    return np.array([_run(p, [1])[1][0]["y"] for _ in range(800)])


def test_rod_seal_leak_makes_a_held_position_creep_slowly():
    # docs/plant.md: C = 5e-13 m^3/(s Pa); measured mean creep 62 um/s here
    ys = _held_at_friction_limit(PlantOptions().rod_leak_conductance)
    rate = (ys[-1] - ys[199]) / 6.0            # mean over 2..8 s [m/s]
    assert 10e-6 < rate < 200e-6               # visible, but tens of um/s
    assert np.all(np.diff(ys) >= -1e-12)       # it creeps one way (B empties)
    still = _held_at_friction_limit(0.0)
    assert np.all(still == still[0])           # no leak: no drift at all


def test_mismatch_knobs_act_in_the_expected_direction():
    def moved(**kw):
        p = DPCPlant(options=PlantOptions(**kw))
        p.reset(y=0.02)
        _run(p, [2] * 25)
        return p.true_state()["y"] - 0.02

    base = moved()
    assert moved(mass_scale=3.0) < base            # heavier payload: slower
    assert moved(pump_flow_scale=1.3) > base       # stronger pump: faster
    assert moved(friction_scale=0.0) > base        # no friction: faster

    def vented(scale):
        p = VCPlant(options=PlantOptions(valve_conductance_scale=scale))
        p.reset(y=0.05, pa=300e3, pb=300e3)
        _run(p, [4] * 5)
        return p.masses()["exhausted_EV1"]

    assert vented(0.5) < vented(1.0) < vented(2.0)


# ------------------------------------------------------------------ ARX delay (review F1)
def _speeds_and_applied_inputs(p, cmds):
    """Step ``p`` through ``cmds`` ((mode, pump_on) pairs); return the measured speeds
    n[0..N] and the ARX inputs u_A, u_B in force in each period k = 0..N-1 [RPM]."""
    n = [(p.measure().n_a, p.measure().n_b)]
    u = []
    for m, s in cmds:
        meas = p.step(m, s)
        n.append((meas.n_a, meas.n_b))
        am, ap = p.applied
        if p.circuit == "DPC":
            u.append((4300.0 if am == 2 else 0.0, 4300.0 if am == 3 else 0.0))
        else:
            u.append((4300.0 if ap else 0.0, 0.0))
    return np.array(n), np.array(u)


@pytest.mark.parametrize("arx_delay", [2, 1, 0])
@pytest.mark.parametrize("cls", [DPCPlant, VCPlant])
def test_plant_speeds_equal_arx_simulate_on_the_applied_input(cls, arx_delay):
    from pneumpc.models.pump import arx_simulate

    params = with_overrides(DEFAULT_PARAMS, {"pumps.A.arx.delay": arx_delay,
                                             "pumps.B.arx.delay": arx_delay})
    rng = np.random.default_rng(3)
    cmds = [(int(rng.integers(1, 6)), bool(rng.integers(0, 2))) for _ in range(20)]
    cmds = [c for c in cmds for _ in range(int(rng.integers(1, 8)))][:120]
    p = cls(params)
    p.reset()
    n, u = _speeds_and_applied_inputs(p, cmds)
    for j, pump in enumerate((params.pumps.A, params.pumps.B)):
        ref = arx_simulate(u[:, j], pump.arx)           # n[k] for k = 0..N-1, zero history
        assert np.max(ref) > 1000.0 or (cls is VCPlant and j == 1)
        np.testing.assert_allclose(n[:-1, j], ref, rtol=1e-12, atol=1e-9)


def test_arx_delay_zero_puts_the_first_speed_step_at_the_sample_the_input_applies():
    # the reviewer's case: S_p commanded at t_0 is in force from t_2 (u[2] = 4300); with
    # ARX delay 0, n[2] = b0 u[2] = 0.0143 * 4300 = 61.49 RPM (with delay 2 it is n[4])
    params = with_overrides(DEFAULT_PARAMS, {"pumps.A.arx.delay": 0})
    p = VCPlant(params)
    p.reset()
    speeds = [p.step(1, True).n_a for _ in range(3)]  # n[1], n[2], n[3]
    assert speeds[0] == 0.0
    assert speeds[1] == pytest.approx(0.0143 * 4300, rel=1e-12)
    assert speeds[2] == pytest.approx(1.7770 * 0.0143 * 4300 + 0.0143 * 4300, rel=1e-12)


@pytest.mark.parametrize("cls,pump", [(DPCPlant, "A"), (DPCPlant, "B"), (VCPlant, "A")])
def test_arx_delay_zero_without_an_actuation_delay_is_refused(cls, pump):
    params = with_overrides(DEFAULT_PARAMS, {f"pumps.{pump}.arx.delay": 0,
                                             "timing.d_sw": 0, "timing.d_hw": 0})
    with pytest.raises(PneumpcConfigError, match=rf"pumps\.{pump}\.arx\.delay = 0"):
        cls(params)


def test_vc_ignores_pump_b_arx_delay():
    # VC has no pump B: its ARX delay of 0 is harmless without an actuation delay
    params = with_overrides(DEFAULT_PARAMS, {"pumps.B.arx.delay": 0,
                                             "timing.d_sw": 0, "timing.d_hw": 0})
    p = VCPlant(params)
    p.reset()
    assert p.step(1, True).n_a == 0.0


# ------------------------------------------------------------------ measure() (review F2)
def test_measure_returns_the_current_reading_without_stepping_or_drawing_noise():
    opt = PlantOptions(noise_y=5e-6, noise_p=300.0, noise_n=5.0)
    a, b = VCPlant(options=opt), VCPlant(options=opt)
    m0 = a.reset(seed=4, pt=250e3, y=0.03)
    b.reset(seed=4, pt=250e3, y=0.03)
    assert a.measure() == m0
    for k in range(15):
        ma = a.step(2, True)
        assert a.measure() == ma and a.measure() == ma   # same reading, no new noise
        assert a.time == pytest.approx((k + 1) * 0.01)   # and no stepping
        assert b.step(2, True) == ma                      # b never called measure()


def test_plant_base_measure_is_additive_and_names_the_backend():
    class Rig(Plant):
        circuit = "DPC"

        def reset(self, **initial):
            return None

        def step(self, mode, pump_on=False):
            return None

        @property
        def time(self):
            return 0.0

        def energy(self):
            return {}

        def true_state(self):
            return {}

    with pytest.raises(NotImplementedError, match="Rig"):
        Rig().measure()  # an older backend still instantiates; measure() says what to do


def test_the_noise_seed_is_the_plants_not_a_patched_reset():
    """make_parts seeds the plant through its constructor (DESIGN 6: no instance patching)."""
    import dataclasses

    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.plant import make_plant

    cfg = apply_overrides(get_experiment("PTest2"), {"plant.noise_y": 2e-6, "seed": 7})
    plant = make_parts(cfg)[0]
    assert "reset" not in vars(plant) and plant.seed == 7
    ref = make_plant("DPC", cfg.params, cfg.plant)
    a = [plant.reset()] + [plant.step(2) for _ in range(3)]
    b = [ref.reset(seed=7)] + [ref.step(2) for _ in range(3)]
    c = [ref.reset()] + [ref.step(2) for _ in range(3)]        # the default seed is 0
    assert a == b and a != c
    with pytest.raises(PneumpcInputError, match="seed = 'x'"):
        make_plant("DPC", seed="x")
    assert dataclasses.is_dataclass(a[0])


@pytest.mark.parametrize("circuit", ["DPC", "VC"])
def test_snapshot_and_restore_repeat_the_same_steps_exactly(circuit):
    """snapshot() / restore(): what-if steps from a point, then back (issue 19's per-command
    latency); with sensor noise on and the plant-only lags, the readings repeat bit for bit."""
    from pneumpc.plant import make_plant

    opts = PlantOptions(noise_y=1e-5, noise_p=100.0, noise_n=5.0, valve_extra_delay=1)
    plant = make_plant(circuit, DEFAULT_PARAMS, opts)
    plant.reset(y=0.1)
    rng = np.random.default_rng(3)
    for m in rng.integers(1, 6, 30):
        plant.step(int(m), True)
    snap = plant.snapshot()
    cmds = [(int(m), bool(rng.integers(0, 2))) for m in rng.integers(1, 6, 40)]

    def run():
        return [(plant.step(m, p), plant.true_state(), plant.energy()) for m, p in cmds]

    first = run()
    other = [plant.step(5 - (i % 3)) for i in range(25)]     # somewhere else entirely
    assert other[-1] != first[-1][0]
    plant.restore(snap)
    assert plant.k == 30 and plant.time == pytest.approx(0.30)
    again = run()
    assert again == first
    plant.restore(snap)                                       # any number of times
    assert run() == first
