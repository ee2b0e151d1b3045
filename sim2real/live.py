"""Showing a recording live as well as writing it: Rerun's usual three ways, as flags of a command.

``--connect [URL]`` sends it to a viewer that is already running (default ``rerun+http://127.0.0.1:9876/proxy``,
what ``rerun`` listens on); ``--spawn`` starts a native viewer here on it; ``--serve`` serves it to a browser
from this process (the command then waits for Ctrl-C).

The ``.rrd`` file is written first, always, with a sink of its own; the live view is fed from that file
afterwards, the same chunks (a receiver holds what the file holds). A viewer that refuses, fails or hangs
mid-way therefore never costs the file, the report or the verdict lines: ``--connect`` sends from a separate
process, given ``SEND_TIMEOUT`` s (a viewer that accepts the connection and never answers would otherwise
hang this process at exit). Everything that can be known before the simulation is checked before it (``check``):
the URL's form, that something listens there, that ``--serve``'s ports are free, that ``--spawn`` has a viewer
and a display. ``--serve`` runs Rerun's own server (``rerun --serve-web``) on ``--bind``'s address: this machine
only unless asked.

``python -m sim2real.live RECORDING URL`` is the sender (its exit status: 0 sent).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

import rerun as rr
from rerun.chunk import RrdReader

from gvdn.errors import GvdnError, one_line
from gvdn_lab.live import DEFAULT_URL

GRPC_PORT, WEB_PORT = 9876, 9090
SEND_TIMEOUT = 20.0
"""s a viewer has to take a whole recording from ``--connect`` before the sender is stopped."""
PROBE_TIMEOUT = 2.0
"""s to reach ``--connect``'s address before the simulation starts."""
SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def viewer_binary() -> str | None:
    """The ``rerun`` viewer of this environment (beside its Python, as pip installs it), else one on PATH."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.is_file() else shutil.which("rerun")


def _address(url: str) -> tuple[str, int]:
    """host, port of a Rerun gRPC URL; one line if it is not one."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if not url.startswith(SCHEMES) or not parts.hostname or port is None or not 0 < port < 65536:
        raise GvdnError(f"--connect takes a Rerun gRPC URL such as {DEFAULT_URL}, got {url!r:.80}")
    return parts.hostname, port


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


