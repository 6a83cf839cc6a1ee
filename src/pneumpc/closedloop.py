"""Closed-loop simulation: a controller driving a plant on a setpoint (SPEC 5, 6).

:func:`simulate_closed_loop` drives the sample step of :class:`pneumpc.loop.ControlLoop`
(the same step the rig loop and the Gymnasium envs use) in virtual time:
read the measurement at t_k, let the VC supervisor set the pump switch
from the measured tank pressure, let the controller choose a mode from the
window of future setpoints, command both, step the plant to t_{k+1}.
For VC the tank is first pre-charged (M1, pump on, until the measured tank
pressure reaches 200 kPa); its time and energy are reported apart and the
tracking clock starts at 0 when it ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from pneumpc.errors import PneumpcConfigError
from pneumpc.loop import ControlLoop, n_samples

__all__ = ["simulate_closed_loop", "ClosedLoopResult", "COLUMNS", "check_pairing", "result_config",
           "sample_row", "RowTable", "make_result", "energy_totals", "INT_COLUMNS"]

#: columns of :meth:`ClosedLoopResult.to_pandas`, in order (units in the names; SI)
COLUMNS: tuple[str, ...] = (
    "t_s", "yd_m", "y_m", "y_true_m", "v_true_m_s", "pa_Pa", "pb_Pa", "pt_Pa",
    "n_a_rpm", "n_b_rpm", "mode", "pump_on", "e_pump_J", "e_valve_J", "e_system_J",
    "solve_ms", "fallback", "proven_optimal", "solve_gap",
)


@dataclass
class ClosedLoopResult:
    """Time series and summary of one closed-loop run.

    Row ``k`` is sample ``t_k = k Ts`` of the tracking phase: the
    measurement and true state at t_k, the mode (1..5) and pump switch
    commanded at t_k, the tracking energy used up to t_k, and the solve
    time of that sample.

    Attributes
    ----------
    data : dict of str -> ndarray
        One array per name of :data:`COLUMNS`. ``y_m`` is the measured
        (encoder) position, ``pa_Pa``/``pb_Pa``/``pt_Pa`` the measured
        (RC-filtered) pressures [Pa] (``pt_Pa`` NaN for DPC), energies
        cumulative from the start of tracking [J].
    circuit : str
        "DPC" or "VC".
    Ts : float
        Sample period [s].
    init_time_s, init_energy_J : float
        VC tank pre-charge duration [s] and system energy [J]; 0 for DPC.
    energy_J : dict
        Tracking energy at the end of the run (after the last sample's
        period) [J]: ``pump``, ``valve``, ``system`` and per component.
    config : dict
        Controller configuration, circuit, solver, delays, duration.
    """

    data: dict[str, np.ndarray]
    circuit: str
    Ts: float
    init_time_s: float = 0.0
    init_energy_J: float = 0.0
    energy_J: dict[str, float] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return int(self.data["t_s"].size)

    def to_pandas(self):
        """The time series as a :class:`pandas.DataFrame` with columns :data:`COLUMNS`."""
        import pandas as pd

        return pd.DataFrame({c: self.data[c] for c in COLUMNS})

    def solve_time_ms(self) -> dict[str, float]:
        """Median, p99 and max solve time over samples that were solved [ms]."""
        s = self.data["solve_ms"]
        s = s[(self.data["fallback"] == "") & np.isfinite(s)]
        if s.size == 0:
            return {"median": math.nan, "p99": math.nan, "max": math.nan}
        return {"median": float(np.median(s)), "p99": float(np.percentile(s, 99)),
                "max": float(np.max(s))}

    def plot(self, ax=None):
        """Setpoint and measured position [mm] over time; returns the figure."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig, ax = plt.subplots(figsize=(8, 3))
        else:
            fig = ax.figure
        t = self.data["t_s"]
        ax.plot(t, self.data["yd_m"] * 1e3, "k--", lw=1, label="setpoint")
        ax.plot(t, self.data["y_m"] * 1e3, lw=1.2, label="measured")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("position [mm]")
        ax.set_title(f"{self.circuit}: {self.config.get('controller', '')}")
        ax.legend(loc="best")
        return fig


