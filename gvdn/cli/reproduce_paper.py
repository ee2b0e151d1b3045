"""``reproduce-paper``: the paper's nine Table I columns, 10 seeds each, in one command.

Example: ``reproduce-paper --out results/paper`` (Ctrl-C, then ``--resume``, continues);
``--seeds 2 --episodes 300`` scales it down. Writes table1.md/.csv/.json, orders.csv and
fig3.png, fig4.png, fig5.png into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gvdn.backend import add_backend_flags, check_backend, reach_cluster
from gvdn.checkpoint import atomic_write_json, folder_lock, read_json_file
from gvdn.cli.common import ArgumentParser, add_dataclass_flags, dataclass_overrides, progress_bar, run_cli
from gvdn.config import TrainConfig, as_int
from gvdn.errors import GvdnError
from gvdn.experiment import config_from_overrides
from gvdn.parallel import progress_so_far
from gvdn.provenance import provenance
from gvdn.reproduce import COLUMNS, group_jobs, table_markdown, train_groups, write_report


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="reproduce-paper", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/paper"),
                   help="output folder (default runs/paper; the committed reproduction is results/paper)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per column (paper: 10)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (one per core), or Ray tasks")
    add_backend_flags(p)
    p.add_argument("--resume", action="store_true", help="continue an interrupted reproduction in --out")
    p.add_argument("--report-only", action="store_true", help="only rebuild the table and figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_dataclass_flags(p, TrainConfig, skip=("threads",))
    return p


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.seeds < 1:
        raise GvdnError(f"--seeds must be at least 1, got {args.seeds}")
    if args.workers < 1:
        raise GvdnError(f"--workers must be at least 1, got {args.workers}")
    check_backend(backend=args.backend, ray_address=args.ray_address)
    overrides = dataclass_overrides(args, TrainConfig)
    config = config_from_overrides(TrainConfig(), overrides)
    if (args.resume or args.report_only) and not args.out.is_dir():
        raise GvdnError(f"nothing to {'report' if args.report_only else 'resume'} in {args.out} (no such folder)")
    reach_cluster(backend=args.backend, ray_address=args.ray_address)  # before anything is written
    with folder_lock(args.out):  # a second reproduce-paper on this --out gets one error line
        return _reproduce(args, argv, config, overrides)


def _reproduce(args: argparse.Namespace, argv: list[str] | None, config: TrainConfig, overrides: dict) -> int:
    """Train (or continue) the columns, then write the table and figures."""
    record_path = args.out / "reproduce.json"
    if (args.resume or args.report_only) and record_path.exists():
        # continue with what is stored; explicit options must agree with it
        stored = read_json_file(record_path, follow_links=False)
        try:
            stored_config, stored_seeds = TrainConfig.from_dict(stored["config"]), as_int(stored["seeds"], "seeds")
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise GvdnError(f"corrupted {record_path}: {exc}") from None
        if config_from_overrides(stored_config, overrides) != stored_config or (
                "--seeds" in (argv or sys.argv) and args.seeds != stored_seeds):
            raise GvdnError(f"{args.out} was made with other options; drop them to continue it")
        config, args.seeds = stored_config, stored_seeds
    elif args.report_only:
        raise GvdnError(f"nothing to report in {args.out} (no reproduce.json)")
    elif args.resume:
        raise GvdnError(f"nothing to resume in {args.out} (no reproduce.json)")
    elif not args.resume and record_path.exists():
        raise GvdnError(f"{args.out} already holds a reproduction: pass --resume to continue it")
    total = sum(args.seeds * config.episodes for _ in COLUMNS)
    start = time.perf_counter()
    if not args.report_only:
        if not args.resume:
            atomic_write_json(record_path, {"config": config.to_dict(), "seeds": args.seeds,
                                            "provenance": provenance(argv)})
        done = sum(progress_so_far(group_jobs(args.out, args.seeds), config)) if args.resume else 0
        bar = progress_bar(total=total, initial=done, disable=args.quiet, unit="run-ep", dynamic_ncols=True,
                   smoothing=0.05, desc="reproduce-paper")
        finished = train_groups(args.out, config, seeds=args.seeds, resume=args.resume, workers=args.workers,
                                on_progress=bar.update, backend=args.backend, ray_address=args.ray_address)
        bar.close()
        if not finished:
            print(f"interrupted: checkpoints saved; continue with: reproduce-paper --out {args.out} --resume "
                  "(and the same options)", file=sys.stderr)
            return 130
    seconds = time.perf_counter() - start
    if not args.report_only:  # keep the training time with the record, for later --report-only runs
        record = read_json_file(record_path, follow_links=False)
        record["train_seconds"] = record.get("train_seconds", 0.0) + seconds
        atomic_write_json(record_path, record)
    seconds = read_json_file(record_path, follow_links=False).get("train_seconds")
    scores = write_report(args.out, config, seconds)
    print(table_markdown(scores))
    print(f"\n{len(COLUMNS)} columns x {args.seeds} seeds x {config.episodes} episodes; "
          f"training {'?' if seconds is None else f'{seconds / 60:.1f}'} min; outputs in {args.out}/ "
          "(table1.md, orders.csv, fig3-5.png)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
