"""What ``train-grid --workers K`` buys: run-episodes/s of R runs (4 agents, the paper's protocol)
trained in one process, against the same R runs split over K processes running at once, and
against one process with K threads: all measured in the same run (the machine is shared).

    python scripts/bench_workers.py [--runs 30] [--workers 2] [--episodes 20] [--busy]

``--busy`` keeps one core spinning in another process meanwhile, as another program would.

Process start-up (importing torch, about 2 s) is not counted: it is paid once per training.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_train import batched_rate

from gvdn import RelationalNetwork
from gvdn.config import TrainConfig
from gvdn.parallel import split_runs


def _config(threads: int) -> TrainConfig:
    return dataclasses.replace(TrainConfig(episodes=10_000), threads=threads, full_observable=False, double_q=False)


def _measure(n_runs: int, episodes: int, start: mp.Barrier, results: mp.Queue) -> None:
    network = RelationalNetwork.preset("fig2i")
    start.wait()  # every process times the same window
    results.put(batched_rate(_config(1), network, n_runs, episodes))


def _spin() -> None:
    while True:
        pass


def in_processes(n_runs: int, workers: int, episodes: int) -> float:
    """Total run-episodes/s of ``n_runs`` split over ``workers`` processes training at once."""
    ctx = mp.get_context("spawn")
    start, results = ctx.Barrier(workers), ctx.Queue()
    parts = [len(p) for p in split_runs(list(range(n_runs)), workers)]
    procs = [ctx.Process(target=_measure, args=(r, episodes, start, results)) for r in parts]
    for p in procs:
        p.start()
    rates = [results.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--episodes", type=int, default=20, help="timed episodes per measurement")
    p.add_argument("--busy", action="store_true", help="keep one core busy with another process meanwhile")
    args = p.parse_args()
    network = RelationalNetwork.preset("fig2i")
    spinner = mp.get_context("spawn").Process(target=_spin, daemon=True)
    if args.busy:
        spinner.start()
    one = in_processes(args.runs, 1, args.episodes)
    threads = batched_rate(_config(args.workers), network, args.runs, args.episodes)
    split = in_processes(args.runs, args.workers, args.episodes)
    if args.busy:
        spinner.terminate()
    print(f"| R = {args.runs} runs{', one core busy' if args.busy else ''} | run-episodes/s | x one process |")
    print("|---|---:|---:|")
    print(f"| one process, one thread | {one:.0f} | 1.00 |")
    print(f"| one process, {args.workers} threads | {threads:.0f} | {threads / one:.2f} |")
    print(f"| {args.workers} processes (--workers {args.workers}) | {split:.0f} | {split / one:.2f} |")


if __name__ == "__main__":
    main()
