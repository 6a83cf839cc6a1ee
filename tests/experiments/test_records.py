"""Run records that survive failures, with a fake closed loop (no plant needed)."""

import json
import os

import pandas as pd
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.runs.records import (
    RunRecorder,
    assemble_parts,
    check_writable,
    prepare_run_dir,
    read_status,
)
from pneumpc.experiments.registry import get_experiment
from pneumpc.report.build import build_report
from pneumpc.runs.runner import run_experiment

from .synthetic import fake_simulate


def test_recorder_writes_parts_as_it_goes(tmp_path):
    rec = RunRecorder(tmp_path, experiment="X", chunk_rows=10)
    rec.start("# cfg\n")
    assert read_status(tmp_path)["status"] == "running"
    for k in range(25):
        rec.on_sample({"t_s": k * 0.01, "mode": 1, "fallback": ""})
    # two complete parts on disk while running, the rest buffered
    assert len(assemble_parts(tmp_path)) == 20
    assert read_status(tmp_path)["samples"] == 20
    df = rec.close("complete")
    assert len(df) == 25 and len(pd.read_parquet(tmp_path / "timeseries.parquet")) == 25
    assert read_status(tmp_path)["status"] == "complete"


def test_running_status_of_a_dead_process_reads_incomplete(tmp_path):
    rec = RunRecorder(tmp_path, experiment="X")
    rec.start("")
    st = json.loads((tmp_path / "status.json").read_text())
    st["pid"] = 2**22 + 12345  # no such process
    (tmp_path / "status.json").write_text(json.dumps(st))
    assert read_status(tmp_path)["status"] == "incomplete"


def test_unwritable_folder_is_reported(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    with pytest.raises(PneumpcInputError, match="cannot write to output folder"):
        check_writable(f / "sub")


def test_finished_run_is_not_overwritten_without_force(tmp_path):
    cfg = get_experiment("PTest5")
    out = run_experiment(cfg, tmp_path / "r", simulate=fake_simulate)
    assert out.status == "complete"
    before = (tmp_path / "r" / "metrics.json").stat().st_mtime_ns  # taken before the refused re-run
    with pytest.raises(PneumpcInputError, match="already holds a run of PTest5.*--force"):
        run_experiment(cfg, tmp_path / "r", simulate=fake_simulate)
    assert (tmp_path / "r" / "metrics.json").stat().st_mtime_ns == before
    run_experiment(cfg, tmp_path / "r", simulate=fake_simulate, force=True)
    # --force removes the old run's files but leaves unrelated files alone
    (tmp_path / "r" / "notes.txt").write_text("mine")
    prepare_run_dir(tmp_path / "r", force=True)
    assert (tmp_path / "r" / "notes.txt").exists() and not (tmp_path / "r" / "metrics.json").exists()


def test_interrupted_run_is_kept_and_marked_incomplete(tmp_path):
    cfg = get_experiment("VTest6")

    def interrupted(cfg, *, on_sample=None, on_precharge=None):
        return fake_simulate(cfg, on_sample=on_sample, on_precharge=on_precharge, stop_at=321)

    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, tmp_path / "r", simulate=interrupted, chunk_rows=100)
    st = read_status(tmp_path / "r")
    assert st["status"] == "incomplete" and st["reason"] == "interrupted" and st["samples"] == 321
    df = pd.read_parquet(tmp_path / "r" / "timeseries.parquet")
    assert len(df) == 321 and df.t_s.iloc[-1] == pytest.approx(3.20)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["complete"] is False and m["status"] == "incomplete"
    assert len(m["sse_mm"]) == 2  # dwells whose window ended before 3.2 s
    # the tank pre-charge (6.4 s, 410 J in the fake) is recorded as soon as it ends and is in the
    # partial metrics: VTest6 counts it in the totals and every cumulative energy includes it
    assert st["init_time_s"] == pytest.approx(6.4) and st["init_energy_J"] == pytest.approx(410.0)
    assert m["init_time_s"] == pytest.approx(6.4) and m["init_energy_J"] == pytest.approx(410.0)
    assert m["energy_J"]["pump"] == pytest.approx(m["energy_tracking_J"]["pump"] + 410.0)
    assert m["energy_J"]["system"] == pytest.approx(df.e_system_J.iloc[-1] + 410.0)
    assert m["energy_by_cycle_J"] == []  # no working cycle ended before 3.2 s
    assert not (tmp_path / "r" / "timeseries.parts").exists()
    # the report lists it as incomplete
    build_report(tmp_path, ["r"])
    assert "status incomplete" in (tmp_path / "report.md").read_text()
    # and a re-run does not silently replace it
    with pytest.raises(PneumpcInputError, match="status: incomplete"):
        run_experiment(cfg, tmp_path / "r", simulate=fake_simulate)


