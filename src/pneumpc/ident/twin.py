"""Twin calibration from a closed-loop log (SPEC 15).

The log of a closed-loop run (``timeseries.parquet`` of ``pneumpc run`` /
``pneumpc rig run``, or a CSV with the same columns, SPEC 10.2) holds, per
sample ``t_k``, the measurements and the mode (and VC pump switch)
*commanded* at ``t_k``. :func:`fit_twin` replays those commands through the
digital twin (:func:`pneumpc.plant.make_plant`) -- ``plant.step(mode[k],
pump_on[k])``, so the plant applies each command after its actuation delay
exactly as in :func:`pneumpc.closedloop.simulate_closed_loop`; for VC the tank
is first pre-charged (M1, pump on) for as long as the logged run did
(``init_time_s`` of its ``metrics.json``), or by the supervisor's rule -- and fits the
named configuration keys (``params.*`` and ``plant.*``, the keys of
:func:`pneumpc.experiments.config.apply_overrides`, so validation is shared)
to the logged measurements with :func:`scipy.optimize.least_squares`.

Residuals, per sample and channel, are ``(replayed - logged) / scale``:

* ``v_m_s`` -- the position's increment per sample over ``Ts`` (the
  replay's true position against the logged encoder reading); scale
  10 mm/s (:data:`POSITION_RESIDUAL` ``"increment"``, the default). The
  replay is open loop: with stiction, a hold sticks where the last small
  motion left it, and a replay a little off sticks a few tenths of a
  millimetre apart for the whole hold. Compared on the absolute position
  that offset dominates the cost and jumps as the keys move (a 2 s
  ``rig run`` log of a hidden rig: a fit stuck at M -5 %, cost 2.2 against
  0.08 at the truth, 2026-12-17, D-I15); the increments compare the
  motions and leave where each hold stuck aside;
* ``y_m`` -- with ``position="absolute"``: the absolute position instead;
  scale 1 mm. The unquantised replay against the encoder; its +-1.6 um
  quantisation is far below either scale;
* ``pa_Pa``, ``pb_Pa`` (and ``pt_Pa`` for VC) -- the replay's RC-filtered
  pressure readings against the logged ones; scale 10 kPa.

The report (``residuals``) holds both position channels whichever is fitted.

The replay runs without measurement noise (the fit is to the expected
reading). The fitted keys start at their default values (the registry
experiment's, not those of a ``config`` file), within bounds from a table of
plausible ranges (:data:`DEFAULT_BOUNDS`), else a decade either side of the
default; both bounds must pass the keys' validators.

Uncertainties are the standard deviations of the linearised least-squares
estimate, ``cov = s^2 (J^T J)^-1`` with ``s^2 = sum(r^2) / (m - n)`` from
the Jacobian at the solution. They treat the residuals as independent; model
error and the closed loop make them correlated, so read them as a lower bound.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pneumpc.errors import PneumpcConfigError, PneumpcInputError, SimulationError
from pneumpc.ident._data import as_frame, columns, sample_period
from pneumpc.loop import ControlLoop, HoldController

__all__ = ["TwinFit", "fit_twin", "read_log", "replay", "noise_floor", "DEFAULT_BOUNDS", "DEFAULT_SCALES",
           "POSITION_RESIDUAL", "twin_channels", "cost_channels", "log_columns"]

#: residual scale of each channel [m, m/s or Pa]
DEFAULT_SCALES: dict[str, float] = {"y_m": 1e-3, "v_m_s": 1e-2, "pa_Pa": 1e4, "pb_Pa": 1e4,
                                    "pt_Pa": 1e4}
#: how the position enters the fit by default: "increment" (``v_m_s``) or "absolute" (``y_m``)
POSITION_RESIDUAL = "increment"
_UNITS = {"y_m": "m", "v_m_s": "m/s"}
#: physically plausible ranges of common keys (SI); other keys: a decade either side of the default
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "params.geometry.M": (0.1, 20.0),
    "params.geometry.V_a0": (1e-7, 1e-4),
    "params.geometry.V_b0": (1e-7, 1e-4),
    "params.geometry.V_t0": (1e-7, 1e-3),
    "params.geometry.V_t": (1e-4, 2e-2),
    "plant.friction_scale": (0.0, 5.0),
    "plant.mass_scale": (0.1, 10.0),
    "plant.pump_flow_scale": (0.1, 10.0),
    "plant.valve_conductance_scale": (0.1, 10.0),
    "plant.rod_leak_conductance": (0.0, 1e-10),
    "plant.piston_leak_conductance": (0.0, 1e-10),
}
#: the registry experiment whose configuration is the default base of each circuit
BASE_EXPERIMENT = {"DPC": "PTest1", "VC": "VTest1"}
_NOISE_OFF = {"noise_y": 0.0, "noise_p": 0.0, "noise_n": 0.0}


def twin_channels(circuit: str) -> tuple[str, ...]:
    """Measured channels of ``circuit`` that the replay reproduces (log columns)."""
    return ("y_m", "pa_Pa", "pb_Pa") + (("pt_Pa",) if circuit == "VC" else ())


def cost_channels(circuit: str, position: str = POSITION_RESIDUAL) -> tuple[str, ...]:
    """Channels of the fit's residual: the position as ``v_m_s`` (increments, default) or
    ``y_m`` (absolute), then the pressures."""
    if position not in ("increment", "absolute"):
        raise PneumpcInputError(f"position = {position!r}: use 'increment' (the position's increments "
                                f"per sample, the default) or 'absolute'")
    return (("v_m_s",) if position == "increment" else ("y_m",)) + twin_channels(circuit)[1:]


def _scaled(rep: Mapping[str, np.ndarray], log: Mapping[str, np.ndarray], ch: str,
            sc: Mapping[str, float]) -> np.ndarray:
    """``(replayed - logged) / scale`` per row for channel ``ch``; ``v_m_s`` compares the
    position's increments over ``Ts`` (row 0: 0, both start at the logged position). Rows
    with ``log["compare"]`` 0 (clock slips, :func:`read_log`) give 0."""
    w = log.get("compare")
    if ch == "v_m_s":
        e = np.asarray(rep["y_m"]) - np.asarray(log["y_m"])
        r = np.diff(e, prepend=e[0]) / (float(log["Ts"]) * sc[ch])
    else:
        r = (np.asarray(rep[ch]) - np.asarray(log[ch])) / sc[ch]
    return r if w is None else r * w[: r.size]


def noise_floor(x: Any) -> float:
    """A logged channel's white measurement noise [its unit], estimated from the log alone: the
    median absolute deviation of its second differences, scaled to a standard deviation for
    Gaussian noise (x 1.4826) and divided by sqrt(6) (a second difference of white noise has
    6 times its variance). The median keeps the signal's own curvature, large only around the
    switches, out; some stays in (on the simulated logs of the tests, 100 Pa of noise reads as
    about 130 Pa), so it is an upper bound rather than an estimate. 0 for a quantised or
    noise-free channel, NaN for fewer than 3 finite values."""
    v = np.asarray(x, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 3:
        return math.nan
    d2 = v[2:] - 2.0 * v[1:-1] + v[:-2]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def log_columns(circuit: str) -> tuple[str, ...]:
    """Columns a log must have for ``circuit`` (names of :data:`pneumpc.closedloop.COLUMNS`)."""
    return ("t_s",) + twin_channels(circuit) + ("mode",) + (("pump_on",) if circuit == "VC" else ())


def _circuit(circuit: Any) -> str:
    c = str(circuit).upper()
    if c not in BASE_EXPERIMENT:
        raise PneumpcInputError(f"circuit must be 'DPC' or 'VC', got {circuit!r}")
    return c


def read_log(data: Any, circuit: str) -> dict[str, np.ndarray]:
    """The checked columns of a closed-loop log (:func:`log_columns`) and its ``Ts`` [s].

    A ``rig run`` log's ``overrun`` column, where present, marks rows whose decision missed
    its deadline: the rig loop discarded it and held every output off for that sample
    (SPEC 13; the row's ``mode`` is the discarded decision), so those rows are read as M1,
    pump off -- what the rig applied (``overrun_rows`` holds their indices).

    Its ``rig_k`` column (the rig's own sample counter), where present, marks **clock slips**:
    a row whose counter did not advance by exactly one from the previous row's was read on
    the other side of a rig tick (the same reading twice, or one tick ahead), or holds no
    reading (-1). That row and the next are not compared (``compare`` is 0 there, 1 elsewhere;
    ``slip_rows`` holds the slipped rows): with the position compared on its increments, one
    stale reading during a motion makes two increments wrong by a whole sample's travel (a
    Modbus log on a loaded machine, 2026-12-17: 42 slips in 401 rows, M +7.9 %, cost 3284;
    without those rows M within 0.03 %, D-I15).

    Raises
    ------
    PneumpcInputError
        Missing columns, NaN or non-numeric values (naming the rows),
        non-uniform sampling, modes outside 1..5, a pump switch not 0/1.
    """
    c = _circuit(circuit)
    frame = as_frame(data)
    cols = columns(frame, log_columns(c), f"{c} closed-loop log")
    cols["Ts"] = np.array(sample_period(cols["t_s"], f"{c} closed-loop log"))
    mode = cols["mode"]
    bad = np.flatnonzero((mode != np.round(mode)) | (mode < 1) | (mode > 5))
    if bad.size:
        i = int(bad[0])
        raise PneumpcInputError(
            f"{c} closed-loop log: column 'mode' must hold the commanded modes 1..5; data row {i} "
            f"has {mode[i]!r} ({bad.size} such row(s))")
    cols["mode"] = mode.astype(np.int64)
    if c == "VC":
        p = cols["pump_on"]
        bad = np.flatnonzero((p != 0) & (p != 1))
        if bad.size:
            i = int(bad[0])
            raise PneumpcInputError(
                f"VC closed-loop log: column 'pump_on' must be 0 or 1; data row {i} has {p[i]!r}")
        cols["pump_on"] = p.astype(np.int64)
    if "overrun" in frame.columns:
        over = np.flatnonzero(np.nan_to_num(_to_numeric(frame["overrun"]), nan=0.0) > 0)
        cols["mode"][over] = 1
        if c == "VC":
            cols["pump_on"][over] = 0
        cols["overrun_rows"] = over
    n = cols["t_s"].size
    cols["compare"] = np.ones(n)
    cols["slip_rows"] = np.zeros(0, dtype=np.int64)
    rk = (_to_numeric(frame["rig_k"]) if "rig_k" in frame.columns
          else np.full(n, np.nan))
    if np.all(np.isfinite(rk)):      # a counter with a gap or a text in it is not used
        slip = np.flatnonzero(np.r_[rk[0] < 0, (np.diff(rk) != 1) | (rk[1:] < 0)])
        for i in slip:
            cols["compare"][i: i + 2] = 0.0
        cols["slip_rows"] = slip
    if cols["t_s"].size < 10:
        raise PneumpcInputError(f"{c} closed-loop log has {cols['t_s'].size} rows; at least 10 are needed")
    return cols


def _to_numeric(col: Any) -> np.ndarray:
    """A column as floats, NaN where a value is missing or not a number."""
    import pandas as pd

    return pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)


def _base_config(circuit: str, config: Any = None, overrides: Mapping[str, Any] | None = None) -> tuple[Any, Any]:
    """(base, defaults): the configuration the replay starts from, and the registry one."""
    from pneumpc.experiments.config import apply_overrides, load_config_file
    from pneumpc.experiments.registry import get_experiment

    name = BASE_EXPERIMENT[circuit]
    if config is not None:
        from pneumpc.experiments.config import read_toml

        data = read_toml(config)
        name = str(data.get("experiment", name))
    defaults = get_experiment(name)
    if defaults.circuit != circuit:
        raise PneumpcConfigError(
            f"the configuration is for experiment {name} ({defaults.circuit}), but the log is {circuit}; "
            f"pass --circuit {defaults.circuit} or a {circuit} run's config.toml")
    cfg = load_config_file(defaults, config) if config is not None else defaults
    if overrides:
        cfg = apply_overrides(cfg, dict(overrides))
    return cfg, defaults


def _key_value(cfg: Any, key: str) -> Any:
    from pneumpc.experiments.config import get_key

    return get_key(cfg, key)


def _check_keys(keys: Sequence[str], defaults: Any) -> list[str]:
    from pneumpc.experiments.config import apply_overrides

    out = []
    for raw in keys:
        key = str(raw).strip()
        if not key:
            continue
        if not (key.startswith("params.") or key.startswith("plant.")):
            raise PneumpcConfigError(
                f"cannot fit {key!r}: the twin fits rig keys params.* (e.g. params.geometry.M, "
                f"params.geometry.V_a0) and plant.* (e.g. plant.friction_scale, "
                f"plant.rod_leak_conductance)")
        apply_overrides(defaults, {key: _key_value_safe(defaults, key)})  # unknown keys raise here
        v = _key_value(defaults, key)
        if isinstance(v, bool) or not isinstance(v, float):
            raise PneumpcConfigError(
                f"cannot fit {key!r} = {v!r}: only real-valued keys can be fitted (not integers, "
                f"switches, strings or coefficient lists)")
        if key in out:
            raise PneumpcConfigError(f"key {key!r} is listed twice in --fit")
        out.append(key)
    if not out:
        raise PneumpcConfigError("--fit needs at least one key, e.g. params.geometry.M,plant.friction_scale")
    return out


def _key_value_safe(cfg: Any, key: str) -> Any:
    try:
        return _key_value(cfg, key)
    except AttributeError:
        return 0.0  # apply_overrides then names the unknown key and the allowed ones


def _bounds(keys: list[str], start: np.ndarray, defaults: Any,
            bounds: Mapping[str, tuple[float, float]] | None) -> tuple[np.ndarray, np.ndarray]:
    from pneumpc.experiments.config import apply_overrides

    given = dict(bounds or {})
    unknown = sorted(set(given) - set(keys))
    if unknown:
        raise PneumpcConfigError(f"bounds given for key(s) not fitted: {', '.join(unknown)}")
    lo, hi = np.empty(len(keys)), np.empty(len(keys))
    for i, (k, x0) in enumerate(zip(keys, start)):
        if k in given:
            b = given[k]
        elif k in DEFAULT_BOUNDS:
            b = DEFAULT_BOUNDS[k]
        elif x0 > 0:
            b = (x0 / 10.0, x0 * 10.0)
        elif x0 < 0:
            b = (x0 * 10.0, x0 / 10.0)
        else:
            raise PneumpcConfigError(
                f"{k} defaults to 0, so no range follows from it: give one, e.g. --bounds {k}=0:1e-12")
        try:
            b_lo, b_hi = float(b[0]), float(b[1])
        except (TypeError, ValueError, IndexError):
            raise PneumpcConfigError(f"bounds of {k} must be two numbers LO:HI, got {b!r}") from None
        if not (math.isfinite(b_lo) and math.isfinite(b_hi) and b_lo < b_hi):
            raise PneumpcConfigError(f"bounds of {k} must be finite with LO < HI, got {b_lo!r}:{b_hi!r}")
        for v in (b_lo, b_hi):  # the keys' own validators decide what is allowed
            try:
                apply_overrides(defaults, {k: v})
            except PneumpcConfigError as exc:
                raise PneumpcConfigError(f"bound {v!r} of {k} is not an allowed value ({exc}); "
                                         f"narrow it with --bounds {k}=LO:HI") from None
        if not b_lo <= x0 <= b_hi:
            raise PneumpcConfigError(f"the default {k} = {x0!r} lies outside its bounds [{b_lo!r}, {b_hi!r}]")
        lo[i], hi[i] = b_lo, b_hi
    return lo, hi


def replay(log: Mapping[str, np.ndarray], cfg: Any, circuit: str,
           precharge_steps: int | None = None, late: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Replay the logged commands through the twin of ``cfg`` (noise off).

    ``precharge_steps`` (VC): pre-charge for exactly this many samples (M1,
    pump on), as the logged run did; None: until the replay's tank reads
    ``tank.precharge_Pa`` (the supervisor's rule; with sensor noise in the
    log its pre-charge may have ended a sample or two apart).

    ``late`` (bool per row, optional): the command of a row marked True
    reached the actuators one sample later than the configured latency (a
    rig that samples its outputs at its own phase, issue 19); during that
    sample the previous row's command is still in force, and a late command
    followed by one on time is never applied (:func:`fed_commands`).

    Returns one array per channel of :func:`twin_channels` (``y_m`` is the
    true, unquantised position), aligned with the log's rows: row ``k`` is
    the state at ``t_k``, before the command of ``t_k`` is issued.
    """
    from pneumpc.plant import make_plant

    c = _circuit(circuit)
    plant = make_plant(c, cfg.params, cfg.plant.replace(**_NOISE_OFF))
    if not math.isclose(float(log["Ts"]), plant.Ts, rel_tol=1e-6):
        raise PneumpcInputError(
            f"the log is sampled at {float(log['Ts']):g} s but the twin at timing.Ts = {plant.Ts:g} s; "
            f"pass --set params.timing.Ts={float(log['Ts']):g}")
    y0 = min(max(float(log["y_m"][0]), cfg.params.geometry.y_min), cfg.params.geometry.y_max)
    meas = plant.reset(y=y0, pa=float(log["pa_Pa"][0]), pb=float(log["pb_Pa"][0]))
    if c == "VC" and precharge_steps is not None:  # as the logged run pre-charged
        for _ in range(int(precharge_steps)):
            meas = plant.step(1, True)
    elif c == "VC":  # the loop's pre-charge (ControlLoop): M1, pump on, until the tank reads 200 kPa
        loop = ControlLoop(HoldController(c, plant.Ts), [0.0], n_steps=1, Ts=plant.Ts, circuit=c,
                           tank=cfg.params.tank)
        loop.start()
        meas = loop.run_precharge(meas, plant.step)
    n = log["t_s"].size
    chans = twin_channels(c)
    out = np.empty((len(chans), n))
    modes, pumps = fed_commands(log, c, late)
    for k in range(n):
        out[0, k] = plant.true_state()["y"]
        out[1, k] = meas.pa
        out[2, k] = meas.pb
        if c == "VC":
            out[3, k] = meas.pt
        if k + 1 < n:
            meas = plant.step(modes[k], pumps[k])
    return dict(zip(chans, out))


def fed_commands(log: Mapping[str, np.ndarray], circuit: str,
                 late: np.ndarray | None = None) -> tuple[list[int], list[bool]]:
    """The (mode, pump switch) fed to the twin at each row, given which rows' commands were late.

    Row ``k``'s command is fed at row ``k`` when it was on time, else at ``k + 1``; at a row
    where two arrive (a late one and the next on time) the newer wins. So the row fed is ``k``
    when on time, else ``k - 1`` (the newest command that has arrived).
    """
    modes = log["mode"].astype(np.int64)
    pumps = log["pump_on"].astype(bool) if circuit == "VC" else np.zeros(modes.size, dtype=bool)
    if late is not None and np.any(late):
        src = np.arange(modes.size) - np.asarray(late, dtype=np.int64)
        src[0] = 0
        modes, pumps = modes[src], pumps[src]
    return modes.tolist(), pumps.tolist()


#: a channel's fitted RMS residual this much (relative) above the start's is warned about; the
#: whole fit is warned about when its cost is not below the start's at all
CHANNEL_WORSE = 0.01
#: more than this fraction of a log's rows left out by clock slips of ``rig_k`` is warned about.
#: Modbus logs with 0-2 % fitted within 0.4 %, one with 15.5 % within 0.12 % (and the tests'
#: synthetic one with 12 % within 5 %); with 20 % and 34 % (a loop reading at the edge of the
#: rig's tick, where the latency is mixed too) two benchmark runs fitted V_a0 20 % and 2.6 % off
SLIP_WARN_FRACTION = 0.15
#: a pressure channel whose fitted RMS residual is this many times its log's own sensor noise
#: (:func:`noise_floor`) is warned about: the model leaves most of what the log shows unexplained
NOISE_RATIO_WARN = 10.0
#: at most this many rounds of (late commands at the fit, fit again) in identify twin
LATE_ROUNDS = 6
#: latencies (of ``latency_range``, best first at the start values) given a short fit each: all
#: of the default range. At a start far from the rig (M 2 x) the replay's cost at the start values
#: ranked the true latency 4th of 5 (D-I15)
SHORT_FITS = 5
#: the short fits use the log's first this many seconds (the latency is the log's throughout)
SHORT_FIT_S = 10.0
#: samples compared after a switch to decide whether its command was late (beyond the delay)
LATE_WINDOW = 4
#: a switch is marked late only when that fits better than on time by this factor (noise margin)
LATE_MARGIN = 0.8
#: candidates (latencies, paths) whose costs are within this fraction of the lowest are told
#: apart by fewer late commands, then by nearness to the configured latency: with late commands,
#: d - 1 with most commands late mimics d (a rig run log, 2026-12-17: 0.06629 against 0.06686,
#: 17 of 20 switches "late", D-I15)
LATENCY_MARGIN = 0.05


def _pick(costs: Mapping[Any, float], tie: Any) -> Any:
    """The key of ``costs`` to keep: the lowest cost, unless others are within
    :data:`LATENCY_MARGIN` of it; among those, the smallest ``tie(key)``."""
    low = min(costs.values())
    near = [k for k, v in costs.items() if v <= (1.0 + LATENCY_MARGIN) * low]
    return min(near, key=lambda k: (tie(k), costs[k]))


def _n_late(late: np.ndarray | None) -> int:
    return 0 if late is None else int(np.sum(late))


def late_commands(log: Mapping[str, np.ndarray], cfg: Any, circuit: str,
                  precharge_steps: int | None = None,
                  scales: Mapping[str, float] | None = None,
                  position: str = POSITION_RESIDUAL) -> np.ndarray:
    """Which logged commands took one sample longer to act than ``cfg``'s latency (issue 19).

    A rig samples its outputs at a phase of its own; when the loop's write lands just before or
    just after that instant, the command acts ``d`` or ``d + 1`` samples after the row that
    logged it, and which one varies from switch to switch. A replay at one integer latency then
    drifts from the log and the fit pays for it with wrong parameters (a Modbus log, 2026-12-17:
    M fitted 0.53 and 1.95 x nominal in two of seven runs). This replays the log once; at each
    row whose mode (or VC pump switch) differs from the previous row's, it steps the twin both
    ways from a :meth:`~pneumpc.plant.SimulatedPlant.snapshot` -- the command fed at this row, or
    one row later -- for ``delay + LATE_WINDOW`` samples and keeps the one whose readings fit the
    log better by the factor :data:`LATE_MARGIN`, else the answer expected: the last switch's in
    a first sweep (the phase that makes a command late drifts slowly), the first sweep's in a
    second. The later switches inside the window are taken to be like this one in the first
    sweep, as the first sweep found them in the second. The misfit is that of the fit's
    channels (:func:`cost_channels` of ``position``).

    Returns
    -------
    numpy.ndarray of bool
        Per row: its command was late. All False for a log made by the simulator itself.
    """
    from pneumpc.plant import make_plant

    c = _circuit(circuit)
    sc = dict(DEFAULT_SCALES)
    sc.update(scales or {})
    chans = cost_channels(c, position)
    plant = make_plant(c, cfg.params, cfg.plant.replace(**_NOISE_OFF))
    y0 = min(max(float(log["y_m"][0]), cfg.params.geometry.y_min), cfg.params.geometry.y_max)
    meas = plant.reset(y=y0, pa=float(log["pa_Pa"][0]), pb=float(log["pb_Pa"][0]))
    if c == "VC" and precharge_steps is not None:
        for _ in range(int(precharge_steps)):
            plant.step(1, True)
    elif c == "VC":
        loop = ControlLoop(HoldController(c, plant.Ts), [0.0], n_steps=1, Ts=plant.Ts, circuit=c,
                           tank=cfg.params.tank)
        loop.start()
        loop.run_precharge(meas, plant.step)
    n = log["t_s"].size
    modes = log["mode"].astype(np.int64).tolist()
    pumps = (log["pump_on"].astype(bool).tolist() if c == "VC" else [False] * n)
    Ts = float(log["Ts"])
    ylog = np.asarray(log["y_m"], dtype=float)
    # per row, what the channels compare, scaled: the logged increment y[k] - y[k-1] for v_m_s
    obs = np.stack([np.diff(ylog, prepend=ylog[0]) / (Ts * sc[ch]) if ch == "v_m_s"
                    else np.asarray(log[ch], dtype=float) / sc[ch] for ch in chans])
    w = np.asarray(log.get("compare", np.ones(n)), dtype=float)   # clock slips: not compared
    window = plant.delay + LATE_WINDOW
    start = plant.snapshot()

    def cmd(j: int, is_late: bool) -> tuple[int, bool]:
        i = j - 1 if (is_late and j > 0) else j
        return modes[i], pumps[i]

    def err(k: int, option: bool, prior: np.ndarray | None) -> float:
        """Squared scaled misfit of rows k+1 .. k+window, row k's command late or not; the later
        rows late as ``prior`` says (None: as ``option``, the latency holding for a while)."""
        e = 0.0
        y_prev = plant.true_state()["y"]
        for j in range(k, min(k + window, n - 1)):
            f = option if (j == k or prior is None) else bool(prior[j])
            m = plant.step(*cmd(j, f))
            y = plant.true_state()["y"]
            r = {"y_m": y, "v_m_s": (y - y_prev) / Ts, "pa_Pa": m.pa, "pb_Pa": m.pb, "pt_Pa": m.pt}
            y_prev = y
            e += float(sum((r[ch] / sc[ch] - obs[i, j + 1]) ** 2 for i, ch in enumerate(chans))
                       ) * float(w[j + 1])
        return e

    def sweep(prior: np.ndarray | None) -> np.ndarray:
        plant.restore(start)
        late = np.zeros(n, dtype=bool)
        last = False
        for k in range(n - 1):
            if k > 0 and (modes[k], pumps[k]) != (modes[k - 1], pumps[k - 1]):
                snap = plant.snapshot()
                e_on = err(k, False, prior)
                plant.restore(snap)
                e_late = err(k, True, prior)
                plant.restore(snap)
                # the answer expected (this row's in the prior, else the last switch's) unless
                # the other fits better by the margin
                d = bool(prior[k]) if prior is not None else last
                e_d, e_o = (e_late, e_on) if d else (e_on, e_late)
                late[k] = last = (not d) if e_o < LATE_MARGIN * e_d else d
            plant.step(*cmd(k, bool(late[k])))
        return late

    # first as if the latency held over the window, then with those answers for the later rows
    return sweep(sweep(None))


@dataclass
class TwinFit:
    """Result of :func:`fit_twin` (SPEC 15).

    Attributes
    ----------
    circuit : str
        "DPC" or "VC".
    keys : list of str
        The fitted configuration keys.
    fitted, start, std : dict
        Fitted value, starting (default) value and standard deviation per key (SI).
    bounds : dict
        ``key -> (low, high)`` used by the optimiser.
    residuals : dict
        Per channel (``y_m``, ``v_m_s`` and the pressures): RMS and max
        |replayed - logged| at the start and at the fit, in the channel's
        unit (m, m/s or Pa), its scale and whether it was ``fitted``.
    position : str
        How the position entered the fit: "increment" (``v_m_s``) or "absolute" (``y_m``).
    cost : float
        ``0.5 sum r^2`` of the scaled residuals at the fit.
    nfev : int
        Optimiser iterations' function evaluations (``least_squares`` nfev).
    replays : int
        Replays of the log in all, finite-difference Jacobians included.
    elapsed_s : float
        Wall time of the fit [s].
    latency : dict
        The loop latency found in the log (SPEC 20): ``key``
        (``params.timing.d_hw``), ``value`` (the hardware delay used by the
        fit [samples]), ``start`` (the configuration's), ``delay_samples``
        (``d_sw + d_hw``: command to effect [samples]), ``delay_ms``,
        ``cost`` per candidate value and ``method``.
    warnings : list of str
        E.g. the fitted residual is not better than the start's.
    config : ExperimentConfig
        The base configuration with the fitted values applied.
    """

    circuit: str
    keys: list[str]
    fitted: dict[str, float]
    start: dict[str, float]
    std: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    residuals: dict[str, dict[str, float]]
    cost: float
    nfev: int
    replays: int
    elapsed_s: float
    success: bool
    message: str
    scales: dict[str, float]
    config: Any = field(repr=False, default=None)
    log: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    replay_start: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    replay_fit: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    base: str = ""
    precharge: dict[str, Any] = field(default_factory=dict)
    latency: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    position: str = POSITION_RESIDUAL

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``params.json``): ``fitted``, ``uncertainty``, per-key detail, residuals."""
        return {
            "procedure": "twin calibration from a closed-loop log (SPEC 15)",
            "circuit": self.circuit,
            "base_experiment": self.base,
            "fitted": dict(self.fitted),
            "uncertainty": dict(self.std),
            "keys": {k: {"value": self.fitted[k], "std": self.std[k], "start": self.start[k],
                         "bounds": list(self.bounds[k]),
                         "rel_std": (self.std[k] / abs(self.fitted[k]) if self.fitted[k] else None)}
                     for k in self.keys},
            "uncertainty_model": "linearised least squares, cov = s^2 (J^T J)^-1, residuals treated as "
                                 "independent (a lower bound)",
            "residuals": self.residuals,
            "residual_scales": dict(self.scales),
            "position_residual": self.position,
            "cost": self.cost,
            "nfev": self.nfev,
            "replays": self.replays,
            "elapsed_s": self.elapsed_s,
            "success": self.success,
            "message": self.message,
            "precharge": dict(self.precharge),
            "latency": dict(self.latency),
            "warnings": list(self.warnings),
            "samples": int(self.log["t_s"].size) if self.log else 0,
            "overrun_rows_read_as_M1": [int(i) for i in self.log.get("overrun_rows", [])],
            "clock_slip_rows": [int(i) for i in self.log.get("slip_rows", [])],
            "rows_not_compared": int(np.sum(self.log["compare"] == 0)) if "compare" in self.log else 0,
            "Ts": float(self.log["Ts"]) if self.log else None,
        }

    def params_overrides(self) -> dict[str, float]:
        """Fitted ``params.*`` keys without the prefix (dotted SystemParams keys)."""
        out = {k[len("params."):]: v for k, v in self.fitted.items() if k.startswith("params.")}
        if self.latency and self.latency.get("value") != self.latency.get("start"):
            out["timing.d_hw"] = int(self.latency["value"])     # the latency found (SPEC 20)
        return out

    def to_params_dict(self) -> dict[str, Any]:
        """The fitted ``params.*`` keys as nested SystemParams sections (``--params`` TOML)."""
        return _nest(self.params_overrides())

    def to_config_dict(self) -> dict[str, Any]:
        """Every fitted key, nested (``pneumpc run NAME --config FILE`` reads it)."""
        flat: dict[str, Any] = dict(self.fitted)
        if self.latency and self.latency.get("value") != self.latency.get("start"):
            flat["params.timing.d_hw"] = int(self.latency["value"])
        return {"circuit": self.circuit, **_nest(flat)}

    def plot(self) -> Any:
        """Logged vs replayed signals (default start and fit), one panel per channel."""
        import matplotlib.pyplot as plt

        chans = twin_channels(self.circuit)
        fig, axes = plt.subplots(len(chans), 1, figsize=(10, 2.2 * len(chans) + 0.6), sharex=True,
                                 constrained_layout=True)
        t = self.log["t_s"]
        unit = {"y_m": (1e3, "position [mm]")}
        for ax, ch in zip(np.atleast_1d(axes), chans):
            f, lab = unit.get(ch, (1e-3, f"{ch[:2]} [kPa]"))
            ax.plot(t, self.log[ch] * f, color="k", lw=1.3, label="logged")
            ax.plot(t, self.replay_start[ch] * f, color="0.6", lw=0.9, ls="--", label="replay, defaults")
            ax.plot(t, self.replay_fit[ch] * f, color="C3", lw=0.9, label="replay, fitted")
            r = self.residuals[ch]
            ax.set_ylabel(lab)
            ax.set_title(f"{ch}: RMS residual {r['rms_start']:.3g} {r['unit']} (defaults) -> {r['rms']:.3g} "
                         f"{r['unit']} (fitted)", fontsize=8, loc="left")
        np.atleast_1d(axes)[0].legend(fontsize=8, loc="best")
        np.atleast_1d(axes)[-1].set_xlabel("time [s]")
        fitted = ", ".join(f"{k.split('.')[-1]} = {v:.4g}" for k, v in self.fitted.items())
        fig.suptitle(f"{self.circuit} twin calibration: {fitted}", fontsize=9)
        return fig


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    return out


def fit_twin(
    data: Any,
    circuit: str,
    keys: Sequence[str] | str,
    *,
    config: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    scales: Mapping[str, float] | None = None,
    max_nfev: int | None = None,
    precharge_s: float | None = None,
    latency: str | int = "estimate",
    latency_range: Sequence[int] = (0, 1, 2, 3, 4),
    latency_jitter: bool | None = None,
    position: str = POSITION_RESIDUAL,
) -> TwinFit:
    """Fit configuration keys of the twin to a closed-loop log (SPEC 15).

    Parameters
    ----------
    data : path, DataFrame or mapping
        The log: columns :func:`log_columns` (``t_s`` [s], ``y_m`` [m],
        ``pa_Pa``, ``pb_Pa`` (VC also ``pt_Pa``) [Pa], ``mode`` 1..5, VC
        ``pump_on`` 0/1), uniformly sampled at ``timing.Ts``.
    circuit : {"DPC", "VC"}
        Which twin replays it.
    keys : sequence of str or str
        Keys to fit (comma-separated if one string), ``params.*`` or
        ``plant.*``, real-valued, e.g. ``params.geometry.M``.
    config : path, optional
        A run's ``config.toml`` (settings of the twin that made or models
        the log: variant, options); the fitted keys still start at the
        registry defaults.
    overrides : mapping, optional
        Further fixed ``KEY=VALUE`` settings, applied after ``config``.
    bounds : mapping, optional
        ``key -> (low, high)`` in SI, replacing :data:`DEFAULT_BOUNDS`.
    scales : mapping, optional
        Residual scale per channel [m or Pa], replacing :data:`DEFAULT_SCALES`.
    max_nfev : int, optional
        Cap on replays (default ``100 * (len(keys) + 1)``).
    precharge_s : float, optional
        VC: duration of the logged run's tank pre-charge [s]; by default
        ``init_time_s`` of the ``metrics.json`` next to a log file (as
        ``pneumpc run`` / ``rig run`` write it), else the supervisor's rule
        (:func:`replay`).
    latency : "estimate", "config" or int
        The loop latency -- samples between a logged command and its effect
        (SPEC 20). ``"estimate"`` (default): the hardware delay
        ``params.timing.d_hw`` is chosen from ``latency_range`` as the value
        whose replay fits the log best, at the start values and again at the
        fitted ones (a real rig, or a Modbus link, has its own latency, not
        the simulator's); ``"config"``: as configured; an integer: that
        ``d_hw`` [samples].
    latency_range : sequence of int
        Candidate ``d_hw`` values for ``"estimate"`` [samples].
    latency_jitter : bool, optional
        Also find which commands acted one sample later than the latency
        (:func:`late_commands`; a rig sampling its outputs at its own phase
        makes that vary from switch to switch) and replay them so. Default:
        with ``latency="estimate"``. Reported in ``latency``
        (``late_commands`` of ``switches``).
    position : {"increment", "absolute"}
        How the position enters the residual (module docstring, D-I15):
        its increments per sample (``v_m_s``, default) or the absolute
        position (``y_m``, the 0.2 fit).

    Returns
    -------
    TwinFit
        With ``latency`` (what was found and used) and ``warnings`` (e.g. the
        fitted residual is not better than the start's).
    """
    from scipy.optimize import least_squares

    from pneumpc.experiments.config import apply_overrides

    c = _circuit(circuit)
    log = read_log(data, c)
    base, defaults = _base_config(c, config, overrides)
    if isinstance(keys, str):
        keys = keys.split(",")
    ks = _check_keys(keys, defaults)
    x0 = np.array([float(_key_value(defaults, k)) for k in ks])
    lo, hi = _bounds(ks, x0, defaults, bounds)
    sc = dict(DEFAULT_SCALES)
    for ch, v in dict(scales or {}).items():
        if ch not in sc or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise PneumpcInputError(f"residual scale {ch}={v!r}: channels are {', '.join(sc)}, scales > 0")
        sc[ch] = float(v)
    pre_steps, pre_src = _precharge(data, c, precharge_s, float(log["Ts"]))
    chans = cost_channels(c, position)
    # optimise in units of the start value (or of the upper bound for a zero default)
    typ = np.where(x0 != 0.0, np.abs(x0), np.maximum(np.abs(lo), np.abs(hi)))
    n_bad = [0]
    n_rep = [0]

    def cfg_at(x: np.ndarray) -> Any:
        return apply_overrides(base, {k: float(v) for k, v in zip(ks, x)})

    jitter = (latency == "estimate") if latency_jitter is None else bool(latency_jitter)
    late: list[np.ndarray | None] = [None]    # per-row lateness in force (late_commands)

    def find_late(x: np.ndarray, current: np.ndarray | None = None) -> np.ndarray | None:
        """The late commands at ``x``: :func:`late_commands`' answer, none late, or ``current``,
        whichever replays the log best (so a new answer never makes the fit's cost worse)."""
        if not jitter:
            return None
        cfg = cfg_at(x)
        log = cur[0]
        try:
            cands = [None, late_commands(log, cfg, c, pre_steps, sc, position)]
        except (SimulationError, PneumpcConfigError):
            return current
        if current is not None:
            cands.append(current)
        best_c, best_v = math.inf, None
        for cand in cands:
            n_rep[0] += 2
            try:
                v = _cost(replay(log, cfg, c, pre_steps, cand), log, chans, sc)
            except SimulationError:
                continue
            if v < best_c:
                best_c, best_v = v, cand
        return best_v

    #: the log the optimiser fits: the whole log, or its head during the short fits
    cur = [log]
    n_head = min(log["t_s"].size, max(10, int(round(SHORT_FIT_S / float(log["Ts"])))))
    head = {k: (v if k in ("Ts", "overrun_rows", "slip_rows") else v[:n_head]) for k, v in log.items()}

    def run(x: np.ndarray) -> np.ndarray:
        n_rep[0] += 1
        rep = replay(cur[0], cfg_at(x), c, pre_steps, late[0])
        return np.concatenate([_scaled(rep, cur[0], ch, sc) for ch in chans])

    def resid(z: np.ndarray) -> np.ndarray:
        x = np.clip(z * typ, lo, hi)
        try:
            return run(x)
        except SimulationError:  # a replay that blows up is far from any fit
            n_bad[0] += 1
            return np.full(len(chans) * cur[0]["t_s"].size, 1e3)

    t0 = time.perf_counter()
    try:
        start_rep = replay(log, cfg_at(x0), c, pre_steps)
    except SimulationError as exc:
        raise PneumpcInputError(f"the twin cannot replay the log at the default values: {exc}") from None
    start_cost = _cost(start_rep, log, chans, sc)
    d_hw0 = int(base.params.timing.d_hw)
    lat: dict[str, Any] = {"key": "params.timing.d_hw", "start": d_hw0}

    def with_dhw(d_hw: int) -> None:
        nonlocal base
        base = apply_overrides(base, {"params.timing.d_hw": int(d_hw)})

    def scan(x: np.ndarray, cands: Sequence[int], with_late: bool = False
             ) -> tuple[dict[int, float], dict[int, np.ndarray | None]]:
        out: dict[int, float] = {}
        lates: dict[int, np.ndarray | None] = {}
        keep = base
        for dh in cands:
            with_dhw(dh)
            lates[int(dh)] = find_late(x) if with_late else None
            try:
                out[int(dh)] = _cost(replay(log, cfg_at(x), c, pre_steps, lates[int(dh)]), log, chans, sc)
            except (SimulationError, PneumpcConfigError):
                out[int(dh)] = math.inf
            n_rep[0] += 1
        _restore(keep)
        return out, lates

    def _restore(cfg: Any) -> None:
        nonlocal base
        base = cfg

    ranked: list[int] = []      # the candidate latencies, best first at the start values
    if latency == "estimate":
        cands = sorted({int(v) for v in latency_range if int(v) >= 0})
        if not cands:
            raise PneumpcInputError(f"latency_range {latency_range!r} needs integers >= 0")
        costs, _ = scan(x0, cands)
        ranked = sorted(costs, key=lambda k: (costs[k], abs(k - d_hw0)))
        best = ranked[0]
        lat.update(method="replay cost over params.timing.d_hw at the start values; short fits "
                          "at each on the log's head, the full fit at the best of those"
                          + ("; at each, which commands acted one sample later (late_commands)"
                             if jitter else ""),
                   cost_start={str(k): v for k, v in costs.items()})
        with_dhw(best)
    elif latency == "config":
        best = d_hw0
        lat.update(method="as configured")
    else:
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise PneumpcInputError(f"latency = {latency!r} must be 'estimate', 'config' or an "
                                    f"integer d_hw >= 0 [samples]")
        best = int(latency)
        lat.update(method="given")
        with_dhw(best)

    def solve(z0: np.ndarray, nfev: int | None = None) -> Any:
        return least_squares(resid, z0, bounds=(lo / typ, hi / typ), method="trf",
                             diff_step=1e-2, x_scale=1.0,
                             max_nfev=nfev or max_nfev or 100 * (len(ks) + 1))

    def search(late_first: bool, cands: Sequence[Any]
               ) -> tuple[Any, int, np.ndarray | None, Any, dict[str, Any]]:
        """One path of the fit: (solution, d_hw, late commands, base config, latency notes).
        ``late_first``: the late commands are found at the start values, before any fit; else
        at the fitted values, and the fit is refined with them. ``cands``: the latencies given a
        short fit (best first)."""
        info: dict[str, Any] = {}
        best = int(base.params.timing.d_hw)
        late[0] = None
        z_start = x0 / typ
        if latency == "estimate" and len(cands) > 1:
            # the start values may be far enough off to prefer a wrong delay: a short fit at each
            # candidate (on the log's head, SHORT_FIT_S), the full fit from the best of them
            short, short_late = {}, {}
            cur[0] = head
            try:
                for dh in [int(v) for v in cands][:SHORT_FITS]:
                    with_dhw(dh)
                    late[0] = short_late[dh] = find_late(x0) if late_first else None
                    short[dh] = solve(x0 / typ, 10 * (len(ks) + 1))
            finally:
                cur[0] = log
            best = _pick({k: float(v.cost) for k, v in short.items()},
                         lambda k: (_n_late(short_late[k]), abs(k - d_hw0)))
            info["short_fit_cost"] = {str(k): 2.0 * float(v.cost) for k, v in short.items()}
            info["short_fit_rows"] = int(n_head)
            with_dhw(best)
            if late_first and n_head < log["t_s"].size:
                late[0] = find_late(x0)                   # over the whole log
            else:
                late[0] = short_late[best]
            z_start = short[best].x
        else:
            if latency == "estimate" and cands:
                best = int(cands[0])
                with_dhw(best)
            if late_first:
                late[0] = find_late(x0)
        sol = solve(z_start)
        for _ in range(LATE_ROUNDS if jitter else 0):
            # which commands were late, at the fitted values; refitted while that changes
            new = find_late(np.clip(sol.x * typ, lo, hi), late[0])
            if new is late[0] or (new is not None and late[0] is not None
                                  and np.array_equal(new, late[0])):
                break
            late[0] = new
            sol = solve(sol.x)
        if latency == "estimate":
            # the latency again at the fitted values: a neighbour that fits better is refitted once
            xf = np.clip(sol.x * typ, lo, hi)
            near = [v for v in (best - 1, best + 1) if v >= 0]
            costs_fit, near_late = scan(xf, near, with_late=jitter)
            costs_fit[best] = 2.0 * float(sol.cost)
            near_late[best] = late[0]
            nb = _pick(costs_fit, lambda k: (k != best, _n_late(near_late[k])))
            if nb != best:
                best = nb
                with_dhw(best)
                late[0] = near_late[best]
                sol = solve(sol.x)
            info["cost_fit"] = {str(k): v for k, v in sorted(costs_fit.items())}
        return sol, best, late[0], base, info

    start_base = base
    paths = [search(False, ranked)]
    if jitter:
        # the late commands found at the start values can be the start's model error, not the
        # log's (a start 30 % off flags most switches); found at a fit they can come too late
        # to undo a fit the jitter misled (a Modbus log): both paths, the better one kept. The
        # second gives short fits to the first's two best latencies only (time)
        _restore(start_base)
        sf = paths[0][4].get("short_fit_cost", {})
        paths.append(search(True, sorted(sf, key=lambda k: sf[k])[:2] if sf else ranked))
        lat["paths_cost"] = {"late_after_fit": 2.0 * float(paths[0][0].cost),
                             "late_at_start": 2.0 * float(paths[1][0].cost)}
    i_path = _pick({i: float(p[0].cost) for i, p in enumerate(paths)},
                   lambda i: (_n_late(paths[i][2]), abs(paths[i][1] - d_hw0), i))
    sol, best, late[0], chosen_base, info = paths[i_path]
    _restore(chosen_base)
    lat.update(info)
    Ts = float(log["Ts"])
    d_sw = int(base.params.timing.d_sw)
    lat.update(value=int(best), delay_samples=d_sw + int(best), delay_ms=(d_sw + int(best)) * Ts * 1e3)
    if jitter:
        modes = np.asarray(log["mode"])
        switch = np.r_[False, modes[1:] != modes[:-1]]
        if c == "VC":
            pumps = np.asarray(log["pump_on"])
            switch |= np.r_[False, pumps[1:] != pumps[:-1]]
        n_late = int(np.sum(late[0])) if late[0] is not None else 0
        lat.update(switches=int(np.sum(switch)), late_commands=n_late,
                   late_rows=[int(i) for i in np.flatnonzero(late[0])] if late[0] is not None else [])
    elapsed = time.perf_counter() - t0
    xf = np.clip(sol.x * typ, lo, hi)
    fit_rep = replay(log, cfg_at(xf), c, pre_steps, late[0])
    m, n = len(chans) * int(np.sum(log["compare"] > 0)), len(ks)
    s2 = 2.0 * float(sol.cost) / max(m - n, 1)
    jac = np.asarray(sol.jac)
    try:
        cov = s2 * np.linalg.pinv(jac.T @ jac)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * typ
    except np.linalg.LinAlgError:  # pragma: no cover - pinv converges for finite J
        std = np.full(n, math.nan)
    # a key the residual does not depend on at all (a log without motion, for the mass) is not
    # known to +- 0 (what the pseudo-inverse gives it) but not at all
    std = np.where(np.any(jac != 0.0, axis=0), std, math.inf) if jac.ndim == 2 else std
    res = {}
    warnings: list[str] = []
    for ch in ("y_m", "v_m_s") + twin_channels(c)[1:]:
        sel = log["compare"] > 0                      # the rows compared (no clock slip)
        d0 = (_scaled(start_rep, log, ch, sc) * sc[ch])[sel]
        d1 = (_scaled(fit_rep, log, ch, sc) * sc[ch])[sel]
        res[ch] = {"rms_start": float(np.sqrt(np.mean(d0 ** 2))), "max_start": float(np.max(np.abs(d0))),
                   "rms": float(np.sqrt(np.mean(d1 ** 2))), "max": float(np.max(np.abs(d1))),
                   "unit": _UNITS.get(ch, "Pa"), "scale": sc[ch], "fitted": ch in chans}
        if ch.endswith("_Pa"):
            # the log's own sensor noise: what a perfect model would still leave (D-I16)
            nf = noise_floor(np.asarray(log[ch])[sel])
            res[ch]["noise"] = nf
            res[ch]["rms_over_noise"] = res[ch]["rms"] / nf if nf > 0 else math.nan
        if ch in chans and res[ch]["rms"] > (1.0 + CHANNEL_WORSE) * res[ch]["rms_start"]:
            warnings.append(f"{ch}: the fitted RMS residual {res[ch]['rms']:.3g} {res[ch]['unit']} is "
                            f"worse than the start's {res[ch]['rms_start']:.3g}")
        ratio = res[ch].get("rms_over_noise", math.nan)
        if ch in chans and ratio > NOISE_RATIO_WARN:
            warnings.append(f"{ch}: the fitted RMS residual {res[ch]['rms']:.3g} Pa is {ratio:.0f} times "
                            f"the log's own sensor noise ({res[ch]['noise']:.3g} Pa): the fitted twin "
                            f"leaves most of what the log shows unexplained (a key not fitted, the "
                            f"latency, a fault); check the fit before using it")
    n_off = int(np.sum(log["compare"] == 0))
    if n_off > SLIP_WARN_FRACTION * log["t_s"].size:
        warnings.append(f"{n_off} of {log['t_s'].size} rows were not compared: the rig's counter rig_k "
                        f"slipped at {log['slip_rows'].size} rows (readings taken on the other side of a "
                        f"rig tick: the loop read the rig at the edge of its sample); the keys and the "
                        f"late commands may then be several percent off -- record again (a less loaded "
                        f"machine, or another start, moves the loop's phase)")
    fit_cost = _cost(fit_rep, log, chans, sc)
    if not fit_cost < start_cost and fit_cost > 0.0:     # (0 and 0: the log replayed exactly)
        warnings.insert(0, f"the fitted residual (cost {fit_cost:.4g}) is not better than the start's "
                           f"({start_cost:.4g}): the model may lack what the log shows (latency, "
                           f"a key not fitted); check the log and the --fit keys")
    msg = str(sol.message) + (f"; {n_bad[0]} replay(s) failed and were scored as far off" if n_bad[0] else "")
    return TwinFit(
        circuit=c, keys=ks, fitted={k: float(v) for k, v in zip(ks, xf)},
        start={k: float(v) for k, v in zip(ks, x0)}, std={k: float(v) for k, v in zip(ks, std)},
        bounds={k: (float(a), float(b)) for k, a, b in zip(ks, lo, hi)}, residuals=res,
        cost=float(sol.cost), nfev=int(sol.nfev), replays=n_rep[0] + 2, elapsed_s=elapsed, success=bool(sol.success),
        message=msg, scales={ch: sc[ch] for ch in chans}, config=cfg_at(xf), log=log,
        replay_start=start_rep, replay_fit=fit_rep, base=defaults.name,
        precharge={"source": pre_src, "steps": pre_steps}, latency=lat, warnings=warnings,
        position=position,
    )


def _cost(rep: Mapping[str, np.ndarray], log: Mapping[str, np.ndarray], chans: Sequence[str],
          sc: Mapping[str, float]) -> float:
    """``sum r^2`` of the scaled residuals of a replay (2 x the least-squares cost)."""
    return float(sum(np.sum(_scaled(rep, log, ch, sc) ** 2) for ch in chans))


def _precharge(data: Any, circuit: str, precharge_s: float | None, Ts: float) -> tuple[int | None, str]:
    """(pre-charge samples or None, where that came from) for the VC replay."""
    if circuit != "VC":
        return None, "none (DPC)"
    if precharge_s is None and isinstance(data, (str, Path)):
        mpath = Path(data).parent / "metrics.json"
        if mpath.is_file():
            import json

            try:
                v = json.loads(mpath.read_text()).get("init_time_s")
            except (ValueError, OSError, AttributeError):
                v = None
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
                return int(round(v / Ts)), f"init_time_s = {v:g} s of {mpath}"
    if precharge_s is None:
        return None, "supervisor rule (until the replayed tank reads tank.precharge_Pa)"
    if isinstance(precharge_s, bool) or not isinstance(precharge_s, (int, float)) or \
            not math.isfinite(precharge_s) or precharge_s < 0:
        raise PneumpcInputError(f"precharge_s = {precharge_s!r} must be a number of seconds >= 0")
    return int(round(precharge_s / Ts)), f"precharge_s = {precharge_s:g} s (given)"
