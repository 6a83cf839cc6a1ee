"""The closed loop as it was before the ControlLoop (pneumpc 0.1.0, closedloop.py at
commit 4324919), kept verbatim as the oracle of tests/test_loop.py: the ControlLoop-driven
simulate_closed_loop must give bit-identical results (DESIGN 1)."""
# flake8: noqa
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np

from pneumpc.closedloop import ClosedLoopResult

# the columns of 0.1.0 (later versions add columns; the comparison covers these)
COLUMNS: tuple[str, ...] = (
    "t_s", "yd_m", "y_m", "y_true_m", "v_true_m_s", "pa_Pa", "pb_Pa", "pt_Pa",
    "n_a_rpm", "n_b_rpm", "mode", "pump_on", "e_pump_J", "e_valve_J", "e_system_J",
    "solve_ms", "fallback",
)
_INT_COLS = ("mode", "pump_on")
from pneumpc.errors import PneumpcConfigError, PneumpcInputError

def _setpoint_fn(setpoint: Any, Ts: float) -> Callable[[np.ndarray], np.ndarray]:
    if callable(setpoint):
        def f(t: np.ndarray) -> np.ndarray:
            return np.asarray(setpoint(t), dtype=np.float64) * np.ones_like(t)
        return f
    arr = np.asarray(setpoint, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise PneumpcInputError("setpoint array is empty; give yd sampled at Ts [m]")
    if not np.all(np.isfinite(arr)):
        raise PneumpcInputError("setpoint array has non-finite values")

    def g(t: np.ndarray) -> np.ndarray:
        k = np.clip(np.rint(np.asarray(t) / Ts).astype(np.int64), 0, arr.size - 1)
        return arr[k]  # beyond the end the last value holds
    return g


def legacy_simulate_closed_loop(
    plant: Any,
    controller: Any,
    setpoint: Callable[[Any], Any] | Sequence[float] | np.ndarray,
    *,
    duration_s: float | None = None,
    n_steps: int | None = None,
    supervisor: Any = None,
    on_sample: Callable[[dict[str, Any]], None] | None = None,
    progress: bool | Callable[[int, int], None] | None = None,
    warmup: bool = True,
) -> ClosedLoopResult:
    """Drive ``plant`` with ``controller`` along ``setpoint``.

    Parameters
    ----------
    plant : pneumpc.plant.Plant
        DPC or VC rig (simulated or real).
    controller : DVMPC3P, DVMPC3V or any object with ``reset()``,
        ``step(meas, window, pump_on=...)``, ``window_length``, ``last_solve``
        (optional: ``Ts`` [s], checked against the plant's, and
        ``observe(meas, mode, pump_on)``, shown each VC pre-charge command).
    setpoint : callable or array_like
        ``yd(t)`` [m] with t [s] from the start of tracking (vectorised
        over a NumPy array), or ``yd`` sampled at Ts (the last value holds
        beyond its end).
    duration_s, n_steps : float or int
        Length of the tracking phase: exactly one of them; ``n_steps =
        round(duration_s / Ts)`` samples (750 for the 7.5 s standard test).
    supervisor : TankSupervisor, optional
        VC pre-charge and pump hysteresis; the default one (SPEC 1) when
        None and the plant is VC. Ignored for DPC.
    on_sample : callable, optional
        Called with each row (a dict with the keys of :data:`COLUMNS`).
    progress : bool or callable, optional
        True shows a tqdm bar; a callable gets ``(k, n_steps)``.
    warmup : bool
        Compile/load the solver and run it once before the loop so the
        first solve time is not the compile time (default True).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    PneumpcConfigError
        Neither or both of ``duration_s`` / ``n_steps``; a controller for the
        other circuit; plant and controller with different ``Ts``.
    """
    from pneumpc.control.supervisor import TankSupervisor

    Ts = float(plant.params.timing.Ts)
    if (duration_s is None) == (n_steps is None):
        raise PneumpcConfigError("give exactly one of duration_s [s] or n_steps (samples)")
    if n_steps is None:
        if not isinstance(duration_s, (int, float)) or not math.isfinite(duration_s) or duration_s <= 0:
            raise PneumpcConfigError(f"duration_s = {duration_s!r} must be a number > 0")
        n_steps = int(round(duration_s / Ts))
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise PneumpcConfigError(f"n_steps = {n_steps!r} must be an integer >= 1")
    n_steps = int(n_steps)
    circuit = str(getattr(plant, "circuit", ""))
    ctrl_circuit = getattr(controller, "circuit", circuit)
    if ctrl_circuit != circuit:
        raise PneumpcConfigError(
            f"{type(controller).__name__} controls the {ctrl_circuit} circuit but the plant is "
            f"{circuit}; use DVMPC3P with DPCPlant and DVMPC3V with VCPlant"
        )
    ctrl_Ts = getattr(controller, "Ts", None)
    if ctrl_Ts is not None and not math.isclose(float(ctrl_Ts), Ts, rel_tol=1e-12, abs_tol=0.0):
        raise PneumpcConfigError(
            f"the controller samples at Ts = {float(ctrl_Ts):g} s but the plant at Ts = {Ts:g} s; "
            f"build both from the same parameters (timing.Ts)"
        )
    is_vc = circuit == "VC"
    if is_vc and supervisor is None:
        supervisor = TankSupervisor(plant.params.tank)
    yd_of = _setpoint_fn(setpoint, Ts)
    W = int(controller.window_length)
    offsets = np.arange(W) * Ts

    if warmup and hasattr(controller, "warmup"):
        controller.warmup()
    meas = plant.reset()          # plant and controller start from their initial state
    controller.reset()

    init_time, init_energy = 0.0, 0.0
    if is_vc:
        # the controller sees the pre-charge commands (M1, pump on): its ARX input and
        # speed histories and the pump switch it predicts as committed over the first d
        # samples then match the plant's delay line (D-C2)
        observe = getattr(controller, "observe", None)
        meas, init_time, init_energy = _legacy_precharge(supervisor, plant, meas, observe)
        supervisor.reset(False)
    e0 = plant.energy()
    t_offset = plant.time

    cols: dict[str, list] = {c: [] for c in COLUMNS}
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="sample", desc=f"{circuit} closed loop")
    for k in range(n_steps):
        t = k * Ts
        pump_on = bool(supervisor.update(meas.pt)) if is_vc else False
        window = yd_of(t + offsets)
        mode = int(controller.step(meas, window, pump_on=pump_on))
        info = getattr(controller, "last_solve", None)
        truth = plant.true_state()
        e = plant.energy()
        row = {
            "t_s": t, "yd_m": float(window[0]), "y_m": float(meas.y),
            "y_true_m": float(truth["y"]), "v_true_m_s": float(truth["v"]),
            "pa_Pa": float(meas.pa), "pb_Pa": float(meas.pb),
            "pt_Pa": float(meas.pt) if is_vc else math.nan,
            "n_a_rpm": float(meas.n_a), "n_b_rpm": float(meas.n_b),
            "mode": mode, "pump_on": int(pump_on),
            "e_pump_J": e["pump"] - e0["pump"], "e_valve_J": e["valve"] - e0["valve"],
            "e_system_J": e["system"] - e0["system"],
            "solve_ms": float(getattr(info, "solve_ms", math.nan)),
            "fallback": str(getattr(info, "fallback", "")),
        }
        for c in COLUMNS:
            cols[c].append(row[c])
        if on_sample is not None:
            on_sample(row)
        meas = plant.step(mode, pump_on)
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(k + 1, n_steps)
    if bar is not None:
        bar.close()
    e_end = plant.energy()
    data = {c: np.asarray(cols[c], dtype=np.int64 if c in _INT_COLS else
                          (str if c == "fallback" else np.float64)) for c in COLUMNS}
    cfg: dict[str, Any] = {
        "circuit": circuit, "controller": type(controller).__name__,
        "n_steps": n_steps, "Ts": Ts, "plant_time_at_start_s": t_offset,
    }
    ccfg = getattr(controller, "config", None)
    if ccfg is not None and hasattr(ccfg, "to_dict"):
        cfg.update(ccfg.to_dict())
    if hasattr(controller, "d"):
        cfg["delay_samples"] = int(controller.d)
    return ClosedLoopResult(
        data=data, circuit=circuit, Ts=Ts, init_time_s=init_time, init_energy_J=init_energy,
        energy_J={k: e_end[k] - e0[k] for k in e_end}, config=cfg,
    )


def _legacy_precharge(supervisor, plant, meas, on_command):
    """The removed ``TankSupervisor.precharge`` of 0.2, verbatim (the second pre-charge loop
    that ControlLoop replaced): M1 and the pump on until the measured tank pressure reaches
    ``precharge_Pa``; returns ``(measurement, time_s, energy_J)``."""
    from pneumpc.errors import SimulationError

    Ts = plant.params.timing.Ts
    e0 = plant.energy()["system"]
    steps = 0
    limit = int(round(supervisor.max_precharge_s / Ts))
    while not (meas.pt >= supervisor.tank.precharge_Pa):
        if steps >= limit:
            raise SimulationError("tank pre-charge did not reach its target", last_good_state=meas)
        if on_command is not None:
            on_command(meas, 1, True)
        meas = plant.step(1, True)
        steps += 1
    supervisor.pump_on = False
    return meas, round(steps * Ts, 9), plant.energy()["system"] - e0
