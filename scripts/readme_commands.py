#!/usr/bin/env python3
"""Run every command of README.md as written, in README order, and print a summary (issue 18, D-P13).

Each shell command of the README's code blocks (``console`` blocks: the lines after ``$ ``, with
``\\`` continuations; plain blocks made only of ``make ...`` lines) and its Python snippet
(``python`` blocks) is run with ``bash -c`` exactly as printed, in one scratch folder that holds
a copy of the repository's tracked files, so a command that reads an earlier command's output
finds it there (README order is the chain). The first ``make`` creates ``.venv`` in that copy
as on a fresh clone; every later command runs with that ``.venv/bin`` first on ``PATH``, as the
README's tour says (". .venv/bin/activate").

Commands that start servers (``rig serve``, ``dashboard``) are started in the background, checked
until they answer (TCP port / HTTP 200), kept for the rest of their code block when a later
command there needs them, then stopped (SIGINT to their process group, SIGKILL after 10 s).

Not run, each with its reason (:data:`EXCLUDED`): ``make test`` (CI's own step, run before this
script by ``.ci/run``), the long studies and calibrations (tens of minutes each; their parts that
fit in CI are run), and the study on a placeholder Dask cluster address. ``--skip-slow`` also
skips :data:`SLOW` (the second full reproduction and the duty-cycle study) when CI time is short;
``--venv .venv`` reuses an existing environment instead of installing one in the copy.

Usage::

    python scripts/readme_commands.py                      # what CI runs (.ci/run, after make test)
    python scripts/readme_commands.py --skip-slow --venv .venv    # quicker, reusing .venv
    python scripts/readme_commands.py --list               # the commands and what would happen

Exit status 0 when every command that ran exited 0 (and every server answered), 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (regex on the command, reason): commands not run
EXCLUDED: list[tuple[str, str]] = [
    (r"^make test$", "the test suite itself: CI's own step (.ci/run runs it before this script)"),
    (r"^make calibrate$", "the twin's calibration: 140 Optuna trials, each the 12 short tests on 3 noise "
                          "seeds (5,040 closed-loop runs); its result ships in the package (D-K0..D-K7)"),
    (r"^make tune-baselines$", "six tuning studies of the baselines (studies/tune-*.toml, docs/baselines.md)"),
    (r"^make studies$", "every built-in study: their wall times in docs/studies.md add up to 17 min, "
                        "plus the figures; `make study-duty-cycle` and `study run studies/payload.toml` "
                        "of the same block are run"),
    (r"--scheduler tcp://host:8786", "placeholder study file (my.toml) and Dask cluster address"),
]
#: commands skipped with --skip-slow: the second full reproduction (the runs of `make reproduce`
#: again, 12 min at load ~11) and the duty-cycle study (15 min at load ~11); 2026-12-17 figures
SLOW: list[str] = [r"^pneumpc reproduce --out repro$", r"^make study-duty-cycle$"]
#: (regex, how to check it is up, keep it for the rest of its block)
SERVERS: list[tuple[str, tuple[str, object], bool]] = [
    (r"^pneumpc rig serve\b", ("tcp", 5020), True),
    (r"^pneumpc dashboard\b", ("http", "http://127.0.0.1:8050/"), False),
]
TIMEOUT_S = 1800
SERVER_READY_S = 120


@dataclass
class Command:
    text: str
    block: int
    kind: str = "shell"          # shell | python
    status: str = "pending"      # ok | FAILED | excluded | skipped | server ok | server FAILED
    seconds: float | None = None
    rc: int | None = None
    reason: str = ""
    log: str = ""
    extra: dict = field(default_factory=dict)


def readme_commands(readme: Path) -> list[Command]:
    """Every command of the README's code blocks, in order (see the module docstring)."""
    cmds: list[Command] = []
    lines = readme.read_text().splitlines()
    i, block = 0, 0
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        lang = m.group(1)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        body = lines[i + 1:j]
        block += 1
        if lang == "python":
            cmds.append(Command("\n".join(body) + "\n", block, kind="python"))
        elif lang == "console":
            k = 0
            while k < len(body):
                if body[k].startswith("$ "):
                    text = body[k][2:]
                    while text.rstrip().endswith("\\") and k + 1 < len(body):
                        k += 1
                        text = text.rstrip()[:-1].rstrip() + " " + body[k].strip()
                    cmds.append(Command(_strip_comment(text), block))
                k += 1
        elif lang == "" and body and all(b.startswith("make ") for b in body if b.strip()):
            cmds.extend(Command(b.strip(), block) for b in body if b.strip())
        i = j + 1
    return cmds


