"""Showing a recording live as well as writing it: Rerun's usual three ways, as flags of a command.

``--connect [URL]`` sends it to a viewer that is already running (default ``rerun+http://127.0.0.1:9876/proxy``,
what ``rerun`` listens on); ``--spawn`` starts a native viewer here and sends it there; ``--serve`` serves the
web viewer from this process (http://localhost:9090; the command then waits for Ctrl-C). The ``.rrd`` file is
written in every case.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import rerun as rr

from gvdn.errors import GvdnError
from gvdn_lab.live import DEFAULT_URL

GRPC_PORT, WEB_PORT = 9876, 9090


@dataclass(frozen=True)
class LiveView:
    """Where a recording goes besides its file: a viewer's URL (``connect``), a viewer spawned here, or the web
    viewer served from here (at most one)."""

    connect: str | None = None
    spawn: bool = False
    serve: bool = False

    def __post_init__(self) -> None:
        if sum((self.connect is not None, self.spawn, self.serve)) > 1:
            raise GvdnError("--connect, --spawn and --serve are three ways to show it live: choose one")
        if self.connect is not None and not self.connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise GvdnError(f"--connect takes a Rerun gRPC URL such as {DEFAULT_URL}, got {self.connect!r}")

    @property
    def on(self) -> bool:
        return self.connect is not None or self.spawn or self.serve

    def sinks(self) -> list[Any]:
        """The Rerun sinks of the live view (none when it is off); ``--spawn`` starts the viewer now."""
        if self.spawn:
            rr.spawn(port=GRPC_PORT, connect=False)
            return [rr.GrpcSink(DEFAULT_URL)]
        if self.connect is not None:
            return [rr.GrpcSink(self.connect)]
        if self.serve:
            return [rr.GrpcServerSink(port=GRPC_PORT)]
        return []

    def after(self) -> None:
        """Once the recording is complete: with ``--serve``, serve the web viewer until Ctrl-C."""
        if not self.serve:
            return
        rr.serve_web_viewer(web_port=WEB_PORT, open_browser=False, connect_to=f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy")
        print(f"serving the recording at http://localhost:{WEB_PORT} (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass


def add_live_flags(p: argparse.ArgumentParser) -> None:
    """``--connect [URL]``, ``--spawn``, ``--serve``."""
    p.add_argument("--connect", nargs="?", const=DEFAULT_URL, default=None, metavar="URL",
                   help=f"also send the recording to a running Rerun viewer (default URL {DEFAULT_URL})")
    p.add_argument("--spawn", action="store_true", help="also show the recording in a Rerun viewer started here")
    p.add_argument("--serve", action="store_true",
                   help=f"also serve the recording to a browser (http://localhost:{WEB_PORT}) until Ctrl-C")


def live_from(args: argparse.Namespace) -> LiveView:
    return LiveView(connect=args.connect, spawn=args.spawn, serve=args.serve)
