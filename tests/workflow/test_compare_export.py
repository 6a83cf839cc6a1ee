"""``pneumpc compare`` and ``pneumpc export`` on short real runs (SPEC 17.3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from pneumpc.cli import cli


def _run(out, *sets):
    args = ["run", "PTest5", "--out", str(out), "--quiet", "--set", "n_patterns=0"]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    return _run(d / "a"), _run(d / "b", "controller.Nm=2")


def test_compare_writes_html_figures_and_a_row_per_run(runs, tmp_path):
    a, b = runs
    res = CliRunner().invoke(cli, ["compare", str(a), str(b), "--out", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    c = tmp_path / "c"
    table = pd.read_csv(c / "metrics.csv")
    assert list(table["run"]) == ["a", "b"]
    for row, d in zip(table.itertuples(), (a, b)):
        m = json.loads((d / "metrics.json").read_text())
        assert row.rmse_mm == m["rmse_mm"] and row.energy_system_J == m["energy_J"]["system"]
        assert row.mode_switches == m["mode_switches"]
    assert table["rmse_mm"].nunique() == 2          # two different runs, not one twice
    for png in ("overlay.png", "energy.png"):
        assert (c / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (c / "compare.html").read_text()
    assert page.count("data:image/png;base64,") == 2   # self-contained
    assert "controller.Nm" in page                    # the key in which the runs differ
    assert "src=\"http" not in page and "<script" not in page


def test_compare_rejects_a_folder_that_is_not_a_finished_run(runs, tmp_path):
    a, _ = runs
    empty = tmp_path / "empty"
    empty.mkdir()
    res = CliRunner().invoke(cli, ["compare", str(a), str(empty), "--out", str(tmp_path / "c")])
    assert res.exit_code != 0 and "holds no run" in str(res.exception)
    assert not (tmp_path / "c").exists()              # nothing written before every folder is checked
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "status.json").write_text(json.dumps({"status": "incomplete", "reason": "killed"}))
    res = CliRunner().invoke(cli, ["compare", str(a), str(bad), "--out", str(tmp_path / "c")])
    assert "did not finish" in str(res.exception) and "incomplete" in str(res.exception)


def test_export_mat_loads_with_scipy_and_matches_the_run(runs, tmp_path):
    from scipy.io import loadmat

    a, _ = runs
    out = tmp_path / "a.mat"
    res = CliRunner().invoke(cli, ["export", str(a), "--format", "mat", "--out", str(out)])
    assert res.exit_code == 0, res.output
    mat = loadmat(out, squeeze_me=True, struct_as_record=False)
    df = pd.read_parquet(a / "timeseries.parquet")
    m = json.loads((a / "metrics.json").read_text())
    text = [c for c in df.columns if not pd.api.types.is_numeric_dtype(df[c])]
    assert text == ["fallback"]
    for col in df.columns:
        if col in text:
            assert [str(v) if isinstance(v, str) else "" for v in np.atleast_1d(mat[col])] == \
                list(df[col].fillna(""))
        else:
            np.testing.assert_array_equal(np.atleast_1d(mat[col]), np.asarray(df[col], dtype=float))
    assert len(mat["t_s"]) == len(df) > 100
    s = mat["metrics"]
    assert s.rmse_mm == m["rmse_mm"] and s.energy_J.system == m["energy_J"]["system"]
    assert s.experiment == "PTest5" and s.mode_switches == m["mode_switches"]
    np.testing.assert_array_equal(np.atleast_1d(s.sse_mm), [np.nan if v is None else v for v in m["sse_mm"]])
    assert "controller" in mat["config"] and "[params" in mat["config"]


def test_export_csv_and_its_errors(runs, tmp_path):
    a, _ = runs
    out = tmp_path / "a.csv"
    res = CliRunner().invoke(cli, ["export", str(a), "--format", "csv", "--out", str(out)])
    assert res.exit_code == 0, res.output
    back, df = pd.read_csv(out), pd.read_parquet(a / "timeseries.parquet")
    assert list(back.columns) == list(df.columns) and len(back) == len(df)
    for col in df.columns:
        if pd.api.types.is_numeric_dtype(df[col]):
            np.testing.assert_allclose(back[col].astype(float), df[col].astype(float), rtol=1e-15)
    kv = dict(pd.read_csv(tmp_path / "a.metrics.csv").itertuples(index=False))
    assert math.isclose(float(kv["energy_J.system"]),
                        json.loads((a / "metrics.json").read_text())["energy_J"]["system"])
    res = CliRunner().invoke(cli, ["export", str(a), "--format", "mat", "--out", str(tmp_path / "x.csv")])
    assert res.exit_code != 0 and ".mat" in str(res.exception)
    res = CliRunner().invoke(cli, ["export", str(tmp_path), "--format", "csv", "--out", str(out)])
    assert "holds no run" in str(res.exception)
