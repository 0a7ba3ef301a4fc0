"""replay.html in a real browser: loads offline and clean, seeks to the simulation's state, plays.

Driven by Debian's Chromium through Playwright (:mod:`browser`); skipped with
the reason when no browser is installed here (CI installs one).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from browser import Browser, PageLog, launch
from replays import fleet_day, reference_states, seed_day

from whsim.replay import record_day, render_html

pytestmark = pytest.mark.slow

DAYS = {
    # name: (scenario, steps to compare)
    "seed-replica": (lambda: seed_day(10_800), (0, 1, 2, 333, 4_000, 5_400, 7_777, 10_799, 10_800)),
    "50-robots": (lambda: fleet_day(400), (0, 1, 7, 100, 255, 399, 400)),
}


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with launch() as launched:
        yield launched


@pytest.fixture(scope="module", params=sorted(DAYS))
def replay(request, tmp_path_factory) -> tuple[str, Path, dict[int, dict]]:
    """A day's page on disk and the simulation's own state at the steps compared."""
    make, steps = DAYS[request.param]
    scenario = make()
    _, recording = record_day(scenario, 1)
    page = tmp_path_factory.mktemp("replay") / "replay.html"
    page.write_text(render_html(recording), encoding="utf-8")
    return request.param, page, reference_states(scenario, 1, steps)


@pytest.fixture(scope="module")
def opened(browser: Browser, replay) -> tuple[Any, PageLog]:
    """The day's page, opened once for the module's tests (a load takes a second or two)."""
    return browser.open(replay[1])


def test_page_loads_offline_without_errors(opened, replay) -> None:
    name, _, _ = replay
    page, log = opened
    hook = page.evaluate("typeof window.whsimReplay")
    assert hook == "object"
    assert page.evaluate("window.whsimReplay.state().step") == 0
    # Every control works without reaching out: seek, step, scrub, keys.
    page.evaluate("window.whsimReplay.seek(window.whsimReplay.horizon)")
    page.click("#back")
    page.keyboard.press("Home")
    page.locator("#scrub").fill("5")
    assert page.evaluate("window.whsimReplay.state().step") == 5
    page.wait_for_timeout(200)
    log.assert_clean()
    want = "seed-replica" if name == "seed-replica" else "warehouse-10-20"
    assert page.locator("#title").inner_text() == f"{want}: day 1"


def test_seek_gives_the_simulations_state(opened, replay) -> None:
    _, _, reference = replay
    page, log = opened
    for step, want in reference.items():
        got = page.evaluate(f"window.whsimReplay.seek({step})")
        assert got == want, f"step {step}: {_diff(got, want)}"
    # Backwards too: seeks reuse keyframes and must not depend on where they start.
    for step, want in sorted(reference.items(), reverse=True):
        assert page.evaluate(f"window.whsimReplay.seek({step})") == want
    log.assert_clean()


def test_play_advances_the_clock(opened) -> None:
    page, log = opened
    page.keyboard.press("Home")
    assert page.locator("#clock").inner_text() == "00:00:00"
    page.select_option("#speed", "1000")
    page.click("#play")
    page.wait_for_function("window.whsimReplay.state().step > 50", timeout=5_000)
    page.keyboard.press(" ")  # Space pauses
    assert not page.evaluate("window.whsimReplay.playing()")
    paused = page.evaluate("window.whsimReplay.state().step")
    assert page.locator("#clock").inner_text() != "00:00:00"
    page.keyboard.press("ArrowRight")
    assert page.evaluate("window.whsimReplay.state().step") == paused + 1
    page.keyboard.press("ArrowLeft")
    page.keyboard.press("ArrowLeft")
    assert page.evaluate("window.whsimReplay.state().step") == paused - 1
    log.assert_clean()


def _diff(got: dict, want: dict) -> str:
    keys = [k for k in want if got.get(k) != want[k]]
    return "; ".join(f"{k}: page {got.get(k)} != world {want[k]}" for k in keys)
