"""A real rig's configuration and safety (SPEC 17.2): register maps, soft limits, the e-stop
input, the start check and --move-to-start, the status line.

Modbus runs use the virtual rig over real TCP on localhost (random free ports) as
tests/rig/test_rig.py does; ``stepped=True`` servers advance the twin one period per read, so
a back-to-back run (``realtime=False``) over Modbus is deterministic and two maps can be
compared to the register resolution.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.config import apply_overrides, config_to_toml, load_config_file
from pneumpc.experiments.registry import get_experiment
from pneumpc.rig.faults import parse_fault
from pneumpc.rig.io import ModbusIO, SimIO
from pneumpc.rig.registers import (DEFAULT_MAP, load_map, map_from_dict, map_to_toml)
from pneumpc.rig.runner import RigLoop, run_on_rig
from pneumpc.rig.server import RigServer
from pneumpc.signals import OUTPUTS_OFF, outputs_for_mode

PY = sys.executable
PNEUMPC = os.path.join(os.path.dirname(PY), "pneumpc")
DPC = get_experiment("PTest5-Nm5")
CUSTOM = Path(__file__).parent / "data" / "custom_map.toml"


def _cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([PNEUMPC, *args], capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ the map


def test_default_map_export_round_trip_and_custom_encoding(tmp_path):
    out = tmp_path / "map.toml"
    r = _cli("rig", "registers", "--export", str(out))
    assert r.returncode == 0, r.stderr
    assert load_map(out) == DEFAULT_MAP                     # the file is the fixed layout
    m = load_map(CUSTOM)
    assert load_map_text(map_to_toml(m)) == m               # and any map writes back to itself
    assert m.device_id == 3 and len(m.blocks()) == 5 and len(m.coil_runs()) == 3
    v = {"y": 0.0312345, "pa": 2.5e5, "pb": math.nan, "pt": 6.5e5, "n_b": -123.45,
         "e_pump_A": 12.345, "e_CV1": 0.5, "status": 5.0}
    d = m.decode(m.encode(v))
    assert d["y"] == pytest.approx(v["y"], abs=1e-9) and d["pa"] == 2.5e5 and math.isnan(d["pb"])
    assert d["pt"] == pytest.approx(6.5e5, rel=1e-7)       # float32
    assert d["n_b"] == pytest.approx(-123.45, abs=0.005) and d["e_CV1"] == 0.5
    assert d["e_pump_A"] == pytest.approx(12.345, rel=1e-7) and d["status"] == 5
    assert math.isnan(d["n_a"]) and math.isnan(d["k"])     # missing: the no-reading values
    # word order: the same value, the two words swapped
    big = map_from_dict({**_base(), "sensors": {**_base()["sensors"],
                                                "y": {"type": "int32", "address": 0}}})
    lit = map_from_dict({**_base(), "sensors": {**_base()["sensors"],
                                                "y": {"type": "int32", "address": 0,
                                                      "order": "little"}}})
    wb, wl = big.encode({"y": 70000.0}), lit.encode({"y": 70000.0})
    assert (wb[0], wb[1]) == (1, 4464) and (wl[0], wl[1]) == (4464, 1)
    # the printed map names the custom layout
    r = _cli("rig", "registers", "--map", str(CUSTOM))
    assert r.returncode == 0 and "device id 3" in r.stdout and "e-stop: discrete_input 7" in r.stdout


def load_map_text(text: str):
    return map_from_dict(tomllib.loads(text))


def _base() -> dict:
    return {"sensors": {"y": {"type": "int32", "address": 0, "scale": 1e-9},
                        "pa": {"type": "uint32", "address": 2},
                        "pb": {"type": "uint32", "address": 4}},
            "outputs": {k: {"address": i} for i, k in
                        enumerate(("CV1", "CV2", "EV1", "EV2", "pump_A", "pump_B"))}}


def _with(path: str, value) -> dict:
    d = json.loads(json.dumps(_base()))
    node = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    if value is None:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


@pytest.mark.parametrize("path,value,msg", [
    ("sensors.pa.type", "int8", r"sensors\.pa\.type = 'int8' is unknown; use one of int16"),
    ("sensors.pa.words", 1, r"sensors\.pa\.words = 1 does not match type uint32 \(2 registers\); "
                            r"set words = 2"),
    ("sensors.pb.address", 3, r"sensors\.pb \(registers 3\.\.4\) overlaps sensors\.pa "
                              r"\(registers 2\.\.3\); give one of them another address"),
    ("sensors.pb", None, r"no sensor 'pb' .*add a \[sensors\.pb\] table"),
    ("sensors.ya", {"type": "int16", "address": 9}, r"\[sensors\.ya\] is not a signal"),
    ("sensors.y.order", "middle", r"sensors\.y\.order = 'middle' must be 'big'"),
    ("sensors.y.scale", 0, r"sensors\.y\.scale = 0 must be a finite number other than 0"),
    ("sensors.y.unit", "mm", r"unknown key sensors\.y\.unit"),
    ("outputs.EV2.address", 0, r"outputs\.EV2 and outputs\.CV1 are both coil 0"),
    ("outputs.EV1", None, r"no output 'EV1'; add \[outputs\.EV1\]"),
    ("estop", {"source": "button", "address": 1}, r"estop\.source = 'button' must be one of"),
    ("estop", {"source": "discrete_input", "address": 1, "active": 2}, r"estop\.active = 2"),
    ("device_id", 300, r"device_id = 300 must be an integer in 0\.\.247"),
])
def test_map_validation_names_the_key_and_the_fix(path, value, msg):
    with pytest.raises(PneumpcConfigError, match=msg):
        map_from_dict(_with(path, value))


def test_map_missing_a_sensor_the_circuit_needs_and_bad_files(tmp_path):
    m = map_from_dict(_base())                                # no n_a, n_b, pt
    with pytest.raises(PneumpcConfigError, match=r"no sensor 'n_a'.*DPC circuit needs"):
        ModbusIO("127.0.0.1", 1, "DPC", 0.01, regmap=m)
    with pytest.raises(PneumpcConfigError, match=r"no sensor 'pt'.*VC circuit"):
        RigServer("VC", DPC.params, regmap=m, port=0)
    with pytest.raises(PneumpcConfigError, match="does not exist; write the default with"):
        load_map(tmp_path / "nope.toml")
    (tmp_path / "bad.toml").write_text("device_id = [")
    with pytest.raises(PneumpcConfigError, match="is not valid TOML"):
        load_map(tmp_path / "bad.toml")
    r = _cli("rig", "run", "PTest5", "--io", "sim", "--out", str(tmp_path / "x"), "--map",
             str(CUSTOM))
    assert r.returncode == 2 and "--map is for a Modbus rig" in r.stderr


def _run_modbus(regmap, out: Path, **kw):
    srv = RigServer("DPC", DPC.params, DPC.plant, port=0, regmap=regmap, stepped=True).start()
    try:
        io = ModbusIO("127.0.0.1", srv.port, "DPC", 0.01, regmap=regmap)
        return run_on_rig(DPC, io, out, realtime=False, figures=False, **kw)
    finally:
        srv.stop()


def _leaves(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, f"{prefix}{k}.")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{prefix}{i}.")
    else:
        yield prefix[:-1], obj


def test_a_non_default_map_over_modbus_gives_the_default_maps_metrics(tmp_path):
    """Other addresses, word orders, types, offsets and device id on both sides of real Modbus
    TCP: the same run. Positions and pressures are exact on both grids (1 nm, 1 Pa with an
    integer offset); only the float32 pump energies round (~1e-7 relative)."""
    m = load_map(CUSTOM)
    a = _run_modbus(None, tmp_path / "default", duration_s=2.0)
    b = _run_modbus(m, tmp_path / "custom", duration_s=2.0)
    assert a.status == b.status == "complete", (a.reason, b.reason)
    for c in ("y_m", "pa_Pa", "pb_Pa", "n_a_rpm", "n_b_rpm", "mode", "y_true_m"):
        assert np.array_equal(a.result.data[c], b.result.data[c], equal_nan=True), c
    ma = dict(_leaves({k: v for k, v in a.metrics.items() if k not in ("loop", "rig", "config")}))
    mb = dict(_leaves({k: v for k, v in b.metrics.items() if k not in ("loop", "rig", "config")}))
    assert ma.keys() == mb.keys()
    for k, va in ma.items():
        if k.startswith("solve_time_ms") or k in ("fingerprint",):
            continue
        if isinstance(va, float) and isinstance(mb[k], float):
            tol = 1e-3 if k.startswith("energy") else 1e-9       # [J] float32; else exact
            assert mb[k] == pytest.approx(va, rel=1e-6, abs=tol, nan_ok=True), k
        else:
            assert mb[k] == va, k
    assert a.metrics["rmse_mm"] > 0 and a.metrics["energy_J"]["system"] > 0


def test_cli_serve_and_run_with_a_map(tmp_path):
    """`rig serve --map` + `rig run --io modbus:// --map` in real time (two processes): the run
    completes at 10 ms deadlines and prints a status line each second."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    srv = subprocess.Popen([PNEUMPC, "rig", "serve", "--circuit", "DPC", "--port", str(port),
                            "--map", str(CUSTOM)], stderr=subprocess.PIPE, text=True)
    try:
        assert "device id 3" in srv.stderr.readline()
        r = _cli("rig", "run", "PTest5-Nm5", "--io", f"modbus://127.0.0.1:{port}", "--map",
                 str(CUSTOM), "--out", str(tmp_path / "run"), "--duration", "2.2",
                 "--no-diagnosis")
        assert r.returncode == 0, r.stderr
        lines = re.findall(r"^  t = +(\d+\.\d\d) s  yd = +[-\d.]+ mm  y = +[-\d.]+ mm  e = "
                           r"+[-+][\d.]+ mm  M[1-5]  overruns \d+$", r.stderr, flags=re.M)
        assert lines == ["0.00", "1.00", "2.00"], r.stderr
        m = json.loads((tmp_path / "run" / "metrics.json").read_text())
        assert m["status"] == "complete" and m["stopped"] is None and m["rmse_mm"] < 30
    finally:
        srv.terminate()
        srv.wait(timeout=10)


