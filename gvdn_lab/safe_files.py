"""Safe files for the lab side and the whole project (the standard library only, Python 3.10 or later):
``gvdn.checkpoint`` re-exports these, so reading and writing files has one implementation.

- Reading: ``open_regular`` / ``read_bytes_file`` / ``read_text_file`` / ``read_json_file`` take regular files
  only (a FIFO, a device such as ``/dev/zero``, a socket or a folder is refused before it is opened, and the
  open never blocks), size-capped, and, for a file in an output folder, never through a symbolic link.
  ``parse_json`` makes bad, duplicated-key or absurdly nested JSON one ``GvdnError`` line.
- Writing: ``atomic_write_*`` write a temporary file that replaces the target only when complete (with the
  umask's permissions), so an interrupted run never leaves a half-written file; a target that exists must be
  a regular file (``check_output_file``: a link, a device or a FIFO is refused, never replaced or written
  through). ``open_append`` appends the same way; ``check_output_tree`` refuses a folder holding links or
  special files; ``make_output_folder`` makes (or takes) an output folder and refuses what is not one;
  ``folder_lock`` holds an output folder for one process.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import json
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gvdn_lab.errors import GvdnError, one_line

MAX_JSON_BYTES = 64 * 2**20
"""Cap on a run folder's JSON records (config.json, reproduce.json): far above any real one."""
MAX_INPUT_BYTES = 2**20
"""Cap on a hand-written input file (a layout, a disturbance level, measured cells): far above any real one."""

# What a path is, for the errors that refuse it (``stat.S_IFMT`` -> words).
_KINDS = {stat.S_IFREG: "a regular file",
          stat.S_IFLNK: "a symbolic link", stat.S_IFDIR: "a folder", stat.S_IFIFO: "a FIFO (named pipe)",
          stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device", stat.S_IFSOCK: "a socket"}


def file_kind(mode: int) -> str:
    """``a symbolic link``, ``a folder``, ``a FIFO (named pipe)``, ... for an ``st_mode``."""
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def _refusal(path: Path, mode: int, what: str) -> GvdnError:
    if stat.S_ISLNK(mode):
        return GvdnError(f"cannot read {what} {path}: it is a symbolic link, not a regular file (files in an "
                         "output folder are never read or written through links)")
    return GvdnError(f"cannot read {what} {path}: it is {file_kind(mode)}, not a regular file")


def open_regular(path: str | Path, *, what: str = "file", follow_links: bool = True,
                 mode: str = "rb") -> io.BufferedIOBase:
    """``path`` opened in binary (``mode`` ``rb``, or ``r+b`` to also write it), if it is a regular file;
    else one ``GvdnError`` line.

    A FIFO, a device (``/dev/zero``), a socket or a folder is refused before it is opened, and the
    open itself never blocks (``O_NONBLOCK``) and is checked again on the descriptor (``fstat``),
    so nothing can swap a FIFO in between. ``follow_links=False`` (files in an output folder) also
    refuses a symbolic link (``O_NOFOLLOW``)."""
    if mode not in ("rb", "r+b"):
        raise ValueError(f"open_regular reads (rb) or updates (r+b), not {mode!r}")
    path = Path(path)
    try:
        st = os.stat(path) if follow_links else os.lstat(path)
    except OSError as exc:
        raise GvdnError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise _refusal(path, st.st_mode, what)
    flags = (os.O_RDONLY if mode == "rb" else os.O_RDWR) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    if not follow_links:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow_links:
            raise _refusal(path, stat.S_IFLNK, what) from None
        raise GvdnError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    f = os.fdopen(fd, mode)
    kind = os.fstat(fd).st_mode
    if not stat.S_ISREG(kind):
        f.close()
        raise _refusal(path, kind, what)
    os.set_blocking(fd, True)  # a regular file: reads and writes as usual
    return f


def read_bytes_file(path: str | Path, *, what: str = "file", max_bytes: int | None = MAX_JSON_BYTES,
                    follow_links: bool = True) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (None: any size), else ``GvdnError``
    (``open_regular`` says what is refused); a file that is too big is refused without reading it."""
    path = Path(path)
    with open_regular(path, what=what, follow_links=follow_links) as f:
        too_big = f"{what} {path} is larger than {(max_bytes or 0) // 2**10} KiB"
        if max_bytes is not None and os.fstat(f.fileno()).st_size > max_bytes:
            raise GvdnError(too_big)
        try:
            data = f.read() if max_bytes is None else f.read(max_bytes + 1)
        except OSError as exc:
            raise GvdnError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if max_bytes is not None and len(data) > max_bytes:
        raise GvdnError(too_big)
    return data


def read_text_file(path: str | Path, *, what: str = "file", max_bytes: int = MAX_JSON_BYTES,
                   follow_links: bool = True) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes``, else ``GvdnError``: a device
    (``/dev/zero``), a FIFO (which would block) or a huge file is refused without reading it all."""
    data = read_bytes_file(path, what=what, max_bytes=max_bytes, follow_links=follow_links)
    try:
        return data.decode()
    except UnicodeDecodeError as exc:
        raise GvdnError(f"{what} {path} is not a text file (not UTF-8, byte {exc.start})") from None


def parse_reason(exc: Exception) -> str:
    """A parser's complaint in one line; Python's integer-digits limit as what it means here."""
    text = one_line(exc)
    return "an integer with more digits than any quantity needs" if "int_max_str_digits" in text else text


def unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are all different (``json`` would silently keep the last of a repeated key)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r:.40} appears twice in one object")
        out[key] = value
    return out


