"""The live page in a real browser during ``pneumpc rig run --io sim --live`` (SPEC 18).

Two real runs of PTest5 on the in-process twin: one without
``--allow-stop`` (no stop button; a stop request is 403 and the run goes on
to its end), one with it (a request without the token is 403 and changes
nothing; the button with the printed token ends the run safely). Then the
runs, run and compare pages over the two real run folders.
"""

from __future__ import annotations

import json
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .browser import launch, need_browser, screenshot

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent / "pneumpc"
#: longest wait for the first live sample [ms] (the loop starts after the controller's warm-up)
WARMUP_MS = 600_000


def start_run(out: Path, *extra: str, duration: float) -> tuple[subprocess.Popen, dict[str, str]]:
    """``rig run PTest5 --io sim --live --live-port 0``; returns the process and its printed url/token."""
    cmd = [str(BIN), "rig", "run", "PTest5", "--io", "sim", "--out", str(out), "--duration", str(duration),
           "--live", "--live-port", "0", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    got: dict[str, str] = {}
    lines: list[str] = []
    buf = b""
    fd = proc.stdout.fileno()
    t_end = time.monotonic() + 240
    while time.monotonic() < t_end and "url" not in got:
        if not select.select([fd], [], [], 0.5)[0]:       # unbuffered reads: select sees every line
            if proc.poll() is not None:
                break
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buf += chunk
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            line = raw.decode(errors="replace")
            lines.append(line + "\n")
            if m := re.match(r"stop token: (\S+)", line):
                got["token"] = m.group(1)
            if m := re.match(r"live dashboard: (\S+)", line):
                got["url"] = m.group(1)
    if "url" not in got:
        proc.kill()
        pytest.fail("rig run --live printed no dashboard URL:\n" + "".join(lines) + proc.stdout.read().decode())
    return proc, got


def finish(proc: subprocess.Popen, timeout: float = 120) -> str:
    out, _ = proc.communicate(timeout=timeout)
    return out.decode(errors="replace")


@pytest.fixture(scope="module")
def browser():
    need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("live")


def trace_length(page) -> int:
    return page.evaluate("window.__plots['live-position'] ? __plots['live-position'].data[0].length : 0")


def post_stop(page, token: str | None) -> int:
    hdr = "{}" if token is None else json.dumps({"X-Pneumpc-Token": token})
    return page.evaluate(f"fetch('/api/stop', {{method: 'POST', headers: {hdr}}}).then(r => r.status)")


def test_live_trace_grows_and_stop_is_absent_without_allow_stop(browser, root):
    proc, got = start_run(root / "PTest5-a", duration=6.0)
    assert "token" not in got
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(got["url"])
    # the first samples come after the controller's warm-up (numba compiles on a cold cache: minutes)
    page.wait_for_function("window.__plots && window.__plots['live-position']", timeout=WARMUP_MS)
    n1 = trace_length(page)
    page.wait_for_timeout(1000)
    n2 = trace_length(page)
    assert n2 > n1 > 0                         # the position trace grows while the loop runs
    assert page.locator("#stop-btn").count() == 0
    assert post_stop(page, "anything") == 403  # stopping is off: refused
    assert post_stop(page, None) == 403
    page.wait_for_timeout(1000)
    assert trace_length(page) > n2 and proc.poll() is None   # ... and the run went on
    updates = page.evaluate("__live.updates")
    screenshot(page, "live")
    page.wait_for_selector("#ended", timeout=120000)
    assert "complete" in page.inner_text("#ended")
    out = finish(proc)
    assert proc.returncode == 0, out
    st = json.loads((root / "PTest5-a" / "status.json").read_text())
    assert st["status"] == "complete"
    assert updates >= 10 and not errors


def test_stop_needs_the_token_and_ends_the_run_safely(browser, root):
    proc, got = start_run(root / "PTest5-b", "--allow-stop", duration=30.0)
    assert len(got["token"]) >= 16
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.goto(got["url"])
    page.wait_for_function("window.__plots && window.__plots['live-position']", timeout=WARMUP_MS)
    assert page.locator("#stop-btn").count() == 1
    # without the token (and with a wrong one): 403, the run goes on
    assert post_stop(page, None) == 403
    assert post_stop(page, got["token"][:-1] + "x") == 403
    n1 = trace_length(page)
    page.wait_for_timeout(800)
    assert proc.poll() is None and trace_length(page) > n1
    # the button, with the printed token
    page.fill("#stop-token", got["token"])
    page.click("#stop-btn")
    page.wait_for_selector("#ended", timeout=30000)
    assert page.inner_text("#stop-msg").startswith("202")
    assert "stopped from the dashboard" in page.inner_text("#ended")
    out = finish(proc, timeout=60)
    assert proc.returncode == 1, out           # an incomplete run: exit 1, as any stopped run
    st = json.loads((root / "PTest5-b" / "status.json").read_text())
    assert st["status"] == "incomplete" and "stopped from the dashboard" in st["reason"]
    m = json.loads((root / "PTest5-b" / "metrics.json").read_text())
    assert m["loop"]["samples"] < 3001          # ended well before its 30 s
    assert (root / "PTest5-b" / "timeseries.parquet").is_file()


def test_result_pages_over_the_real_runs(browser, root):
    if not (root / "PTest5-a" / "metrics.json").is_file() or not (root / "PTest5-b" / "metrics.json").is_file():
        pytest.skip("needs the two live runs above")
    from pneumpc.dashboard.server import start_child

    child = start_child([root], port=0, live=False)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(child.url + "#/runs")
        page.wait_for_selector("#runs-table tbody tr")
        names = page.eval_on_selector_all("#runs-table tbody tr", "rs => rs.map(r => r.dataset.name)")
        assert sorted(names) == ["PTest5-a", "PTest5-b"]
        assert "(rig)" in page.inner_text('tr[data-name="PTest5-a"]')
        screenshot(page, "runs")
        page.goto(child.url + "#/run/PTest5-a")
        page.wait_for_selector('.plot[data-plot="timing"] canvas')
        page.goto(child.url + "#/compare?runs=PTest5-a,PTest5-b")
        page.wait_for_selector('.plot[data-plot="cmp-position"] canvas')
        screenshot(page, "compare")
    finally:
        child.stop()
