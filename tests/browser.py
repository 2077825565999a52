"""A results page opened in a real browser: headless Chromium (Debian's package) driven by
Playwright. ``.ci/run`` installs Chromium; where none is installed, the tests that need it
skip and say how to install one."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

# As the machine's probe starts it: headless, no sandbox (root), no background traffic.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@dataclass(frozen=True)
class PageCheck:
    """What the browser saw: console errors, figures without a drawing, the hover text."""

    errors: list[str]
    empty_figures: list[str]
    hover_text: str


def chromium() -> str:
    """The Chromium executable, or a skip that says how to install one."""
    pytest.importorskip("playwright.sync_api", reason="pip install playwright (make test does)")
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no Chromium: apt-get install -y chromium (.ci/run does)")
    return path


def check_page(page_path: Path, hover_figure: str, screenshot: Path) -> PageCheck:
    """Open ``page_path`` from disk, wait for plotly, hover the first point of
    ``hover_figure``'s first trace that has points, and save a full-page screenshot."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_path.resolve().as_uri())
            page.wait_for_function("typeof Plotly !== 'undefined'")
            page.wait_for_timeout(500)
            empty = page.evaluate(
                """() => [...document.querySelectorAll('.figure')]
                    .filter(d => !d.querySelector('svg.main-svg *'))
                    .map(d => d.id)"""
            )
            hover = page.evaluate(
                """(id) => {
                    const div = document.getElementById(id);
                    const curve = div.data.findIndex(t => t.text && t.text.length);
                    Plotly.Fx.hover(div, [{curveNumber: curve, pointNumber: 0}]);
                    const box = document.querySelector('.hoverlayer .hovertext');
                    return box ? box.textContent : '';
                }""",
                hover_figure,
            )
            page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()
    return PageCheck(errors, empty, hover)
