"""Safe, atomic files: numpy ``.npz`` archives with a JSON header, and JSON/text writes.

Loading never executes code (``allow_pickle=False``; the header is plain JSON), and
every write goes to a temporary file that replaces the target only when complete, so
an interrupted run never leaves a half-written checkpoint behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import stat
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.errors import GvdnError

META_KEY = "__meta__"
FORMAT = "gvdn"


MAX_JSON_BYTES = 64 * 2**20
"""Cap on a run folder's JSON records (config.json, reproduce.json): far above any real one."""


def read_text_file(path: str | Path, *, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes``, else ``GvdnError``: a device
    (``/dev/zero``), a FIFO (which would block) or a huge file is refused without reading it all."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO must not block the open
    except OSError as exc:
        raise GvdnError(f"cannot read {what} {path}: {exc.strerror}") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise GvdnError(f"{what} {path} is not a regular file")
        try:
            data = f.read(max_bytes + 1)
        except OSError as exc:
            raise GvdnError(f"cannot read {what} {path}: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise GvdnError(f"{what} {path} is larger than {max_bytes // 2**10} KiB")
    try:
        return data.decode()
    except UnicodeDecodeError:
        raise GvdnError(f"{what} {path} is not a text file (not UTF-8)") from None


def parse_json(text: str, *, what: str) -> Any:
    """``json.loads``, with bad or absurdly nested JSON as ``GvdnError``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise GvdnError(f"corrupted {what}: {exc}") from None
    except RecursionError:
        raise GvdnError(f"corrupted {what}: nested too deeply") from None


def read_json_file(path: str | Path, *, what: str | None = None, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """A regular, size-capped JSON file's content; every failure is one ``GvdnError`` line."""
    return parse_json(read_text_file(path, what="file", max_bytes=max_bytes), what=what or str(path))


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes (outputs record the files they came from); unreadable is one line."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise GvdnError(f"cannot read {path}: {exc.strerror or exc}") from None


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private (0600); outputs are for sharing
    except OSError as exc:
        raise GvdnError(f"cannot write {path}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], *, kind: str,
             compress: bool = True) -> None:
    """Save ``arrays`` plus a JSON ``meta`` header (tagged with ``kind``) atomically."""
    header = {"format": FORMAT, "kind": kind, **meta}
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload[META_KEY] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **payload)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path: str | Path, *, kind: str,
             header_only: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Load a file written by ``save_npz``; a missing, corrupted or foreign file raises ``GvdnError``.

    ``header_only`` reads just the JSON header (arrays come back empty): cheap on a big checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise GvdnError(f"{path} is not a regular file" if path.exists() else f"no such file: {path}")
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = [META_KEY] if header_only and META_KEY in archive.files else archive.files
            arrays = {k: archive[k] for k in names}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error) as exc:
        raise GvdnError(f"corrupted or unreadable file {path}: {exc}") from None
    if META_KEY not in arrays:
        raise GvdnError(f"{path} is not a gvdn {kind} file (no header)")
    try:
        meta = json.loads(arrays.pop(META_KEY).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GvdnError(f"corrupted header in {path}: {exc}") from None
    except RecursionError:
        raise GvdnError(f"corrupted header in {path}: nested too deeply") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise GvdnError(f"{path} is not a gvdn file")
    if meta.get("kind") != kind:
        raise GvdnError(f"{path} is a gvdn {meta.get('kind')} file, expected a {kind} file")
    return arrays, meta


@contextlib.contextmanager
def folder_lock(folder: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (its ``.lock`` file, made with the folder if need be) while one
    process writes into it: a second process on the same folder gets one error line instead of mixing
    two runs. The lock goes with the process (the kernel releases it even after SIGKILL); the temporary
    files such a process left behind (``atomic_write_*``) are removed when the lock is taken."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.read(fd, 32).decode("ascii", errors="replace").strip()
            raise GvdnError(f"{folder} is in use by another process{f' (pid {pid})' if pid else ''}: wait for it "
                            "to finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode("ascii"))
        for stale in folder.glob(".*.tmp"):  # half-written files of a process killed mid-write (we hold the lock)
            stale.unlink(missing_ok=True)
        yield
    finally:
        os.close(fd)