def test_quiet_suppresses_the_status_line(tmp_path):
    from click.testing import CliRunner

    from pneumpc.cli import cli

    outs = {}
    for flag in ("", "--quiet"):
        args = ["rig", "run", "PTest5-Nm5", "--io", "sim", "--out", str(tmp_path / f"r{flag}"),
                "--duration", "0.3", "--no-diagnosis"] + ([flag] if flag else [])
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 0, r.output
        outs[flag] = r.stderr
    assert re.search(r"^  t = +0\.00 s  yd = +0\.00 mm  y = ", outs[""], flags=re.M), outs[""]
    assert "yd =" not in outs["--quiet"] and "wrote" not in outs["--quiet"]


# ------------------------------------------------------------------ soft limits, e-stop


class _LogIO(SimIO):
    """SimIO that logs every read and write (and can press its e-stop at a read)."""

    def __init__(self, *a, estop_at: int | None = None, **kw):
        super().__init__(*a, **kw)
        self.log: list[tuple[str, object]] = []
        self.estop_at = estop_at
        self.n_reads = 0

    def read(self):
        self.n_reads += 1
        if self.estop_at is not None and self.n_reads >= self.estop_at:
            self.estop = True
        r = super().read()
        self.log.append(("read", r))
        return r

    def write(self, outputs):
        self.log.append(("write", outputs))
        return super().write(outputs)


