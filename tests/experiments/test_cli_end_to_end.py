"""``pneumpc run`` and ``pneumpc reproduce`` end to end on the real plant and controllers."""

import json
import re
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

import pneumpc

import pneumpc.runs.runner as runner
from _cli import run_cli
from pneumpc.experiments.metrics import LONG_KEYS, METRICS_KEYS, VC_KEYS
from pneumpc.runs.records import assemble_parts, read_status

FLAGS = {"", "*", "**", "+", "#"}


_run = run_cli  # pneumpc ARGV in-process -> exit code


def _check_common(m, circuit, n_dwells=5):
    for key in METRICS_KEYS + LONG_KEYS:
        assert key in m, key
    assert m["circuit"] == circuit
    assert 0.0 <= m["mae_mm"] <= m["rmse_mm"] < 120.0
    assert len(m["sse_mm"]) == len(m["sse_flags"]) == n_dwells
    assert set(m["sse_flags"]) <= FLAGS
    for v, f in zip(m["sse_mm"], m["sse_flags"]):
        assert (v is None) == (f == "#")
    assert len(m["os_mm"]) == n_dwells and all(o is None or o >= 0.0 for o in m["os_mm"])
    # a stalled move has neither SSE nor OS; MOS is the mean over the moves that have one
    for o, note in zip(m["os_mm"], m["sse_notes"]):
        assert (o is None) == note.startswith("stalled")
    os_ = [o for o in m["os_mm"] if o is not None]
    assert m["mos_mm"] == (pytest.approx(sum(os_) / len(os_)) if os_ else None)
    e = m["energy_J"]
    assert set(e) >= {"pump", "valve", "system"}
    assert e["system"] == pytest.approx(e["pump"] + e["valve"], rel=1e-9, abs=1e-9)
    assert min(e.values()) >= 0.0
    assert isinstance(m["mode_switches"], int) and m["mode_switches"] >= 0
    s = m["solve_time_ms"]
    assert s["median"] <= s["p99"] <= s["max"] and s["median"] < 10.0  # real-time (SPEC 5.4)
    if m["stalled"]:
        assert "#" in m["sse_flags"]


