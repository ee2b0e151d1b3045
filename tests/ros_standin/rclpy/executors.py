"""Stand-in of rclpy.executors.SingleThreadedExecutor (Humble's signatures). ``spin_once`` runs one ready callback
of its nodes; with none ready it waits, for ever when ``timeout_sec`` is None, as rcl_wait does: in C, so a
signal's Python handler runs only once the wait returns (the signals are held back meanwhile)."""

import signal
import time

import rclpy

_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


class SingleThreadedExecutor:
    def __init__(self, *, context=None):
        self._nodes = []

    def add_node(self, node):
        if node in self._nodes:
            return False
        self._nodes.append(node)
        return True

    def remove_node(self, node):
        if node in self._nodes:
            self._nodes.remove(node)

    def get_nodes(self):
        return list(self._nodes)

    def _ready(self):
        for node in self._nodes:
            callback = node._ready()
            if callback is not None:
                return callback
        return None

    def spin_once(self, timeout_sec=None):
        rclpy._check()
        deadline = None if timeout_sec is None or timeout_sec < 0 else time.monotonic() + timeout_sec
        callback = self._ready()
        if callback is None:
            held = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
            try:
                while callback is None and (deadline is None or time.monotonic() < deadline):
                    time.sleep(0.005)
                    callback = self._ready()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
        if callback is not None:
            callback()

    def spin_until_future_complete(self, future, timeout_sec=None):
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not future.done():
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                return
            self.spin_once(timeout_sec=left)

    def shutdown(self, timeout_sec=None):
        self._nodes = []
        return True
