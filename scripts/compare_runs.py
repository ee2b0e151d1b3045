"""Compare two run folders array by array: the reproducibility contract.

    python scripts/compare_runs.py runs/a runs/b

File hashes differ between identical runs (headers record when a run started and the command);
the arrays do not. Every ``.npz`` of the first folder (metrics, policies, checkpoint) is compared
with the same file of the second, every array bit for bit (NaN equal to NaN); the headers are
ignored. Prints one line per file and exits 0 when all are equal, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from gvdn.checkpoint import META_KEY
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError


def arrays(path: Path) -> dict[str, np.ndarray]:
    """A project ``.npz``'s arrays without its header, never unpickled."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files if k != META_KEY}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise GvdnError(f"cannot read {path}: {exc}") from None


def differences(a: Path, b: Path) -> list[str]:
    """What differs between the arrays of two ``.npz`` files (empty: bit-identical)."""
    xa, xb = arrays(a), arrays(b)
    out = [f"{k}: only in {a if k in xa else b}" for k in sorted(set(xa) ^ set(xb))]
    for k in sorted(set(xa) & set(xb)):
        if xa[k].dtype != xb[k].dtype or xa[k].shape != xb[k].shape:
            out.append(f"{k}: {xa[k].dtype}{list(xa[k].shape)} vs {xb[k].dtype}{list(xb[k].shape)}")
        elif not np.array_equal(xa[k], xb[k], equal_nan=xa[k].dtype.kind in "fc"):
            out.append(f"{k}: values differ")
    return out


def run(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="compare_runs.py", description=__doc__.splitlines()[0])
    p.add_argument("first")
    p.add_argument("second")
    args = p.parse_args(argv)
    first, second = Path(args.first), Path(args.second)
    for folder in (first, second):
        if not folder.is_dir():
            raise GvdnError(f"{folder} is not a run folder")
    files = sorted(f.relative_to(first) for f in first.rglob("*.npz"))
    if not files:
        raise GvdnError(f"no .npz files in {first}")
    bad = 0
    for rel in files:
        other = second / rel
        diff = ["missing"] if not other.is_file() else differences(first / rel, other)
        bad += bool(diff)
        print(f"{'equal  ' if not diff else 'DIFFERS'} {rel}" + (f": {'; '.join(diff)}" if diff else ""))
    print(f"{len(files) - bad} of {len(files)} file(s) bit-identical")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
