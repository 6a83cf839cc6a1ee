"""The real-time loop: a registry experiment against a rig at Ts = 10 ms (SPEC 13).

:class:`RigLoop` (front door :func:`run_on_rig`) is ``pneumpc rig run``. Per sample ``k`` (absolute
deadline ``t_0 + k Ts``: coarse sleep, then spin for the last stretch):

1. write the outputs decided in the previous period (the software delay is
   the loop's own: a decision is written at the next deadline, SPEC 3);
2. read the sensors;
3. :meth:`pneumpc.loop.ControlLoop.decide` -- the same step as
   ``pneumpc run`` (with the stuck-sensor detector on);
4. hand the row to the recorder process (Parquet parts, ``status.json``).

An I/O error gives the safe state for that sample (M1, every output off,
shown to the controller) and a reconnection attempt at the next deadline; a
decision that finished after the next deadline (an **overrun**) is
discarded (the controller and the detectors are told so:
:meth:`~pneumpc.loop.ControlLoop.overruled`), the missed samples are
recorded as safe samples and the outputs go off. A sample without a reading repeats the last reading in the record
(sample and hold) and says why in ``fallback``. Both are counted and their reasons recorded (``fallback``). Garbage
collection is frozen during the loop; real-time scheduling (SCHED_FIFO) is
used only if the OS allows it. Ctrl-C (or SIGTERM) writes every output off
at once and keeps the data (the recorder is a separate process, so the
Parquet writing never holds the loop's interpreter lock). The time series, metrics (with ``loop``, SPEC
13) and figure are those of ``pneumpc run``.

Safety (SPEC 17.2, ``cfg.rig``, :class:`~pneumpc.experiments.rig_options.RigOptions`):

* **soft limits** -- ``rig.soft_limits_m = [lo, hi]``: the setpoint must lie
  inside (checked before the rig is touched); a measured position outside
  puts every output off at once (in the same sample), ends the run
  (``incomplete``) and writes ``stopped`` (``reason``, ``time_s``,
  ``position_m``, ``phase``) into metrics.json; the samples up to there are
  kept, the last one marked in ``fallback``;
* **emergency stop** -- the map's e-stop input active in a reading does the
  same, in the sample that read it;
* **start check** -- before the loop: every sensor plausible
  (:func:`pneumpc.signals.check_measurement`), no e-stop, inside the soft
  limits, and the carriage within ``rig.start_tolerance_m`` of the
  setpoint at t = 0 (any trajectory: the run's own setpoint table), else
  :class:`~pneumpc.errors.PneumpcInputError` with the reading (exit 2);
  ``move_to_start`` first moves the carriage there with the run's
  controller on a slow ramp (``rig.move_speed_m_s``), the same safety
  checks, outputs off on success, failure or ``rig.move_timeout_s``;
* **status** -- ``on_status`` gets a dict every second (time, setpoint,
  position, error, mode, overruns; ``pneumpc rig run`` prints it).
"""

from __future__ import annotations

import gc
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from pneumpc.closedloop import COLUMNS, ClosedLoopResult, RowTable, check_pairing, make_result, sample_row
from pneumpc.errors import PneumpcInputError
from pneumpc.diagnosis import FaultDetector
from pneumpc.experiments.rig_options import RigOptions
from pneumpc.loop import ControlLoop, StuckSensorDetector, n_samples
from pneumpc.rig.io import RigIOError
from pneumpc.signals import OUTPUTS_OFF, check_measurement

__all__ = ["run_on_rig", "RigLoop", "RigRun", "loop_summary", "LOOP_COLUMNS",
           "check_setpoint_limits", "format_reading"]

#: extra columns of a rig run's time series [ms, -]
LOOP_COLUMNS = ("period_ms", "compute_ms", "io_ms", "rig_k", "overrun")
_SPIN_S = 0.0015     # spin this long before a deadline (sleep before)


@dataclass
class RigRun:
    """What :func:`run_on_rig` produced.

    Attributes
    ----------
    dir : Path
        Run folder.
    status : str
        "complete" or "incomplete" (interrupted, or stopped safely after a
        link loss).
    metrics : dict
        metrics.json content (``loop`` included).
    result : ClosedLoopResult
        The recorded time series.
    reason : str
        Why the run stopped early ("" if it did not).
    """

    dir: Path
    status: str
    metrics: dict[str, Any]
    result: ClosedLoopResult
    reason: str = ""
    events: list[Any] = field(default_factory=list)


