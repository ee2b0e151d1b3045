"""Worker tasks on Ray (``--backend ray``): a local Ray on this machine, or a cluster, with no shared disk.

A Ray task does exactly what a local worker process does (a share of run folders, a chunk of
sweep trials), so the results do not depend on the backend. Tasks are Ray generators: they
send back what they made, as bytes, as soon as each piece is done (a finished run folder's
files, a trial record), and the driver writes it into the output folder atomically
(``write_files``); nothing is assumed about the workers' disks. Every worker needs the same
``gvdn`` installed. Ray is optional: it is imported here, and only when ``--backend ray`` asks for it.
"""

from __future__ import annotations

import logging
import re
import socket
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from types import ModuleType
from typing import Any

from gvdn.checkpoint import atomic_write_bytes, read_bytes_file
from gvdn.errors import GvdnError

BACKENDS = ("local", "ray")
INSTALL_HINT = "pip install 'gvdn[ray]'"


def require_ray() -> ModuleType:
    """The ``ray`` module, or one clear error naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise GvdnError(f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def add_backend_flags(parser: Any) -> None:
    """``--backend local|ray`` and ``--ray-address``, the same for every command that has workers."""
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="where the workers run: local processes, or Ray tasks (a local Ray, or a cluster "
                             "with --ray-address); the results are the same")
    parser.add_argument("--ray-address", metavar="ADDR",
                        help="with --backend ray: 'auto' joins the cluster started on this machine by "
                             "'ray start', HOST:PORT joins another; default: start a local Ray for this command")


_ADDRESS = re.compile(r"^(?:ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?):([0-9]{1,5})$")
REACH_TIMEOUT_S = 5.0
"""How long ``reach_cluster`` waits for a cluster's head to answer."""


def parse_ray_address(address: str) -> tuple[str, int] | None:
    """``HOST:PORT`` (or ``ray://HOST:PORT``, ``[IPv6]:PORT``) as (host, port); None for ``auto``; else one line."""
    if address == "auto":
        return None
    match = _ADDRESS.match(address)
    port = int(match[2]) if match else 0
    if not 1 <= port <= 65535:
        raise GvdnError(f"--ray-address {address!r:.80}: expected auto or HOST:PORT (e.g. 10.0.0.5:6379)")
    return match[1].strip("[]"), port


def check_backend(*, backend: str, ray_address: str | None) -> None:
    """Refuse ``--ray-address`` without ``--backend ray`` or in a form Ray does not take, and ``--backend ray``
    without Ray installed."""
    if ray_address is not None and backend != "ray":
        raise GvdnError("--ray-address needs --backend ray")
    if ray_address is not None:
        parse_ray_address(ray_address)
    if backend == "ray":
        require_ray()


def reach_cluster(*, backend: str, ray_address: str | None, timeout: float = REACH_TIMEOUT_S) -> None:
    """With ``--backend ray --ray-address HOST:PORT``, check that something answers there (a TCP connection
    within ``timeout`` seconds), so an unreachable cluster is one line before any output is written, not
    Ray's retries and warnings after. ``auto`` is left to Ray, which finds the local cluster or says it has none."""
    if backend != "ray" or ray_address is None:
        return
    target = parse_ray_address(ray_address)
    if target is None:
        return
    try:
        socket.create_connection(target, timeout=timeout).close()
    except OSError as exc:
        why = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc) or type(exc).__name__)
        raise GvdnError(f"cannot reach the Ray cluster at {ray_address}: {why} (is 'ray start --head' running "
                        "there, on that port?)") from None


@contextmanager
def session(*, address: str | None) -> Iterator[ModuleType]:
    """Ray for the length of one command. ``address`` None starts a local Ray (one CPU per core) and
    stops it at the end, even where a cluster runs on this machine (joining one takes ``auto``);
    ``auto`` or ``HOST:PORT`` joins a running cluster. A Ray that is already
    initialised in this process (a test's, a notebook's) is used as it is and left running."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is None:
        options["include_dashboard"] = False
    try:
        ray.init(address="local" if address is None else address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = "start a local Ray" if address is None else f"connect to the Ray cluster at {address}"
        raise GvdnError(f"cannot {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def cluster_cpus(ray: ModuleType) -> int:
    """The CPUs the cluster has (at least 1): how many tasks run at once."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


