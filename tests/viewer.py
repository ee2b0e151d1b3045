"""A Rerun viewer stand-in for the live-view tests: ``rerun --port P --save FILE`` receives what is sent to
it as a viewer would and saves it, so a test can read back what a live view showed."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

RERUN = Path(sys.executable).parent / "rerun"
"""The virtualenv's ``rerun`` command (a Python wrapper round Rerun's own binary)."""


def rerun_binary() -> Path:
    """Rerun's own binary, which ``RERUN`` wraps: a receiver run directly gets a Ctrl-C itself."""
    import rerun_cli

    native = Path(rerun_cli.__file__).parent / "rerun"
    return native if native.exists() else RERUN


def start(args: list[str]) -> subprocess.Popen:
    """``rerun ARGS`` in a process group of its own (``stop`` ends the whole group)."""
    return subprocess.Popen([str(rerun_binary()), *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def stop(proc: subprocess.Popen, grace: float = 30.0) -> None:
    """Ctrl-C ``proc``'s group, as a terminal sends it; past ``grace`` s, kill it (a hung viewer never outlives a
    test holding its ports)."""
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    except ProcessLookupError:
        proc.wait()


def free_port() -> int:
    """A TCP port nothing on this machine listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def receiver(save: Path) -> Iterator[str]:
    """A receiver listening on a free port until the block ends (then given a second to save); yields its URL."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = start(["--port", str(port), "--save", str(save)])
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy"
        time.sleep(1.0)
    finally:
        stop(proc)
