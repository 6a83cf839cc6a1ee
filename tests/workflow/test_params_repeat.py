"""Repeated ``--params`` (merged left to right, each file listed) and one key prefix for
``openloop`` (SPEC 17.3; D-WF2, D-WF3)."""

from __future__ import annotations

import json
import tomllib

from click.testing import CliRunner

from pneumpc.cli import cli, main


def _files(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text("[geometry]\nM = 2.0\n[valves.CV1]\nb = 0.48\n")
    b = tmp_path / "b.toml"
    b.write_text("[geometry]\nM = 3.0\n")
    return a, b


def test_repeated_params_merge_left_to_right_and_are_listed(tmp_path):
    a, b = _files(tmp_path)
    res = CliRunner().invoke(cli, ["run", "VTest6", "--params", str(a), "--params", str(b),
                                   "--print-config"])
    assert res.exit_code == 0, res.output
    cfg = tomllib.loads(res.output)
    assert cfg["params"]["geometry"]["M"] == 3.0           # the later file wins
    assert cfg["params"]["valves"]["CV1"]["b"] == 0.48     # the earlier file's other keys stay
    assert cfg["overrides"][:2] == [f"--params={a}", f"--params={b}"]   # each file, in order
    # the other order: the first file's M wins
    res = CliRunner().invoke(cli, ["run", "VTest6", "--params", str(b), "--params", str(a),
                                   "--print-config"])
    assert tomllib.loads(res.output)["params"]["geometry"]["M"] == 2.0


def test_reproduce_configs_merge_several_files(tmp_path):
    from pneumpc.studies.reproduce import reproduce_configs

    a, b = _files(tmp_path)
    cfgs = reproduce_configs(True, ["PTest5"], None, [a, b])
    assert cfgs[0].params.geometry.M == 3.0 and cfgs[0].params.valves.CV1.b == 0.48


def _openloop(tmp_path, key, capsys):
    out = tmp_path / key.replace(".", "_")
    code = main_code(["openloop", "--circuit", "DPC", "--schedule", "M2:0.1,M1:0.05", "--out", str(out),
                      "--set", f"{key}=2.0", "--no-plot"])
    cap = capsys.readouterr()
    return code, json.loads(cap.out)["energy_J"], cap.err


def main_code(argv):
    try:
        main(argv)
    except SystemExit as exc:
        return exc.code
    return 0


def test_openloop_takes_the_params_prefix_and_notes_the_old_form(tmp_path, capsys):
    code, new, err_new = _openloop(tmp_path, "params.geometry.M", capsys)
    assert code == 0 and "deprecated" not in err_new
    code, old, err_old = _openloop(tmp_path, "geometry.M", capsys)
    assert code == 0 and new == old
    assert "deprecated" in err_old and "params.geometry.M" in err_old
    # and the mass did change the run (not silently ignored)
    out = tmp_path / "default"
    assert main_code(["openloop", "--circuit", "DPC", "--schedule", "M2:0.1,M1:0.05", "--out", str(out),
                      "--no-plot"]) == 0
    assert json.loads(capsys.readouterr().out)["energy_J"] != new
