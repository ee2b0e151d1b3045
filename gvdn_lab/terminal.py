"""The operator's lines, written so that a terminal nobody reads never holds the robots up.

A full pipe (``run_lab.py | less`` left on a page), a terminal stopped with Ctrl-S or a dropped ssh session
blocks a plain ``print``, and with it the loop that watches the robots and answers signals. Here a thread
writes the lines (to the file descriptor itself, so nothing stays in Python's buffers to block at exit); the
run only queues them, and drops lines while the queue is full (the run log keeps every line).
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading

MAX_QUEUED = 1000
"""Lines that may wait for a slow terminal before new ones are dropped."""


class Terminal:
    """One output stream (``fd``: 1 stdout, 2 stderr) written by its own daemon thread."""

    def __init__(self, fd: int) -> None:
        self.fd, self.dropped = fd, 0
        self.lines: queue.Queue[str | None] = queue.Queue(MAX_QUEUED)
        self.thread = threading.Thread(target=self._write, name=f"terminal-{fd}", daemon=True)
        self.thread.start()

    def say(self, line: str) -> None:
        """Queue ``line`` (never blocks; dropped while the terminal is ``MAX_QUEUED`` lines behind)."""
        try:
            self.lines.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def _write(self) -> None:
        while True:
            line = self.lines.get()
            if line is None:
                return
            data = (line + "\n").encode("utf-8", errors="replace")
            try:
                while data:
                    data = data[os.write(self.fd, data):]
            except OSError:  # the terminal is gone (SIGHUP, a closed pipe): the log and the report have it all
                return

    def close(self, timeout: float = 2.0) -> None:
        """Write what is queued, waiting at most ``timeout`` s for a slow terminal (then the rest is lost)."""
        with contextlib.suppress(queue.Full):
            self.lines.put(None, timeout=timeout)
        self.thread.join(timeout)
