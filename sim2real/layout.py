"""Layout files: the ``--layout`` TOML read into a ``gvdn_lab.layout.GridLayout`` (its format is
documented there), through the project's bounded, regular-file-only reader."""

from __future__ import annotations

from pathlib import Path

from gvdn.checkpoint import MAX_INPUT_BYTES, parse_toml, read_bytes_file
from gvdn.errors import GvdnError
from gvdn_lab.facts import DEFAULT_CELL_SIZE
from gvdn_lab.layout import GridLayout, parse_layout


def layout_from(path: str | Path | None, *, cell_size: float | None = None, strict: bool = True) -> GridLayout:
    """The layout the command line asks for: the ``--layout`` file (its cell size overridden by
    ``--cell-size`` when given), else the nominal grid of ``--cell-size`` (default 0.8 m). ``strict``: its measured
    centres within ``gvdn_lab.layout.centre_room`` (what a lab needs; a simulation may drive a worse one)."""
    if path is not None:
        return load_layout(path, cell_size=cell_size, strict=strict)
    return GridLayout(cell_size=DEFAULT_CELL_SIZE if cell_size is None else cell_size)


def load_layout(path: str | Path, *, cell_size: float | None = None, strict: bool = True) -> GridLayout:
    """Read a layout TOML file; ``cell_size`` (from the command line) overrides the file's."""
    path = Path(path)
    data = read_bytes_file(path, what="layout file", max_bytes=MAX_INPUT_BYTES)  # a FIFO or /dev/zero: one line
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GvdnError(f"layout file {path} is not a UTF-8 text file (byte {exc.start}); expected TOML") from None
    doc = parse_toml(text, what=f"layout file {path}")
    if cell_size is not None:
        doc["cell_size"] = cell_size
    return parse_layout(doc, source=str(path), strict=strict)
