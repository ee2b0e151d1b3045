"""A headless Chromium for the tests of what a user sees: chromedriver's W3C WebDriver protocol spoken over HTTP
with the standard library (no Selenium), so a test can open a served recording and take a screenshot.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them where it can); ``available()``
says whether they are here."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from viewer import free_port

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--window-size=1600,1000"]


def available() -> bool:
    return CHROMIUM is not None and DRIVER is not None


def _call(base: str, method: str, path: str, body: dict | None = None) -> dict:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=120) as answer:
        return json.loads(answer.read() or b"{}")


@contextmanager
def browser() -> Iterator[object]:
    """A headless Chromium session; yields ``screenshot(url, path, wait)``."""
    port = free_port()
    driver = subprocess.Popen([str(DRIVER), f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                _call(base, "GET", "/status")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        session = _call(base, "POST", "/session", {"capabilities": {"alwaysMatch": {
            "goog:chromeOptions": {"binary": CHROMIUM, "args": ARGS}}}})["value"]["sessionId"]

        def screenshot(url: str, path: Path, wait: float = 25.0) -> Path:
            _call(base, "POST", f"/session/{session}/url", {"url": url})
            time.sleep(wait)  # the web viewer's wasm loads and the recording streams in
            png = _call(base, "GET", f"/session/{session}/screenshot")["value"]
            Path(path).write_bytes(base64.b64decode(png))
            return Path(path)

        try:
            yield screenshot
        finally:
            _call(base, "DELETE", f"/session/{session}")
    finally:
        driver.terminate()
        driver.wait(timeout=30)
