"""Headless Chromium through Playwright for Python, driving the system Chromium.

``open_page(chromium, path)`` loads a local HTML file and returns what a reader's browser
would show: console errors, uncaught exceptions and failed requests, every image's
``naturalWidth``, and a PNG screenshot. Playwright's own browser builds are never used (they
would be downloaded by ``playwright install``, which this project's machines cannot reach):
``executable_path`` points at Debian's ``chromium``, which ``make chromium`` (run by ``make
test``) installs with apt-get.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
ARGS = ("--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking")

#: every image decoded (or failed), then what the page shows
_INFO_JS = """async () => {
  await Promise.all(Array.from(document.images).map(i => i.decode().then(() => 1, () => 0)));
  return {title: document.title, text: document.body.innerText.length,
          images: Array.from(document.images).map(i => ({complete: i.complete,
            width: i.naturalWidth, height: i.naturalHeight, alt: i.alt})),
          sections: Array.from(document.querySelectorAll('h2'))
            .filter(h => h.offsetHeight > 0).map(h => h.id),
          criteria: Array.from(document.querySelectorAll('td.crit')).map(t => t.innerText.trim())};
}"""


def find_chromium() -> str | None:
    for name in NAMES:
        p = shutil.which(name)
        if p:
            return p
    return None


@dataclass
class PageResult:
    errors: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)
    screenshot: bytes = b""
    title: str = ""
    text_length: int = 0
    #: ids of the rendered h2 sections, and the visible text of every claim's criterion cell
    sections: list[str] = field(default_factory=list)
    criteria: list[str] = field(default_factory=list)


def open_page(chromium: str, path, *, timeout: float = 60.0) -> PageResult:
    """Load ``path`` (a local HTML file) and collect errors, images and a screenshot."""
    from playwright.sync_api import sync_playwright

    url = Path(path).resolve().as_uri()
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=chromium, headless=True, args=list(ARGS), timeout=timeout * 1e3
        )
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 1600})
            page.on(
                "console",
                lambda m: (
                    errors.append(f"console.{m.type}: {m.text}")
                    if m.type in ("error", "assert")
                    else None
                ),
            )
            page.on("pageerror", lambda exc: errors.append(f"exception: {exc}"))
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            page.goto(url, wait_until="load", timeout=timeout * 1e3)
            info = page.evaluate(_INFO_JS)
            shot = page.screenshot(type="png")
            page.wait_for_timeout(200)  # late console messages
        finally:
            browser.close()
    return PageResult(
        errors=errors,
        images=info["images"],
        screenshot=shot,
        title=info["title"],
        text_length=int(info["text"]),
        sections=info.get("sections", []),
        criteria=info.get("criteria", []),
    )
