"""``fit-layout``: fit the grid -> map transform(s) to measured cell centres and write a layout TOML.

    fit-layout --measured cells.csv [--per-robot] [--similarity] [--threshold 0.05]
               [--cell-size 0.8] [--origin X,Y] --out lab.toml

The paper's lab measured each cell's coordinates on each robot's SLAM map. Given those
measurements (CSV columns ``robot,row,col,x,y``, map metres), this fits by least squares the
transform ``map = s * R(theta) * grid + t`` (one shared frame, or one per robot with
``--per-robot``; rigid unless ``--similarity``), prints it with every cell's residual, flags the
residuals above ``--threshold``, and writes the frame(s) and the measured cells as a layout
file for ``rollout-physics --layout``. Bad input: one ``error:`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import math
import os
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import MAX_INPUT_BYTES, atomic_write_text, check_output_file, read_bytes_file
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES, is_open
from gvdn_lab.facts import CALIBRATION_TOLERANCE, DEFAULT_CELL_SIZE
from gvdn_lab.layout import MAX_COORDINATE, SHARED, GridLayout, MapFrame, parse_layout

COLUMNS = ("robot", "row", "col", "x", "y")
DEFAULT_THRESHOLD = CALIBRATION_TOLERANCE


@dataclass(frozen=True)
class Measurement:
    """One robot's map coordinates (m) of one open cell's centre."""

    robot: str
    row: int
    col: int
    x: float
    y: float


def read_measurements(path: str | Path) -> list[Measurement]:
    """Read and validate a measurements CSV (header ``robot,row,col,x,y`` in any order)."""
    path = Path(path)
    data = read_bytes_file(path, what="measurements file", max_bytes=MAX_INPUT_BYTES)  # a FIFO, /dev/zero: one line
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise GvdnError(f"measurements file {path} is not a UTF-8 text file (byte {exc.start}); expected CSV") from None
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise GvdnError(f"measurements file {path} is not valid CSV: {exc}") from None
    numbered = [(k, row) for k, row in enumerate(rows, start=1) if any(cell.strip() for cell in row)]
    if not numbered:
        raise GvdnError(f"measurements file {path} is empty; expected a header {','.join(COLUMNS)} and one row a cell")
    header = [name.strip().lower() for name in numbered[0][1]]
    if sorted(header) != sorted(COLUMNS):
        raise GvdnError(f"{path}: bad header {numbered[0][1]}; expected the columns {','.join(COLUMNS)}")
    out: list[Measurement] = []
    seen: dict[tuple[str, int, int], int] = {}
    for line, row in numbered[1:]:
        where = f"{path}:{line}"
        if len(row) != len(COLUMNS):
            raise GvdnError(f"{where}: expected {len(COLUMNS)} values ({','.join(COLUMNS)}), got {len(row)}")
        value = dict(zip(header, (cell.strip() for cell in row), strict=True))
        robot = value["robot"].lower()
        if robot not in AGENT_NAMES:
            raise GvdnError(f"{where}: unknown robot {value['robot']!r}; expected one of {list(AGENT_NAMES)}")
        r, c = (_integer(value[k], f"{where}: {k}") for k in ("row", "col"))
        if not is_open(r, c):
            raise GvdnError(f"{where}: cell ({r}, {c}) is a wall or off the 3x7 grid")
        x, y = (_finite(value[k], f"{where}: {k}") for k in ("x", "y"))
        key = (robot, r, c)
        if key in seen:
            raise GvdnError(f"{where}: {robot}'s cell ({r}, {c}) is measured twice (also on line {seen[key]})")
        seen[key] = line
        out.append(Measurement(robot, r, c, x, y))
    if not out:
        raise GvdnError(f"measurements file {path} is empty: a header but no measured cells")
    return out


def _integer(text: str, where: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise GvdnError(f"{where}: expected an integer, got {text!r}") from None


def _finite(text: str, where: str) -> float:
    """A map coordinate: finite and within ``MAX_COORDINATE`` m of zero (the bound ``origin`` has)."""
    try:
        value = float(text)
    except ValueError:
        raise GvdnError(f"{where}: expected a number of metres, got {text!r:.40}") from None
    if not math.isfinite(value):
        raise GvdnError(f"{where}: expected a finite number of metres, got {text!r:.40}")
    if abs(value) > MAX_COORDINATE:
        raise GvdnError(f"{where}: {value:.4g} m is not within {MAX_COORDINATE:g} m of the map's origin "
                        "(wrong units?)")
    return value


def fit_frame(grid: np.ndarray, mapped: np.ndarray, *, similarity: bool = False) -> MapFrame:
    """The least-squares ``MapFrame`` taking grid points (N, 2) to map points (N, 2).

    Closed form (Umeyama 1991): a proper rotation (never a reflection), the translation, and
    with ``similarity`` the scale too. The points must not be collinear (the caller checks).
    """
    mu_g, mu_m = grid.mean(axis=0), mapped.mean(axis=0)
    g, m = grid - mu_g, mapped - mu_m
    u, sv, vt = np.linalg.svd(m.T @ g / len(grid))
    d = np.diag([1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / (g**2).sum(axis=1).mean()) if similarity else 1.0
    t = mu_m - scale * rot @ mu_g
    return MapFrame(rotation_deg=math.degrees(math.atan2(rot[1, 0], rot[0, 0])),
                    translation=(float(t[0]), float(t[1])), scale=scale)


@dataclass(frozen=True)
class LayoutFit:
    """The fitted frame(s) (``"*"`` = shared), the measurements and their residuals."""

    cell_size: float
    origin: tuple[float, float]
    frames: dict[str, MapFrame]
    measurements: list[Measurement]
    residuals: np.ndarray
    """(N,) m, in map units: |measured - frame(nominal centre)|, in measurement order."""
    similarity: bool = False
    source: str = "measurements"

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))

    def layout(self) -> GridLayout:
        """The layout: the frames plus the measured cells as calibration tables (map frame), validated
        as a layout file is (a cell more than half a cell from its nominal centre is refused)."""
        robots: dict[str, dict[str, list[float]]] = {}
        for m in self.measurements:
            robots.setdefault(m.robot, {})[f"{m.row},{m.col}"] = [m.x, m.y]
        doc: dict[str, Any] = {"cell_size": self.cell_size, "origin": list(self.origin), "robots": robots,
                               "frames": {r: f.to_dict() for r, f in self.frames.items() if r != SHARED}}
        if SHARED in self.frames:
            doc["frame"] = self.frames[SHARED].to_dict()
        return parse_layout(doc, source=self.source)


def fit_layout(measurements: Sequence[Measurement], *, per_robot: bool = False, similarity: bool = False,
               cell_size: float = DEFAULT_CELL_SIZE, origin: tuple[float, float] = (0.0, 0.0),
               source: str = "measurements") -> LayoutFit:
    """Fit one grid -> map frame to all ``measurements``, or one per robot; each needs >= 3 non-collinear cells."""
    grid_layout = GridLayout(cell_size=cell_size, origin=origin)
    groups: dict[str, list[int]] = {}
    for k, m in enumerate(measurements):
        groups.setdefault(m.robot if per_robot else SHARED, []).append(k)
    if not groups:
        raise GvdnError(f"{source}: no measured cells to fit")
    grid = np.array([grid_layout.nominal(m.row, m.col) for m in measurements]).reshape(-1, 2)
    mapped = np.array([(m.x, m.y) for m in measurements], dtype=float).reshape(-1, 2)
    frames: dict[str, MapFrame] = {}
    for key, idx in groups.items():
        what = "the shared frame" if key == SHARED else f"{key}'s frame"
        cells = {(measurements[k].row, measurements[k].col) for k in idx}
        if len(cells) < 3:
            raise GvdnError(f"{source}: {what} needs at least 3 measured cells, got {len(cells)}")
        spread = np.linalg.svd(grid[idx] - grid[idx].mean(axis=0), compute_uv=False)
        if spread[-1] < 1e-6 * cell_size:
            raise GvdnError(f"{source}: {what}'s cells {sorted(cells)} are collinear; measure cells off that line too")
        try:
            frames[key] = fit_frame(grid[idx], mapped[idx], similarity=similarity)
        except GvdnError as exc:
            raise GvdnError(f"{source}: {what} as fitted is implausible: {exc} (wrong units or cells?)") from None
    predicted = np.array([frames[m.robot if per_robot else SHARED].apply(g)
                          for m, g in zip(measurements, grid, strict=True)])
    residuals = np.hypot(*(mapped - predicted).T)
    return LayoutFit(cell_size=cell_size, origin=(float(origin[0]), float(origin[1])), frames=frames,
                     measurements=list(measurements), residuals=residuals, similarity=similarity, source=source)


def format_fit(fit: LayoutFit, *, threshold: float) -> tuple[str, int]:
    """The printed report (transforms, every cell's residual, the RMS) and how many residuals exceed ``threshold``."""
    kind = "similarity" if fit.similarity else "rigid"
    lines = [f"fitted grid -> map ({kind}): map = scale * R(rotation) * grid + translation"]
    for key, f in fit.frames.items():
        name = "shared" if key == SHARED else key
        lines.append(f"  {name:<7} rotation {f.rotation_deg:+9.4f} deg   translation [{f.translation[0]:+.4f}, "
                     f"{f.translation[1]:+.4f}] m   scale {f.scale:.5f}")
    lines.append(f"  {'robot':<7} {'cell':<7} {'map x':>9} {'map y':>9} {'residual':>9}")
    flagged = 0
    for m, res in zip(fit.measurements, fit.residuals, strict=True):
        mark = ""
        if res > threshold:
            flagged += 1
            mark = f"  <-- ABOVE {threshold * 1000:g} mm"
        lines.append(f"  {m.robot:<7} {f'({m.row},{m.col})':<7} {m.x:9.4f} {m.y:9.4f} {res * 1000:6.1f} mm{mark}")
    lines.append(f"RMS residual {fit.rms * 1000:.1f} mm over {len(fit.measurements)} cells; "
                 f"{flagged} above the {threshold * 1000:g} mm threshold" + (" (marked <--)" if flagged else ""))
    return "\n".join(lines), flagged


def _origin(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, got {text!r}")
    return x, y


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="fit-layout",
        description="Fit the grid -> map transform to cell centres measured on the robots' maps and write a layout "
        "TOML for rollout-physics --layout.",
    )
    p.add_argument("--measured", required=True, help="CSV with the header robot,row,col,x,y (map metres)")
    p.add_argument("--out", required=True, help="layout TOML to write")
    p.add_argument("--per-robot", action="store_true", help="fit one frame per robot (each has its own map)")
    p.add_argument("--similarity", action="store_true", help="fit a scale too (default: rigid)")
    p.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                   help=f"flag residuals above this many metres (default {DEFAULT_THRESHOLD:g})")
    p.add_argument("--cell-size", type=float, default=DEFAULT_CELL_SIZE,
                   help=f"grid cell size in metres (default {DEFAULT_CELL_SIZE:g})")
    p.add_argument("--origin", type=_origin, default=(0.0, 0.0), help="grid x,y of cell (0, 0) (default 0,0)")
    p.add_argument("--force", action="store_true", help="replace an --out that fit-layout did not write")
    return p


