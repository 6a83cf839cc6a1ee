"""``pneumpc dashboard`` and ``rig run --live`` options: bad input is exit 2 with the fix named."""

from __future__ import annotations

import socket

import pytest

from pneumpc.cli import main


def run(argv, capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(argv)
    return e.value.code, capsys.readouterr().err


def test_missing_folder_is_exit_2(tmp_path, capsys):
    code, err = run(["dashboard", str(tmp_path / "nope")], capsys)
    assert code == 2 and "is not a folder" in err and "nope" in err


def test_port_in_use_is_exit_2(tmp_path, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    port = s.getsockname()[1]
    try:
        code, err = run(["dashboard", str(tmp_path), "--port", str(port)], capsys)
    finally:
        s.close()
    assert code == 2 and f"127.0.0.1:{port}" in err and "--port" in err


def test_allow_stop_needs_live(tmp_path, capsys):
    code, err = run(["rig", "run", "PTest5", "--io", "sim", "--out", str(tmp_path / "r"), "--allow-stop"], capsys)
    assert code == 2 and "--allow-stop needs --live" in err
    assert not (tmp_path / "r").exists()          # refused before anything was written