def simulate_closed_loop(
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
    on_precharge: Callable[[float, float], None] | None = None,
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
        Length of the tracking phase: exactly one of them; ``duration_s`` [s]
        gives :func:`pneumpc.loop.n_samples` ``= round(duration_s / Ts) + 1``
        samples, the sample at the end time included (751 for the 7.5 s
        standard test, as ``pneumpc run``; D-E2, D-L1).
    supervisor : TankSupervisor, optional
        VC pre-charge and pump hysteresis; the default one (SPEC 1, with
        ``plant.params.tank``) when None and the plant is VC. Ignored for DPC.
    on_sample : callable, optional
        Called with each row (a dict with the keys of :data:`COLUMNS`).
    progress : bool or callable, optional
        True shows a tqdm bar; a callable gets ``(k, n_steps)``.
    warmup : bool
        Compile/load the solver and run it once before the loop so the
        first solve time is not the compile time (default True).
    on_precharge : callable, optional
        VC: ``on_precharge(time_s, energy_J)`` once the tank pre-charge has
        ended, before the first tracking sample is recorded.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    PneumpcConfigError
        Neither or both of ``duration_s`` / ``n_steps``; a controller for the
        other circuit; plant and controller with different ``Ts``.
    """
    Ts = float(plant.params.timing.Ts)
    if (duration_s is None) == (n_steps is None):
        raise PneumpcConfigError("give exactly one of duration_s [s] or n_steps (samples)")
    if n_steps is None:
        n_steps = n_samples(duration_s, Ts)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise PneumpcConfigError(f"n_steps = {n_steps!r} must be an integer >= 1")
    n_steps = int(n_steps)
    circuit = str(getattr(plant, "circuit", ""))
    check_pairing(controller, circuit, Ts)
    is_vc = circuit == "VC"
    loop = ControlLoop(controller, setpoint, n_steps=n_steps, Ts=Ts, circuit=circuit,
                       supervisor=supervisor, tank=plant.params.tank)

    if warmup:
        loop.warmup()
    meas = plant.reset()          # plant and controller start from their initial state
    loop.start()

    init_time, init_energy = 0.0, 0.0
    e_pre = plant.energy()["system"] if is_vc else 0.0
    # VC: M1 with the pump on until the measured tank pressure reaches the target; the
    # controller is shown each command (ControlLoop, D-C2)
    meas = loop.run_precharge(meas, plant.step)
    if is_vc:
        init_time, init_energy = loop.precharge_time_s, plant.energy()["system"] - e_pre
        if on_precharge is not None:
            on_precharge(float(init_time), float(init_energy))
    e0 = plant.energy()
    t_offset = plant.time

    rows = RowTable()
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="sample", desc=f"{circuit} closed loop")
    while not loop.done:
        cmd = loop.decide(meas)
        truth = plant.true_state()
        row = sample_row(cmd, meas, Ts=Ts, is_vc=is_vc, y_true=truth["y"], v_true=truth["v"],
                         energy=plant.energy(), energy0=e0)
        rows.add(row)
        if on_sample is not None:
            on_sample(row)
        meas = plant.step(cmd.mode, cmd.pump_on)
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(cmd.k + 1, n_steps)
    if bar is not None:
        bar.close()
    e_end = plant.energy()
    return make_result(rows.arrays(), controller, circuit=circuit, Ts=Ts, n_steps=n_steps,
                       init_time_s=init_time, init_energy_J=init_energy,
                       energy_J={k: e_end[k] - e0[k] for k in e_end}, t_offset=t_offset)


#: integer columns of a record (the rig loop adds rig_k and overrun)
INT_COLUMNS = ("mode", "pump_on", "rig_k", "overrun")


def energy_totals(energy: dict[str, float]) -> dict[str, float]:
    """``pump``, ``valve`` and ``system`` [J] of an energy dict: as given when it has them
    (``plant.energy()``), else summed from the components ``pump_A``, ``pump_B``, ``CV1``,
    ``CV2``, ``EV1``, ``EV2`` (a rig reading); NaN when empty (no reading yet)."""
    if not energy:
        return {"pump": math.nan, "valve": math.nan, "system": math.nan}
    if "system" in energy:
        return {k: float(energy[k]) for k in ("pump", "valve", "system")}
    pump = energy.get("pump_A", math.nan) + energy.get("pump_B", math.nan)
    valve = sum(energy.get(k, math.nan) for k in ("CV1", "CV2", "EV1", "EV2"))
    return {"pump": pump, "valve": valve, "system": pump + valve}


def sample_row(cmd: Any, meas: Any, *, Ts: float, is_vc: bool, y_true: float, v_true: float,
               energy: dict[str, float], energy0: dict[str, float]) -> dict[str, Any]:
    """The record row of one tracking sample (the keys of :data:`COLUMNS`; SI units).

    The one row builder of every driver (closed loop, rig loop; DESIGN 1).

    Parameters
    ----------
    cmd : pneumpc.loop.Command
        The command of the sample (``k``, ``yd``, mode, pump switch, solve info).
    meas : Measurement or None
        The reading at ``t_k`` (None: no reading, every sensor column NaN).
    Ts : float
        Sample period [s]; ``t_s = k Ts``.
    is_vc : bool
        VC circuit (``pt_Pa`` recorded; NaN for DPC).
    y_true, v_true : float
        True position [m] and velocity [m/s] (NaN when unknown).
    energy, energy0 : dict
        Energy now and at the start of tracking [J] (see :func:`energy_totals`).
    """
    nan = math.nan
    e, e0 = energy_totals(energy), energy_totals(energy0)
    info = cmd.info
    m = meas
    return {
        "t_s": cmd.k * Ts, "yd_m": cmd.yd, "y_m": float(m.y) if m else nan,
        "y_true_m": float(y_true), "v_true_m_s": float(v_true),
        "pa_Pa": float(m.pa) if m else nan, "pb_Pa": float(m.pb) if m else nan,
        "pt_Pa": float(m.pt) if (m and is_vc) else nan,
        "n_a_rpm": float(m.n_a) if m else nan, "n_b_rpm": float(m.n_b) if m else nan,
        "mode": int(cmd.mode), "pump_on": int(cmd.pump_on),
        "e_pump_J": e["pump"] - e0["pump"], "e_valve_J": e["valve"] - e0["valve"],
        "e_system_J": e["system"] - e0["system"],
        "solve_ms": float(getattr(info, "solve_ms", nan)) if info is not None else nan,
        "fallback": cmd.reason,
        **solve_flags(info),
    }


class RowTable:
    """Rows of a record collected column by column; :meth:`arrays` gives typed arrays."""

    def __init__(self, columns: Sequence[str] = COLUMNS) -> None:
        self.columns = tuple(columns)
        self.cols: dict[str, list] = {c: [] for c in self.columns}

    def add(self, row: dict[str, Any]) -> None:
        """Append one row (a dict with at least :attr:`columns`)."""
        for c in self.columns:
            self.cols[c].append(row[c])

    def __len__(self) -> int:
        return len(self.cols[self.columns[0]])

    def arrays(self) -> dict[str, np.ndarray]:
        """One array per column: int64 for :data:`INT_COLUMNS`, str for ``fallback``,
        float64 otherwise."""
        return {c: np.asarray(v, dtype=np.int64 if c in INT_COLUMNS else
                              (str if c == "fallback" else np.float64))
                for c, v in self.cols.items()}


def make_result(data: dict[str, np.ndarray], controller: Any, *, circuit: str, Ts: float,
                n_steps: int, init_time_s: float, init_energy_J: float,
                energy_J: dict[str, float], t_offset: float) -> ClosedLoopResult:
    """The :class:`ClosedLoopResult` of a record (the one assembly of every driver).

    ``data`` holds :data:`COLUMNS` and any extra columns (kept); ``init_*`` are the VC
    pre-charge time [s] and energy [J]; ``energy_J`` the tracking energy [J];
    ``t_offset`` the plant time at the first tracking sample [s].
    """
    return ClosedLoopResult(
        data=data, circuit=circuit, Ts=Ts, init_time_s=init_time_s, init_energy_J=init_energy_J,
        energy_J=energy_J, config=result_config(controller, circuit, n_steps, Ts, t_offset),
    )


def solve_flags(info: Any) -> dict[str, float]:
    """``proven_optimal`` (1/0) and ``solve_gap`` of a sample (SPEC 13 time budget); NaN when
    nothing was solved (a fallback, or a controller that does not search)."""
    if info is None or getattr(info, "fallback", "") or not hasattr(info, "proven_optimal"):
        return {"proven_optimal": math.nan, "solve_gap": math.nan}
    return {"proven_optimal": 1.0 if info.proven_optimal else 0.0,
            "solve_gap": float(getattr(info, "gap", 0.0))}


def check_pairing(controller: Any, circuit: str, Ts: float) -> None:
    """Raise :class:`PneumpcConfigError` if ``controller`` is for the other circuit or
    samples at another ``Ts`` [s] than the plant or rig."""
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


def result_config(controller: Any, circuit: str, n_steps: int, Ts: float,
                  t_offset: float) -> dict[str, Any]:
    """The ``config`` of a :class:`ClosedLoopResult`: circuit, controller class, its settings."""
    cfg: dict[str, Any] = {
        "circuit": circuit, "controller": type(controller).__name__,
        "n_steps": n_steps, "Ts": Ts, "plant_time_at_start_s": t_offset,
    }
    ccfg = getattr(controller, "config", None)
    if ccfg is not None and hasattr(ccfg, "to_dict"):
        cfg.update(ccfg.to_dict())
    if hasattr(controller, "d"):
        cfg["delay_samples"] = int(controller.d)
    return cfg
