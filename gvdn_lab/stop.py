"""One way to stop a lab run: SIGINT (Ctrl-C), SIGTERM (``kill``, a service manager), SIGHUP (a closed terminal,
a dropped ssh session), SIGTSTP (Ctrl-Z: a suspended runner would leave the robots driving unwatched) and
SIGQUIT are handled alike: the run stops and every robot is halted.

The handler only records the signal; the runner looks at it between two steps (``check``), where nothing is half
sent, so a goal is never sent without the runner knowing it, and a signal that arrives while the runner
shuts down (a second Ctrl-C) is recorded without breaking the shutdown. Every wait of the runner is bounded
(at most a poll period), so a signal is acted on within that.
"""

from __future__ import annotations

import os
import signal
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGTSTP, signal.SIGQUIT)
FORCE_AFTER = 3
"""The signal that ends the runner at once, without its halt (the first two wait for it: it is bounded)."""


class Stopped(Exception):
    """Raised by ``StopSignals.check`` once a stop signal has arrived."""

    def __init__(self, name: str, number: int) -> None:
        super().__init__(name)
        self.name, self.number = name, number


class StopSignals:
    """Records ``SIGNALS`` once ``install``-ed; ``check()`` raises ``Stopped`` for the first."""

    def __init__(self) -> None:
        self.received: list[tuple[str, int]] = []

    def install(self) -> StopSignals:
        for number in SIGNALS:
            signal.signal(number, self._handler)
        # a runner in the background on a terminal set to stop writers (stty tostop) would be stopped by its own
        # status lines, the robots unwatched: its lines are written regardless
        signal.signal(signal.SIGTTOU, signal.SIG_IGN)
        return self

    def _handler(self, number: int, frame: FrameType | None) -> None:
        self.received.append((signal.Signals(number).name, number))
        if len(self.received) >= FORCE_AFTER:  # the halt itself hangs: the operator's third signal ends it now
            os._exit(128 + number)

    @property
    def first(self) -> tuple[str, int] | None:
        return self.received[0] if self.received else None

    def check(self) -> None:
        if self.received:
            raise Stopped(*self.received[0])
