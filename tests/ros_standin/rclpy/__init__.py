"""Stand-in of rclpy (Humble): ``init``, ``ok``, ``shutdown``, ``try_shutdown`` with Humble's signatures. As the
real ``init`` does by default, it installs handlers that shut the context down on SIGINT (and SIGTERM) before
Python's own handling; ``signal_handler_options=SignalHandlerOptions.NO`` installs none."""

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
    options = SignalHandlerOptions.ALL if signal_handler_options is None else signal_handler_options
    wanted = {SignalHandlerOptions.SIGINT: [_signal.SIGINT], SignalHandlerOptions.SIGTERM: [_signal.SIGTERM],
              SignalHandlerOptions.ALL: [_signal.SIGINT, _signal.SIGTERM]}.get(options, [])
    for signum in wanted:
        previous = _signal.getsignal(signum)

        def handler(number, frame, previous=previous):
            _context["ok"] = False  # rclpy shuts every context down first
            if callable(previous):
                previous(number, frame)

        _signal.signal(signum, handler)


def ok(*, context=None):
    return _context["ok"]


def shutdown(*, context=None, uninstall_handlers=None):
    if not _context["ok"]:
        raise RuntimeError("Context must be initialized before it can be shutdown")
    _context["ok"] = False


def try_shutdown(*, context=None, uninstall_handlers=None):
    _context["ok"] = False
