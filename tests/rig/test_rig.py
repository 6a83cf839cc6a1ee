"""The rig (SPEC 13): the virtual rig over real Modbus TCP on localhost (random free ports,
short runs), its watchdog, one-writer rule, the real-time loop and bad input."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.build import make_parts
from pneumpc.experiments.registry import get_experiment
from pneumpc.rig.faults import parse_fault
from pneumpc.rig.io import ModbusIO, SimIO, parse_io_url
from pneumpc.rig.runner import run_on_rig
from pneumpc.rig.server import RigServer
from pneumpc.rig.registers import REGISTERS, decode_registers, encode_registers
from pneumpc.signals import outputs_for_mode

pytest.importorskip("pymodbus")
from pymodbus.client import ModbusTcpClient  # noqa: E402

PY = sys.executable
DPC = get_experiment("PTest5")


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.fixture
def server():
    srv = RigServer("DPC", DPC.params, DPC.plant, port=0, watchdog_s=0.1).start()
    yield srv
    srv.stop()


def client(port: int) -> ModbusTcpClient:
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=0.5, retries=0)
    assert c.connect()
    return c


def coils(c: ModbusTcpClient) -> list[bool]:
    return list(c.read_coils(0, count=6, device_id=1).bits[:6])


@pytest.fixture
def realtime():
    """The measuring thread at real-time priority if the OS allows it, so a loaded machine
    delays the measurement less than the 20 ms it checks (restored afterwards)."""
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
    except (AttributeError, PermissionError, OSError):
        yield
        return
    try:
        yield
    finally:
        os.sched_setscheduler(0, old[0], old[1])


def test_registers_round_trip_with_missing_readings():
    v = {"k": 12.0, "y": 0.0312345, "pa": 2.5e5, "pb": math.nan, "n_a": -12.34, "y_true": -1e-3,
         "circuit": 1.0, "Ts": 0.01, "watchdog": 0.1, "e_pump_A": 12.345}
    d = decode_registers(encode_registers(v))
    assert d["k"] == 12 and d["y"] == pytest.approx(0.0312345, abs=1e-9)
    assert d["pa"] == 2.5e5 and math.isnan(d["pb"]) and math.isnan(d["pt"])
    assert d["n_a"] == pytest.approx(-12.34) and d["y_true"] == pytest.approx(-1e-3)
    assert d["Ts"] == pytest.approx(0.01) and d["e_pump_A"] == pytest.approx(12.345)
    assert max(a + w for a, w, *_ in REGISTERS.values()) == 36


def test_pymodbus_client_reads_sensors_writes_coils_second_writer_refused(server):
    c1, c2 = client(server.port), client(server.port)
    assert not c1.write_coils(0, [True, False, False, False, True, False], device_id=1).isError()
    assert coils(c2) == [True, False, False, False, True, False]       # reads are open to all
    rr = c2.write_coils(0, [False] * 6, device_id=1)
    assert rr.isError() and rr.exception_code == 6                     # busy: one writer
    regs = c2.read_input_registers(0, count=36, device_id=1)
    assert decode_registers(regs.registers)["circuit"] == 0             # DPC
    bad = c2.read_input_registers(30, count=10, device_id=1)           # beyond the map
    assert bad.isError() and bad.exception_code == 2
    other = c2.read_input_registers(0, count=2, device_id=7)           # device id is 1
    assert other.isError()
    # the rig is live: after charging A for a while the chamber pressure rose
    for _ in range(30):
        c1.write_coils(0, [True, False, False, False, True, False], device_id=1)
        time.sleep(0.01)
    pa = decode_registers(c2.read_input_registers(0, count=36, device_id=1).registers)["pa"]
    assert pa > 1.02e5
    c1.close()
    c2.close()


def test_watchdog_turns_every_output_off_within_watchdog_plus_20ms(server, realtime):
    c1, c2 = client(server.port), client(server.port)
    c1.write_coils(0, [True] * 6, device_id=1)
    t_last = time.perf_counter()
    assert coils(c2) == [True] * 6
    while any(coils(c2)):
        assert time.perf_counter() - t_last < 1.0
        time.sleep(0.001)
    dt = time.perf_counter() - t_last
    # the rig's clock started at its receipt of the write, a little before t_last
    assert 0.1 - 0.005 <= dt <= 0.1 + 0.020, dt
    st = decode_registers(c2.read_input_registers(0, count=36, device_id=1).registers)
    assert int(st["status"]) & 1 and st["watchdog_trips"] == 1
    c1.close()
    c2.close()


def test_client_killed_with_sigkill_outputs_off_within_watchdog_plus_20ms(server, realtime):
    code = (
        "import time, sys\n"
        "from pymodbus.client import ModbusTcpClient\n"
        f"c = ModbusTcpClient('127.0.0.1', port={server.port}, timeout=0.5, retries=0)\n"
        "c.connect()\n"
        "print('go', flush=True)\n"
        "while True:\n"
        "    c.write_coils(0, [True] * 6, device_id=1)\n"
        "    time.sleep(0.01)\n"
    )
    proc = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "go"
        c2 = client(server.port)
        t0 = time.perf_counter()
        while not all(coils(c2)):
            assert time.perf_counter() - t0 < 5
            time.sleep(0.005)
        time.sleep(0.2)                       # mid-run: it is writing every 10 ms
        assert all(coils(c2))
        os.kill(proc.pid, signal.SIGKILL)
        t_kill = time.perf_counter()
        while any(coils(c2)):
            assert time.perf_counter() - t_kill < 1.0
            time.sleep(0.001)
        assert time.perf_counter() - t_kill <= 0.1 + 0.020
        c2.close()
    finally:
        proc.kill()
        proc.wait()


def test_rig_run_in_process_equals_the_simulated_run(tmp_path):
    """--io sim without deadlines gives the simulated closed loop sample for sample (the
    twin applies d_hw, the loop's write at the next deadline is d_sw)."""
    from pneumpc.closedloop import simulate_closed_loop

    for name in ("PTest5", "VTest6"):
        cfg = get_experiment(name)
        plant, ctrl, sup, sp = make_parts(cfg)
        ref = simulate_closed_loop(plant, ctrl, sp, n_steps=51, supervisor=sup)
        io = SimIO(cfg.circuit, cfg.params, cfg.plant, seed=cfg.seed)
        r = run_on_rig(cfg, io, tmp_path / name, duration_s=0.5, realtime=False, figures=False)
        assert r.status == "complete"
        for c in ("y_m", "y_true_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "mode", "pump_on"):
            assert np.array_equal(ref.data[c], r.result.data[c], equal_nan=True), (name, c)
        assert r.result.init_time_s == ref.init_time_s
        assert r.metrics["loop"]["samples"] == 51
        assert (tmp_path / name / "timeseries.parquet").exists()


def test_rig_run_over_modbus_real_time_records_the_loop(server, tmp_path):
    io = ModbusIO("127.0.0.1", server.port, "DPC", 0.01)
    r = run_on_rig(DPC, io, tmp_path / "run", duration_s=1.0, figures=False)
    assert r.status == "complete", r.reason
    lp = r.metrics["loop"]
    assert lp["samples"] == 101
    assert set(lp) >= {"period_ms", "overruns", "overrun_fraction", "io_ms"}
    assert 9.0 < lp["period_ms"]["median"] < 11.0
    assert r.metrics["rmse_mm"] is not None
    assert np.isfinite(r.result.data["y_true_m"]).all()
    # the loop left the rig safe
    c = client(server.port)
    assert not any(coils(c))
    c.close()


def test_stuck_position_fault_is_detected_by_the_loop(tmp_path):
    cfg = DPC
    f = parse_fault("stuck:y:1.6:0.8", "DPC")    # during the first cycloid: the carriage moves
    io = SimIO("DPC", cfg.params, cfg.plant, faults=(f,), seed=0)
    r = run_on_rig(cfg, io, tmp_path / "stuck", duration_s=2.6, realtime=False, figures=False,
                   faults=(f,))
    fb = r.result.data["fallback"]
    # either the loop's stuck-sensor check or, first since D-DG7, the fault detector (SPEC 20)
    # names the frozen position; the fault detector then holds the safe state
    by_check = any(s.startswith("stuck sensor: y") for s in fb)
    first = next((a for a in r.metrics["alarms"] if a["t_s"] >= 1.6), None)
    by_detector = (first is not None and (first["kind"], first["target"]) == ("stuck", "y")
                   and first["action"] == "safe" and first["t_s"] <= 1.6 + 0.3
                   and any(s == "safe state: stuck:y detected" for s in fb))
    assert by_check or by_detector, (r.metrics["alarms"], set(fb))
    if by_check:
        assert r.metrics["rig"]["stuck_detected"] == ["y"]


def test_comms_loss_in_process_reaches_the_safe_state_and_the_run_survives(tmp_path):
    f = parse_fault("comms-loss:link:1.6:0.3", "DPC")    # mid-cycloid: valves are open
    io = SimIO("DPC", DPC.params, DPC.plant, faults=(f,), seed=0)
    r = run_on_rig(DPC, io, tmp_path / "loss", duration_s=2.2, realtime=False, figures=False)
    assert r.status == "complete"
    assert r.metrics["loop"]["io_errors"] >= 25
    # the rig's watchdog (100 ms = 10 samples) has every output off from then on
    assert len(io.loss_off) == 30 and all(io.loss_off[10:]), io.loss_off


def test_fault_grammar():
    f = parse_fault("leak:ROD:1:3:20", "DPC")
    assert (f.kind, f.target, f.start_s, f.duration_s, f.value) == ("leak", "rod", 1.0, 3.0, 20.0)
    assert parse_fault("stuck:y:2", "VC").duration_s == math.inf
    assert parse_fault("spike:pa:1:0.1", "DPC").value == 1e5          # default magnitude
    for bad, msg in [("stuck:y", "malformed"), ("melt:y:1", "unknown kind"),
                     ("stuck:pt:1", "does not exist"), ("pump-fail:B:1", None),
                     ("stuck:y:-1", ">= 0"), ("stuck:y:x", "not a number")]:
        circuit = "VC" if bad.startswith("pump-fail") else "DPC"
        with pytest.raises(PneumpcInputError, match=msg or "does not exist"):
            parse_fault(bad, circuit)


def test_io_url_parsing():
    assert parse_io_url("modbus://127.0.0.1:5020") == ("127.0.0.1", 5020)
    for bad in ("modbus://host", "tcp://h:1", "modbus://:502", "modbus://h:99999", "sim2"):
        with pytest.raises(PneumpcInputError, match="--io"):
            parse_io_url(bad)


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "pneumpc.cli", *args] if False else
                          [os.path.join(os.path.dirname(PY), "pneumpc"), *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args,msg", [
    (["rig", "run", "PTest5", "--io", "modbus://nohost", "--out", "{tmp}/a"], "malformed"),
    (["rig", "run", "PTest5", "--io", "modbus://127.0.0.1:{free}", "--out", "{tmp}/b"], "unreachable"),
    (["rig", "run", "PTest5", "--io", "sim", "--out", "{tmp}/c", "--fault", "stuck:y"], "malformed"),
    (["rig", "run", "PTest5", "--io", "sim", "--out", "{tmp}/d", "--fault", "stuck:pt:1"],
     "does not exist for stuck on the DPC"),
    (["rig", "serve", "--circuit", "VC", "--port", "{busy}", "--fault", "pump-fail:B:1"],
     "does not exist"),
    (["rig", "serve", "--circuit", "DPC", "--port", "{busy}"], "in use"),
])
def test_bad_input_exits_2_with_a_clear_message(args, msg, tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    subs = {"tmp": str(tmp_path), "free": str(free_port()), "busy": str(busy.getsockname()[1])}
    try:
        r = _cli(*[a.format(**subs) for a in args])
    finally:
        busy.close()
    assert r.returncode == 2, r.stderr
    assert msg in r.stderr


def test_ctrl_c_turns_the_outputs_off_at_once_and_keeps_the_data(tmp_path):
    """SIGINT to `pneumpc rig run` mid-run: every coil off well before the rig's watchdog
    (2 s here) could do it, the record kept and marked incomplete."""
    import json

    srv = RigServer("DPC", DPC.params, DPC.plant, port=0, watchdog_s=2.0).start()
    out = tmp_path / "run"
    proc = subprocess.Popen([os.path.join(os.path.dirname(PY), "pneumpc"), "rig", "run",
                             "PTest5-Nm5", "--io", f"modbus://127.0.0.1:{srv.port}", "--out",
                             str(out), "--duration", "6"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # Ctrl-C must reach it even when the suite was started as a
                            # background job, whose children inherit SIGINT ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        c = client(srv.port)
        t0 = time.perf_counter()
        while srv.writer is None or srv.twin.k_first is None or \
                srv.twin.k - srv.twin.k_first < 150:          # 1.5 s into the run
            assert time.perf_counter() - t0 < 120 and proc.poll() is None
            time.sleep(0.01)
        # a moment when some output is on (the controller is moving the carriage)
        while not any(coils(c)):
            assert time.perf_counter() - t0 < 120
            time.sleep(0.002)
        proc.send_signal(signal.SIGINT)
        t_int = time.perf_counter()
        while any(coils(c)):
            assert time.perf_counter() - t_int < 1.0
            time.sleep(0.001)
        assert time.perf_counter() - t_int < 0.5               # not the 2 s watchdog
        proc.wait(timeout=60)
        assert proc.returncode != 0
        st = json.loads((out / "status.json").read_text())
        assert st["status"] == "incomplete"
        import pandas as pd

        df = pd.read_parquet(out / "timeseries.parquet")
        assert len(df) >= 100
        m = json.loads((out / "metrics.json").read_text())
        assert m["status"] == "incomplete" and m["loop"]["samples"] == len(df)
        c.close()
    finally:
        proc.kill()
        srv.stop()


def test_one_register_map_for_client_server_and_twin():
    import pneumpc.rig.io as rio
    import pneumpc.rig.registers as regs
    import pneumpc.rig.server as rsrv
    import pneumpc.rig.twin as rtwin

    assert rio.decode_registers is regs.decode_registers and rio.N_REGISTERS == regs.N_REGISTERS
    assert rsrv.encode_registers is regs.encode_registers and rsrv.N_COILS == regs.N_COILS == 6
    assert rtwin.REGISTERS is regs.REGISTERS and rio.DEVICE_ID == regs.DEVICE_ID == 1
    assert "pneumpc.rig.twin" not in (rio.decode_registers.__module__, rsrv.encode_registers.__module__)


def test_faulty_io_wraps_any_backend():
    """Sensor and link faults on the loop's side of a backend: the fault clock starts at the
    first write, a dropout reads NaN, comms-loss fails reads and never delivers a write,
    actuator faults are refused with where to inject them."""
    from pneumpc.rig.io import FaultyIO, RigIOError
    from pneumpc.signals import outputs_for_mode

    inner = SimIO("DPC", DPC.params, DPC.plant, seed=0)
    io = FaultyIO(inner, (parse_fault("dropout:pa:0.02:0.02", "DPC"),
                          parse_fault("comms-loss:link:0.05:0.02", "DPC")), seed=0)
    assert (io.circuit, io.Ts, io.advances_on_read) == ("DPC", 0.01, True)
    io.open()
    first = io.read()                                  # before any write: no fault clock yet
    assert np.isfinite(first.meas.pa)
    pa = []
    for k in range(4):                                 # t = 0 at the first write, +Ts per read
        io.write(outputs_for_mode("DPC", 2))
        pa.append(io.read().meas.pa)
    assert [bool(np.isnan(v)) for v in pa] == [False, True, True, False]   # 0.01 .. 0.04 s
    got = []
    for k in range(4):                                 # reads at 0.05 .. 0.08 s
        try:
            got.append(np.isfinite(io.read().meas.pa))
        except RigIOError as exc:
            assert "comms-loss" in str(exc)
            got.append("lost")
    assert got == ["lost", "lost", True, True]
    assert io.events() == inner.events()
    io.close()
    with pytest.raises(PneumpcInputError, match="stuck-open:CV1.*rig serve --fault"):
        FaultyIO(inner, (parse_fault("stuck-open:CV1:1", "VC"),))


def test_rig_loop_is_the_class_behind_run_on_rig(tmp_path):
    from pneumpc.rig.runner import RigLoop

    io = SimIO("DPC", DPC.params, DPC.plant, seed=DPC.seed)
    rl = RigLoop(DPC, io, tmp_path / "a", duration_s=0.2, realtime=False, figures=False)
    assert rl.n_steps == 21 and not (tmp_path / "a" / "metrics.json").exists()
    r = rl.run()
    b = run_on_rig(DPC, SimIO("DPC", DPC.params, DPC.plant, seed=DPC.seed), tmp_path / "b",
                   duration_s=0.2, realtime=False, figures=False)
    assert r.status == b.status == "complete"
    for c in ("y_m", "pa_Pa", "mode", "e_system_J"):
        assert np.array_equal(r.result.data[c], b.result.data[c]), c
    assert r.metrics["loop"]["samples"] == 21 and r.metrics["fingerprint"] == b.metrics["fingerprint"]


def test_an_overrun_tells_the_controller_and_the_detectors_the_discarded_command(tmp_path):
    """SPEC 13: a decision that misses its deadline is discarded and every output goes off;
    the controller and both detectors are told (ControlLoop.overruled), once, at that sample."""
    from pneumpc.rig.runner import RigLoop

    io = SimIO("DPC", DPC.params, DPC.plant, seed=DPC.seed)
    rl = RigLoop(DPC, io, tmp_path / "a", duration_s=0.4, realtime=True, figures=False)
    ctrl, diag, stuck = rl.controller, rl.diagnosis, rl.loop.detector
    told: list[tuple[str, int, int, bool]] = []
    step = ctrl.step

    def slow_step(meas, window, pump_on=False):
        mode = step(meas, window, pump_on)
        if rl.loop.k == 20:
            time.sleep(0.025)                 # this decision finishes after the next deadline
        return mode

    def spy(name, f):
        def g(mode, pump_on=False):
            told.append((name, rl.loop.k, mode, pump_on))
            f(mode, pump_on)
        return g

    ctrl.step = slow_step
    ctrl.overruled = spy("controller", ctrl.overruled)
    diag.overruled = spy("diagnosis", diag.overruled)
    stuck.overruled = spy("stuck", stuck.overruled)
    r = rl.run()
    over = np.flatnonzero(np.asarray(r.result.data["overrun"]) == 1)
    assert 20 in over, over
    # the three memories hold M1 with the pumps off for that sample (loop.k is then 21)
    assert [t for t in told if t[1] == 21] == [
        ("controller", 21, 1, False), ("stuck", 21, 1, False), ("diagnosis", 21, 1, False)], told
    # any other overrun of the machine's is told the same way, and only an overrun is
    assert len(told) % 3 == 0 and {t[2:] for t in told} == {(1, False)}, told
    assert {t[1] - 1 for t in told} <= set(over.tolist()), (told, over)