def _after(log, pred):
    """The entries after the first read that satisfies ``pred``."""
    i = next(i for i, (kind, r) in enumerate(log) if kind == "read" and pred(r))
    return log[i + 1:]


def test_leaving_the_soft_limits_stops_the_run_outputs_off_data_kept(tmp_path):
    cfg = apply_overrides(DPC, {"rig.soft_limits_m": "[-0.005, 0.040]"})
    f = parse_fault("spike:y:0.8:0.05:0.02", "DPC")          # the reading jumps 20 mm at 0.8 s
    io = _LogIO("DPC", cfg.params, cfg.plant, faults=(f,), seed=0)
    r = run_on_rig(cfg, io, tmp_path / "soft", duration_s=1.2, realtime=False, figures=False)
    assert r.status == "incomplete" and r.reason.startswith("soft limit: y = ")
    m = json.loads((tmp_path / "soft" / "metrics.json").read_text())
    st = m["stopped"]
    assert st["reason"] == r.reason and st["phase"] == "track" and st["position_m"] > 0.040
    assert 0.79 <= st["time_s"] <= 0.82
    # outputs off in that sample, and nothing else written after
    rest = _after(io.log, lambda rd: rd.meas.y > 0.040)
    writes = [o for kind, o in rest if kind == "write"]
    assert writes and all(o == OUTPUTS_OFF for o in writes)
    assert rest[0] == ("write", OUTPUTS_OFF)
    # the data up to the stop kept, the stop sample marked
    df = pd.read_parquet(tmp_path / "soft" / "timeseries.parquet")
    assert len(df) == round(st["time_s"] / 0.01) + 1 == m["loop"]["samples"]
    assert df["fallback"].iloc[-1].startswith("soft limit") and df["y_m"].iloc[-1] > 0.040
    assert (df["fallback"].iloc[:-1] == "").all() and df["y_m"].iloc[:-1].max() < 0.040


