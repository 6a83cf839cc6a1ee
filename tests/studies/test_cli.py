"""``pneumpc study`` bad input: a clear message and exit status 2, before anything runs."""

from __future__ import annotations

import pytest

from _cli import run_cli

GOOD = 'experiment = "PTest5"\n[set]\nn_patterns = 0\n[grid]\n"controller.w_p" = [0.0]\n'


_run = run_cli  # pneumpc ARGV in-process -> exit code


@pytest.mark.parametrize("text, extra, words", [
    ('experiment = "PTest5"\n[grid]\n"controller.Nmm" = [2]\n', [], ["controller.Nmm"]),
    ('experiment = "PTest5"\n[grid]\n"controller.w_p" = []\n', [], ["non-empty"]),
    ('experiment = "PTest5"\n[sample]\nn = 2\n"controller.w_p" = [1e-3, 0]\n', [], ["low > high"]),
    ('experiment = "PTest5"\n[sample]\nn = 2\n"controller.w_p" = ["x", 1]\n', [], ["finite numbers"]),
    ("not toml [", [], ["not valid TOML"]),
    (GOOD, ["--workers", "0"], ["--workers"]),
    (GOOD, ["--workers", "1", "--scheduler", "tcp://127.0.0.1:1"], ["not both"]),
    (GOOD, ["--scheduler", "127.0.0.1:8786"], ["not an address", "tcp://"]),
])
def test_study_run_bad_input_is_exit_2(tmp_path, capsys, text, extra, words):
    f = tmp_path / "s.toml"
    f.write_text(text)
    code = _run(["study", "run", str(f), "--out", str(tmp_path / "out"), "--quiet", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    for w in words:
        assert w in err


def test_missing_file_and_bad_objective_are_exit_2(tmp_path, capsys):
    assert _run(["study", "run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    f = tmp_path / "t.toml"
    f.write_text('experiment = "VTest6"\nobjectives = ["energy"]\n[search]\n"controller.w_i" = [0.2, 2.0]\n')
    assert _run(["study", "tune", str(f), "--out", str(tmp_path / "t"), "--trials", "2"]) == 2
    assert "'energy' is not a metric" in capsys.readouterr().err


def test_folder_that_is_not_a_study_is_refused(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(GOOD)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert _run(["study", "run", str(f), "--out", str(out), "--quiet"]) == 2
    assert "not empty and holds no study" in capsys.readouterr().err
