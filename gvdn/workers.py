"""Local worker processes, as training (``gvdn.parallel``) and sweeps (``sim2real.sweep.trials``) start them:
spawned (no state inherited by fork), and born with Ctrl-C blocked, so that Ctrl-C is the parent's alone and
the parent decides how its workers stop (training: a checkpoint after the current episode; a sweep: the
finished trials kept). Ray tasks, the other backend, are ``gvdn.backend``'s.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


def spawn_context() -> Any:
    """The multiprocessing context every worker is started from."""
    return mp.get_context("spawn")


@contextmanager
def ctrl_c_blocked() -> Iterator[None]:
    """Processes started inside inherit SIGINT blocked (a worker keeps it so, or ignores it once set up); a
    Ctrl-C pressed meanwhile reaches the parent when the block is lifted."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
