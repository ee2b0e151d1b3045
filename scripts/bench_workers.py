"""What ``train-grid --workers K`` buys: run-episodes/s of R runs (4 agents, the paper's protocol)
trained in one process, against the same R runs split over K processes running at once, against
one process with K threads, and (``--ray``) against K Ray tasks on a local Ray: all measured in
the same run (the machine is shared), as ratios to the one process.

    python scripts/bench_workers.py [--runs 30] [--workers 2] [--episodes 20] [--busy] [--ray] [--repeat N]

``--busy`` keeps one core spinning in another process meanwhile, as another program would.

Start-up (importing torch, about 2 s; with Ray also starting it) is not in the rates: it is paid
once per command, and ``--ray`` prints it separately, for K processes and for K Ray tasks.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import multiprocessing as mp
import statistics
import sys
import time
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


def _ready(_: int) -> None:
    import gvdn.trainer  # noqa: F401  (what a worker imports before its first episode)


def process_start(workers: int) -> float:
    """Seconds until ``workers`` fresh processes have imported the trainer (a training's start-up)."""
    start = time.perf_counter()
    with mp.get_context("spawn").Pool(workers) as pool:
        pool.map(_ready, range(workers))
    return time.perf_counter() - start


class _Barrier:
    """A Ray actor that lets ``n`` tasks through together, so they time the same window."""

    def __init__(self, n: int) -> None:
        self.n, self.arrived = n, 0

    async def wait(self) -> None:
        self.arrived += 1
        while self.arrived < self.n:
            await asyncio.sleep(0.005)


def _measure_on_ray(n_runs: int, episodes: int, barrier: object, scripts: str) -> float:
    import ray

    sys.path.insert(0, scripts)  # the worker has the installed gvdn, not this folder
    from bench_train import batched_rate

    ray.get(barrier.wait.remote())
    return batched_rate(_config(1), RelationalNetwork.preset("fig2i"), n_runs, episodes)


def start_ray(workers: int) -> float:
    """Start a local Ray with ``workers`` CPUs (Ray's defaults otherwise, so its workers run at its
    niceness, 15); returns the seconds until ``workers`` tasks have imported the trainer."""
    import ray

    start = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    ray.get([ray.remote(num_cpus=1)(_ready).remote(k) for k in range(workers)])
    return time.perf_counter() - start


def on_ray(n_runs: int, workers: int, episodes: int) -> float:
    """Total run-episodes/s of ``n_runs`` split over ``workers`` Ray tasks training at once (``start_ray`` first)."""
    import ray

    barrier = ray.remote(num_cpus=0)(_Barrier).remote(workers)
    task = ray.remote(num_cpus=1)(_measure_on_ray)
    parts = [len(p) for p in split_runs(list(range(n_runs)), workers)]
    return sum(ray.get([task.remote(r, episodes, barrier, str(Path(__file__).parent)) for r in parts]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--episodes", type=int, default=20, help="timed episodes per measurement")
    p.add_argument("--busy", action="store_true", help="keep one core busy with another process meanwhile")
    p.add_argument("--ray", action="store_true", help="also K Ray tasks on a local Ray (pip install 'gvdn[ray]')")
    p.add_argument("--repeat", type=int, default=1,
                   help="rounds of every measurement, one after the other; the medians are shown (a shared "
                        "machine's load drifts)")
    args = p.parse_args()
    network = RelationalNetwork.preset("fig2i")
    spinner = mp.get_context("spawn").Process(target=_spin, daemon=True)
    if args.busy:
        spinner.start()
    if args.ray:
        import ray

        proc_start, ray_start = process_start(args.workers), start_ray(args.workers)
    rounds: dict[str, list[float]] = {"one": [], "threads": [], "split": [], "ray": []}
    try:
        for _ in range(args.repeat):
            rounds["one"].append(in_processes(args.runs, 1, args.episodes))
            rounds["threads"].append(batched_rate(_config(args.workers), network, args.runs, args.episodes))
            rounds["split"].append(in_processes(args.runs, args.workers, args.episodes))
            if args.ray:
                rounds["ray"].append(on_ray(args.runs, args.workers, args.episodes))
    finally:
        if args.ray:
            ray.shutdown()
    if args.busy:
        spinner.terminate()
    one, threads, split = (statistics.median(rounds[k]) for k in ("one", "threads", "split"))
    medians = f", medians of {args.repeat}" if args.repeat > 1 else ""
    print(f"| R = {args.runs} runs{', one core busy' if args.busy else ''}{medians} | run-episodes/s | "
          "x one process |")
    print("|---|---:|---:|")
    print(f"| one process, one thread | {one:.0f} | 1.00 |")
    print(f"| one process, {args.workers} threads | {threads:.0f} | {threads / one:.2f} |")
    print(f"| {args.workers} processes (--workers {args.workers}) | {split:.0f} | {split / one:.2f} |")
    if args.ray:
        ray_rate = statistics.median(rounds["ray"])
        print(f"| {args.workers} Ray tasks, local Ray (--backend ray) | {ray_rate:.0f} | {ray_rate / one:.2f} |")
        print(f"\nstart-up until {args.workers} workers have imported the trainer: {args.workers} processes "
              f"{proc_start:.1f} s, local Ray {ray_start:.1f} s (starting Ray included)")


if __name__ == "__main__":
    main()