# ---- files travel as bytes ---------------------------------------------------------------------


def folder_files(*, folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``, by its path relative to it (``/``-separated): what a task sends back."""
    folder = Path(folder)
    if not folder.is_dir():
        return {}
    return {p.relative_to(folder).as_posix(): read_bytes_file(p, max_bytes=None, follow_links=False)
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def write_files(*, folder: Path, files: Mapping[str, bytes], last: str | None = None) -> None:
    """Write files a task sent into ``folder``, each atomically, with ``last`` (the mark of a finished
    run folder) after all the others, so an interruption never leaves a folder that looks finished."""
    for name in sorted(files, key=lambda n: n == last):
        rel = PurePosixPath(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise GvdnError(f"a Ray task sent a file outside its folder: {name!r}")
        target = Path(folder).joinpath(*rel.parts)
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(target, files[name])


# ---- tasks whose items arrive as they are made ----------------------------------------------------


@dataclass(frozen=True)
class Failed:
    """A task that raised, or whose worker died or was cancelled (``message`` says which)."""

    message: str


class Streams:
    """One Ray generator task per call of ``function`` (one CPU each, never retried: a failed task is
    reported, as a failed worker process is); ``poll`` returns their items as they arrive."""

    def __init__(self, ray: ModuleType, function: Callable[..., Iterator[Any]], calls: Sequence[tuple]) -> None:
        self._ray = ray
        remote = ray.remote(num_cpus=1, max_retries=0)(function)
        self._live = {k: remote.remote(*call) for k, call in enumerate(calls)}

    @property
    def running(self) -> bool:
        return bool(self._live)

    def poll(self, *, timeout: float) -> list[tuple[int, Any]]:
        """``(call index, item)`` for what is ready within ``timeout`` seconds; a failed task gives
        one ``Failed`` item and is done."""
        ray, got = self._ray, []
        if not self._live:
            return got
        ready, _ = ray.wait(list(self._live.values()), num_returns=1, timeout=timeout, fetch_local=False)
        for k, gen in list(self._live.items()):
            if gen not in ready:
                continue
            try:
                got.append((k, ray.get(next(gen))))
            except StopIteration:
                del self._live[k]
            except ray.exceptions.RayError as exc:
                del self._live[k]
                got.append((k, Failed(_describe(exc))))
        return got

    def cancel(self) -> None:
        """End every task at once (what is running is lost; what arrived stands)."""
        for gen in self._live.values():
            self._ray.cancel(gen, force=True)

    def __enter__(self) -> Streams:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cancel()
        self._live.clear()


def _describe(exc: BaseException) -> str:
    """A Ray error as one line: the task's own exception if it raised, else what happened to it."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException) and not isinstance(cause, type(exc)):
        return f"{type(cause).__name__}: {cause}".splitlines()[0]
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# ---- driver <-> tasks: a stop request out, progress back ------------------------------------------


class _Control:
    """A tiny actor: the driver's stop request, and each job's latest progress (run-episodes done,
    tests counted, the latest test means) as the tasks report it."""

    def __init__(self) -> None:
        self.stop_requested = False
        self.progress: dict[int, tuple[int, int, list[float] | None]] = {}

    def update(self, index: int, done: int, n_tests: int, test: list[float] | None) -> bool:
        self.progress[index] = (done, n_tests, test)
        return self.stop_requested

    def stop(self) -> None:
        self.stop_requested = True

    def take(self) -> dict[int, tuple[int, int, list[float] | None]]:
        progress, self.progress = self.progress, {}
        return progress


def control(ray: ModuleType) -> Any:
    """A new control actor (no CPU of its own, so it never waits for one)."""
    return ray.remote(num_cpus=0)(_Control).remote()
