"""Safe files: the one place where the package's files are read and written (the generic layer is the lab
side's ``gvdn_lab.safe_files``, re-exported here; this module adds TOML, npz checkpoints and folder locks).

- Reading: ``open_regular`` / ``read_bytes_file`` / ``read_text_file`` / ``read_json_file`` take
  regular files only (a FIFO, a device such as ``/dev/zero``, a socket or a folder is refused
  before it is opened, and the open never blocks), size-capped, and, for a file in an output
  folder, never through a symbolic link. ``parse_json`` / ``parse_toml`` make bad or absurdly
  nested text one ``GvdnError`` line.
- Writing: ``atomic_write_*`` and ``save_npz`` write a temporary file that replaces the target only
  when complete, so an interrupted run never leaves a half-written file behind; a target that
  exists must be a regular file (``check_output_file``: a link, a device or a FIFO is refused,
  never replaced or written through). ``open_append`` appends the same way. ``folder_lock`` holds
  an output folder for one process and refuses one holding links or special files.
- Loading never executes code (``allow_pickle=False``; the header is plain JSON).
"""

from __future__ import annotations

import io
import json
import os
import tomllib
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.errors import GvdnError
from gvdn_lab.safe_files import (  # noqa: F401 (re-exported: the project's one safe-file layer)
    MAX_INPUT_BYTES,
    MAX_JSON_BYTES,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_output_file,
    check_output_tree,
    file_kind,
    folder_lock,
    make_output_folder,
    open_append,
    open_regular,
    parse_json,
    parse_reason,
    read_bytes_file,
    read_json_file,
    read_text_file,
    sha256_file,
)

META_KEY = "__meta__"
FORMAT = "gvdn"


def parse_toml(text: str, *, what: str) -> dict[str, Any]:
    """``tomllib.loads``, with bad or absurdly nested TOML as one ``GvdnError`` line naming ``what``."""
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more digits than Python converts
        raise GvdnError(f"{what} is not valid TOML: {parse_reason(exc)}") from None
    except RecursionError:
        raise GvdnError(f"{what} is not valid TOML: nested too deeply") from None


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], *, kind: str,
             compress: bool = True) -> None:
    """Save ``arrays`` plus a JSON ``meta`` header (tagged with ``kind``) atomically."""
    header = {"format": FORMAT, "kind": kind, **meta}
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload[META_KEY] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **payload)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path: str | Path, *, kind: str, header_only: bool = False,
             follow_links: bool = True) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Load a file written by ``save_npz``; a missing, corrupted, foreign or non-regular file (``open_regular``;
    ``follow_links=False`` for a file in an output folder) raises ``GvdnError``.

    ``header_only`` reads just the JSON header (arrays come back empty): cheap on a big checkpoint.
    """
    path = Path(path)
    if not os.path.lexists(path):
        raise GvdnError(f"no such file: {path}")
    try:
        with open_regular(path, what=f"gvdn {kind} file", follow_links=follow_links) as f, \
                np.load(f, allow_pickle=False) as archive:
            names = [META_KEY] if header_only and META_KEY in archive.files else archive.files
            arrays = {k: archive[k] for k in names}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error) as exc:
        if isinstance(exc, GvdnError):
            raise
        raise GvdnError(f"corrupted or unreadable file {path}: {exc}") from None
    if META_KEY not in arrays:
        raise GvdnError(f"{path} is not a gvdn {kind} file (no header)")
    meta = parse_json(arrays.pop(META_KEY).tobytes(), what=f"header in {path}")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise GvdnError(f"{path} is not a gvdn file")
    if meta.get("kind") != kind:
        raise GvdnError(f"{path} is a gvdn {meta.get('kind')} file, expected a {kind} file")
    return arrays, meta