def test_run_ptest5(tmp_path, capsys):
    out = tmp_path / "p5"
    assert _run(["run", "ptest5", "--out", str(out), "--quiet", "--csv"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    _check_common(m, "DPC")
    assert m["experiment"] == "PTest5" and m["complete"] is True
    for key in VC_KEYS:
        assert key not in m
    df = pd.read_parquet(out / "timeseries.parquet")
    assert len(df) == 751 and df.t_s.iloc[-1] == pytest.approx(7.5)
    assert len(pd.read_csv(out / "timeseries.csv")) == 751
    assert (out / "PTest5.png").stat().st_size > 10_000
    assert read_status(out)["status"] == "complete"
    assert "PTest5 (DPC): RMSE" in capsys.readouterr().out


def test_run_vtest6_with_overrides(tmp_path):
    out = tmp_path / "v6"
    code = _run(["run", "VTest6", "--out", str(out), "--quiet",
                 "--set", "n_patterns=1", "--set", "plant.noise_p=150.0"])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    _check_common(m, "VC", n_dwells=3)
    for key in VC_KEYS:
        assert key in m
    # pre-charge: SPEC 2.6 calibration fact, 6.43 s and 412.73 J within 5 %
    assert m["init_time_s"] == pytest.approx(6.43, rel=0.05)
    assert m["init_energy_J"] == pytest.approx(412.73, rel=0.05)
    assert m["energy_J"]["pump"] >= m["init_energy_J"]  # short VC tests count the pre-charge
    assert m["tank_pressure_drop_kPa"] > 0.0
    assert isinstance(m["replenishments"], list)
    assert m["overrides"] == ["n_patterns=1", "plant.noise_p=150.0"]
    assert len(m["energy_by_cycle_J"]) == 1 and m["energy_by_cycle_J"][0] > m["init_energy_J"]


def test_config_file_round_trip(tmp_path, capsys):
    assert _run(["run", "PTest5", "--print-config", "--set", "controller.Nm=4"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "c.toml"
    f.write_text(text.replace("n_patterns = 2", "n_patterns = 1"))
    out = tmp_path / "r"
    assert _run(["run", "PTest5", "--config", str(f), "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["controller"]["Nm"] == 4 and m["n_patterns"] == 1


def test_unknown_experiment_lists_valid_names(tmp_path, capsys):
    assert _run(["run", "PTest9", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown experiment 'PTest9'" in err
    for n in ("PTest1", "PTest6", "VTest1", "VTest6", "DPC-long", "VC-long", "PTest5-Nm5", "VTest6-Nm6"):
        assert n in err


@pytest.mark.parametrize(
    "setting, expect",
    [
        ("controller.Nx=3", "unknown key 'controller.Nx'"),
        ("controller.Nm=three", "controller.Nm"),
        ("params.geometry.M=-1", "M"),
        ("plant.noise_y=-1e-6", "noise_y"),
        ("novalue", "KEY=VALUE"),
    ],
)
def test_bad_set_is_exit_2_naming_the_key(tmp_path, capsys, setting, expect):
    assert _run(["run", "PTest5", "--out", str(tmp_path / "x"), "--set", setting]) == 2
    assert expect in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing was simulated or written


def test_unwritable_output_reported_before_simulating(tmp_path, capsys, monkeypatch):
    def must_not_run(*a, **k):
        raise AssertionError("simulated although the output folder is unwritable")

    monkeypatch.setattr(runner, "simulate_experiment", must_not_run)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _run(["run", "PTest5", "--out", str(blocker / "sub"), "--quiet"]) == 2
    assert "cannot write to output folder" in capsys.readouterr().err
    assert _run(["reproduce", "--out", str(blocker / "sub"), "--quick", "--quiet"]) == 2
    assert "cannot write to output folder" in capsys.readouterr().err


def test_interrupted_cli_run_is_marked_incomplete_and_kept(tmp_path, monkeypatch, capsys):
    real = runner.simulate_experiment

    def interrupted(cfg, *, on_sample=None):
        def hook(row):
            on_sample(row)
            if row["t_s"] >= 2.0 - 1e-9:
                raise KeyboardInterrupt

        return real(cfg, on_sample=hook)

    monkeypatch.setattr(runner, "simulate_experiment", interrupted)
    out = tmp_path / "r"
    assert _run(["run", "VTest6", "--out", str(out), "--quiet"]) == 130
    assert "interrupted" in capsys.readouterr().err
    st = read_status(out)
    assert st["status"] == "incomplete" and st["reason"] == "interrupted"
    df = pd.read_parquet(out / "timeseries.parquet")
    assert len(df) == 201
    # a re-run refuses to overwrite it, --force replaces it
    monkeypatch.setattr(runner, "simulate_experiment", real)
    assert _run(["run", "VTest6", "--out", str(out), "--quiet", "--set", "n_patterns=0"]) == 2
    assert "--force" in capsys.readouterr().err
    assert _run(["run", "VTest6", "--out", str(out), "--quiet", "--set", "n_patterns=0", "--force"]) == 0
    assert read_status(out)["status"] == "complete"


@pytest.mark.slow
def test_killed_process_keeps_its_record(tmp_path):
    """kill -9 mid-run: the Parquet parts on disk survive; the status reads incomplete."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pneumpc.cli", "run", "DPC-long", "--out", str(out), "--quiet",
           "--set", "n_patterns=1000"]  # ~50 min of simulated time: still running when killed
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from pneumpc.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", *cmd[3:]], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300  # a cold numba cache compiles first (~1 min on a busy machine)
        while time.time() < deadline and len(list((out / "timeseries.parts").glob("part-*.parquet"))) < 2:
            if proc.poll() is not None:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    st = read_status(out)
    assert st["status"] == "incomplete" and "ended without finishing" in st["reason"]
    assert len(assemble_parts(out)) >= 1000  # two parts of 500 samples
    code = subprocess.run([sys.executable, "-c", "import sys; from pneumpc.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "run", "DPC-long", "--out", str(out)],
                          capture_output=True, text=True)
    assert code.returncode == 2 and "status: incomplete" in code.stderr


@pytest.mark.slow
def test_reproduce_quick(tmp_path, capsys):
    out = tmp_path / "repro"
    # (how long it takes is measured by the README's figures, not asserted here)
    assert _run(["reproduce", "--out", str(out), "--quick", "--jobs", "2", "--quiet"]) == 0
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html
    for name in ("PTest5", "VTest6", "DPC-long", "VC-long", "DPC-long-Nm5", "VC-long-Nm5"):
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["complete"] and m["experiment"] == name
        assert (out / name / f"{name}.png").exists()
        assert f"{name}/{name}.png" in md
    long = json.loads((out / "VC-long" / "metrics.json").read_text())
    assert len(long["energy_by_cycle_J"]) == 4 and "sdsse_mm" in long
    # the pre-charge is reported apart from the long test's totals, but in its per-cycle energy
    assert long["energy_by_cycle_J"][-1] == pytest.approx(long["energy_J"]["system"] + long["init_energy_J"])
    dpc = json.loads((out / "DPC-long" / "metrics.json").read_text())
    assert dpc["energy_by_cycle_J"][-1] == pytest.approx(dpc["energy_J"]["system"])
    assert all(b >= a for a, b in zip(long["energy_by_cycle_J"], long["energy_by_cycle_J"][1:]))
    for t in ("sse_DPC", "sse_VC", "os_DPC", "position_VC", "energy_DPC", "energy_saving", "comparison",
              "solve_time", "parameters"):
        assert (out / "tables" / f"{t}.csv").exists(), t
    assert (out / "figures" / "cumulative_energy.png").exists()
    assert "Energy saving of DPC over VC" in md and "Model parameters and assumptions" in md
    # issue 18: the version, a table of contents whose every link has its anchor, markup rendered
    assert f"pneumpc {pneumpc.__version__}, generated" in md and "**Contents**" in md
    hrefs = re.findall(r"<a href='#([^']+)'>", html)
    assert "summary" in hrefs and "controller-solve-time" in hrefs
    assert set(hrefs) <= set(re.findall(r" id='([^']+)'", html))
    # no bold left as literal asterisks outside code (flag strings such as ".**..." stay text)
    assert not re.search(r"\*\*[A-Za-z][^*<]*\*\*", re.sub(r"<code>.*?</code>", "", html))
    assert "<strong>" in html
    assert "beyond Ts" in md
    # a second reproduce reuses the finished runs instead of overwriting them
    capsys.readouterr()
    assert _run(["reproduce", "--out", str(out), "--quick", "--quiet"]) == 0
    # 6 runs, 2 more seeds of the 2 short tests, and 4 runs under each of rig-0.2 and literal
    assert "reused 18" in capsys.readouterr().out
    # a different configuration in the same folder is refused without --force
    assert _run(["reproduce", "--out", str(out), "--only", "VC-long", "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err


def test_seed_reaches_the_plant_noise():
    from pneumpc.experiments.build import build_closed_loop
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    base = apply_overrides(get_experiment("PTest4"), {"n_patterns": "0", "plant.noise_p": "200.0"})
    a = build_closed_loop(base).to_pandas()
    b = build_closed_loop(base).to_pandas()
    c = build_closed_loop(apply_overrides(base, {"seed": "7"})).to_pandas()
    assert len(a) == base.n_steps == 151
    pd.testing.assert_series_equal(a.pa_Pa, b.pa_Pa)  # same seed: the same run
    assert not a.pa_Pa.equals(c.pa_Pa)
