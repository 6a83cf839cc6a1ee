"""`pneumpc run --params FILE`: identified parameters go straight into a run."""

from __future__ import annotations

import tomllib

from click.testing import CliRunner

from pneumpc.cli import cli


def test_params_file_from_identify_is_used_by_run(tmp_path):
    # the shape `pneumpc identify valve` writes: a SystemParams section, SI units
    fit = tmp_path / "params.toml"
    fit.write_text("[valves.CV1]\nc_choked = 2.5e-09\nc_unchoked = 2.2e-09\nb = 0.48\n")
    res = CliRunner().invoke(cli, ["run", "VTest6", "--params", str(fit), "--print-config"])
    assert res.exit_code == 0, res.output
    cfg = tomllib.loads(res.output)
    cv1 = cfg["params"]["valves"]["CV1"]
    assert (cv1["c_choked"], cv1["c_unchoked"], cv1["b"]) == (2.5e-09, 2.2e-09, 0.48)
    # untouched values keep the published defaults (SPEC 2.4 table)
    assert cfg["params"]["valves"]["CV2"]["c_choked"] == 2.87e-09


def test_params_file_with_a_bad_value_is_a_usage_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[valves.CV1]\nb = 1.5\n")
    res = CliRunner().invoke(cli, ["run", "VTest6", "--params", str(bad), "--print-config"])
    assert res.exit_code != 0
    assert "b = 1.5" in str(res.exception) or "b = 1.5" in res.output
