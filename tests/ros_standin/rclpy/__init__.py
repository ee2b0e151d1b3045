"""Stand-in of rclpy (Humble): ``init``, ``ok``, ``shutdown``, ``spin_once`` and ``spin_until_future_complete``
with Humble's signatures. As the real ``init`` does by default, it installs a SIGINT handler that shuts the
context down before Python's KeyboardInterrupt (``signal_handler_options=SignalHandlerOptions.NO`` does not)."""

import signal as _signal

_context = {"ok": False}


def _check():
    if not _context["ok"]:
        raise RuntimeError("rcl node's context is invalid, at ./src/rcl/node.c")


def init(*, args=None, context=None, domain_id=None, signal_handler_options=None):
    from rclpy.signals import SignalHandlerOptions

    if _context["ok"]:
        raise RuntimeError("Context.init() must only be called once")
    _context["ok"] = True
    if signal_handler_options in (None, SignalHandlerOptions.SIGINT, SignalHandlerOptions.ALL):
        previous = _signal.getsignal(_signal.SIGINT)

        def handler(signum, frame):
            _context["ok"] = False  # rclpy shuts every context down first
            if callable(previous):
                previous(signum, frame)

        _signal.signal(_signal.SIGINT, handler)


def ok(*, context=None):
    return _context["ok"]


def shutdown(*, context=None, uninstall_handlers=None):
    if not _context["ok"]:
        raise RuntimeError("Context must be initialized before it can be shutdown")
    _context["ok"] = False


def spin_once(node, *, executor=None, timeout_sec=None):
    """Executes one ready callback of ``node`` at most, as the real one does."""
    _check()
    node._spin_one()


def spin_until_future_complete(node, future, executor=None, timeout_sec=None):
    _check()
    node._spin_one()
