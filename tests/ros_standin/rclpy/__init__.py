"""Stand-in of rclpy (Humble): ``init``, ``shutdown``, ``ok`` and ``spin_once`` with Humble's signatures."""

_context = {"ok": False}


def init(*, args=None, context=None, domain_id=None, signal_handler_options=None):
    if _context["ok"]:
        raise RuntimeError("Context.init() must only be called once")
    _context["ok"] = True


def ok(*, context=None):
    return _context["ok"]


def shutdown(*, context=None, uninstall_handlers=None):
    if not _context["ok"]:
        raise RuntimeError("Context must be initialized before it can be shutdown")
    _context["ok"] = False


def spin_once(node, *, executor=None, timeout_sec=None):
    if not _context["ok"]:
        raise RuntimeError("rclpy is not initialized")
    node._spin()
