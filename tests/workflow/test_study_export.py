"""``pneumpc study export``: a study's or tune's row, run again with ``pneumpc run --config``,
reproduces that row's metrics exactly (SPEC 17.3; D-WF4)."""

from __future__ import annotations

import json
import tomllib

import pandas as pd
import pytest
from click.testing import CliRunner

from pneumpc.cli import cli

#: the metrics compared exactly (floats as written to metrics.json)
SAME = ("rmse_mm", "mae_mm", "msse_mm", "mos_mm", "sse_mm", "os_mm", "energy_J", "mode_switches",
        "settling_time_s", "fingerprint")


def _invoke(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, (res.output, res.exception)
    return res


def _rerun(exported, out):
    _invoke("run", "--config", exported, "--out", out, "--quiet")   # no NAME: the file names it
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def tune_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    f = d / "t.toml"
    f.write_text('experiment = "PTest5"\nobjectives = ["rmse_mm", "energy_system_J"]\nseed = 3\n'
                 '[set]\nn_patterns = 0\n"controller.Nm" = 2\n'
                 '[search]\n"controller.w_p" = [0.0, 5e-4]\n"controller.w_bi" = [0.2, 0.8]\n')
    _invoke("study", "tune", f, "--out", d / "out", "--trials", 2, "--workers", 1, "--quiet")
    return d / "out"


def test_tune_best_row_exported_and_rerun_gives_its_metrics(tune_dir, tmp_path):
    table = pd.read_parquet(tune_dir / "trials.parquet")
    assert len(table) == 2 and table["controller.w_bi"].nunique() == 2
    exported = tmp_path / "best.toml"
    _invoke("study", "export", tune_dir, "--best", "rmse_mm", "--out", exported)
    ok = table[(table["status"] == "complete") & table["feasible"]]
    best = ok.sort_values("rmse_mm").iloc[0]
    cfg = tomllib.loads(exported.read_text())
    assert cfg["experiment"] == "PTest5" and cfg["n_patterns"] == 0
    assert cfg["controller"]["w_bi"] == best["controller.w_bi"]
    m = _rerun(exported, tmp_path / "again")
    recorded = json.loads((tune_dir / best["run_dir"] / "metrics.json").read_text())
    for k in SAME:
        assert m[k] == recorded[k], k
    assert m["rmse_mm"] == best["rmse_mm"]


def test_a_row_recorded_by_other_source_is_refused_naming_the_record(tune_dir, tmp_path):
    """The fingerprint check says which record disagrees (the table or the run's metrics.json)
    and both values, so the two printed fingerprints are never the same string."""
    import shutil

    from pneumpc.errors import PneumpcInputError
    from pneumpc.studies.export import export_row

    d = tmp_path / "tune"
    shutil.copytree(tune_dir, d)
    table = pd.read_parquet(d / "trials.parquet")
    run = d / table.iloc[0]["run_dir"] / "metrics.json"
    m = json.loads(run.read_text())
    true_fp = m["fingerprint"]
    m["fingerprint"] = "0123456789abcdef"
    run.write_text(json.dumps(m))
    with pytest.raises(PneumpcInputError) as e:
        export_row(d, tmp_path / "x.toml", trial=int(table.iloc[0]["trial"]))
    msg = str(e.value)
    assert f"fingerprint {true_fp}, not the 0123456789abcdef recorded in" in msg and "metrics.json" in msg
    m["fingerprint"] = true_fp
    run.write_text(json.dumps(m))
    table.loc[0, "fingerprint"] = "fedcba9876543210"
    table.to_parquet(d / "trials.parquet")
    with pytest.raises(PneumpcInputError, match="not the fedcba9876543210 recorded in the tune's table"):
        export_row(d, tmp_path / "x.toml", trial=int(table.iloc[0]["trial"]))
    assert not (tmp_path / "x.toml").exists()


def test_study_trial_exported_and_rerun_gives_its_metrics(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('experiment = "VTest6"\n[set]\nn_patterns = 0\n"controller.Nm" = 2\n'
                 '[grid]\n"controller.w_cv" = [0.0, 2e-3]\n')
    out = tmp_path / "study"
    _invoke("study", "run", f, "--out", out, "--workers", 1, "--quiet")
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 2 and table["energy_system_J"].nunique() == 2
    exported = tmp_path / "row1.toml"
    _invoke("study", "export", out, "--trial", 1, "--out", exported)
    assert tomllib.loads(exported.read_text())["controller"]["w_cv"] == 2e-3
    m = _rerun(exported, tmp_path / "again")
    recorded = json.loads((out / table.iloc[1]["run_dir"] / "metrics.json").read_text())
    for k in SAME:
        assert m[k] == recorded[k], k
    # bad choices: a clear message
    for args, words in ((["--trial", 7], "not in this study"), (["--best", "nope"], "not a metric"),
                        ([], "exactly one of")):
        res = CliRunner().invoke(cli, ["study", "export", str(out), *map(str, args), "--out",
                                       str(tmp_path / "x.toml")])
        assert res.exit_code != 0 and words in str(res.exception), res.exception
    res = CliRunner().invoke(cli, ["study", "export", str(tmp_path), "--trial", "0", "--out",
                                   str(tmp_path / "x.toml")])
    assert "not a study or tune folder" in str(res.exception)
