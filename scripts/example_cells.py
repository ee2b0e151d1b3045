"""Write an example ``cells.csv``: each open cell's centre as a lab would measure it on each robot's map.

The map is the grid turned by ``--rotation`` degrees and moved by ``--offset`` metres, measured with
``--noise`` metres of Gaussian error per axis, so the hand-off can be tried without a lab:

    python scripts/example_cells.py --out cells.csv
    fit-layout --measured cells.csv --out lab.toml      # recovers about 10 deg and (1.0, 0.5) m

A lab measures the same thing: for each robot, the map x, y (m) where that robot stands at the centre
of each open cell (row 0 is the north row, column 0 the west column; the 15 open cells are the two
3 x 2 rooms and the 3-cell corridor between them). Three non-collinear cells per frame are the
minimum; all 15 average out the noise.
"""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from gvdn.checkpoint import atomic_write_text, check_output_file
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES
from gvdn_lab.layout import GridLayout, MapFrame


def example_cells(*, rotation_deg: float, offset: tuple[float, float], noise: float, seed: int,
                  n_robots: int = 4) -> str:
    """The CSV text: header ``robot,row,col,x,y``, then every open cell of each robot."""
    cells, nominal = GridLayout().cell_centres()
    frame, rng = MapFrame(rotation_deg=rotation_deg, translation=offset), np.random.default_rng(seed)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["robot", "row", "col", "x", "y"])
    for robot in AGENT_NAMES[:n_robots]:
        measured = frame.apply(nominal) + rng.normal(0.0, noise, nominal.shape)
        writer.writerows([robot, r, c, f"{x:.4f}", f"{y:.4f}"] for (r, c), (x, y) in zip(cells, measured, strict=True))
    return out.getvalue()


def run(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="example_cells.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="the CSV to write")
    p.add_argument("--rotation", type=float, default=10.0, help="map rotation, degrees (default 10)")
    p.add_argument("--offset", type=float, nargs=2, default=(1.0, 0.5), metavar=("X", "Y"),
                   help="map translation, m (default 1.0 0.5)")
    p.add_argument("--noise", type=float, default=0.02, help="measurement noise per axis, m (default 0.02)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (it may hold real measurements)")
    args = p.parse_args(argv)
    if args.seed < 0:
        raise GvdnError(f"--seed must be >= 0, got {args.seed}")
    if os.path.lexists(args.out) and not args.force:
        raise GvdnError(f"--out {args.out} exists (real measurements?): choose another name, or pass --force")
    values = (args.rotation, *args.offset, args.noise)
    if not all(math.isfinite(v) for v in values) or max(abs(v) for v in values[1:]) > 1000 or args.noise < 0:
        raise GvdnError("--rotation, --offset and --noise must be finite, the offset and noise within 1000 m "
                        "and the noise >= 0")
    check_output_file(args.out, what=f"--out {args.out}")
    atomic_write_text(args.out, example_cells(rotation_deg=args.rotation, offset=tuple(args.offset),
                                              noise=args.noise, seed=args.seed))
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
