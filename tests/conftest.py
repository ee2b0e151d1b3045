"""Tests send Ctrl-C and other signals to the commands they start. A test run started where those signals are
ignored (``nohup``, a shell's background job without job control) would hand the ignoring on to every child,
and a child that ignores Ctrl-C cannot be tested for how it takes one: restore the defaults first."""

from __future__ import annotations

import signal


def pytest_configure() -> None:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for name in ("SIGQUIT", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