def _strip_comment(text: str) -> str:
    """The command without its trailing ``# comment`` (a ``#`` after whitespace, outside quotes)."""
    quote = None
    for n, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "#" and n > 0 and text[n - 1] in " \t":
            return text[:n].rstrip()
    return text.rstrip()


def _classify(c: Command, skip_slow: bool) -> tuple[str, object]:
    for rx, reason in EXCLUDED:
        if re.search(rx, c.text):
            return "excluded", reason
    if skip_slow and any(re.search(rx, c.text) for rx in SLOW):
        return "skipped", "--skip-slow"
    for rx, check, keep in SERVERS:
        if re.search(rx, c.text):
            return "server", (check, keep)
    return "run", None


def _copy_tree(dst: Path) -> None:
    """The repository's tracked files (git ls-files), as a fresh clone would have them."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


def _env(work: Path) -> dict[str, str]:
    env = dict(os.environ)
    venv = work / ".venv"
    env["VIRTUAL_ENV"] = str(venv)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env.pop("PYTHONHOME", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _ready(check: tuple[str, object]) -> bool:
    kind, target = check
    try:
        if kind == "tcp":
            with socket.create_connection(("127.0.0.1", int(target)), timeout=1):  # type: ignore[arg-type]
                return True
        with urllib.request.urlopen(str(target), timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def _stop(proc: subprocess.Popen) -> None:
    """Stop a server this script started: SIGINT to its own process group, SIGKILL after 10 s."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(10)
    except (OSError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
        proc.wait()


def _load() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def run_all(cmds: list[Command], work: Path, logs: Path, skip_slow: bool) -> None:
    env = _env(work)
    servers: list[tuple[Command, subprocess.Popen, int]] = []

    def stop_servers(block: int | None) -> None:
        for s in list(servers):
            if block is None or s[2] != block:
                _stop(s[1])
                servers.remove(s)

    for c in cmds:
        n = c.extra["n"]
        stop_servers(c.block)  # servers live until the end of their block
        what, info = _classify(c, skip_slow)
        c.log = str(logs / f"{n:02d}.log")
        if what in ("excluded", "skipped"):
            c.status, c.reason = what, str(info)
            continue
        print(f"[{n:02d}] $ {c.text.splitlines()[0] if c.kind == 'shell' else 'python (README snippet)'}",
              flush=True)
        t0 = time.perf_counter()
        with open(c.log, "w") as log:
            if what == "server":
                (check, keep) = info  # type: ignore[misc]
                # SIGINT at its default, so that _stop's SIGINT reaches it even when this
                # script runs as a background job (whose children inherit SIGINT ignored)
                proc = subprocess.Popen(["bash", "-c", c.text], cwd=work, env=env, stdout=log,
                                        stderr=subprocess.STDOUT, start_new_session=True,
                                        preexec_fn=lambda: signal.signal(signal.SIGINT,
                                                                         signal.SIG_DFL))
                up = False
                while time.perf_counter() - t0 < SERVER_READY_S and proc.poll() is None:
                    if _ready(check):
                        up = True
                        break
                    time.sleep(0.5)
                c.seconds = time.perf_counter() - t0
                c.status = "server ok" if up else "server FAILED"
                c.reason = (f"answered {check[0]} {check[1]} after {c.seconds:.1f} s" if up else
                            f"no answer on {check[0]} {check[1]} (exit {proc.poll()})")
                if up and keep:
                    servers.append((c, proc, c.block))
                else:
                    _stop(proc)
                continue
            argv = ["bash", "-c", c.text] if c.kind == "shell" else [str(work / ".venv/bin/python"), "-"]
            try:
                r = subprocess.run(argv, cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT,
                                   input=c.text.encode() if c.kind == "python" else None,
                                   timeout=TIMEOUT_S, start_new_session=True)
                c.rc = r.returncode
            except subprocess.TimeoutExpired:
                c.rc = -1
                c.reason = f"timed out after {TIMEOUT_S} s"
        c.seconds = time.perf_counter() - t0
        c.status = "ok" if c.rc == 0 else "FAILED"
        if c.rc != 0:
            tail = Path(c.log).read_text(errors="replace").strip().splitlines()[-5:]
            c.reason = c.reason or ("exit %s: " % c.rc) + " | ".join(tail)[-400:]
        print(f"     {c.status} in {c.seconds:.1f} s", flush=True)
    stop_servers(None)


def summary(cmds: list[Command], total_s: float, load0: str, load1: str) -> str:
    w = max(len(c.text.splitlines()[0]) if c.kind == "shell" else 24 for c in cmds)
    w = min(w, 100)
    out = ["", "README commands, as written, in README order", ""]
    out.append(f"{'#':>3}  {'status':<13} {'time':>8}  command")
    for n, c in enumerate(cmds, 1):
        text = c.text.splitlines()[0] if c.kind == "shell" else "python (the README's Python snippet)"
        t = "" if c.seconds is None else f"{c.seconds:.1f} s"
        out.append(f"{n:>3}  {c.status:<13} {t:>8}  {text[:w]}")
        if c.reason and c.status not in ("ok",):
            out.append(f"{'':>3}  {'':<13} {'':>8}    -> {c.reason}")
    counts: dict[str, int] = {}
    for c in cmds:
        counts[c.status] = counts.get(c.status, 0) + 1
    out.append("")
    out.append(", ".join(f"{v} {k}" for k, v in sorted(counts.items())) +
               f"; {total_s:.0f} s in all; load average (1/5/15 min) {load0} at the start, {load1} at the end")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="scratch folder (default: a new temporary one, removed after a success)")
    ap.add_argument("--venv", type=Path, default=None,
                    help="use this existing environment (linked as .venv) instead of the one `make` creates")
    ap.add_argument("--skip-slow", action="store_true", help="skip SLOW (second full reproduction, duty-cycle study)")
    ap.add_argument("--only", default=None, help="run only commands matching this regex (others: skipped)")
    ap.add_argument("--list", action="store_true", help="print the commands and their handling, run nothing")
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    a = ap.parse_args(argv)

    cmds = readme_commands(a.readme)
    for n, c in enumerate(cmds, 1):
        c.extra["n"] = n
    if a.list:
        for n, c in enumerate(cmds, 1):
            what, info = _classify(c, a.skip_slow)
            text = c.text.splitlines()[0] if c.kind == "shell" else "python (README snippet)"
            print(f"{n:>3}  {what:<9} {text}" + (f"   [{info}]" if what in ("excluded", "skipped") else ""))
        return 0
    if a.only:
        for c in cmds:
            if not re.search(a.only, c.text):
                c.status, c.reason = "skipped", "--only"
    work = a.workdir or Path(tempfile.mkdtemp(prefix="pneumpc-readme-"))
    work.mkdir(parents=True, exist_ok=True)
    logs = work / "_readme_logs"
    logs.mkdir(exist_ok=True)
    _copy_tree(work)
    if a.venv is not None:
        venv = a.venv.resolve()
        if not (venv / "bin" / "pneumpc").exists():
            print(f"--venv {a.venv}: no pneumpc in {venv}/bin (run `make test` first)", file=sys.stderr)
            return 2
        (work / ".venv").symlink_to(venv)
        # keep make from re-installing into the linked environment: the copy's pyproject.toml is
        # as old as the environment's stamp
        stamp = venv / ".installed"
        if stamp.exists():
            t = stamp.stat().st_mtime - 1
            os.utime(work / "pyproject.toml", (t, t))
    print(f"running the README's commands in {work} (logs: {logs})", flush=True)
    load0 = _load()
    t0 = time.perf_counter()
    todo = [c for c in cmds if c.status == "pending"]
    try:
        run_all(todo, work, logs, a.skip_slow)
    finally:
        total = time.perf_counter() - t0
        text = summary(cmds, total, load0, _load())
        print(text, flush=True)
        if a.json:
            a.json.write_text(json.dumps([c.__dict__ for c in cmds], indent=2))
    bad = [c for c in cmds if "FAILED" in c.status]
    if not bad and a.workdir is None:
        shutil.rmtree(work, ignore_errors=True)
    elif bad:
        print(f"\n{len(bad)} README command(s) failed; their logs are in {logs}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
