"""A screenshot of the claims block (`#headline`) of a report page, as a reader sees it at 1280x800 (headless
Chromium through Playwright, the system's Chromium as the browser tests use it):

    python scripts/headline_screenshot.py results/paper/index.html docs/measurements/reproduce/headline.png

`scripts/docs_results.py reproduce` calls it on the page it ran, so the README's picture is the page's own.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_MS = 30_000


def screenshot_headline(page: Path, out: Path) -> Path:
    """Write the PNG of `page`'s #headline element to `out`."""
    from playwright.sync_api import sync_playwright
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("headline_screenshot: Chromium is not installed (Debian: apt-get install chromium).")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, timeout=TIMEOUT_MS,
                                     args=["--no-sandbox", "--disable-gpu", "--host-resolver-rules=MAP * ~NOTFOUND"])
        try:
            tab = browser.new_page(viewport=VIEWPORT, device_scale_factor=1)
            tab.goto(Path(page).resolve().as_uri(), timeout=TIMEOUT_MS)
            tab.locator("#headline").screenshot(path=str(out), timeout=TIMEOUT_MS)
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("page", type=Path, help="the report page (index.html)")
    p.add_argument("out", type=Path, help="the PNG to write")
    a = p.parse_args(argv)
    if not a.page.is_file():
        p.error(f"{a.page} is not a file; give a report page (index.html).")
    print(screenshot_headline(a.page, a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
