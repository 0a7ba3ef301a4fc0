"""Benchmark: replay page sizes (issue 15), and the README's screenshot.

Prints (does not assert), per day: the robot-steps, the changes recorded
(robot cells, robot states, human cells), the page's size in MB and the
seconds to record and render it. The days are the issue's two:

* ``seed-replica``, day 1, the whole 18-hour day (target: under 2 MB);
* ``warehouse-20-40``, day 1, a one-hour horizon, 500 robots on pibt (target:
  under 20 MB).

With ``--screenshots FOLDER`` it also opens each page in headless Chromium
(Playwright with the system's ``chromium``, as the tests do), seeks to a busy
mid-day step and saves a PNG: ``replay.png`` (seed-replica) and
``replay-warehouse-20-40.png``, the README's ``reports/screenshots/``.

Run: ``python benchmarks/bench_replay.py [--screenshots reports/screenshots]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from whsim.replay import record_day, render_html
from whsim.scenario import load_scenario

DAYS = (("seed-replica", None), ("warehouse-20-40", 3600))

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def measure(name: str, horizon: int | None) -> tuple[str, object]:
    """Record and render one day; print its figures; return the page and the recording."""
    scenario = load_scenario(name, horizon=horizon, days=1)
    start = time.perf_counter()
    _, recording = record_day(scenario, 1)
    recorded = time.perf_counter() - start
    page = render_html(recording)
    rendered = time.perf_counter() - start - recorded
    changes = [len(s.arrays()[2]) for s in (recording.cells, recording.codes, recording.humans)]
    size = len(page.encode("utf-8"))
    print(
        f"{name:16s} horizon {scenario.horizon:6d}  robots {scenario.fleet.robots:4d}  "
        f"changes cells/states/humans {changes[0]:,}/{changes[1]:,}/{changes[2]:,}  "
        f"orders {len(recording.orders['cell']):,}  page {size / 1e6:6.2f} MB  "
        f"record {recorded:5.1f} s  render {rendered:4.1f} s",
        flush=True,
    )
    return page, recording


def screenshot(page: str, recording, path: Path) -> None:
    """Save a PNG of the page at the busiest mid-day step (most waiting orders)."""
    from playwright.sync_api import sync_playwright

    exe = os.environ.get("WHSIM_CHROMIUM") or shutil.which("chromium")
    horizon = recording.meta["horizon"]
    # Mid-day, at a moment with work on the floor: most orders waiting near noon.
    span = min(1800, horizon // 4)
    steps = range(horizon // 2 - span, horizon // 2 + span, 7)
    step = max(steps, key=lambda s: (recording.state(s)["waiting"], -abs(s - horizon // 2)))
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "replay.html"
        file.write_text(page, encoding="utf-8")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)
            tab = browser.new_page(viewport={"width": 1100, "height": 720})
            tab.goto(file.as_uri())
            tab.evaluate(f"window.whsimReplay.seek({step})")
            path.parent.mkdir(parents=True, exist_ok=True)
            tab.screenshot(path=str(path))
            browser.close()
    print(f"screenshot of step {step}: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--screenshots", type=Path, help="folder for a PNG of each page")
    args = parser.parse_args()
    for name, horizon in DAYS:
        page, recording = measure(name, horizon)
        if args.screenshots is not None:
            png = "replay.png" if name == "seed-replica" else f"replay-{name}.png"
            screenshot(page, recording, args.screenshots / png)


if __name__ == "__main__":
    main()
