"""A real browser for page tests: the system's Chromium driven by Playwright.

Playwright's own browser download does not work here (no network at run
time), so the tests drive the Debian ``chromium`` package (or
``chromium-headless-shell``) through ``executable_path``. ``.ci/run``
installs it; on a machine without it, or without the ``playwright`` Python
package, every test that asks for a browser is skipped with the reason.

Use it as a context manager or as fixtures::

    from browser import launch

    def test_page(tmp_path):
        with launch() as browser:
            page, log = browser.open(tmp_path / "replay.html")
            ...
            log.assert_clean()

or ``from browser import browser, browser_page  # noqa: F401`` and take
``browser_page`` (a ``(page, log)`` pair on a blank page) as an argument.

Every page records its console errors, uncaught exceptions and each request
that leaves the machine (any URL not ``file:``, ``data:``, ``blob:`` or
``about:``), and such requests are aborted, so a page that reaches for a CDN
fails fast and visibly instead of hanging on the closed network.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

#: Environment variable naming a Chromium binary to use before the defaults.
ENV_VAR = "WHSIM_CHROMIUM"

#: Binary names tried, in order, after ``$WHSIM_CHROMIUM``.
CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-headless-shell", "chromium-browser")

#: Without the background-networking flags Chromium keeps calling home
#: (updates, sync, field trials) and floods a closed network with retries.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
)

#: URL schemes that stay on the machine; any other request is recorded.
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:")


def find_chromium() -> str | None:
    """Return the path of a usable Chromium binary, or None when there is none.

    ``$WHSIM_CHROMIUM`` wins when set (and must then exist); otherwise the
    Debian binaries are looked up on ``PATH``.
    """
    override = os.environ.get(ENV_VAR)
    if override:
        found = shutil.which(override)
        return found if found else None
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


def skip_reason() -> str | None:
    """Why browser tests cannot run here, or None when they can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[dev]')"
    if find_chromium() is None:
        where = os.environ.get(ENV_VAR)
        if where:
            return f"${ENV_VAR}={where!r} is not an executable"
        return (
            "no Chromium found (tried $WHSIM_CHROMIUM, "
            + ", ".join(CANDIDATES)
            + "); install it with `apt-get install chromium`"
        )
    return None


@dataclass
class PageLog:
    """What one page did that a test may want to forbid.

    Attributes:
        console_errors: text of each ``console.error`` message (and other
            messages of type error, such as failed resource loads).
        page_errors: uncaught exceptions thrown by the page's scripts.
        requests: URLs of requests that would leave the machine.
    """

    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[str]:
        """Console errors and uncaught exceptions together."""
        return self.console_errors + self.page_errors

    def assert_clean(self) -> None:
        """Fail the test if the page logged an error or reached the network."""
        assert not self.errors, f"page errors: {self.errors}"
        assert not self.requests, f"network requests: {self.requests}"


class Browser:
    """A launched headless Chromium; ``open`` gives recorded pages.

    Args:
        browser: the Playwright browser object.
    """

    def __init__(self, browser: Any) -> None:
        self._browser = browser
        self._contexts: list[Any] = []

    @property
    def playwright_browser(self) -> Any:
        """The underlying Playwright ``Browser``."""
        return self._browser

    def new_page(self, *, viewport: tuple[int, int] = (1280, 800)) -> tuple[Any, PageLog]:
        """A blank page in a fresh context, with its :class:`PageLog` attached."""
        context = self._browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
        self._contexts.append(context)
        log = PageLog()

        def on_route(route: Any) -> None:
            url = route.request.url
            if url.startswith(LOCAL_SCHEMES):
                route.continue_()
            else:
                route.abort()

        def on_request(request: Any) -> None:
            if not request.url.startswith(LOCAL_SCHEMES):
                log.requests.append(request.url)

        def on_console(message: Any) -> None:
            if message.type == "error":
                log.console_errors.append(message.text)

        context.route("**/*", on_route)
        page = context.new_page()
        page.on("request", on_request)
        page.on("console", on_console)
        page.on("pageerror", lambda exc: log.page_errors.append(str(exc)))
        return page, log

    def open(
        self, target: str | os.PathLike[str], *, viewport: tuple[int, int] = (1280, 800)
    ) -> tuple[Any, PageLog]:
        """Open a file (a path) or URL in a new recorded page and wait for its load event."""
        page, log = self.new_page(viewport=viewport)
        url = str(target)
        if "://" not in url and not url.startswith(LOCAL_SCHEMES):
            url = Path(url).resolve().as_uri()
        page.goto(url, wait_until="load")
        return page, log

    def close(self) -> None:
        """Close every context opened so far and the browser."""
        for context in self._contexts:
            context.close()
        self._contexts.clear()
        self._browser.close()


@contextmanager
def launch() -> Iterator[Browser]:
    """Start headless Chromium, or skip the calling test when none can run here.

    A browser that is present but fails to start is an error, not a skip:
    CI installs one, and a broken install must not pass silently.
    """
    reason = skip_reason()
    if reason is not None:
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        raw = pw.chromium.launch(
            executable_path=find_chromium(), headless=True, args=list(CHROMIUM_ARGS)
        )
        browser = Browser(raw)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    """One Chromium per test module (starting one takes about a second)."""
    with launch() as launched:
        yield launched


@pytest.fixture
def browser_page(browser: Browser) -> tuple[Any, PageLog]:
    """A fresh blank page and its log; ``page.goto(path.as_uri())`` to load a file."""
    return browser.new_page()