def test_failure_is_recorded_as_failed(tmp_path):
    def broken(cfg, *, on_sample=None):
        on_sample({"t_s": 0.0, "mode": 1})
        raise RuntimeError("solver exploded")

    with pytest.raises(RuntimeError):
        run_experiment(get_experiment("PTest1"), tmp_path, simulate=broken)
    st = read_status(tmp_path)
    assert st["status"] == "failed" and "solver exploded" in st["reason"]
    assert os.path.exists(tmp_path / "timeseries.parquet")


def test_failed_run_metrics_say_failed(tmp_path):
    def broken(cfg, *, on_sample=None):
        for k in range(5):
            on_sample({"t_s": k * 0.01, "yd_m": 0.0, "y_m": 0.0, "mode": 1, "e_pump_J": 0.0,
                       "e_valve_J": 0.0, "e_system_J": 0.0})
        raise RuntimeError("solver exploded")

    with pytest.raises(RuntimeError):
        run_experiment(get_experiment("PTest1"), tmp_path, simulate=broken)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert read_status(tmp_path)["status"] == "failed"
    assert m["status"] == "failed" and m["complete"] is False


def test_report_from_fake_runs(tmp_path):
    for n in ("PTest5", "VTest6", "DPC-long", "VC-long"):
        run_experiment(get_experiment(n), tmp_path / n, simulate=fake_simulate)
    paths = build_report(tmp_path, ["PTest5", "VTest6", "DPC-long", "VC-long", "PTest1"])
    md = paths["md"].read_text()
    html = paths["html"].read_text()
    assert "PTest1: no result" in md
    assert "Energy saving of DPC over VC" in md and "| 29 |" in md
    for n in (1, 11, 13, 24, 26):
        assert f"| {n} |" in md
    assert "data:image/png;base64," in html and "<img src='PTest5" not in html
    for t in ("sse_DPC", "os_VC", "position_DPC", "energy_VC", "energy_saving", "comparison",
              "solve_time", "parameters", "cumulative_energy", "replenishments_VC-long"):
        assert (tmp_path / "tables" / f"{t}.csv").exists(), t
    assert (tmp_path / "figures" / "cumulative_energy.png").exists()
    assert "params.geometry.M" in md and "calibrated" in md