@dataclass(frozen=True)
class LiveView:
    """Where a recording goes besides its file: a viewer's URL (``connect``), a viewer spawned here, or the web
    viewer served from here (at most one)."""

    connect: str | None = None
    spawn: bool = False
    serve: bool = False
    bind: str = "127.0.0.1"

    def __post_init__(self) -> None:
        if sum((self.connect is not None, self.spawn, self.serve)) > 1:
            raise GvdnError("--connect, --spawn and --serve are three ways to show it live: choose one")
        if self.connect is not None:
            _address(self.connect)

    @property
    def on(self) -> bool:
        return self.connect is not None or self.spawn or self.serve

    def check(self) -> None:
        """What can be refused before the simulation runs, as one line each."""
        if self.connect is not None:
            host, port = _address(self.connect)
            try:
                with socket.create_connection((host, port), timeout=PROBE_TIMEOUT):
                    pass
            except OSError as exc:
                raise GvdnError(f"no Rerun viewer answers at {self.connect} ({exc.strerror or exc}): start one "
                                f"(rerun) or drop --connect") from None
        if self.serve:
            if viewer_binary() is None:
                raise GvdnError("--serve needs Rerun's viewer (rerun), which this environment lacks")
            for port in (GRPC_PORT, WEB_PORT):
                if not _port_free(port):
                    raise GvdnError(f"--serve needs port {port}, which another program holds: stop it, or open "
                                    "the recording with rerun --web-viewer instead")
        if self.spawn:
            if viewer_binary() is None:
                raise GvdnError("--spawn needs Rerun's viewer (rerun), which this environment lacks")
            display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            if sys.platform.startswith("linux") and not display:
                raise GvdnError("--spawn needs a display, and this machine has none: use --serve (a browser), or "
                                "--connect to a viewer elsewhere")

    def show(self, recording: Path, say=print) -> None:
        """Show the written ``recording``: a failure is one ``warning:`` line (the file is there whatever)."""
        if self.connect is not None:
            try:
                done = subprocess.run([sys.executable, "-m", "sim2real.live", str(recording), self.connect],
                                      capture_output=True, text=True, timeout=SEND_TIMEOUT)
                failed = None if done.returncode == 0 else (done.stderr.strip().splitlines() or ["it failed"])[-1]
            except subprocess.TimeoutExpired:
                failed = f"it took no recording within {SEND_TIMEOUT:g} s"
            if failed:
                say(f"warning: the viewer at {self.connect} did not take the recording ({failed:.200}); it is in "
                    f"{recording}")
            else:
                say(f"live view: sent to the viewer at {self.connect}")
        elif self.spawn:
            subprocess.Popen([str(viewer_binary()), str(recording)], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            say(f"live view: a Rerun viewer started on {recording}")
        elif self.serve:
            serve(recording, say, bind=self.bind)


def _stream_of(recording: Path) -> tuple[rr.RecordingStream, RrdReader]:
    """A recording stream with the file's own application and recording ids, and the file's reader."""
    reader = RrdReader(recording)
    entry = reader.recordings()[0]
    return rr.RecordingStream(entry.application_id, recording_id=entry.recording_id, send_properties=False), reader


def send(recording: Path, url: str) -> None:
    """Send the recording's chunks (and the default blueprint) to the viewer at ``url``."""
    from sim2real.recording import default_blueprint

    rec, reader = _stream_of(recording)
    rec.connect_grpc(url, default_blueprint=default_blueprint())
    rec.send_chunks(reader.stream(store=reader.recordings()[0]))
    rec.flush(timeout_sec=SEND_TIMEOUT)
    rec.disconnect()


def serve(recording: Path, say=print, *, bind: str = "127.0.0.1") -> None:
    """Serve the recording (gRPC on ``GRPC_PORT``) and the web viewer (``WEB_PORT``) until Ctrl-C, with Rerun's own
    server (``rerun --serve-web``) listening on ``bind`` only (this machine alone, unless asked); the printed URL
    opens the recording itself, not the viewer's welcome page."""
    server = subprocess.Popen([str(viewer_binary()), "--serve-web", "--bind", bind, "--port", str(GRPC_PORT),
                               "--web-viewer-port", str(WEB_PORT), str(recording)],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:  # from here on, however it ends (Ctrl-C included), the server goes with this command
        host = "localhost" if bind in ("127.0.0.1", "localhost", "::1") else bind
        uri = f"rerun+http://{'127.0.0.1' if host == 'localhost' else host}:{GRPC_PORT}/proxy"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and server.poll() is None:
            try:
                with socket.create_connection(("127.0.0.1" if host == "localhost" else host, WEB_PORT), timeout=1.0):
                    break
            except OSError:
                time.sleep(0.1)
        if server.poll() is not None:
            raise GvdnError(f"Rerun's server could not start on {bind} (ports {GRPC_PORT} and {WEB_PORT})")
        where = "this machine only" if host == "localhost" else f"{bind}: every machine that reaches it"
        say(f"serving the recording at http://{host}:{WEB_PORT}/?url={quote(uri, safe='')} (to {where}; Ctrl-C to "
            "stop)")
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.send_signal(signal.SIGINT)  # how Rerun's server stops; then harder
        try:
            server.wait(timeout=5)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def add_live_flags(p: argparse.ArgumentParser) -> None:
    """``--connect [URL]``, ``--spawn``, ``--serve``."""
    p.add_argument("--connect", nargs="?", const=DEFAULT_URL, default=None, metavar="URL",
                   help=f"also send the recording to a running Rerun viewer (default URL {DEFAULT_URL})")
    p.add_argument("--spawn", action="store_true", help="also show the recording in a Rerun viewer started here")
    p.add_argument("--serve", action="store_true",
                   help=f"also serve the recording to a browser (http://localhost:{WEB_PORT}) until Ctrl-C")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="the address --serve listens on (default: this machine only; 0.0.0.0: every interface)")


def live_from(args: argparse.Namespace) -> LiveView:
    return LiveView(connect=args.connect, spawn=args.spawn, serve=args.serve, bind=args.bind)


def main(argv: list[str] | None = None) -> int:
    """The sender: ``python -m sim2real.live RECORDING URL``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m sim2real.live RECORDING URL", file=sys.stderr)
        return 2
    try:
        send(Path(args[0]), args[1])
    except Exception as exc:  # the caller keeps the file and says the view failed, in one line
        print(f"{type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