def test_a_setpoint_outside_the_soft_limits_is_refused_before_the_rig_is_touched(tmp_path):
    cfg = apply_overrides(DPC, {"rig.soft_limits_m": "[0.0, 0.05]"})
    io = _LogIO("DPC", cfg.params, cfg.plant, seed=0)
    with pytest.raises(PneumpcInputError, match=r"setpoint leaves rig\.soft_limits_m = \[0, 0\.05\] "
                                                r"m: yd = 51\.45 mm at t = 1\.70 s \(range 0\.00\.\.100\.00 mm\)"):
        RigLoop(cfg, io, tmp_path / "x", realtime=False)
    assert io.log == []
    with pytest.raises(PneumpcConfigError, match=r"rig\.soft_limits_m = \[0\.1, 0\.0\] must be"):
        apply_overrides(DPC, {"rig.soft_limits_m": "[0.1, 0.0]"})
    # the rig section goes through a config file and back
    cfg2 = apply_overrides(DPC, {"rig.soft_limits_m": "[0.0, 0.11]", "rig.start_tolerance_m": "0.003"})
    p = tmp_path / "c.toml"
    p.write_text(config_to_toml(cfg2))
    back = load_config_file(DPC, p)
    assert back.rig == cfg2.rig and back.rig.soft_limits_m == (0.0, 0.11)


def test_the_estop_input_stops_the_run_within_one_sample(tmp_path):
    io = _LogIO("DPC", DPC.params, DPC.plant, seed=0, estop_at=90)   # 0.88 s into tracking
    r = run_on_rig(DPC, io, tmp_path / "estop", duration_s=1.5, realtime=False, figures=False)
    assert r.status == "incomplete" and r.reason == "emergency stop input active"
    st = r.metrics["stopped"]
    assert st["reason"] == r.reason
    rest = _after(io.log, lambda rd: rd.estop)
    assert rest[0] == ("write", OUTPUTS_OFF)                     # the same sample, before anything
    assert all(o == OUTPUTS_OFF for kind, o in rest if kind == "write")
    first = next(rd for kind, rd in io.log if kind == "read" and rd.estop)
    df = pd.read_parquet(tmp_path / "estop" / "timeseries.parquet")
    assert int(df["rig_k"].iloc[-1]) == first.k                  # the stop sample is the press
    assert df["fallback"].iloc[-1] == "emergency stop input active"
    before = [o for kind, o in io.log[:io.log.index(("read", first))] if kind == "write"]
    assert any(o != OUTPUTS_OFF for o in before[-20:])          # it was moving when pressed


