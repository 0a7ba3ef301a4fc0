"""The run and compare reports in a real browser (headless Chromium, see ``browser.py``).

Each page must load without a console error or a network request, and fit
a 1,280 px window: the page never scrolls sideways, and a table wider than
its box scrolls inside it. The heatmaps answer a hover with their cell's
value, and the compare page links to files that exist.

With ``WHSIM_SCREENSHOTS=DIR`` set, the tests also save full-page
screenshots of both reports there (``run-report.png``, ``compare-report.png``;
the README's are ``reports/screenshots/``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from browser import browser  # noqa: F401  (the module-scoped fixture)

from whsim.engine import simulate
from whsim.report.compare import write_compare
from whsim.report.render import write_run
from whsim.scenario import load_scenario

pytestmark = pytest.mark.slow

WIDTH = 1280

#: Right edges of the page's table boxes and tables, and the page's own width.
LAYOUT_JS = """() => ({
  page: document.documentElement.scrollWidth,
  boxes: Array.from(document.querySelectorAll('.table-wrap'))
    .map(b => b.getBoundingClientRect().right),
  loose: Array.from(document.querySelectorAll('table'))
    .filter(t => !t.closest('.table-wrap'))
    .map(t => t.getBoundingClientRect().right),
  svgs: Array.from(document.querySelectorAll('svg.chart'))
    .map(s => s.getBoundingClientRect().right),
  images: Array.from(document.querySelectorAll('img'))
    .filter(i => !i.complete || i.naturalWidth === 0).length,
})"""


def _assert_fits(page: Any) -> dict:
    got = page.evaluate(LAYOUT_JS)
    assert got["page"] <= WIDTH, f"the page scrolls sideways: {got['page']} px"
    assert got["boxes"], "no table on the page"
    assert max(got["boxes"]) <= WIDTH, f"a table box passes the page: {max(got['boxes'])} px"
    assert not got["loose"], "a table outside a scrolling box"
    assert max(got["svgs"], default=0) <= WIDTH
    assert got["images"] == 0, "an image did not load"
    return got


def _screenshot(page: Any, name: str) -> None:
    folder = os.environ.get("WHSIM_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(folder) / name), full_page=True)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    # Three days, so that the report shows means over days; two hours each.
    scenario = load_scenario("seed-replica", horizon=7_200, days=3)
    return write_run(simulate(scenario), tmp_path_factory.mktemp("run") / "asnas-swap")


def test_run_report_loads_cleanly_and_fits_the_page(browser, run_folder: Path) -> None:  # noqa: F811
    page, log = browser.open(run_folder / "report.html", viewport=(WIDTH, 900))
    _assert_fits(page)
    headers = page.eval_on_selector_all("th", "els => els.map(e => e.textContent)")
    assert "Measure" in headers and not [h for h in headers if "_" in h], headers
    assert page.locator("svg.chart").count() == 2
    # Two robots: a panel each, beside the fleet panels, every one an image that loaded.
    assert page.locator(".heat-grid.robots img.heat").count() == 2
    assert page.locator(".heat-grid.fleet img.heat").count() >= 2
    _screenshot(page, "run-report.png")
    log.assert_clean()


def test_heatmap_hover_reads_out_the_cell(browser, run_folder: Path) -> None:  # noqa: F811
    page, log = browser.open(run_folder / "report.html", viewport=(WIDTH, 900))
    img = page.locator('img[data-heat="heatmap_arrivals"]')
    img.scroll_into_view_if_needed()
    box = img.bounding_box()
    rows, cols = int(img.get_attribute("data-rows")), int(img.get_attribute("data-cols"))
    # The middle of cell (row 3, col 6): a storage cell of the seed's floor.
    page.mouse.move(box["x"] + box["width"] * 6.5 / cols, box["y"] + box["height"] * 3.5 / rows)
    tip = page.locator(".heat-tip")
    assert tip.is_visible()
    assert tip.text_content().startswith("row 3, col 6: ")
    float(tip.text_content().rsplit(": ", 1)[1])  # a number, not "blocked"
    log.assert_clean()


def test_a_large_fleet_keeps_the_page_inside_1280_px(browser, tmp_path: Path) -> None:  # noqa: F811
    # Fifty robots: seed tables of 50 columns scroll in their box, the heatmaps
    # show the robots that moved most in a grid.
    scenario = load_scenario("warehouse-10-20", horizon=300, days=1)
    out = write_run(simulate(scenario), tmp_path / "wh")
    page, log = browser.open(out / "report.html", viewport=(WIDTH, 900))
    got = _assert_fits(page)
    widths = page.eval_on_selector_all("table", "els => els.map(e => e.scrollWidth)")
    assert max(widths) > WIDTH  # the 50-robot table is wide, and scrolls inside its box
    assert got["page"] <= WIDTH
    assert page.locator(".heat-grid.robots img.heat").count() == 12
    log.assert_clean()


def test_compare_report_loads_cleanly_links_and_fits(browser, tmp_path: Path) -> None:  # noqa: F811
    scenario = load_scenario("seed-replica", horizon=3_600, days=3)
    labels = ["asnas", "asnas-swap", "asnas-swap:chaining=true"]
    runs = [simulate(scenario, label) for label in labels]
    out = write_compare(runs, tmp_path / "compare")
    page, log = browser.open(out / "compare.html", viewport=(WIDTH, 900))
    _assert_fits(page)
    headers = page.eval_on_selector_all("th", "els => els.map(e => e.textContent)")
    assert "Folder" not in headers
    # The totals chart, and one dot-and-whisker chart per paired measure.
    assert page.locator("svg.chart").count() == 3
    assert page.locator("svg.chart circle").count() == 3 + 2 * 2
    hrefs = page.eval_on_selector_all(".links a", "els => els.map(e => e.getAttribute('href'))")
    assert len(hrefs) == len(labels)
    for href in hrefs:
        assert (out / href).is_file(), href
    _screenshot(page, "compare-report.png")
    log.assert_clean()
    # Each policy's own report, reached by its link, loads cleanly too.
    page.click(".links a >> nth=2")
    page.wait_for_load_state("load")
    assert page.title().endswith("asnas-swap:chaining=true")
    assert not log.errors