def check_setpoint_limits(yd: np.ndarray, Ts: float, limits: tuple[float, ...]) -> None:
    """Refuse a setpoint that leaves the soft limits (SPEC 17.2).

    Parameters
    ----------
    yd : ndarray
        The setpoint at each tracking sample [m].
    Ts : float
        Sample period [s].
    limits : tuple of float
        ``(lo, hi)`` [m]; empty: nothing to check.

    Raises
    ------
    PneumpcInputError
        The first sample outside, with its time and value.
    """
    if not limits:
        return
    lo, hi = limits
    bad = np.flatnonzero((yd < lo) | (yd > hi))
    if bad.size:
        k = int(bad[0])
        raise PneumpcInputError(
            f"the setpoint leaves rig.soft_limits_m = [{lo:g}, {hi:g}] m: yd = {yd[k] * 1e3:.2f} mm "
            f"at t = {k * Ts:.2f} s (range {yd.min() * 1e3:.2f}..{yd.max() * 1e3:.2f} mm); widen "
            f"the limits (--set rig.soft_limits_m=[LO,HI]) or change the trajectory")


def format_reading(meas: Any) -> str:
    """A reading for a message: ``y = 12.34 mm, pa = 101.3 kPa, ...`` (SI -> mm, kPa, RPM)."""
    def f(v: float, scale: float, unit: str) -> str:
        return f"{v * scale:.2f} {unit}" if math.isfinite(v) else "no reading"

    return (f"y = {f(meas.y, 1e3, 'mm')}, pa = {f(meas.pa, 1e-3, 'kPa')}, pb = "
            f"{f(meas.pb, 1e-3, 'kPa')}, pt = {f(meas.pt, 1e-3, 'kPa')}, n_a = "
            f"{f(meas.n_a, 1, 'RPM')}, n_b = {f(meas.n_b, 1, 'RPM')}")


def _stats(a: np.ndarray) -> dict[str, float]:
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(np.max(a))}


def loop_summary(data: dict[str, np.ndarray], *, n_io_errors: int, rt: str,
                 reconnects: int = 0) -> dict[str, Any]:
    """The ``loop`` key of metrics.json (SPEC 13): period, compute and I/O times [ms],
    overruns and their fraction, I/O errors, the scheduling used."""
    n = int(data["period_ms"].size)
    over = int(np.sum(data["overrun"])) if n else 0
    return {
        "period_ms": _stats(data["period_ms"]),
        "compute_ms": _stats(data["compute_ms"]),
        "io_ms": _stats(data["io_ms"]),
        "overruns": over,
        "overrun_fraction": over / n if n else math.nan,
        "io_errors": int(n_io_errors),
        "reconnects": int(reconnects),
        "samples": n,
        "scheduling": rt,
    }


