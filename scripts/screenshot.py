"""A screenshot of a recording as a browser shows it: the recording is served (``sim2real.live.serve``, what
``rollout-physics --serve`` does) and headless Chromium opens it (``tests/browser.py``: needs Debian's chromium
and chromium-driver).

    python scripts/screenshot.py fig2i.rrd docs/images/fig2i.png
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import browser


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("recording", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--wait", type=float, default=25.0, help="s to let the web viewer load the recording")
    args = p.parse_args()
    if not browser.available():
        print("error: needs chromium and chromedriver (apt-get install chromium chromium-driver)", file=sys.stderr)
        return 2
    code = f"from pathlib import Path; from sim2real.live import serve; serve(Path({str(args.recording)!r}))"
    server = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        line = server.stdout.readline()
        if not line.startswith("serving the recording at "):
            print(f"error: the recording was not served: {line.strip()}", file=sys.stderr)
            return 1
        with browser.browser() as screenshot:
            screenshot(line.split()[4], args.out, wait=args.wait)
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    print(f"screenshot: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
