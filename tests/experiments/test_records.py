"""Run records that survive failures, with a fake closed loop (no plant needed)."""

import json
import os

import pandas as pd
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.records import (
    RunRecorder,
    assemble_parts,
    check_writable,
    prepare_run_dir,
    read_status,
)
from pneumpc.experiments.registry import get_experiment
from pneumpc.experiments.report import build_report
from pneumpc.experiments.runner import run_experiment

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
    with pytest.raises(PneumpcInputError, match="already holds a run of PTest5.*--force"):
        run_experiment(cfg, tmp_path / "r", simulate=fake_simulate)
    before = (tmp_path / "r" / "metrics.json").stat().st_mtime_ns
    assert (tmp_path / "r" / "metrics.json").stat().st_mtime_ns == before
    run_experiment(cfg, tmp_path / "r", simulate=fake_simulate, force=True)
    # --force removes the old run's files but leaves unrelated files alone
    (tmp_path / "r" / "notes.txt").write_text("mine")
    prepare_run_dir(tmp_path / "r", force=True)
    assert (tmp_path / "r" / "notes.txt").exists() and not (tmp_path / "r" / "metrics.json").exists()


def test_interrupted_run_is_kept_and_marked_incomplete(tmp_path):
    cfg = get_experiment("VTest6")

    def interrupted(cfg, *, on_sample=None):
        return fake_simulate(cfg, on_sample=on_sample, stop_at=321)

    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, tmp_path / "r", simulate=interrupted, chunk_rows=100)
    st = read_status(tmp_path / "r")
    assert st["status"] == "incomplete" and st["reason"] == "interrupted" and st["samples"] == 321
    df = pd.read_parquet(tmp_path / "r" / "timeseries.parquet")
    assert len(df) == 321 and df.t_s.iloc[-1] == pytest.approx(3.20)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["complete"] is False and m["status"] == "incomplete"
    assert len(m["sse_mm"]) == 2  # dwells whose window ended before 3.2 s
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
    from pneumpc.experiments.reproduce import reproduce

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
    (tmp_path / "PTest5" / "status.json").write_text(
        (tmp_path / "PTest5" / "status.json").read_text().replace('"fingerprint": "', '"fingerprint": "x'))
    with pytest.raises(PneumpcInputError, match="PTest5 \\(complete, other configuration\\)"):
        reproduce(tmp_path, names=names, jobs=1, progress=False, simulate=flaky)
