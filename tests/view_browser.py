"""A headless Chromium for the view's tests and bench: Debian's `chromium` (installed by
deploy/system-packages.sh), driven by Playwright; Playwright's own browser download is
never used. Without either, the caller skips with the reason `missing()` gives."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

CHROMIUM = "chromium"  #: the Debian package's command


def missing() -> str | None:
    """Why no headless browser can be had here, or None when one can."""
    if importlib.util.find_spec("playwright") is None:
        return "playwright is not installed (the dev extra: make setup)"
    if shutil.which(CHROMIUM) is None:
        return f"no {CHROMIUM} on PATH (make system-packages installs Debian's)"
    return None


@contextmanager
def browser_page(width: int = 1400, height: int = 620) -> Iterator[Any]:
    """A page of a headless Chromium, `width`×`height` CSS pixels; its JavaScript errors
    are collected on `page.errors`."""
    from playwright.sync_api import sync_playwright

    path = shutil.which(CHROMIUM)
    assert path is not None
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=path, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.errors = []
            page.on("pageerror", lambda exc: page.errors.append(str(exc)))
            yield page
        finally:
            browser.close()


def url_line(proc: subprocess.Popen[str]) -> str:
    """The URL of a `g2p view` process, from its first line of output (`view: URL …`)."""
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("view: "), f"g2p view printed {line!r}"
    return line.split()[1]
