"""``train-grid``: train VDN / G-VDN on Switch for several seeds (and networks) at once.

Example: ``train-grid --graph fig2b --seeds 10 --out runs/fig2b``; Ctrl-C saves a
checkpoint, ``train-grid --out runs/fig2b --resume`` continues to the same final result.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gvdn.backend import add_backend_flags, check_backend, reach_cluster
from gvdn.checkpoint import folder_lock
from gvdn.cli.common import ArgumentParser, add_dataclass_flags, dataclass_overrides, progress_bar, run_cli
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError
from gvdn.experiment import (
    RunFolder,
    config_differences,
    config_from_overrides,
    format_summary,
    summarize,
    train_folder,
)
from gvdn.parallel import progress_so_far, shard_jobs, train_sharded
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from gvdn.trainer import BatchTrainer, Run, check_memory


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="train-grid", description=__doc__.split("\n\n")[0])
    p.add_argument("--graph", nargs="+", metavar="NET",
                   help="required (unless --resume): relational network(s): a preset (fig2a..fig2i), a .toml/.json "
                        "file, or edges like 'R->B, R->R:0.5, B->B'; several networks must have the same agent count")
    p.add_argument("--seeds", type=int, help="seeds per network (default 10)")
    p.add_argument("--seed-base", type=int, help="first seed (default 0)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<first graph>)")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S",
                   help="seconds between checkpoints (default 60)")
    p.add_argument("--workers", type=int, metavar="K",
                   help="processes, one per core (default 1): the runs are split into K shard-k folders trained "
                        "side by side and merged into --out at the end, with the same results as one process")
    add_backend_flags(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_dataclass_flags(p, TrainConfig)
    return p


def _safe_name(spec: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in Path(spec).stem)[:40] or "run"


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    overrides = dataclass_overrides(args, TrainConfig)
    if not (args.checkpoint_every > 0):
        raise GvdnError(f"--checkpoint-every must be a positive number of seconds, got {args.checkpoint_every}")
    if args.workers is not None and args.workers < 1:
        raise GvdnError(f"--workers must be at least 1, got {args.workers}")
    check_backend(backend=args.backend, ray_address=args.ray_address)
    shards = 1
    if args.resume:
        if args.out is None:
            raise GvdnError("--resume needs --out (the run folder to continue)")
        given = [flag for flag, value in (("--graph", args.graph), ("--seeds", args.seeds),
                                          ("--seed-base", args.seed_base)) if value is not None]
        if given:
            raise GvdnError(f"--resume continues the runs stored in {args.out}; drop {', '.join(given)}")
        stored = RunFolder(args.out).read_config()
        runs, shards = stored.runs, stored.shards
        config = config_from_overrides(stored.config, overrides)
        if config != stored.config:
            diff = config_differences(stored.config.to_dict(), config, saved_as="stored")
            raise GvdnError(f"{args.out} was made with another config ({diff}); drop those options")
        if shards == 1 and (args.workers or 1) > 1:
            raise GvdnError(f"{args.out} was started in one process; resume it without --workers")
    else:
        if not args.graph:
            raise GvdnError("--graph is required (a preset such as fig2b, a network file, or edges like 'R->B')")
        seeds = 10 if args.seeds is None else args.seeds
        seed_base = 0 if args.seed_base is None else args.seed_base
        if seeds < 1:
            raise GvdnError(f"--seeds must be at least 1, got {seeds}")
        if seed_base < 0:
            raise GvdnError(f"--seed-base must be >= 0, got {seed_base}")
        if len(set(args.graph)) != len(args.graph):
            raise GvdnError("the same --graph is given twice")
        config = config_from_overrides(TrainConfig(), overrides)
        networks = [RelationalNetwork.parse(g) for g in args.graph]
        # a network file is labelled by its name; an edge string by itself (to_string), a preset by its name
        networks = [n if n.label or "->" in g else RelationalNetwork(n.weights, n.names, label=_safe_name(g),
                                                                      warn=False)
                    for n, g in zip(networks, args.graph, strict=True)]
        if len({n.n_agents for n in networks}) > 1:
            raise GvdnError("all --graph networks of one batch must have the same number of agents")
        if len(set(networks)) != len(networks):
            raise GvdnError("two --graph values describe the same network")
        labels = [n.label for n in networks]
        networks = [n if n.label is None or labels.count(n.label) == 1 else
                    RelationalNetwork(n.weights, n.names, label=f"{n.label}-{k}", warn=False)
                    for k, n in enumerate(networks)]
        check_memory(config, len(networks) * seeds, networks[0].n_agents)  # before building the run list
        runs = [Run(net, seed_base + s) for net in networks for s in range(seeds)]
        shards = min(args.workers or 1, len(runs))
    if args.backend == "ray" and shards == 1:
        raise GvdnError(f"{args.out} was started in one process; resume it without --backend ray" if args.resume
                        else "--backend ray runs the --workers K shard folders as Ray tasks: give --workers 2 or more")
    out = args.out or Path("runs") / _safe_name(args.graph[0])
    if not args.resume and RunFolder(out).holds_run:
        raise GvdnError(f"{out} already holds a run: pass --resume to continue it or choose another --out")
    argv_used = sys.argv[1:] if argv is None else argv
    if args.resume and not out.is_dir():
        raise GvdnError(f"nothing to resume in {out} (no such folder)")
    reach_cluster(backend=args.backend, ray_address=args.ray_address)  # before anything is written
    with folder_lock(out):  # a second train-grid on this --out gets one error line
        if shards > 1:
            return _train_sharded(args, out, config, runs, shards, argv_used,
                                  resumed_from=stored.provenance if args.resume else None)
        return _train_one(args, out, config, runs, argv_used)


def _train_one(args: argparse.Namespace, out: Path, config: TrainConfig, runs: list[Run],
               argv_used: list[str]) -> int:
    """Train the runs in this process, with a progress bar; the summary table at the end."""

    names = runs[0].network.names
    bars: list[tqdm] = []  # made on the first episode, so input errors print without a bar

    def on_episode(trainer: BatchTrainer) -> None:
        if not bars:  # starts where a resumed checkpoint was
            bars.append(progress_bar(total=config.episodes, initial=trainer.episode - 1, disable=args.quiet, unit="ep",
                             dynamic_ncols=True, desc=f"{len(runs)} run(s)"))
        bar = bars[0]
        bar.update(1)
        if trainer.episode % trainer.config.test_every == 0:
            test = trainer.metrics["test_rewards"][:, trainer.episode // trainer.config.test_every - 1].mean(axis=0)
            bar.set_postfix_str(f"eps {trainer.config.epsilon(trainer.episode - 1):.2f} | test "
                                + " ".join(f"{n[0].upper()} {x:+.2f}" for n, x in zip(names, test, strict=True)))

    try:
        result = train_folder(out, config, runs, resume=args.resume, checkpoint_every_s=args.checkpoint_every,
                              argv=argv_used, on_episode=on_episode)
    finally:
        for bar in bars:
            bar.close()
    if result.interrupted:
        print(f"interrupted at episode {result.trainer.episode}: checkpoint saved in {RunFolder(out).checkpoint}\n"
              f"continue with: train-grid --out {out} --resume", file=sys.stderr)
        return 130
    print(format_summary(summarize(result.results)))
    rate = len(runs) * result.episodes_trained / max(result.seconds, 1e-9)
    now = "" if result.episodes_trained == config.episodes else f", {result.episodes_trained} of them after the resume,"
    print(f"\n{len(runs)} run(s) x {config.episodes} episodes{now} in {result.seconds:.0f} s "
          f"({rate:.0f} run-episodes/s); outputs in {out}/")
    print(_next_steps(out, runs[0].network.label))
    return 0


def _next_steps(out: Path, label: str | None) -> str:
    """Where the policies are and how to drive the robots with one."""
    return (f"policies: {out}/policies/run-K.npz (K = 0..); drive the robots with one:\n"
            f"  rollout-physics --policy {out}/policies/run-0.npz" + (f" --graph {label}" if label else ""))


def _train_sharded(args: argparse.Namespace, out: Path, config: TrainConfig, runs: list[Run], shards: int,
                   argv: list[str], *, resumed_from: dict | None) -> int:
    """``--workers K``: the runs in K shard folders, one process each, merged into ``out`` at the end."""
    jobs = shard_jobs(out, runs, shards)
    done = sum(progress_so_far(jobs, config)) if args.resume else 0  # also checks the shard checkpoints
    made_by = provenance(argv)
    if args.resume:
        made_by["resumed_from"] = resumed_from
    RunFolder(out).write_config(config=config, runs=runs, shards=shards, provenance=made_by)
    names, latest = runs[0].network.names, {}
    shard_sizes = [len(part) for _, part in jobs]
    processes = min(args.workers or shards, shards)
    where = f"{processes} Ray task(s)" if args.backend == "ray" else f"{processes} process(es)"
    bar = progress_bar(total=len(runs) * config.episodes, initial=done, disable=args.quiet, unit="run-ep",
               dynamic_ncols=True, desc=f"{len(runs)} run(s) in {where}")

    def on_progress(job: int, added: int, test: list[float] | None) -> None:
        bar.update(added)
        if test is not None:
            latest[job] = np.asarray(test)
            mean = sum(shard_sizes[j] * t for j, t in latest.items()) / sum(shard_sizes[j] for j in latest)
            epsilon = config.epsilon(max(bar.n // len(runs) - 1, 0))  # the shards' average episode
            bar.set_postfix_str(f"eps {epsilon:.2f} | test " + " ".join(f"{n[0].upper()} {x:+.2f}"
                                                                       for n, x in zip(names, mean, strict=True)))

    start = time.perf_counter()
    try:
        results = train_sharded(out, config, runs, shards=shards, workers=processes, resume=args.resume, argv=argv,
                                checkpoint_every_s=args.checkpoint_every, on_progress=on_progress,
                                backend=args.backend, ray_address=args.ray_address)
    finally:
        bar.close()
    if results is None:
        print(f"interrupted: checkpoints saved in {out}/shard-*/\ncontinue with: train-grid --out {out} --resume",
              file=sys.stderr)
        return 130
    print(format_summary(summarize(results)))
    print(f"\n{len(runs)} run(s) x {config.episodes} episodes in {where}, "
          f"{time.perf_counter() - start:.0f} s; outputs in {out}/ (each process's own folder and checkpoint "
          f"in {out}/shard-*/)")
    print(_next_steps(out, runs[0].network.label))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
