"""The README's commands as scripts/readme_commands.py sees them (issue 18; D-P13).

The script itself runs every command in CI (.ci/run, after the suite: several of them take
minutes); these quick checks keep its parsing and its exclusion list honest, and catch the two
mistakes found by running the README as written: a `run` without `--out` (exit 2) and two
commands writing the same run folder (the second refuses to overwrite a finished run).
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import sys
from pathlib import Path

import click
import pytest

from pneumpc.cli import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rc():
    spec = importlib.util.spec_from_file_location("readme_commands", ROOT / "scripts" / "readme_commands.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["readme_commands"] = mod      # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("readme_commands", None)


@pytest.fixture(scope="module")
def cmds(rc):
    return rc.readme_commands(ROOT / "README.md")


def test_every_code_block_command_is_found(cmds):
    shell = [c.text for c in cmds if c.kind == "shell"]
    assert shell[:2] == ["make reproduce", "make test"]
    assert sum(c.kind == "python" for c in cmds) == 1
    # a continued command is joined into one line
    twin = [t for t in shell if t.startswith("pneumpc identify twin")]
    assert len(twin) == 1 and "--fit params.geometry.M" in twin[0] and "\\" not in twin[0]
    readme = (ROOT / "README.md").read_text()
    assert len(shell) == readme.count("\n$ ") + len(re.findall(r"^make \w", readme, re.M))


def test_exclusions_and_slow_commands_name_real_readme_commands(rc, cmds):
    texts = [c.text for c in cmds]
    for rx, reason in rc.EXCLUDED:
        assert any(re.search(rx, t) for t in texts), f"stale exclusion {rx!r}"
        assert reason
    for rx in rc.SLOW:
        assert any(re.search(rx, t) for t in texts), f"stale slow pattern {rx!r}"
    for rx, _, _ in rc.SERVERS:
        assert any(re.search(rx, t) for t in texts), f"stale server pattern {rx!r}"
    excluded = [t for t in texts if rc._classify(rc.Command(t, 0), False)[0] == "excluded"]
    assert len(excluded) == len(rc.EXCLUDED)     # each exclusion removes exactly one command


def _pneumpc_argv(cmds):
    for c in cmds:
        if c.kind == "shell" and c.text.startswith("pneumpc "):
            yield c.text, shlex.split(c.text.split(">")[0])[1:]


def test_every_pneumpc_command_parses_with_the_cli(cmds):
    for text, argv in _pneumpc_argv(cmds):
        cmd, args = cli, list(argv)
        while isinstance(cmd, click.Group):
            sub = cmd.get_command(click.Context(cmd), args[0]) if args else None
            assert sub is not None, f"no such command: {text}"
            cmd, args = sub, args[1:]
        # option names and arities only (files named by the command need not exist here)
        ctx = click.Context(cmd)
        opts, rest, _ = cmd.make_parser(ctx).parse_args(args=args)
        assert opts or rest or not args, text
        for p in cmd.params:      # a value outside a Choice fails as the CLI would (exit 2)
            if isinstance(p.type, click.Choice) and opts.get(p.name) is not None:
                for v in (opts[p.name] if isinstance(opts[p.name], list) else [opts[p.name]]):
                    p.type.convert(v, p, ctx)


def test_runs_name_their_folder_and_no_two_commands_share_one(cmds):
    outs = []
    for text, argv in _pneumpc_argv(cmds):
        if argv[0] in ("run", "reproduce") or argv[:2] == ["rig", "run"]:
            assert "--out" in argv or "--print-config" in argv, f"no --out: {text}"
        if "--out" in argv:
            outs.append(argv[argv.index("--out") + 1])
    dup = {o for o in outs if outs.count(o) > 1}
    assert not dup, f"README commands writing the same folder: {dup}"


def test_comments_are_stripped_outside_quotes(rc):
    assert rc._strip_comment("pneumpc params   # every parameter") == "pneumpc params"
    assert rc._strip_comment("pneumpc openloop --schedule \"M2:0.3 # x\" --out a") == \
        "pneumpc openloop --schedule \"M2:0.3 # x\" --out a"
    assert rc._strip_comment("echo a#b") == "echo a#b"