_DIGEST = "# sha256 of the rest of this file: "


def _body_digest(text: str) -> str:
    """The sha256 of a layout file's text less its digest line: the layout and every comment of its header."""
    kept = [line for line in text.splitlines(keepends=True) if not line.startswith(_DIGEST)]
    return hashlib.sha256("".join(kept).encode("utf-8")).hexdigest()


def _written_by_fit_layout(path: str) -> bool:
    """Whether the file at ``path`` is a layout fit-layout wrote and nobody edited since (a refit may replace it):
    its header names fit-layout and carries the sha256 of the rest of the file (header comments included),
    which still matches. A forged header with a correct digest passes: this guards against mistakes, not
    against someone who sets out to lose their own file."""
    try:
        text = read_bytes_file(path, what="--out", max_bytes=MAX_INPUT_BYTES).decode("utf-8")
    except (GvdnError, UnicodeDecodeError):
        return False
    head = [line for line in text.splitlines() if line.startswith("#")]
    recorded = [line[len(_DIGEST):] for line in head if line.startswith(_DIGEST)]
    return text.startswith("# written by: fit-layout ") and recorded == [_body_digest(text)]


def _printable(text: str) -> str:
    return "".join(ch if ch.isprintable() else f"\\x{ord(ch):02x}" for ch in text)


