"""The study engine on a real Dask cluster (SPEC 12): a study's rows equal the same
runs made one by one; reruns reuse; failures are recorded; a killed study resumes;
an external `dask scheduler` / `dask worker` pair runs it too."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import run_experiment
from pneumpc.studies.run import run_study
from pneumpc.studies.spec import load_study, load_tune
from pneumpc.studies.tune import tune_study

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent

STUDY = """
experiment = "PTest5"
[set]
n_patterns = 0
[grid]
"controller.w_p" = [0.0, 9e-5]
"plant.mass_scale" = [1.0, 1.5]
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def test_rows_equal_single_runs_and_rerun_reuses(tmp_path):
    spec = load_study(_write(tmp_path / "s.toml", STUDY))
    res = run_study(spec, tmp_path / "out", workers=2, progress=False)
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(df) == 4 and (df["status"] == "complete").all()
    assert res.summary["new_runs"] == 4 and res.summary["failed"] == 0
    for _, row in df.iterrows():
        cfg = apply_overrides(get_experiment("PTest5"), {
            "n_patterns": 0, "controller.w_p": row["controller.w_p"],
            "plant.mass_scale": row["plant.mass_scale"]})
        alone = run_experiment(cfg, tmp_path / f"alone-{row['fingerprint']}", figures=False).metrics
        assert row["rmse_mm"] == alone["rmse_mm"]
        assert row["mae_mm"] == alone["mae_mm"]
        assert row["energy_system_J"] == alone["energy_J"]["system"]
        assert bool(row["stalled"]) == alone["stalled"]
        assert row["fingerprint"] == alone["fingerprint"]
        on_disk = json.loads((tmp_path / "out" / row["run_dir"] / "metrics.json").read_text())
        assert on_disk["rmse_mm"] == alone["rmse_mm"]
    summary = json.loads((tmp_path / "out" / "study.json").read_text())
    assert {"runs", "new_runs", "failed", "wall_time_s"} <= set(summary)
    assert (tmp_path / "out" / "report.html").read_text().count("data:image/png;base64") >= 2
    front = pd.read_csv(tmp_path / "out" / "pareto.csv")
    assert 1 <= len(front) <= 4
    # the same command again simulates nothing
    again = run_study(spec, tmp_path / "out", workers=2, progress=False)
    assert again.summary["new_runs"] == 0 and again.summary["reused"] == 4
    pd.testing.assert_frame_equal(again.table.drop(columns=["task_time_s"]),
                                  res.table.drop(columns=["task_time_s"]))


def test_failed_run_is_recorded_and_others_go_on(tmp_path):
    # an ARX without delay cannot run with the direct pump path: the plant raises
    # inside the worker, after the configuration passed validation
    spec = load_study(_write(tmp_path / "s.toml", """
        experiment = "PTest5"
        [set]
        n_patterns = 0
        "plant.pump_command_path" = "direct"
        [grid]
        "params.pumps.A.arx.delay" = [0, 2]
    """))
    res = run_study(spec, tmp_path / "out", workers=1, progress=False)
    df = res.table.set_index("params.pumps.A.arx.delay")
    assert df.loc[0, "status"] == "failed" and "arx.delay = 0" in df.loc[0, "error"]
    assert df.loc[2, "status"] == "complete"
    assert res.summary["failed"] == 1


def test_folder_of_another_study_is_refused(tmp_path):
    spec = load_study(_write(tmp_path / "s.toml", STUDY))
    run_study(spec, tmp_path / "out", workers=1, progress=False)
    other = load_study(_write(tmp_path / "o.toml", STUDY.replace("plant.mass_scale", "plant.friction_scale")))
    with pytest.raises(PneumpcInputError, match="different study"):
        run_study(other, tmp_path / "out", workers=1, progress=False)