def parse_json(text: str | bytes, *, what: str, **kwargs: Any) -> Any:
    """``json.loads``, with bad JSON (a repeated key, an integer of more digits than Python converts,
    absurd nesting) as one ``GvdnError`` line."""
    kwargs.setdefault("object_pairs_hook", unique_keys)
    try:
        return json.loads(text, **kwargs)
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError, a repeated key, int digits limit
        raise GvdnError(f"corrupted {what}: {parse_reason(exc)}") from None
    except RecursionError:
        raise GvdnError(f"corrupted {what}: nested too deeply") from None


def read_json_file(path: str | Path, *, what: str | None = None, max_bytes: int = MAX_JSON_BYTES,
                   follow_links: bool = True) -> Any:
    """A regular, size-capped JSON file's content; every failure is one ``GvdnError`` line."""
    text = read_text_file(path, what="file", max_bytes=max_bytes, follow_links=follow_links)
    return parse_json(text, what=what or str(path))


def sha256_file(path: str | Path, *, what: str = "file") -> str:
    """Hex sha256 of a regular file's bytes (outputs record the files they came from); else one line."""
    digest = hashlib.sha256()
    with open_regular(path, what=what) as f:
        try:
            for block in iter(lambda: f.read(2**20), b""):
                digest.update(block)
        except OSError as exc:
            raise GvdnError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    return digest.hexdigest()


def check_output_file(path: str | Path, *, what: str | None = None) -> None:
    """Refuse an output path that exists and is not a regular file, looking at the path itself (a link is
    not followed): a symbolic link, a folder, a FIFO, a device or a socket is never replaced or written
    through. An absent path (or one whose folder is missing) passes; the write makes it."""
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise GvdnError(f"cannot write {what or path}: {exc.strerror or exc}") from None
    if stat.S_ISREG(mode):
        return
    if stat.S_ISLNK(mode):
        raise GvdnError(f"cannot write {what or path}: it is a symbolic link; outputs are never written through "
                        "links (remove it, or name the file it points to)")
    raise GvdnError(f"cannot write {what or path}: it is {file_kind(mode)}, not a regular file")