def _realtime_scheduling() -> str:
    """Ask for SCHED_FIFO (priority 10) if the OS allows it; say what we got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # type: ignore[attr-defined]
        return "SCHED_FIFO"
    except (AttributeError, PermissionError, OSError):
        return "SCHED_OTHER (real-time scheduling not permitted)"


def _restore_scheduling(rt: str) -> None:
    if rt == "SCHED_FIFO":
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # type: ignore[attr-defined]
        except (AttributeError, PermissionError, OSError):
            pass


def _record_main(run_dir: str, experiment: str, fingerprint: str, chunk_rows: int,
                 status: dict, q: Any, parent: int, ready: Any) -> None:
    """The recorder process: rows from the queue to Parquet parts and status.json."""
    from pneumpc.runs.records import RunRecorder

    rec = RunRecorder(run_dir, experiment=experiment, fingerprint=fingerprint,
                      chunk_rows=chunk_rows)
    rec._status = dict(status)
    ready.set()
    while True:
        if not q.poll(1.0):
            if os.getppid() != parent:      # the loop's process is gone (kill -9): keep what came
                rec.flush()
                return
            continue
        try:
            item = q.recv()
        except EOFError:                    # the loop's end of the pipe closed
            rec.flush()
            return
        if item is None:
            rec.flush()
            return
        kind, payload = item
        if kind == "row":
            rec.on_sample(payload)
        else:
            rec.update(**payload)


class _Writer:
    """The recorder in its own process, so Parquet writing never holds the loop's GIL
    (a writer *thread* stalled the loop 40-100 ms per part on a loaded machine)."""

    def __init__(self, rec: Any) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.rec = rec
        # a plain pipe written by the loop thread itself: a Queue's feeder thread (normal
        # priority) would take the interpreter lock the real-time loop needs
        child, self.q = ctx.Pipe(duplex=False)
        self.ready = ctx.Event()
        self.proc = ctx.Process(
            target=_record_main, daemon=True, name="rig-recorder",
            args=(str(rec.dir), rec.experiment, rec.fingerprint, rec.chunk_rows,
                  dict(rec._status), child, os.getpid(), self.ready))
        self._child = child
        self.error: BaseException | None = None
        self.rows = 0

    def start(self) -> None:
        self.proc.start()
        self._child.close()                # the child holds its end
        self.ready.wait(timeout=30)        # imported and listening before the loop starts

    def put(self, item: Any) -> None:
        if item[0] == "row":
            self.rows += 1
        self.q.send(item)

    def stop(self) -> None:
        try:
            self.q.send(None)
        except OSError:
            pass
        self.proc.join(timeout=60)
        self.q.close()
        if self.proc.exitcode != 0:
            self.error = RuntimeError(f"recorder process exit code {self.proc.exitcode}")
        self.rec._n = self.rows           # what the parts on disk hold


def _sleep_until(deadline: float) -> float:
    """Sleep, then spin, until ``deadline`` (perf_counter) [s]; return the wake time."""
    now = time.perf_counter()
    rest = deadline - now - _SPIN_S
    if rest > 0:
        time.sleep(rest)
    while True:
        now = time.perf_counter()
        if now >= deadline:
            return now


class RigLoop:
    """The real-time loop of one run: timing, overruns, recording (see the module docstring).

    Build it (checks the duration and the run folder, builds the controller,
    nothing touches the rig yet), then :meth:`run`. :func:`run_on_rig` does
    both. Parameters as :func:`run_on_rig`.
    """

    def __init__(self, cfg: Any, io: Any, out_dir: str | Path, *,
                 duration_s: float | None = None, force: bool = False, csv: bool = False,
                 figures: bool = True, realtime: bool = True, faults: tuple = (),
                 max_link_loss_s: float = 1.0, progress: Callable[[int, int], None] | None = None,
                 stop: threading.Event | None = None, diagnosis: bool = True,
                 reactions: Mapping[str, str] | None = None,
                 on_alarm: Callable[[Any], None] | None = None,
                 thresholds: Any = None, live: Any = None, move_to_start: bool = False,
                 on_status: Callable[[dict[str, Any]], None] | None = None) -> None:
        from pneumpc.experiments.build import make_parts
        from pneumpc.runs.records import prepare_run_dir

        self.cfg, self.io = cfg, io
        self.Ts = Ts = float(cfg.params.timing.Ts)
        if duration_s is None:
            n_steps = cfg.n_steps
        else:
            if not isinstance(duration_s, (int, float)) or not math.isfinite(duration_s) \
                    or duration_s <= 0:
                raise PneumpcInputError(f"--duration {duration_s!r} must be a number of seconds > 0")
            n_steps = min(n_samples(duration_s, Ts), cfg.n_steps)
        self.n_steps = n_steps
        self.csv, self.figures, self.realtime = csv, figures, realtime
        self.faults, self.max_link_loss_s = tuple(faults), float(max_link_loss_s)
        self.progress, self.stop, self.live = progress, stop, live
        self.run_dir = prepare_run_dir(out_dir, force=force)
        _, self.controller, supervisor, setpoint = make_parts(cfg)
        check_pairing(self.controller, cfg.circuit, Ts)
        d = getattr(self.controller, "d", cfg.params.timing.delay)
        det = StuckSensorDetector(cfg.circuit, cfg.params, d)
        # the fault detector of SPEC 20 (thresholds from fault-free runs, docs/diagnosis.md)
        # its commands take effect after the rig's actuation delay (timing.delay = d_sw + d_hw),
        # the delay its thresholds were calibrated with -- not the controller's own prediction
        # delay (DVMPC's `delay` key; 1 in the published tuning), D-DG9
        self.diagnosis = (FaultDetector(cfg.circuit, cfg.params, thresholds, reactions=reactions)
                          if diagnosis else None)
        self.on_alarm = on_alarm
        self.loop = ControlLoop(self.controller, setpoint, n_steps=n_steps, Ts=Ts,
                                circuit=cfg.circuit, supervisor=supervisor, detector=det,
                                diagnosis=self.diagnosis)
        self.is_vc = cfg.circuit == "VC"
        self.rows = RowTable(COLUMNS + LOOP_COLUMNS)
        self.e0: dict[str, float] | None = None     # energy at the first tracking sample
        self.e_pre0: float | None = None            # energy at the first pre-charge sample
        self.init_time = self.init_energy = 0.0
        self.n_io_errors = 0
        self.held: Any = None                        # the last good reading
        self.writer: _Writer | None = None
        # SPEC 17.2: soft limits, start check, e-stop, status line
        self.opts: RigOptions = getattr(cfg, "rig", None) or RigOptions()
        self.supervisor = supervisor
        self.move_to_start = bool(move_to_start)
        self.on_status = on_status
        self.status_every = max(1, int(round(1.0 / Ts)))     # one status per second
        self.n_overruns = 0
        self.stopped: dict[str, Any] | None = None
        self.moved: dict[str, Any] | None = None
        yd = self.loop.windows[:, 0]
        self.y_start = float(yd[0])                  # the setpoint at t = 0, whatever the trajectory
        check_setpoint_limits(yd, Ts, self.opts.soft_limits_m)

    # ------------------------------------------------------------ recording
    def _record(self, cmd: Any, reading: Any, period: float, compute: float, io_s: float,
                overrun: bool) -> None:
        """One tracking sample into the record (a missing reading holds the last one)."""
        if reading is None:
            reading = self.held
        e = reading.energy if reading is not None else {}
        if self.e0 is None:
            self.e0 = dict(e) if e else {}
        nan = math.nan
        row = sample_row(cmd, reading.meas if reading is not None else None, Ts=self.Ts,
                         is_vc=self.is_vc, y_true=reading.y_true if reading else nan,
                         v_true=reading.v_true if reading else nan, energy=e, energy0=self.e0)
        row.update({"period_ms": period * 1e3, "compute_ms": compute * 1e3, "io_ms": io_s * 1e3,
                    "rig_k": int(reading.k) if reading else -1, "overrun": int(overrun)})
        self.rows.add(row)
        self.writer.put(("row", {c: row[c] for c in COLUMNS + LOOP_COLUMNS}))
        if self.live is not None:    # SPEC 18: never blocks, a datagram the socket cannot take is dropped
            self.live.on_row(row)

    def _alarms(self) -> list[dict[str, Any]] | None:
        """The live detector's alarms (metrics.json ``alarms``); None without a detector."""
        return None if self.diagnosis is None else self.diagnosis.alarm_dicts

    def _tracking_started(self, cmd: Any) -> None:
        """VC: the pre-charge's time and energy, on disk before tracking is recorded."""
        if cmd.tracking_started and self.is_vc:
            self.init_time = self.loop.precharge_time_s
            e = self.held.energy if self.held is not None else {}
            self.init_energy = sum(e.values()) - (self.e_pre0 or 0.0)
            self.writer.put(("status", {"init_time_s": self.init_time,
                                        "init_energy_J": self.init_energy}))

    def _safe(self, meas: Any, why: str, period: float, io_s: float, overrun: bool) -> Any:
        """A safe sample decided by the rig loop (overrun, I/O error); recorded if tracking."""
        cmd = self.loop.safe_command(meas, why)
        if cmd.phase == "track":
            self._record(cmd, None, period, 0.0, io_s, overrun)
        return cmd

    # ------------------------------------------------------------ safety (SPEC 17.2)
    def _violation(self, reading: Any) -> str:
        """Why ``reading`` must stop the run (e-stop, outside the soft limits), or ""."""
        if reading.estop:
            return "emergency stop input active"
        lim = self.opts.soft_limits_m
        y = reading.meas.y
        if lim and math.isfinite(y) and not lim[0] <= y <= lim[1]:
            return (f"soft limit: y = {y * 1e3:.2f} mm outside rig.soft_limits_m = "
                    f"[{lim[0] * 1e3:g}, {lim[1] * 1e3:g}] mm")
        return ""

    def _off_now(self) -> None:
        """Every output off at once (not at the next deadline); best effort."""
        try:
            self.io.write(OUTPUTS_OFF)
        except RigIOError:
            self.io.safe()

    def _status(self, phase: str, t: float, reading: Any, yd: float, mode: int) -> None:
        if self.on_status is None:
            return
        y = reading.meas.y if reading is not None else math.nan
        self.on_status({"phase": phase, "t_s": t, "setpoint_m": yd, "position_m": y,
                        "error_m": yd - y, "mode": mode, "overruns": self.n_overruns,
                        "pt_Pa": reading.meas.pt if reading is not None else math.nan})

    def _start_check(self) -> None:
        """Refuse to start unless the rig reads plausibly and the carriage is at the start.

        Raises
        ------
        PneumpcInputError
            An implausible sensor, an active e-stop, a position outside the soft
            limits or away from the start (without ``move_to_start``), a failed move.
        """
        o, io = self.opts, self.io
        if not o.start_check:
            return
        try:
            r = getattr(io, "peek", io.read)()
        except RigIOError as exc:
            raise PneumpcInputError(f"start check: no reading from the rig ({exc})") from None
        g = self.cfg.params.geometry
        why = check_measurement(r.meas, y_min=g.y_min, y_max=g.y_max, has_tank=self.is_vc)
        if why:
            raise PneumpcInputError(
                f"start check: {why}; reading: {format_reading(r.meas)}. Check the sensor, its "
                f"wiring and its entry in the register map (address, type, scale, offset: "
                f"`pneumpc rig registers --export map.toml`)")
        stop = self._violation(r)
        if stop:
            raise PneumpcInputError(f"start check: {stop}; reading: {format_reading(r.meas)}. "
                                    f"Release the e-stop / bring the carriage inside the limits")
        dist = r.meas.y - self.y_start
        if abs(dist) <= o.start_tolerance_m:
            return
        if not self.move_to_start:
            raise PneumpcInputError(
                f"start check: the carriage is at y = {r.meas.y * 1e3:.2f} mm, the setpoint starts "
                f"at {self.y_start * 1e3:.2f} mm ({abs(dist) * 1e3:.2f} mm away, tolerance "
                f"{o.start_tolerance_m * 1e3:g} mm: rig.start_tolerance_m); move it there or run "
                f"with --move-to-start. Reading: {format_reading(r.meas)}")
        self._move(r)

    def _move(self, r0: Any) -> None:
        """``--move-to-start``: the run's controller on a ramp from the carriage to the start."""
        o, io, Ts = self.opts, self.io, self.Ts
        y0, target = float(r0.meas.y), self.y_start
        t_ramp = abs(target - y0) / o.move_speed_m_s
        n = max(2, int(math.ceil(o.move_timeout_s / Ts)))

        def ramp(t: Any) -> Any:
            return y0 + (target - y0) * np.clip(np.asarray(t, dtype=float) / t_ramp, 0.0, 1.0)

        ml = ControlLoop(self.controller, ramp, n_steps=n, Ts=Ts, circuit=self.cfg.circuit,
                         supervisor=self.supervisor)
        ml.start()
        g = self.cfg.params.geometry
        t0 = time.perf_counter() + 0.02
        pending = None
        settled = i = 0
        why = ""
        r = r0
        try:
            while True:
                if self.realtime:
                    _sleep_until(t0 + i * Ts)
                i += 1
                if pending is not None:
                    io.write(pending)
                r = io.read()
                why = self._violation(r) or check_measurement(
                    r.meas, y_min=g.y_min, y_max=g.y_max, has_tank=self.is_vc)
                if why:
                    break
                if ml.done or i * Ts > o.move_timeout_s:
                    why = (f"the carriage did not reach the start within rig.move_timeout_s = "
                           f"{o.move_timeout_s:g} s")
                    break
                cmd = ml.decide(r.meas)
                pending = cmd.outputs
                if cmd.phase == "track":
                    if cmd.k % self.status_every == 0:
                        self._status("move", cmd.k * Ts, r, cmd.yd, cmd.mode)
                    near = abs(r.meas.y - target) <= 0.5 * o.start_tolerance_m
                    settled = settled + 1 if (cmd.k * Ts >= t_ramp and near) else 0
                    if settled >= 20:           # 0.2 s at the start
                        break
        except RigIOError as exc:
            why = f"I/O error ({exc})"
        finally:
            self._off_now()
        if why:
            raise PneumpcInputError(f"--move-to-start failed, outputs off: {why}; last reading: "
                                    f"{format_reading(r.meas)}")
        r = io.read()
        self.moved = {"from_m": y0, "to_m": float(r.meas.y), "time_s": round(i * Ts, 9)}
        if abs(r.meas.y - target) > o.start_tolerance_m:
            raise PneumpcInputError(
                f"--move-to-start: the carriage drifted to y = {r.meas.y * 1e3:.2f} mm after the "
                f"outputs went off (start {target * 1e3:.2f} mm, tolerance "
                f"{o.start_tolerance_m * 1e3:g} mm)")

    # ------------------------------------------------------------ the loop
    def _loop(self) -> tuple[str, str]:
        """The deadline loop; returns ``(status, reason)`` (exceptions propagate)."""
        io, loop, Ts, realtime = self.io, self.loop, self.Ts, self.realtime
        t_start = time.perf_counter() + 0.02
        i = 0
        prev_wake = math.nan
        last_ok = time.perf_counter()
        last_meas = None
        pending = None                  # outputs to write at the next deadline
        io.safe()
        while not loop.done:
            if self.stop is not None and self.stop.is_set():
                return "incomplete", "stopped"
            if self.live is not None and self.live.poll_stop():    # the token checked by the publisher
                return "incomplete", "stopped from the dashboard"
            deadline = t_start + i * Ts
            wake = _sleep_until(deadline) if realtime else time.perf_counter()
            period = wake - prev_wake if realtime else math.nan
            prev_wake = wake
            io_s = 0.0
            err = ""
            try:
                if pending is not None:
                    io_s += io.write(pending)
                reading = io.read()
                io_s += reading.io_s
                last_ok = time.perf_counter()
            except RigIOError as exc:
                reading, err = None, f"I/O error: {exc}"
                self.n_io_errors += 1
                if getattr(io, "advances_on_read", False):
                    try:            # the in-process twin keeps its clock through a lost link
                        io.read()
                    except RigIOError:
                        pass
            t_io = time.perf_counter()
            if err:
                cmd = self._safe(last_meas, err, period, t_io - wake, False)
                self._tracking_started(cmd)
                pending = cmd.outputs
                if time.perf_counter() - last_ok > self.max_link_loss_s:
                    return "incomplete", (f"link lost for more than {self.max_link_loss_s:g} s; "
                                          f"stopped safely")
                i += 1
                if realtime:
                    # the failed request took its time-out: the deadlines it covered are safe
                    # samples of the same failure (not overruns of the controller)
                    missed = int((time.perf_counter() - (t_start + i * Ts)) // Ts) + 1
                    for _ in range(max(missed, 0)):
                        if loop.done:
                            break
                        self._safe(last_meas, err + " (deadline passed)", math.nan, 0.0, False)
                        i += 1
                continue
            last_meas = reading.meas
            self.held = reading
            stop = self._violation(reading)
            if stop:                    # SPEC 17.2: outputs off in this sample, run over, data kept
                self._off_now()
                phase, k_stop = loop.phase, loop.k
                self._safe(reading.meas, stop, period, t_io - wake, False)
                self.stopped = {"reason": stop, "phase": phase,
                                "time_s": round(k_stop * Ts, 9) if phase == "track" else 0.0,
                                "position_m": float(reading.meas.y)}
                return "incomplete", stop
            if loop.phase == "precharge" and self.e_pre0 is None:
                self.e_pre0 = sum(reading.energy.values())
            cmd = loop.decide(reading.meas)
            t_done = time.perf_counter()
            self._tracking_started(cmd)
            if realtime and t_done > deadline + Ts:
                # the decision missed its deadline: safe outputs, missed samples recorded as safe;
                # the controller and the detectors are told the discarded command was not applied
                loop.overruled(1, False)
                if cmd.phase == "track":
                    self._record(cmd, reading, period, t_done - t_io, io_s, True)
                missed = int((t_done - deadline) // Ts)
                self.n_overruns += max(missed, 1)
                for _ in range(missed - 1):
                    if loop.done:
                        break
                    self._safe(reading.meas, "overrun", math.nan, 0.0, True)
                pending = OUTPUTS_OFF
                i += missed
                continue
            pending = cmd.outputs
            if cmd.alarms and self.on_alarm is not None:
                for a in cmd.alarms:           # rare: the status line (SPEC 20)
                    self.on_alarm(a)
            if cmd.phase == "track":
                self._record(cmd, reading, period, t_done - t_io, io_s, False)
                if self.progress is not None and cmd.k % 50 == 0:
                    self.progress(cmd.k, self.n_steps)
                if cmd.k % self.status_every == 0:
                    self._status("track", cmd.k * Ts, reading, cmd.yd, cmd.mode)
            elif cmd.k % self.status_every == 0:
                self._status("precharge", -1.0, reading, math.nan, cmd.mode)
            i += 1
        # the last decision is written at the next deadline and held one period
        if realtime:
            _sleep_until(t_start + i * Ts)
        try:
            if pending is not None:
                io.write(pending)
            if realtime:
                _sleep_until(t_start + (i + 1) * Ts)
            io.read()
        except RigIOError:
            pass
        return "complete", ""

    def run(self) -> RigRun:
        """Open the rig, run the loop, write the run folder; the :class:`RigRun`.

        Raises
        ------
        PneumpcInputError
            An unreachable rig.
        KeyboardInterrupt
            After the outputs went off and the record was saved (incomplete).
        """
        from pneumpc.experiments.config import config_to_toml
        from pneumpc.experiments.fingerprint import config_fingerprint
        from pneumpc.runs.records import RunRecorder

        cfg, io, loop = self.cfg, self.io, self.loop
        loop.warmup()
        io.open()                                   # unreachable rig: PneumpcInputError, exit 2
        try:
            self._start_check()                     # SPEC 17.2: refuse (exit 2) or move first
        except BaseException:
            io.safe()
            io.close()
            raise
        loop.start()
        rec = RunRecorder(self.run_dir, experiment=cfg.name, fingerprint=config_fingerprint(cfg),
                          chunk_rows=500)
        rec.start(config_to_toml(cfg), circuit=cfg.circuit, n_steps=self.n_steps,
                  overrides=list(cfg.overrides), rig=True)
        self.writer = _Writer(rec)
        self.writer.start()
        interrupted: BaseException | None = None
        rt = "none (back to back)"
        gc.collect()
        gc.freeze()
        gc.disable()
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)     # the writer thread gives the GIL back within 0.5 ms
        if self.realtime:
            rt = _realtime_scheduling()
        try:
            status, reason = self._loop()
        except BaseException as exc:  # Ctrl-C, SIGTERM, a failure: outputs off first
            io.safe()
            interrupted = exc
            status = "incomplete"
            reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
        finally:
            io.safe()
            _restore_scheduling(rt)
            sys.setswitchinterval(old_switch)
            gc.enable()
            gc.unfreeze()
        if self.diagnosis is not None and loop.k > 0:
            # an alarm still waiting for its valve's isolation (D-DG11) is not lost at the end
            self.diagnosis.finish(round((loop.k - 1) * self.Ts, 9))
        events = list(io.events()) if hasattr(io, "events") else []
        reconnects = int(getattr(io, "reconnects", 0))
        io.close()
        self.writer.stop()
        result, metrics = self._write(rec, status, reason, rt, reconnects)
        if interrupted is not None and not isinstance(interrupted, Exception):
            raise interrupted
        if isinstance(interrupted, Exception) and not isinstance(interrupted, RigIOError):
            raise interrupted
        return RigRun(self.run_dir, status, metrics, result, reason, events)

    def _write(self, rec: Any, status: str, reason: str, rt: str,
               reconnects: int) -> tuple[ClosedLoopResult, dict[str, Any]]:
        """The run folder: time series, metrics.json (with ``loop`` and ``rig``), figure."""
        import pandas as pd

        from pneumpc.runs.records import write_run
        from pneumpc.runs.runner import run_metrics

        cfg, run_dir, Ts = self.cfg, self.run_dir, self.Ts
        data = self.rows.arrays()
        result = make_result(
            dict(data), self.controller, circuit=cfg.circuit, Ts=Ts, n_steps=self.n_steps,
            init_time_s=self.init_time, init_energy_J=self.init_energy,
            energy_J={k: float(data[c][-1]) if data[c].size else math.nan
                      for k, c in (("pump", "e_pump_J"), ("valve", "e_valve_J"),
                                   ("system", "e_system_J"))},
            t_offset=0.0)
        df = pd.DataFrame({c: data[c] for c in COLUMNS + LOOP_COLUMNS})
        rec.close("incomplete", reason=reason or "loop finished; writing metrics", csv=False)
        df.to_parquet(run_dir / "timeseries.parquet", index=False)   # the loop's record is authoritative
        if self.csv:
            df.to_csv(run_dir / "timeseries.csv", index=False)
        metrics: dict[str, Any] = {}
        if len(df) >= 2:
            try:
                metrics = run_metrics(cfg, df, result, alarms=self._alarms())
            except Exception as exc:  # noqa: BLE001 - a short or broken record still keeps its data
                metrics = {"experiment": cfg.name, "circuit": cfg.circuit,
                           "metrics_error": f"{type(exc).__name__}: {exc}"}
        else:
            metrics = {"experiment": cfg.name, "circuit": cfg.circuit}
        metrics["alarms"] = self._alarms()
        metrics["stopped"] = self.stopped            # SPEC 17.2: soft limit / e-stop, else None
        if self.moved is not None:
            metrics["moved_to_start"] = self.moved
        metrics["loop"] = loop_summary(data, n_io_errors=self.n_io_errors, rt=rt,
                                       reconnects=reconnects)
        metrics["rig"] = {
            # the backend's name, also behind a FaultyIO (as before it was a wrapper)
            "io": type(getattr(self.io, "io", self.io)).__name__, "realtime": self.realtime,
            "faults": [f.spec for f in self.faults],
            "stuck_detected": sorted({r.split(":")[1].split()[0] for r in data["fallback"]
                                      if r.startswith("stuck sensor")}),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "cpus": os.cpu_count(),
            "recorder_error": repr(self.writer.error) if self.writer.error else "",
        }
        if self.live is not None:
            lv = self.live
            metrics["live"] = {"sent": lv.sent, "dropped": lv.dropped, "alarms": lv.alarms,
                               "refused_stops": lv.refused_stops}
        metrics = write_run(run_dir, cfg, metrics, status=status, reason=reason)
        if self.figures and len(df) >= 2 and "rmse_mm" in metrics:
            from pneumpc.runs.figures import plot_test, save_figure

            save_figure(plot_test(df, metrics, title=f"{cfg.name} (rig)"), run_dir / f"{cfg.name}.png")
        rec.update(status=status, reason=reason)
        return result, metrics


def run_on_rig(cfg: Any, io: Any, out_dir: str | Path, *, duration_s: float | None = None,
               force: bool = False, csv: bool = False, figures: bool = True,
               realtime: bool = True, faults: tuple = (), max_link_loss_s: float = 1.0,
               progress: Callable[[int, int], None] | None = None,
               stop: threading.Event | None = None, diagnosis: bool = True,
               reactions: Mapping[str, str] | None = None,
               on_alarm: Callable[[Any], None] | None = None, live: Any = None,
               move_to_start: bool = False,
               on_status: Callable[[dict[str, Any]], None] | None = None) -> RigRun:
    """Run experiment ``cfg``'s controller on the rig behind ``io`` (see the module docstring).

    A thin front door of :class:`RigLoop`.

    Parameters
    ----------
    cfg : ExperimentConfig
        The experiment (controller, setpoint, circuit).
    io : RigIO
        The backend (:func:`pneumpc.rig.io.open_io`); opened and closed here.
    out_dir : path
        Run folder (as ``pneumpc run``).
    duration_s : float, optional
        Tracking duration [s] (default: the experiment's); ``n_samples(duration_s, Ts)``
        samples.
    realtime : bool
        Absolute 10 ms deadlines (default). False runs back to back (tests:
        with ``--io sim`` a run then equals ``pneumpc run`` sample for sample).
    faults : tuple of Fault
        Recorded in metrics.json (the backend or a :class:`~pneumpc.rig.io.FaultyIO`
        injects them).
    max_link_loss_s : float
        Stop safely after this long without a successful read [s].
    stop : threading.Event, optional
        Set it to end the run early (safe state, data kept).
    diagnosis : bool
        Run the fault detector of SPEC 20 (default): alarms in metrics.json
        ``alarms``, its reactions in the loop (docs/diagnosis.md).
    reactions : mapping, optional
        ``KIND`` or ``KIND:TARGET`` -> ``alarm`` / ``degrade`` / ``safe``
        (over :data:`pneumpc.diagnosis.DEFAULT_REACTIONS`).
    on_alarm : callable, optional
        Called with each :class:`~pneumpc.diagnosis.Alarm` as it is raised.
    live : LivePublisher, optional
        Publishes every recorded row to a dashboard without blocking and
        reports a stop request carrying the run's token (SPEC 18,
        :mod:`pneumpc.rig.live`); such a stop ends the run as ``stop`` does,
        reason "stopped from the dashboard". Counts in metrics.json ``live``.
    move_to_start : bool
        If the start check finds the carriage away from the setpoint's start,
        move it there first (SPEC 17.2) instead of refusing.
    on_status : callable, optional
        Called every second of the run with a dict: ``phase`` ("move",
        "precharge", "track"), ``t_s`` [s], ``setpoint_m``, ``position_m``,
        ``error_m`` [m], ``mode``, ``overruns``, ``pt_Pa`` [Pa].

    Raises
    ------
    PneumpcInputError
        Bad duration, an unwritable or occupied ``out_dir``, an unreachable rig,
        a setpoint outside ``rig.soft_limits_m``, a failed start check.
    KeyboardInterrupt
        After the outputs went off and the record was saved (incomplete).
    """
    return RigLoop(cfg, io, out_dir, duration_s=duration_s, force=force, csv=csv,
                   figures=figures, realtime=realtime, faults=faults,
                   max_link_loss_s=max_link_loss_s, progress=progress, stop=stop,
                   diagnosis=diagnosis, reactions=reactions, on_alarm=on_alarm, live=live,
                   move_to_start=move_to_start, on_status=on_status).run()