def test_the_estop_input_over_modbus(tmp_path):
    """A discrete input of the custom map, pressed at the virtual rig in real time: the loop's
    record ends within a sample (plus the rig's own period) of the press, every coil off."""
    m = load_map(CUSTOM)
    srv = RigServer("DPC", DPC.params, DPC.plant, port=0, regmap=m, watchdog_s=2.0).start()
    pressed: list[int] = []

    def press():
        t0 = time.perf_counter()
        while srv.twin.k_first is None or srv.twin.k - srv.twin.k_first < 80:
            if time.perf_counter() - t0 > 120:
                return
            time.sleep(0.002)
        pressed.append(srv.twin.k)
        srv.set_estop(True)

    th = threading.Thread(target=press, daemon=True)
    try:
        th.start()
        io = ModbusIO("127.0.0.1", srv.port, "DPC", 0.01, regmap=m)
        r = run_on_rig(DPC, io, tmp_path / "estop", duration_s=3.0, figures=False,
                       diagnosis=False)
        th.join(5)
        assert r.status == "incomplete" and r.metrics["stopped"]["reason"].startswith("emergency")
        last_k = int(r.result.data["rig_k"][-1])
        assert 0 <= last_k - pressed[0] <= 2, (last_k, pressed)
        assert srv.twin.coils == OUTPUTS_OFF
    finally:
        srv.stop()


# ------------------------------------------------------------------ start check


class _DisplacedIO(SimIO):
    """The twin with the carriage pushed out (mode 2 for 20 samples) when opened."""

    def open(self):
        super().open()
        self.read()
        for _ in range(20):
            self.write(outputs_for_mode("DPC", 2))
            self.read()
        for _ in range(20):
            self.write(OUTPUTS_OFF)
            self.read()


def test_the_start_check_refuses_away_from_the_start_and_move_to_start_moves_there(tmp_path):
    io = _DisplacedIO("DPC", DPC.params, DPC.plant, seed=0)
    with pytest.raises(PneumpcInputError, match=r"start check: the carriage is at y = \d+\.\d\d mm, "
                                                r"the setpoint starts at 0\.00 mm .*--move-to-start"
                                                r"\. Reading: y = .* pa = .* kPa"):
        run_on_rig(DPC, io, tmp_path / "refused", duration_s=0.5, realtime=False, figures=False)
    assert io.twin.coils == OUTPUTS_OFF
    status: list[dict] = []
    io = _DisplacedIO("DPC", DPC.params, DPC.plant, seed=0)
    r = run_on_rig(DPC, io, tmp_path / "moved", duration_s=0.5, realtime=False, figures=False,
                   move_to_start=True, on_status=status.append)
    assert r.status == "complete", r.reason
    mv = r.metrics["moved_to_start"]
    assert mv["from_m"] > 0.01 and abs(mv["to_m"]) <= DPC.rig.start_tolerance_m
    assert 0 < mv["time_s"] < DPC.rig.move_timeout_s
    assert any(s["phase"] == "move" for s in status) and status[-1]["phase"] == "track"
    assert abs(r.result.data["y_m"][0]) <= DPC.rig.start_tolerance_m
    # a timeout too short for the move: outputs off, refused
    cfg = apply_overrides(DPC, {"rig.move_timeout_s": "0.2"})
    io = _DisplacedIO("DPC", cfg.params, cfg.plant, seed=0)
    with pytest.raises(PneumpcInputError, match=r"--move-to-start failed, outputs off: .*within "
                                                r"rig\.move_timeout_s = 0\.2 s"):
        run_on_rig(cfg, io, tmp_path / "timeout", duration_s=0.5, realtime=False, figures=False,
                   move_to_start=True)
    assert io.twin.coils == OUTPUTS_OFF


