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
    """What the browser saw: console errors, figures without a drawing, the hover text, and
    how many tables and loaded images the page shows."""

    errors: list[str]
    empty_figures: list[str]
    hover_text: str
    tables: int
    images: int


def chromium() -> str:
    """The Chromium executable, or a skip that says how to install one."""
    pytest.importorskip("playwright.sync_api", reason="pip install playwright (make test does)")
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no Chromium: apt-get install -y chromium (.ci/run does)")
    return path


def check_page(page_path: Path, hover_figure: str | None, screenshot: Path) -> PageCheck:
    """Open ``page_path`` from disk, hover the first point of ``hover_figure``'s first
    trace with hover text (none: a page without figures), and save a full-page screenshot."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_path.resolve().as_uri())
            if hover_figure is not None:
                page.wait_for_function("typeof Plotly !== 'undefined'")
            page.wait_for_timeout(500)
            empty = page.evaluate(
                """() => [...document.querySelectorAll('.figure')]
                    .filter(d => !d.querySelector('svg.main-svg *'))
                    .map(d => d.id)"""
            )
            hover = (
                ""
                if hover_figure is None
                else page.evaluate(
                    """(id) => {
                    const div = document.getElementById(id);
                    const curve = div.data.findIndex(t => t.text && t.text.length);
                    Plotly.Fx.hover(div, [{curveNumber: curve, pointNumber: 0}]);
                    const box = document.querySelector('.hoverlayer .hovertext');
                    return box ? box.textContent : '';
                }""",
                    hover_figure,
                )
            )
            tables = page.evaluate(
                "() => [...document.querySelectorAll('table')]"
                ".filter(t => t.querySelector('tbody tr')).length"
            )
            images = page.evaluate(
                "() => [...document.images].filter(i => i.complete && i.naturalWidth > 0).length"
            )
            page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()
    return PageCheck(errors, empty, hover, tables, images)
