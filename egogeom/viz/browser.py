"""A headless Chromium for the viewer: find the browser, open a page, take screenshots.

Driven through the ``playwright`` Python package with the system's Chromium (``/usr/bin/chromium``
on Debian: ``apt-get install chromium``; set ``EGOGEOM_CHROMIUM`` to use another binary), never
a browser that playwright downloads itself. WebGL runs in software (SwiftShader), so no GPU or
display is needed. Both packages are imported when a page opens.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["CHROMIUM_ARGS", "find_chromium", "headless_page", "settled_screenshot"]

#: Headless flags: software WebGL, and no background traffic (the build machines have no
#: network beyond the package registries, and every refused connection costs time).
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
)


def find_chromium() -> Path | None:
    """The Chromium binary: ``$EGOGEOM_CHROMIUM``, else ``chromium`` / ``chromium-browser`` /
    ``google-chrome`` on the PATH, else ``/usr/bin/chromium``; None when there is none."""
    env = os.environ.get("EGOGEOM_CHROMIUM")
    if env:
        return Path(env) if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return Path(found)
    fallback = Path("/usr/bin/chromium")
    return fallback if fallback.is_file() else None


@contextmanager
def headless_page(
    url: str, *, size: tuple[int, int] = (1280, 800), timeout_s: float = 30.0
) -> Iterator[Any]:
    """A playwright ``Page`` of ``size`` (width, height) in headless Chromium at ``url``.

    Raises:
        FileNotFoundError: no Chromium (see :func:`find_chromium`).
        ImportError: the ``playwright`` package is missing.
    """
    exe = find_chromium()
    if exe is None:
        raise FileNotFoundError(
            "no Chromium found (apt-get install chromium, or set EGOGEOM_CHROMIUM)"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        raise ImportError(
            'a headless screenshot needs playwright: pip install -e ".[view]"'
        ) from err
    with (
        tempfile.TemporaryDirectory(prefix="egogeom-chromium-") as profile,
        sync_playwright() as pw,
    ):
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=str(exe),
            headless=True,
            args=list(CHROMIUM_ARGS),
            viewport={"width": size[0], "height": size[1]},
        )
        try:
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.set_default_timeout(timeout_s * 1000)
            page.goto(url, wait_until="load")
            yield page
        finally:
            ctx.close()


def settled_screenshot(page: Any, *, timeout_s: float = 20.0, interval_s: float = 0.4) -> bytes:
    """A PNG of ``page`` once two screenshots in a row agree (textures and labels decode
    asynchronously after the scene arrives); the last one if it never settles in time."""
    last = page.screenshot(type="png")
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        time.sleep(interval_s)
        shot = page.screenshot(type="png")
        if shot == last:
            return bytes(shot)
        last = shot
    return bytes(last)
