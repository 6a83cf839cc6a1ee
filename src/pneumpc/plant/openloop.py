"""Open-loop runs: drive a plant with a fixed mode schedule (SPEC 4).

    >>> from pneumpc.plant import DPCPlant, run_open_loop
    >>> res = run_open_loop(DPCPlant(), "M2:0.3,M1:1.0")
    >>> df = res.to_pandas(); res.energy["system"]

A schedule is a list of ``(mode, duration_s)`` or ``(mode, duration_s,
pump_on)`` tuples, or a string ``"M2:0.3,M1:1.0"`` (a VC pump switch is
written ``"M1:2.0:P"``, i.e. a third field ``P``/``1``/``on``). Each
duration must be a whole number of control periods ``Ts`` (to within
1e-6 of a period, which absorbs decimal round-off such as ``0.3/0.01 =
29.999999999999996``); anything else is an error, never silently rounded.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pneumpc.errors import PneumpcInputError
from pneumpc.modes import mode_index
from pneumpc.plant.base import Plant

__all__ = ["parse_schedule", "run_open_loop", "OpenLoopResult", "COLUMNS"]

#: columns of :meth:`OpenLoopResult.to_pandas`, units in the names
COLUMNS = (
    "t_s", "mode_cmd", "pump_on_cmd", "mode_applied", "pump_on_applied",
    "y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm",
    "y_true_m", "v_true_m_s", "pa_true_Pa", "pb_true_Pa", "pt_true_Pa",
    "ta_true_K", "tb_true_K", "tt_true_K",
    "E_pump_A_J", "E_pump_B_J", "E_CV1_J", "E_CV2_J", "E_EV1_J", "E_EV2_J",
    "E_pump_J", "E_valve_J", "E_system_J",
    "mdot_CV1_kg_s", "mdot_CV2_kg_s", "mdot_EV1_kg_s", "mdot_EV2_kg_s", "mdot_leak_kg_s",
)

_ON = {"p", "1", "on", "true", "pump", "yes"}
_OFF = {"0", "off", "false", "no", ""}
_PERIOD_TOL = 1e-6  # a duration may differ from a whole number of periods by this many periods


def _pump_flag(flag: Any, item: Any) -> bool:
    """``pump_on`` of a schedule item: a bool, the number 0 or 1, or an on/off string."""
    if isinstance(flag, (bool, np.bool_)):
        return bool(flag)
    if isinstance(flag, (int, float, np.integer, np.floating)) and flag in (0, 1):
        return bool(flag)  # NaN compares unequal to both and is refused below
    if isinstance(flag, str):
        f = flag.strip().lower()
        if f in _ON:
            return True
        if f in _OFF:
            return False
    raise PneumpcInputError(
        f"schedule item {item!r}: pump flag {flag!r} must be True/False, 0/1, or one of "
        f"{sorted(_ON - {''})} (on) / {sorted(_OFF - {''})} (off)")


def parse_schedule(schedule: str | Sequence[Sequence[Any]], *,
                   Ts: float | None = None) -> list[tuple[int, float, bool]]:
    """Normalise a schedule to ``[(mode 1..5, duration_s, pump_on), ...]``.

    Parameters
    ----------
    schedule : str or list
        See the module docstring.
    Ts : float, optional
        Control period [s]. When given, every duration must be a whole
        number (>= 1) of periods, to within 1e-6 of a period.

    Raises
    ------
    PneumpcInputError
        For an unknown mode, a non-positive or non-finite duration, a
        duration that is not a whole number of periods ``Ts``, a pump flag
        that is not a bool, 0/1 or an on/off string, or a malformed string,
        naming the offending item.
    """
    items: list[Sequence[Any]]
    if isinstance(schedule, str):
        items = []
        for raw in schedule.split(","):
            part = raw.strip()
            if not part:
                continue
            f = part.split(":")
            if len(f) not in (2, 3):
                raise PneumpcInputError(
                    f"schedule item {part!r} must look like 'M2:0.3' or 'M1:2.0:P'")
            try:
                dur = float(f[1])
            except ValueError:
                raise PneumpcInputError(
                    f"schedule item {part!r}: duration {f[1]!r} is not a number") from None
            pump: Any = False
            if len(f) == 3:
                flag = f[2].strip().lower()
                if flag in _ON:
                    pump = True
                elif flag not in _OFF:
                    raise PneumpcInputError(
                        f"schedule item {part!r}: pump flag {f[2]!r} must be P/on/1 or off/0")
            name = f[0].strip()
            items.append((int(name) if name.isdigit() else name, dur, pump))
    else:
        items = list(schedule)
    out: list[tuple[int, float, bool]] = []
    for it in items:
        if not isinstance(it, (tuple, list)) or len(it) not in (2, 3):
            raise PneumpcInputError(
                f"schedule item {it!r} must be (mode, duration_s) or (mode, duration_s, pump_on)")
        m = mode_index(it[0]) + 1
        d = it[1]
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(d)) or float(d) <= 0:
            raise PneumpcInputError(
                f"schedule item {tuple(it)!r}: duration must be a finite number > 0 s")
        d = float(d)
        if Ts is not None:
            n = round(d / Ts)
            if n < 1 or abs(d / Ts - n) > _PERIOD_TOL:
                lo = max(1, math.floor(d / Ts))
                raise PneumpcInputError(
                    f"schedule item {tuple(it)!r}: duration {d!r} s is not a whole number of "
                    f"control periods Ts = {Ts!r} s; use e.g. {lo * Ts:.6g} s or "
                    f"{(lo + 1) * Ts:.6g} s")
        p = _pump_flag(it[2], tuple(it)) if len(it) == 3 else False
        out.append((m, d, p))
    if not out:
        raise PneumpcInputError("the schedule is empty; give at least one (mode, duration_s)")
    return out


@dataclass
class OpenLoopResult:
    """Time series of an open-loop run, one row per sample (t_0 = reset).

    Attributes
    ----------
    circuit : str
        "DPC" or "VC".
    data : dict[str, ndarray]
        Columns of :data:`COLUMNS` (SI; units in the names). Commands at row
        k are those issued at t_k (NaN/0 in the last row); measurements,
        true states and cumulative energies are at t_k; flows are the means
        over ``[t_{k-1}, t_k]``.
    energy : dict[str, float]
        Final electrical energy per component and the sums [J].
    masses : dict[str, float]
        Final cumulative masses (:meth:`SimulatedPlant.masses`) [kg], if the
        plant provides them.
    schedule : list
        The normalised schedule.
    """

    circuit: str
    data: dict[str, np.ndarray]
    energy: dict[str, float]
    masses: dict[str, float] = field(default_factory=dict)
    schedule: list = field(default_factory=list)

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame`` (columns with units in the names)."""
        import pandas as pd

        return pd.DataFrame({c: self.data[c] for c in COLUMNS})

    def plot(self, ax=None):
        """Position, pressures and energy over time; returns the figure (never shows).

        ``ax`` may be one Axes (position only) or a sequence of three Axes.
        """
        if ax is None:
            from matplotlib.figure import Figure  # no pyplot: no GUI, never shows

            fig = Figure(figsize=(8, 7), constrained_layout=True)
            axes = fig.subplots(3, 1, sharex=True)
        else:
            axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
            fig = axes[0].figure
        d = self.data
        t = d["t_s"]
        axes[0].plot(t, d["y_m"] * 1e3, label="measured")
        axes[0].plot(t, d["y_true_m"] * 1e3, "--", lw=0.8, label="true")
        axes[0].set_ylabel("y [mm]")
        axes[0].legend(loc="best")
        axes[0].set_title(f"{self.circuit} open loop")
        if len(axes) > 1:
            for key, lab in (("pa_Pa", "P_a"), ("pb_Pa", "P_b"), ("pt_Pa", "P_t")):
                if np.any(np.isfinite(d[key])):
                    axes[1].plot(t, d[key] / 1e3, label=lab)
            axes[1].set_ylabel("pressure [kPa abs]")
            axes[1].legend(loc="best")
        if len(axes) > 2:
            axes[2].plot(t, d["E_pump_J"], label="pump")
            axes[2].plot(t, d["E_valve_J"], label="valve")
            axes[2].plot(t, d["E_system_J"], label="system")
            axes[2].set_ylabel("energy [J]")
            axes[2].legend(loc="best")
        axes[-1].set_xlabel("t [s]")
        return fig

    def write(self, directory: str | Path, csv: bool = False) -> list[Path]:
        """Write ``timeseries.parquet`` (and ``timeseries.csv``) and ``energy.json``."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        df = self.to_pandas()
        paths = [out / "timeseries.parquet"]
        df.to_parquet(paths[0], index=False)
        if csv:
            paths.append(out / "timeseries.csv")
            df.to_csv(paths[-1], index=False)
        info = {"circuit": self.circuit, "energy_J": self.energy, "masses_kg": self.masses,
                "duration_s": float(self.data["t_s"][-1]),
                "schedule": [list(s) for s in self.schedule]}
        paths.append(out / "energy.json")
        paths[-1].write_text(json.dumps(info, indent=2))
        return paths


def run_open_loop(plant: Plant, schedule: str | Sequence[Sequence[Any]], *,
                  reset: bool = True, initial: dict[str, Any] | None = None) -> OpenLoopResult:
    """Run ``plant`` through a fixed mode schedule.

    Parameters
    ----------
    plant : Plant
        A DPC or VC plant (any :class:`~pneumpc.plant.base.Plant`).
    schedule : str or list
        ``"M2:0.3,M1:1.0"`` or ``[(2, 0.3), (1, 1.0)]``; VC pump switch as a
        third element (``"M1:6.5:P"``, ``(1, 6.5, True)``; a bool, 0/1 or an
        on/off string). Durations [s] must be whole numbers of periods ``Ts``.
    reset : bool
        Reset the plant first (with ``initial``); False continues from its state.
    initial : dict, optional
        Keyword arguments for :meth:`Plant.reset` (``y``, ``pa``, ``pb``, ``pt``, ``seed`` ...).

    Returns
    -------
    OpenLoopResult
    """
    Ts = float(plant.params.timing.Ts)
    sched = parse_schedule(schedule, Ts=Ts)
    cmds: list[tuple[int, bool]] = []
    for m, d, p in sched:
        cmds.extend([(m, p)] * round(d / Ts))  # a whole number >= 1 (parse_schedule)
    n = len(cmds)
    data = {c: np.full(n + 1, np.nan) for c in COLUMNS}
    meas = plant.reset(**(initial or {})) if reset else None
    has_flows = hasattr(plant, "mean_flows")
    has_applied = hasattr(plant, "applied")
    flow_keys = (("mdot_CV1_kg_s", "CV1"), ("mdot_CV2_kg_s", "CV2"), ("mdot_EV1_kg_s", "EV1"),
                 ("mdot_EV2_kg_s", "EV2"), ("mdot_leak_kg_s", "rod_leak"))

    def record(k: int, m) -> None:
        s = plant.true_state()
        e = plant.energy()
        data["t_s"][k] = m.t
        data["y_m"][k] = m.y
        data["pa_Pa"][k] = m.pa
        data["pb_Pa"][k] = m.pb
        data["pt_Pa"][k] = m.pt
        data["n_a_rpm"][k] = m.n_a
        data["n_b_rpm"][k] = m.n_b
        data["y_true_m"][k] = s["y"]
        data["v_true_m_s"][k] = s["v"]
        data["pa_true_Pa"][k] = s["pa"]
        data["pb_true_Pa"][k] = s["pb"]
        data["pt_true_Pa"][k] = s["pt"]
        data["ta_true_K"][k] = s.get("ta", math.nan)
        data["tb_true_K"][k] = s.get("tb", math.nan)
        data["tt_true_K"][k] = s.get("tt", math.nan)
        for name in ("pump_A", "pump_B", "CV1", "CV2", "EV1", "EV2", "pump", "valve", "system"):
            data[f"E_{name}_J"][k] = e[name]
        if has_flows:
            f = plant.mean_flows()
            for col, key in flow_keys:
                data[col][k] = f[key]
        if has_applied:
            am, ap = plant.applied
            data["mode_applied"][k] = am
            data["pump_on_applied"][k] = float(ap)

    if meas is None:  # continuing: the plant's current reading (never the true state)
        try:
            meas = plant.measure()
        except NotImplementedError:
            from pneumpc.plant.base import Measurement

            nan = math.nan
            meas = Measurement(plant.time, nan, nan, nan, nan, nan, nan)  # not measured
    record(0, meas)
    for k, (m, p) in enumerate(cmds):
        data["mode_cmd"][k] = m
        data["pump_on_cmd"][k] = float(p)
        meas = plant.step(m, p)
        record(k + 1, meas)
    masses = plant.masses() if hasattr(plant, "masses") else {}
    return OpenLoopResult(plant.circuit, data, plant.energy(), masses, sched)