def test_unreachable_scheduler_fails_fast(tmp_path):
    spec = load_study(_write(tmp_path / "s.toml", STUDY))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    r = subprocess.run([str(BIN / "pneumpc"), "study", "run", str(tmp_path / "s.toml"), "--out",
                        str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}", "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "cannot reach the Dask scheduler" in r.stderr
    assert time.monotonic() - t0 < 25  # the 10 s connect timeout plus start-up; no warm-up first
    del spec


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_external_scheduler_and_worker(tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                              str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    worker = subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nworkers", "1", "--nthreads",
                               "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _write(tmp_path / "s.toml", STUDY)
        r = subprocess.run([str(BIN / "pneumpc"), "study", "run", str(tmp_path / "s.toml"), "--out",
                            str(tmp_path / "out"), "--scheduler", addr, "--quiet"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        summary = json.loads(r.stdout.strip().splitlines()[-1])
        assert summary["runs"] == 4 and summary["new_runs"] == 4 and summary["failed"] == 0
        study = json.loads((tmp_path / "out" / "study.json").read_text())
        assert study["scheduler"] == addr and study["workers"] == 1
    finally:
        for p in (worker, sched):
            os.killpg(p.pid, signal.SIGTERM)
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def test_killed_study_resumes_keeping_finished_runs(tmp_path):
    _write(tmp_path / "s.toml", """
        experiment = "PTest5"
        [set]
        n_patterns = 1
        [grid]
        "plant.mass_scale" = [0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2, 1.25]
    """)
    out = tmp_path / "out"
    cmd = [str(BIN / "pneumpc"), "study", "run", str(tmp_path / "s.toml"), "--out", str(out),
           "--workers", "1", "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    deadline = time.monotonic() + 240
    done: list[Path] = []
    while time.monotonic() < deadline and p.poll() is None:
        done = list((out / "runs").glob("*/metrics.json")) if (out / "runs").exists() else []
        if len(done) >= 3:
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    kept = {f: f.stat().st_mtime_ns for f in (out / "runs").glob("*/metrics.json")}
    assert 3 <= len(kept) < 10, "the study should have been killed mid-way"
    for f in kept:
        assert json.loads(f.read_text())["status"] == "complete"
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["runs"] == 10 and summary["reused"] == len(kept)
    assert summary["new_runs"] == 10 - len(kept)
    for f, mtime in kept.items():
        assert f.stat().st_mtime_ns == mtime  # finished runs were not simulated again
    df = pd.read_parquet(out / "results.parquet")
    assert (df["status"] == "complete").all() and len(df) == 10


def test_tune_resumes_to_the_total(tmp_path):
    spec = load_tune(_write(tmp_path / "t.toml", """
        experiment = "VTest6"
        objectives = ["energy_system_J", "rmse_mm"]
        seed = 4
        [set]
        n_patterns = 0
        [search]
        "controller.w_cv" = [0.0, 5e-3]
        [constraints]
        msse_mm = 5.0
    """))
    first = tune_study(spec, tmp_path / "out", trials=3, workers=2, progress=False)
    assert first.summary["trials"] == 3 and first.summary["new_trials"] == 3
    second = tune_study(spec, tmp_path / "out", trials=5, workers=2, progress=False)
    assert second.summary["new_trials"] == 2
    df = pd.read_parquet(tmp_path / "out" / "trials.parquet")
    assert list(df["trial"]) == [0, 1, 2, 3, 4]
    assert df["controller.w_cv"].between(0.0, 5e-3).all()
    assert df["controller.w_cv"].nunique() == 5  # a resumed tune draws new points
    feas = df["feasible"]
    assert (feas == ((df["msse_mm"] <= 5.0) & ~df["stalled"] & (df["state"] == "COMPLETE"))).all()
    front = pd.read_csv(tmp_path / "out" / "pareto.csv")
    assert len(front) >= 1 and front["feasible"].all()
    # a trial equals the same configuration run alone
    row = df.iloc[0]
    cfg = apply_overrides(get_experiment("VTest6"), {"n_patterns": 0,
                                                     "controller.w_cv": row["controller.w_cv"]})
    alone = run_experiment(cfg, tmp_path / "alone", figures=False).metrics
    assert row["rmse_mm"] == alone["rmse_mm"]
    assert row["energy_system_J"] == alone["energy_J"]["system"]


def test_sigterm_stops_cleanly_and_keeps_what_finished(tmp_path):
    """Ctrl-C / SIGTERM: exit 130, the finished runs in the table, study.json says so."""
    _write(tmp_path / "s.toml", """
        experiment = "PTest5"
        [set]
        n_patterns = 4
        [grid]
        "plant.mass_scale" = [0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15]
    """)
    out = tmp_path / "out"
    p = subprocess.Popen([str(BIN / "pneumpc"), "study", "run", str(tmp_path / "s.toml"), "--out",
                          str(out), "--workers", "1", "--quiet"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and p.poll() is None:
        if (out / "runs").exists() and len(list((out / "runs").glob("*/metrics.json"))) >= 2:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    os.killpg(p.pid, signal.SIGKILL) if p.poll() is None else None
    assert p.returncode == 130, err
    assert "interrupted" in err
    study = json.loads((out / "study.json").read_text())
    df = pd.read_parquet(out / "results.parquet")
    done = int((df["status"] == "complete").sum())
    assert study["status"] == "interrupted" and study["new_runs"] == done >= 2
    assert study["missing"] == 8 - done > 0
