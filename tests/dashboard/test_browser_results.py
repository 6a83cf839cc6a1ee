"""The dashboard's pages in a real browser, over a results folder of known content (SPEC 18)."""

from __future__ import annotations

import pytest

from .browser import launch, need_browser, screenshot

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server(results):
    pytest.importorskip("uvicorn")
    from pneumpc.dashboard.server import start_child

    child = start_child([results], port=0, live=False)
    yield child.url
    child.stop()


@pytest.fixture(scope="module")
def page(server):
    need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        pg = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.errors = errors
        yield pg
        browser.close()


def test_runs_table_lists_the_reproductions_runs(page, server):
    page.goto(server + "#/runs")
    page.wait_for_selector("#runs-table tbody tr")
    names = page.eval_on_selector_all("#runs-table tbody tr", "rs => rs.map(r => r.dataset.name)")
    assert {"results/PTest5", "results/PTest6", "results/VTest6", "results/PTest1", "results/PTest2"} <= set(names)
    row = page.locator('tr[data-name="results/PTest5"]')
    assert "1.250" in row.inner_text() and "40.0" in row.inner_text() and "complete" in row.inner_text()
    assert "failed" in page.locator('tr[data-name="results/PTest1"]').inner_text()
    page.fill("#filter", "vtest")
    visible = page.eval_on_selector_all("#runs-table tbody tr:not(.hidden)", "rs => rs.map(r => r.dataset.name)")
    assert visible == ["results/VTest6"]
    assert page.inner_text("#count") == f"1 of {len(names)} shown"
    page.fill("#filter", "")
    screenshot(page, "fixture-runs")
    assert page.errors == []


def test_run_page_shows_its_plots(page, server):
    page.goto(server + "#/run/results/PTest5")
    page.wait_for_selector('.plot[data-plot="position"] canvas')
    shown = page.eval_on_selector_all(".plot", "ps => ps.map(p => p.dataset.plot)")
    assert shown == ["position", "error", "pressures", "mode", "pumps", "energy"]   # DPC: no tank
    # the plotted data are the run's: 501 samples, setpoint 100 mm at the end
    n, yd_end = page.evaluate("[__plots.position.data[0].length, __plots.position.data[2].at(-1)]")
    assert n == 501 and yd_end == pytest.approx(100.0)
    assert "1.2500" in page.inner_text("table.metrics")
    page.goto(server + "#/run/results/VTest6")
    page.wait_for_selector('.plot[data-plot="tank"] canvas')
    assert page.errors == []


def test_compare_overlays_the_chosen_runs(page, server):
    page.goto(server + "#/runs")
    page.wait_for_selector("#runs-table tbody tr")
    page.check('input.pick[value="results/PTest5"]')
    assert page.is_disabled("#compare-btn")
    page.check('input.pick[value="results/PTest6"]')
    page.click("#compare-btn")
    page.wait_for_selector('.plot[data-plot="cmp-position"] canvas')
    labels = page.evaluate("__plots['cmp-position'].series.slice(1).map(s => s.label)")
    assert labels == ["results/PTest5", "results/PTest6", "setpoint (results/PTest5)"]
    ends = page.evaluate("__plots['cmp-position'].data.slice(1, 3).map(d => d.at(-1))")
    assert ends[0] == pytest.approx(100.0, abs=0.1) and ends[1] == pytest.approx(50.0, abs=0.1)
    heads = page.eval_on_selector_all("table.metrics th", "hs => hs.map(h => h.textContent)")
    assert heads == ["metric", "results/PTest5", "results/PTest6"]
    screenshot(page, "fixture-compare")
    assert page.errors == []


def test_study_pareto_front_clicks_through_to_a_run(page, server):
    page.goto(server + "#/study/studies/payload")
    page.wait_for_selector('.plot[data-plot="pareto"] circle')
    assert page.locator('.plot[data-plot="pareto"] circle').count() == 3
    assert page.locator('.plot[data-plot="pareto"] circle.pareto').count() == 2
    assert page.locator('.plot[data-plot="effect-params.geometry.M"] circle').count() == 3
    screenshot(page, "fixture-study")
    page.locator('.plot[data-plot="pareto"] circle').first.click()
    page.wait_for_selector('.plot[data-plot="position"] canvas')
    assert page.evaluate("location.hash") == "#/run/studies/payload/runs/fp0"
    assert page.errors == []


def test_live_page_without_a_live_run_says_how_to_start_one(page, server):
    page.goto(server + "#/live")
    page.wait_for_selector("#no-live")
    assert "--live" in page.inner_text("#no-live")
    assert page.locator("#stop-btn").count() == 0
