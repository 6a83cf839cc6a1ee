"""Playwright driving Debian's Chromium for the dashboard's browser tests (SPEC 18).

Playwright's own browser download needs its vendor's servers; the system
Chromium (``apt-get install -y chromium``) is launched by its path instead.
The tests skip, saying so, only when that browser is absent. Set
``PNEUMPC_DASHBOARD_SCREENSHOTS=DIR`` to save the pages' screenshots there
(docs/figures/dashboard/ was made that way).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
#: the flags of a headless Chromium on a machine without outside network
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def need_browser() -> None:
    """Skip the calling test when Chromium or Playwright is missing."""
    if not CHROMIUM.exists():
        pytest.skip("Chromium is not installed at /usr/bin/chromium "
                    "(apt-get install -y chromium); the browser tests need it")
    pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")


def launch(playwright):
    """A headless Chromium (Playwright gives it a new empty profile of its own)."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)


def screenshot(page, name: str) -> None:
    """Save ``page`` as NAME.png when PNEUMPC_DASHBOARD_SCREENSHOTS names a folder."""
    out = os.environ.get("PNEUMPC_DASHBOARD_SCREENSHOTS")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(out) / f"{name}.png"), full_page=True)
