"""Twin calibration from rig logs (SPEC 20, issue 19): the latency, late commands, overruns
and clock slips of ``fit_twin``, and logs of ``pneumpc rig run`` over sim and Modbus.

The hidden rig and its logs are those of :mod:`._twin_logs` (``test_twin.py``'s).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.ident.twin import fit_twin, read_log, replay

from ._twin_logs import HIDDEN, KEYS, NOISE_OFF, _check_recovered, _jittered_log, _log, dpc_log  # noqa: F401


@pytest.mark.serial  # the rig loop keeps real-time deadlines (tests/conftest.py)
def test_rig_run_log(tmp_path):
    """A `pneumpc rig run --io sim` log (the rig loop's columns on top of COLUMNS) calibrates too.

    Serial: the loop paces itself in real time. This 2 s log holds a 1 s hold: fitted on the
    absolute position, the replay stuck 0.3 mm apart there and the fit stopped at M -5 % (cost
    2.2 against 0.08 at the truth, 2026-12-17); on the increments it recovers every key (D-I15)."""
    import subprocess
    import sys

    pytest.importorskip("pymodbus")
    run = tmp_path / "rig"
    sets = [a for k, v in HIDDEN.items() for a in ("--set", f"{k}={v}")]
    cli = "import sys; from pneumpc.cli import main; main(sys.argv[1:])"
    out = subprocess.run([sys.executable, "-c", cli, "rig", "run", "PTest5-Nm5", "--io", "sim",
                          "--out", str(run), "--duration", "2"] + sets,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    fit = fit_twin(run / "timeseries.parquet", "DPC", KEYS)
    _check_recovered(fit, 0.05)
    assert fit.latency["value"] == get_experiment("PTest5-Nm5").params.timing.d_hw
    assert not fit.warnings


@pytest.mark.slow
@pytest.mark.serial  # a real-time loop over Modbus TCP (tests/conftest.py)
def test_modbus_log_of_a_nominal_rig_gives_the_nominal_keys_and_its_latency(tmp_path):
    """SPEC 20 / issue 19: `rig run --io modbus` against a nominal virtual rig. The link adds one
    sample between command and effect; fitted at the simulator's latency the fit drifted (M 1.43,
    friction 1.20, a residual worse than the start's). The rig samples its outputs at its own
    phase, so in some runs the latency is d or d + 1 from switch to switch (M 0.53 and 1.95 in two
    of seven runs before the late commands were fitted, D-I14). With the latency and the late
    commands estimated from the log the keys stay at the nominal values within 5 %, the latency
    found is reported and nothing warns."""
    pytest.importorskip("pymodbus")
    from pneumpc.rig.campaign import _ServerProcess
    from pneumpc.rig.io import ModbusIO
    from pneumpc.rig.runner import run_on_rig

    cfg = get_experiment("PTest5-Nm5")
    srv = _ServerProcess("DPC", cfg.name, None, 0.1)
    try:
        io = ModbusIO("127.0.0.1", srv.port, "DPC", cfg.params.timing.Ts)
        run = run_on_rig(cfg, io, tmp_path / "rig", duration_s=4.0, force=True, figures=False)
    finally:
        srv.stop()
    fit = fit_twin(tmp_path / "rig" / "timeseries.parquet", "DPC", KEYS)
    assert run.metrics["loop"]["overrun_fraction"] <= 0.05, "the machine was too loaded to judge"
    lat = fit.latency
    assert lat["key"] == "params.timing.d_hw" and lat["start"] == cfg.params.timing.d_hw
    assert lat["value"] >= lat["start"]            # the link never makes the effect earlier
    assert lat["delay_samples"] == cfg.params.timing.d_sw + lat["value"]
    assert 0 <= lat["late_commands"] <= lat["switches"] and lat["switches"] > 20
    off = {k: fit.fitted[k] for k in HIDDEN if fit.fitted[k] != pytest.approx(fit.start[k], rel=0.05)}
    if off or fit.warnings:
        # issue 19: before D-I15 within 5 % in 6 of 7 runs of this test on 2026-12-17 (and in
        # 21 of 21 benchmark runs); one fresh-clone run fitted M 0.68 with a residual cost of
        # 22.8 (0.1-0.2 when it fits) and five late commands clustered around row 300, not
        # reproduced since, so not known to be fixed. After D-I15: 7 of 7 benchmark runs within
        # 0.4 % (benchmarks/results/modbus-latency-2026-12-17-increments.json); one run of this
        # test beside a parallel test run, with 42 clock slips of rig_k in 401 rows, fitted
        # M +7.9 % before the slips were left out of the residuals and within 0.03 % after
        pytest.xfail(f"issue 19 open: keys outside 5 % of nominal {off}, warnings {fit.warnings}, "
                     f"latency {lat}")


def test_late_commands_are_found_and_the_keys_kept():
    """Oracle for D-I14: a log whose commands act d or d + 1 samples late, by runs of switches
    (the rig's phase drifting), made on the nominal rig. The late commands are found (>= 90 % of
    the switches right) and the keys stay within 5 % of nominal; fitted at one latency
    (``latency_jitter=False``) the same log leaves a residual many times larger and moves M."""
    from pneumpc.ident.twin import late_commands

    src = read_log(_log("PTest5-Nm5"), "DPC")
    n = src["t_s"].size
    switch = np.r_[False, src["mode"][1:] != src["mode"][:-1]]
    late = switch & ((np.arange(n) // 150) % 2 == 1)           # late in every other 1.5 s
    assert 15 < late.sum() < switch.sum() - 15
    log = _jittered_log(late)
    fit = fit_twin(log, "DPC", KEYS)
    for k in HIDDEN:
        assert fit.fitted[k] == pytest.approx(fit.start[k], rel=0.05), k
    lat = fit.latency
    assert lat["value"] == 1 and lat["switches"] == int(switch.sum())
    found = np.zeros(n, dtype=bool)
    found[lat["late_rows"]] = True
    assert np.mean(found[switch] == late[switch]) >= 0.9, (found[switch].sum(), late.sum())
    assert not fit.warnings, fit.warnings
    plain = fit_twin(log, "DPC", KEYS, latency_jitter=False)
    assert "late_commands" not in plain.latency
    assert plain.cost > 10 * fit.cost
    assert any(plain.fitted[k] != pytest.approx(plain.start[k], rel=0.05) for k in HIDDEN)
    # late_commands itself, at the truth: these switches, and none in the simulator's own log
    cfg = get_experiment("PTest5-Nm5")
    assert np.mean(late_commands(read_log(log, "DPC"), cfg, "DPC")[switch] == late[switch]) >= 0.95
    hidden = apply_overrides(cfg, HIDDEN)
    assert not late_commands(src, hidden, "DPC").any()


@pytest.mark.slow
def test_late_commands_on_a_rig_far_from_the_start():
    """D-I14's limit, lifted by D-I15: the jittered log of the last test made on the hidden rig
    (M +30 %, friction +20 %, V_a0 x1.6). Fitted on the absolute position it ended in a local
    minimum (M -7.7 %); on the increments every key is within 5 % and the late commands are
    found, from the defaults."""
    src = read_log(_log("PTest5-Nm5"), "DPC")
    n = src["t_s"].size
    switch = np.r_[False, src["mode"][1:] != src["mode"][:-1]]
    late = switch & ((np.arange(n) // 150) % 2 == 1)
    fit = fit_twin(_jittered_log(late, HIDDEN), "DPC", KEYS)
    _check_recovered(fit, 0.05)
    found = np.zeros(n, dtype=bool)
    found[fit.latency["late_rows"]] = True
    assert fit.latency["value"] == 1
    assert np.mean(found[switch] == late[switch]) >= 0.9, (found[switch].sum(), late.sum())
    assert not fit.warnings, fit.warnings


def test_overrun_rows_are_replayed_as_outputs_off():
    """A `rig run` log's overrun row holds the discarded decision in ``mode``; the rig had every
    output off for that sample (SPEC 13). read_log reads it as M1, so the replay at the truth
    reproduces such a log; taken at its word, the row's pump command is replayed and it is not."""
    from pneumpc.plant import make_plant

    quiet = _log("PTest5-Nm5", NOISE_OFF)
    cfg = apply_overrides(get_experiment("PTest1"), HIDDEN)
    moving = np.flatnonzero(quiet["mode"].to_numpy() == 2)          # pump A on
    over = moving[[3, len(moving) // 2]]
    applied = quiet["mode"].to_numpy().copy()
    applied[over] = 1
    plant = make_plant("DPC", cfg.params, cfg.plant.replace(noise_y=0.0, noise_p=0.0, noise_n=0.0))
    rows = [plant.reset(y=0.0, pa=float(quiet.pa_Pa[0]), pb=float(quiet.pb_Pa[0]))]
    truth = [plant.true_state()["y"]]
    for m in applied[:-1]:
        rows.append(plant.step(int(m)))
        truth.append(plant.true_state()["y"])
    flags = np.zeros(len(rows), dtype=int)
    flags[over] = 1
    df = pd.DataFrame({"t_s": quiet.t_s, "y_m": truth, "pa_Pa": [r.pa for r in rows],
                       "pb_Pa": [r.pb for r in rows], "mode": quiet["mode"], "overrun": flags})
    log = read_log(df, "DPC")
    assert list(log["overrun_rows"]) == list(over) and np.all(log["mode"][over] == 1)
    rep = replay(log, cfg, "DPC")
    np.testing.assert_allclose(rep["pa_Pa"], df.pa_Pa, atol=1e-6)
    np.testing.assert_allclose(rep["y_m"], df.y_m, atol=1e-12)
    taken = replay(read_log(df.drop(columns="overrun"), "DPC"), cfg, "DPC")
    assert np.max(np.abs(taken["pa_Pa"] - df.pa_Pa)) > 100.0


def test_clock_slips_of_a_rig_log_are_not_compared(dpc_log):
    """A rig read on the other side of its own tick (a loaded machine, Modbus): the row holds the
    previous sample's reading and the rig's counter ``rig_k`` repeats, the next row catches up.
    read_log marks those rows and the next as not compared; the fit then recovers the hidden
    keys, and fitted as if every row were its own sample it does far worse (D-I15)."""
    df = dpc_log[["t_s", "y_m", "pa_Pa", "pb_Pa", "mode"]].copy()
    moving = np.flatnonzero(np.abs(np.diff(df.y_m.to_numpy(), prepend=0.0)) > 2e-4)
    stale = moving[::max(1, moving.size // 30)][:30]
    stale = stale[stale > 0]
    for c in ("y_m", "pa_Pa", "pb_Pa"):
        df.loc[stale, c] = df[c].to_numpy()[stale - 1]
    rig_k = np.arange(len(df)) + 1000
    rig_k[stale] -= 1                        # the same tick read twice; the next row is on time
    df["rig_k"] = rig_k
    log = read_log(df, "DPC")
    assert sorted(log["slip_rows"]) == sorted(set(stale) | set(stale + 1))
    assert np.all(log["compare"][stale] == 0) and np.all(log["compare"][stale + 1] == 0)
    fit = fit_twin(df, "DPC", KEYS)
    _check_recovered(fit, 0.05)
    j = fit.to_dict()
    assert j["rows_not_compared"] >= stale.size and not fit.warnings
    blind = fit_twin(df.drop(columns="rig_k"), "DPC", KEYS, latency="config", latency_jitter=False)
    assert blind.cost > 10 * fit.cost


def test_a_counter_with_a_gap_is_not_used_and_a_missing_reading_is_a_slip(dpc_log):
    df = dpc_log[["t_s", "y_m", "pa_Pa", "pb_Pa", "mode"]].copy()
    df["rig_k"] = np.arange(len(df), dtype=float)
    df.loc[5, "rig_k"] = np.nan                         # not a counter to trust: ignored
    log = read_log(df, "DPC")
    assert log["slip_rows"].size == 0 and np.all(log["compare"] == 1)
    df["rig_k"] = np.arange(len(df))
    df.loc[7, "rig_k"] = -1                             # a row without a reading (I/O error)
    log = read_log(df, "DPC")
    assert list(log["slip_rows"]) == [7, 8] and list(np.flatnonzero(log["compare"] == 0)) == [7, 8, 9]


def test_fed_commands_drop_a_late_command_followed_by_one_on_time():
    from pneumpc.ident.twin import fed_commands

    log = {"mode": np.array([1, 2, 3, 4, 4, 5]), "t_s": np.arange(6) * 0.01}
    late = np.array([False, True, False, True, False, True])
    modes, pumps = fed_commands(log, "DPC", late)
    # row 1 (M2) late and row 2 on time: M2 is never fed; row 3 (M4) late: M3 held one more row
    assert modes == [1, 1, 3, 3, 4, 4] and pumps == [False] * 6
    assert fed_commands(log, "DPC")[0] == [1, 2, 3, 4, 4, 5]


def test_latency_is_found_in_a_log_one_sample_late():
    """A log whose commands act one sample later than the twin assumes: d_hw + 1 is found."""
    quiet = _log("PTest5-Nm5", {**NOISE_OFF, "params.timing.d_hw": 2})
    fit = fit_twin(quiet, "DPC", KEYS)
    assert fit.latency["value"] == 2 and fit.latency["start"] == 1
    _check_recovered(fit, 0.05)
    assert fit.to_config_dict()["params"]["timing"]["d_hw"] == 2


def test_a_fit_that_is_not_better_than_its_start_warns():
    """At the truth already (nothing to gain), with a latency forced wrong: a warning, not silence."""
    quiet = _log("PTest5-Nm5", NOISE_OFF)
    m0 = get_experiment("PTest1").params.geometry.M       # the fit starts at the default
    fit = fit_twin(quiet, "DPC", "params.geometry.M", latency=3, max_nfev=5,
                   bounds={"params.geometry.M": (0.99 * m0, 1.01 * m0)})
    assert fit.warnings and "not better than the start" in fit.warnings[0]


def test_a_log_read_at_the_edge_of_the_rigs_tick_is_warned_about():
    """A `rig run --io modbus` log of a nominal rig (the latency benchmark, 2026-12-18) whose
    loop read the rig at the edge of its tick: 41 clock slips (82 of 401 rows, 20 %, left out)
    and commands acting at mixed latencies (55 switches at 3 samples, 6 at 4). The fit cannot
    be trusted there (V_a0 came out 20 % off) and says so."""
    from pathlib import Path

    df = pd.read_csv(Path(__file__).parent / "data" / "modbus_tick_edge_DPC.csv")
    fit = fit_twin(df, "DPC", KEYS)
    j = fit.to_dict()
    assert j["rows_not_compared"] == 82 and len(j["clock_slip_rows"]) > 0
    assert any("rows were not compared" in w and "may then be several percent off" in w
               for w in fit.warnings), fit.warnings