def test_reproduce_resumes_after_an_interruption(tmp_path):
    from pneumpc.studies.reproduce import reproduce

    calls = []

    def flaky(cfg, *, on_sample=None):
        calls.append(cfg.name)
        if cfg.name == "PTest5" and calls.count("PTest5") == 1:
            return fake_simulate(cfg, on_sample=on_sample, stop_at=100)
        return fake_simulate(cfg, on_sample=on_sample)

    names = ["PTest5", "VTest6"]
    with pytest.raises(KeyboardInterrupt):
        reproduce(tmp_path, names=names, jobs=1, progress=False, simulate=flaky)
    # the longest (VTest6, Np = 9) runs first and finishes; PTest5 is interrupted
    assert read_status(tmp_path / "VTest6")["status"] == "complete"
    assert read_status(tmp_path / "PTest5")["status"] == "incomplete"
    assert (tmp_path / "report.md").exists()  # written with what there was
    s = reproduce(tmp_path, names=names, jobs=1, progress=False, simulate=flaky)
    assert s.reused == ["VTest6"] and s.ran == ["PTest5"] and not s.failed
    assert read_status(tmp_path / "PTest5")["status"] == "complete"
    # a finished run of another configuration is not overwritten without force
    for f in ("status.json", "metrics.json"):      # both records of the run say so
        (tmp_path / "PTest5" / f).write_text(
            (tmp_path / "PTest5" / f).read_text().replace('"fingerprint": "', '"fingerprint": "x'))
    with pytest.raises(PneumpcInputError, match="PTest5 \\(complete, other configuration\\)"):
        reproduce(tmp_path, names=names, jobs=1, progress=False, simulate=flaky)


def test_real_vc_run_interrupted_keeps_its_precharge(tmp_path):
    # the real closed loop (build.py hooks the supervisor's pre-charge): interrupted after 60
    # tracking samples, the partial metrics still carry the ~6.4 s / ~410 J pre-charge
    from pneumpc.experiments.config import apply_overrides

    cfg = apply_overrides(get_experiment("VTest6"), {"n_patterns": 0})

    def stop(row):
        if row["t_s"] >= 0.6 - 1e-9:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, tmp_path / "r", on_sample=stop, figures=False)
    st = read_status(tmp_path / "r")
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert st["status"] == m["status"] == "incomplete"
    assert 5.0 < st["init_time_s"] < 8.0 and 300.0 < st["init_energy_J"] < 500.0
    assert m["init_energy_J"] == pytest.approx(st["init_energy_J"])
    assert m["energy_J"]["system"] == pytest.approx(m["energy_tracking_J"]["system"] + st["init_energy_J"])


def test_force_removes_only_the_runs_own_files(tmp_path):
    cfg = get_experiment("PTest5")
    d = tmp_path / "r"
    run_experiment(cfg, d, simulate=fake_simulate)
    assert (d / "PTest5.png").exists()
    (d / "my_sketch.png").write_bytes(b"not a run figure")
    prepare_run_dir(d, force=True)
    assert not (d / "PTest5.png").exists() and not (d / "metrics.json").exists()
    assert (d / "my_sketch.png").read_bytes() == b"not a run figure"


def test_a_run_being_written_by_a_live_process_is_never_touched(tmp_path):
    import subprocess
    import sys

    from pneumpc.studies.reproduce import reproduce

    d = tmp_path / "PTest5"
    rec = RunRecorder(d, experiment="PTest5")
    rec.start("")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        st = json.loads((d / "status.json").read_text())
        st["pid"] = child.pid  # another live process on this host is writing it
        (d / "status.json").write_text(json.dumps(st))
        for force in (False, True):
            with pytest.raises(PneumpcInputError, match=f"process {child.pid} is still writing"):
                reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, force=force,
                          simulate=fake_simulate)
            with pytest.raises(PneumpcInputError, match=f"process {child.pid} is still writing"):
                prepare_run_dir(d, force=force)
        assert (d / "status.json").exists() and (d / "config.toml").exists()
    finally:
        child.kill()
        child.wait()


def test_reproduce_moves_a_failed_record_aside(tmp_path):
    from pneumpc.studies.reproduce import reproduce

    def broken(cfg, *, on_sample=None):
        on_sample({"t_s": 0.0, "mode": 1})
        raise RuntimeError("solver exploded")

    s = reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, simulate=broken)
    assert "PTest5" in s.failed and read_status(tmp_path / "PTest5")["status"] == "failed"
    s = reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, simulate=fake_simulate)
    assert s.ran == ["PTest5"] and read_status(tmp_path / "PTest5")["status"] == "complete"
    aside = sorted(tmp_path.glob("PTest5.failed-*"))
    assert len(aside) == 1  # the failed record is kept as evidence, not deleted
    st = read_status(aside[0])
    assert st["status"] == "failed" and "solver exploded" in st["reason"]