def test_cli_start_check_refusals_exit_2_with_the_reading(tmp_path):
    """A map whose offset puts the carriage 20 mm away, and one whose scale makes pa
    implausible: `rig run` refuses with exit 2 and prints the reading."""
    import tomllib as tl

    srv = RigServer("DPC", DPC.params, DPC.plant, port=0)
    writes: list[dict[int, bool]] = []
    server_write = srv._write

    def recording_write(cid: int, new: dict[int, bool]) -> bool:
        writes.append(dict(new))
        return server_write(cid, new)

    srv._write = recording_write  # every coil write the refused runs make, as the server saw it
    srv.start()
    try:
        d = tl.loads(map_to_toml(DEFAULT_MAP))
        d["sensors"]["y"]["offset"] = 0.02
        off = tmp_path / "off.toml"
        off.write_text(map_to_toml(map_from_dict(d)))
        r = _cli("rig", "run", "PTest5", "--io", f"modbus://127.0.0.1:{srv.port}", "--map",
                 str(off), "--out", str(tmp_path / "a"), "--duration", "0.5")
        assert r.returncode == 2, r.stderr
        assert re.search(r"start check: the carriage is at y = 20\.\d\d mm.*Reading: y = 20", r.stderr)
        d["sensors"]["y"]["offset"] = 0.0
        d["sensors"]["pa"]["scale"] = 1000.0
        bad = tmp_path / "bad.toml"
        bad.write_text(map_to_toml(map_from_dict(d)))
        r = _cli("rig", "run", "PTest5", "--io", f"modbus://127.0.0.1:{srv.port}", "--map",
                 str(bad), "--out", str(tmp_path / "b"), "--duration", "0.5")
        assert r.returncode == 2, r.stderr
        assert "start check: bad measurement: pa=" in r.stderr and "outside the plausible" in r.stderr
        # a refused run drives nothing: at most its fail-safe "every output off" reached the rig
        # (the virtual rig goes back to rest 1 s after a session, so k_first alone cannot tell)
        assert writes and all(not any(w.values()) for w in writes), writes
        assert srv.twin.coils == OUTPUTS_OFF
    finally:
        srv.stop()


@pytest.mark.parametrize("estop,circuit", [
    ({"source": "coil", "address": 9, "active": 1}, "DPC"),
    ({"source": "input_register", "address": 40, "bit": 3, "active": 0}, "VC"),
])
def test_estop_sources_coil_and_register_bit_over_modbus(estop, circuit):
    """Every e-stop source reads back through the client: idle -> False, pressed -> True
    (active high and active low); a VC map without pump B is valid."""
    d = tomllib.loads(map_to_toml(DEFAULT_MAP))
    d["estop"] = estop
    if circuit == "VC":
        del d["outputs"]["pump_B"]
    m = map_from_dict(d)
    cfg = get_experiment("VTest6" if circuit == "VC" else "PTest5")
    srv = RigServer(circuit, cfg.params, cfg.plant, port=0, regmap=m, stepped=True).start()
    try:
        io = ModbusIO("127.0.0.1", srv.port, circuit, 0.01, regmap=m)
        io.open()
        assert io.read().estop is False
        srv.set_estop(True)
        r = io.read()
        assert r.estop is True and math.isfinite(r.meas.y)
        srv.set_estop(False)
        assert io.read().estop is False
        io.close()
    finally:
        srv.stop()
    if circuit == "DPC":
        with pytest.raises(PneumpcConfigError, match=r"estop and outputs\.pump_A are both coil 4"):
            map_from_dict({**d, "estop": {"source": "coil", "address": 4}})
    else:
        with pytest.raises(PneumpcConfigError, match="no output 'pump_B', which the DPC circuit"):
            ModbusIO("127.0.0.1", 1, "DPC", 0.01, regmap=m)