def run(argv: list[str] | None = None) -> int:
    """``fit-layout`` itself; bad input raises ``GvdnError``, which ``main`` turns into one line and 2."""
    args = build_parser().parse_args(argv)
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise GvdnError(f"--threshold must be a positive number of metres, got {args.threshold}")
    if not args.out.strip():
        raise GvdnError("--out must name a file")
    if Path(args.out).resolve() == Path(args.measured).resolve():
        raise GvdnError(f"--out {args.out} is the measurements file; write the layout elsewhere")
    if os.path.isdir(args.out) and not os.path.islink(args.out):
        raise GvdnError(f"--out {args.out} is a folder; name the layout file to write, e.g. "
                        f"{os.path.join(args.out, 'lab.toml')}")
    check_output_file(args.out, what=f"--out {args.out}")  # a link, a device or a FIFO: refused, never replaced
    if os.path.lexists(args.out) and not args.force and not _written_by_fit_layout(args.out):
        raise GvdnError(f"--out {args.out} exists and fit-layout did not write it, or it was edited since: "
                        "choose another name, or pass --force")
    GridLayout(cell_size=args.cell_size)  # refuses a bad --cell-size before reading
    if not os.path.lexists(args.measured):
        raise GvdnError(f"--measured {args.measured}: no such file (measure each robot's cell centres on its map, "
                        f"or, to try without a lab: python scripts/example_cells.py --out {args.measured})")
    fit = fit_layout(read_measurements(args.measured), per_robot=args.per_robot, similarity=args.similarity,
                     cell_size=args.cell_size, origin=args.origin, source=args.measured)
    report, flagged = format_fit(fit, threshold=args.threshold)
    print(report)
    layout = fit.layout()
    command = _printable(shlex.join(["fit-layout", *(sys.argv[1:] if argv is None else argv)]))
    frames = "per-robot frames" if args.per_robot else "shared frame"
    comment = (f"written by: {command}\n{'similarity' if args.similarity else 'rigid'} grid -> map {frames} fitted to "
               f"{len(fit.measurements)} measured cells; RMS residual {fit.rms * 1000:.1f} mm, "
               f"{flagged} above {args.threshold * 1000:g} mm")
    text = layout.to_toml(comment)
    lines = text.splitlines(keepends=True)
    k = len(comment.splitlines())  # the digest line closes the header
    atomic_write_text(args.out, "".join([*lines[:k], f"{_DIGEST}{_body_digest(text)}\n", *lines[k:]]))
    print(f"wrote {args.out}" + (f" ({flagged} residual(s) flagged: re-measure those cells?)" if flagged else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