def check_output_tree(folder: str | Path) -> None:
    """Refuse an output folder that holds a symbolic link or a special file (a FIFO, a device, a socket)
    anywhere below it, so no output is ever written through a link, nor into something that is not a
    file. ``folder`` itself may be a link (the user's own choice of where outputs go)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    try:
        tree = list(os.walk(folder, followlinks=False))
    except RecursionError:
        raise GvdnError(f"{folder} holds folders nested too deeply to be an output folder") from None
    for root, dirs, files in tree:
        for name in (*dirs, *files):
            path = Path(root) / name
            try:
                mode = os.lstat(path).st_mode
            except FileNotFoundError:
                continue
            except OSError as exc:
                raise GvdnError(f"cannot read {path}: {exc.strerror or exc}") from None
            if stat.S_ISLNK(mode):
                raise GvdnError(f"{folder} holds a symbolic link, {path}: outputs are never written through "
                                "links; remove it or choose another --out")
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise GvdnError(f"{folder} holds {path}, {file_kind(mode)}: an output folder holds only files "
                                "and folders; remove it or choose another --out")


def open_append(path: str | Path) -> io.TextIOWrapper:
    """``path`` opened for appending text (made if absent), never through a link (``O_NOFOLLOW``) and
    never blocking on a FIFO; anything but a regular file is one ``GvdnError`` line."""
    path = Path(path)
    check_output_file(path)
    flags = (os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            check_output_file(path)  # a link made since: the same one line
        raise GvdnError(f"cannot write {path}: {exc.strerror or exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise GvdnError(f"cannot write {path}: it is {file_kind(mode)}, not a regular file")
    os.set_blocking(fd, True)
    return open(fd, "a", encoding="utf-8")  # the caller closes it


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``.

    An existing ``path`` must be a regular file (``check_output_file``): a link, a device or a FIFO
    is refused, never replaced. The temporary file is made with ``O_EXCL`` (never through a link),
    and the rename replaces the name itself, so nothing outside the folder is ever written."""
    path = Path(path)
    check_output_file(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise GvdnError(f"cannot write {path}: {exc.strerror}") from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private (0600); outputs are for sharing
    except OSError as exc:
        os.close(fd)
        Path(tmp).unlink(missing_ok=True)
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


def make_output_folder(folder: str | Path, *, what: str = "--out", exclusive: bool = False) -> Path:
    """``folder`` made if absent (with its parents), or taken as it is when it is a folder (``exclusive``: it must
    not exist yet, so two processes never share it); a file, a FIFO, a device, a dangling link or a folder that
    cannot be written is one ``GvdnError`` line."""
    folder = Path(folder)
    try:
        mode = os.lstat(folder).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise GvdnError(f"cannot write {what} {folder}: {exc.strerror or exc}") from None
    if mode is not None:
        if exclusive:
            raise GvdnError(f"{what} {folder} exists already")
        if stat.S_ISLNK(mode) and not folder.is_dir():
            raise GvdnError(f"cannot write {what} {folder}: it is a symbolic link to nothing (a dangling link)")
        if not folder.is_dir():
            raise GvdnError(f"cannot write {what} {folder}: it is {file_kind(mode)}, not a folder")
    else:
        try:
            folder.parent.mkdir(parents=True, exist_ok=True)
            folder.mkdir()
        except FileExistsError:
            if exclusive:
                raise GvdnError(f"{what} {folder} exists already") from None
        except OSError as exc:
            raise GvdnError(f"cannot make {what} {folder}: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise GvdnError(f"cannot write {what} {folder}: permission denied (a read-only folder)")
    return folder


@contextlib.contextmanager
def folder_lock(folder: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (its ``.lock`` file, made with the folder if need be) while one
    process writes into it: a second process on the same folder gets one error line instead of mixing
    two runs. The lock goes with the process (the kernel releases it even after SIGKILL); the temporary
    files such a process left behind (``atomic_write_*``) are removed when the lock is taken. A ``.lock``
    that is a link or not a regular file, and a folder holding a link or a special file anywhere
    (``check_output_tree``), are refused with one line."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise GvdnError(f"--out {folder} is a file, not a folder") from None
    except OSError as exc:
        raise GvdnError(f"cannot write {folder}: {exc.strerror or exc}") from None
    lock = folder / ".lock"
    check_output_file(lock)  # a link or a FIFO planted as the lock is refused, never followed or opened
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(lock, flags, 0o644)
    except OSError as exc:
        raise GvdnError(f"cannot lock {folder}: {lock}: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise GvdnError(f"cannot lock {folder}: {lock} is {file_kind(mode)}, not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.read(fd, 32).decode("ascii", errors="replace").strip()
            raise GvdnError(f"{folder} is in use by another process{f' (pid {pid})' if pid else ''}: wait for it "
                            "to finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode("ascii"))
        for stale in folder.glob(".*.tmp"):  # half-written files of a process killed mid-write (we hold the lock)
            if stale.is_symlink() or stale.is_file():  # never a folder someone keeps under such a name
                stale.unlink(missing_ok=True)
        check_output_tree(folder)  # no output of this process goes through a link planted in the folder
        yield
    finally:
        os.close(fd)