def test_reproduce_does_not_reuse_a_run_of_older_code(tmp_path, monkeypatch):
    import pneumpc._version
    from pneumpc.studies.reproduce import reproduce

    real = pneumpc._version.__version__
    monkeypatch.setattr(pneumpc._version, "__version__", "0.0.0-older")
    reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, simulate=fake_simulate)
    f = tmp_path / "PTest5" / "status.json"
    f.write_text(f.read_text().replace(f'"pneumpc_version": "{real}"', '"pneumpc_version": "0.0.0-older"'))
    monkeypatch.setattr(pneumpc._version, "__version__", real)
    with pytest.raises(PneumpcInputError, match="PTest5 \\(complete, made by pneumpc 0.0.0-older\\)"):
        reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, simulate=fake_simulate)
    s = reproduce(tmp_path, names=["PTest5"], jobs=1, progress=False, force=True, simulate=fake_simulate)
    assert s.ran == ["PTest5"] and not s.reused


def test_report_prints_a_dash_for_the_overshoot_of_a_stalled_run(tmp_path):
    from .synthetic import FakeResult, series

    def stalled(cfg, *, on_sample=None):
        df = series(lambda t: 0.0 * t, n_patterns=cfg.n_patterns)
        for row in df.to_dict("records"):
            on_sample(row)
        return FakeResult(df, cfg.circuit)

    run_experiment(get_experiment("PTest5"), tmp_path / "PTest5", simulate=stalled)
    m = json.loads((tmp_path / "PTest5" / "metrics.json").read_text())
    assert m["os_mm"] == [None] * 5 and m["mos_mm"] is None
    md = build_report(tmp_path, ["PTest5"])["md"].read_text()
    os_rows = [ln for ln in md.splitlines() if ln.startswith("| PTest5 |")]
    assert "| PTest5 | — | — | — | — | — | — |" in os_rows  # OS_1..5 and MOS: no value, not 0.000
    assert "| PTest5 | 66.109 | 56.964 | — | — | — | — | 0 | 0.000 |" in os_rows  # MSSE, MOS, start, settling


def test_one_envelope_writer_and_reader(tmp_path):
    """write_run adds the one envelope; read_run/finished_run are the one reuse check."""
    from pneumpc.experiments.fingerprint import config_fingerprint
    from pneumpc.runs.records import finished_run, read_run, write_run
    from pneumpc.experiments.registry import get_experiment

    cfg = get_experiment("PTest5")
    fp = config_fingerprint(cfg)
    m = write_run(tmp_path, cfg, {"rmse_mm": float("nan"), "x": 1}, status="complete",
                  wall_time_s=2.5)
    disk = read_run(tmp_path)
    assert disk == {**m, "rmse_mm": None}                 # strict JSON: NaN written as null
    assert (disk["experiment"], disk["circuit"], disk["complete"], disk["status"]) == \
        ("PTest5", "DPC", True, "complete")
    assert disk["fingerprint"] == fp and disk["wall_time_s"] == 2.5 and "reason" not in disk
    assert disk["config"]["experiment"] == "PTest5" and disk["pneumpc_version"]
    assert finished_run(tmp_path, fp) == disk
    assert read_run(tmp_path, "other") is None and finished_run(tmp_path, "other") is None
    write_run(tmp_path, cfg, {}, status="failed", reason="boom")
    assert read_run(tmp_path, fp)["complete"] is False and read_run(tmp_path)["reason"] == "boom"
    assert finished_run(tmp_path, fp) is None             # a failed run is never reused
    (tmp_path / "metrics.json").write_text("{not json")
    assert read_run(tmp_path) is None and read_run(tmp_path / "missing") is None
