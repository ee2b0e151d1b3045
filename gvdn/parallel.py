"""Training on several cores: run folders trained in worker processes, one per core.

Small batched matmuls scale badly with threads, and two threads of one process lose
badly when the other core is busy, so cores are used by processes, each training
whole run folders (``experiment.train_folder``). Runs never depend on the rest of their
batch, so splitting them over processes changes no result: ``train_sharded`` splits a
batch into ``shard-K`` folders and merges their outputs into the usual run-folder
layout, bit-identical to training the batch in one process (a test checks it).

Ctrl-C reaches only the parent (workers run in their own session). It asks every worker
to stop, and each saves a checkpoint after its current episode; a second Ctrl-C ends
them at once (checkpoints are written atomically, so the last one stands).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import atomic_write_bytes, atomic_write_json, atomic_write_text, load_npz, save_npz
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError
from gvdn.experiment import RunResult, format_summary, runs_to_json, summarize, train_folder
from gvdn.policy import load_policy
from gvdn.trainer import BatchTrainer, Run

Job = tuple[Path, list[Run]]
Progress = Callable[[int, int, "list[float] | None"], None]
"""``on_progress(job, run_episodes_added, latest_test_means_or_None)``."""

_INTERRUPTED, _BAD_INPUT = 3, 2


def _worker(jobs: list[tuple[int, Job]], config: TrainConfig, resume: bool, argv: list[str] | None,
            progress: Any, stop: Any, parent: int) -> None:
    """One process: train its folders in turn; exit 0 when all finished, 3 when stopped, 2 on bad input."""
    if hasattr(os, "setsid"):
        os.setsid()  # the terminal's Ctrl-C goes to the parent alone, which sets ``stop``

    def stopped() -> bool:
        return stop.is_set() or os.getppid() != parent  # asked to, or the parent died

    try:
        for index, (folder, runs) in jobs:
            if (folder / "summary.json").exists():
                check_finished(folder, config, runs)
                progress.put(("progress", index, len(runs) * config.episodes, None))
                continue
            if stopped():
                sys.exit(_INTERRUPTED)

            def report(trainer: BatchTrainer, index: int = index) -> None:
                e, every = trainer.episode, trainer.config.test_every
                test = trainer.metrics["test_rewards"][:, e // every - 1].mean(axis=0).tolist() if e % every == 0 \
                    else None
                progress.put(("progress", index, len(trainer.runs) * e, test))

            started = (folder / "checkpoint.npz").exists()
            result = train_folder(folder, config, runs, resume=resume and started, argv=argv, on_episode=report,
                                  should_stop=stopped)
            if result.interrupted:
                sys.exit(_INTERRUPTED)
    except GvdnError as exc:
        progress.put(("error", str(exc)))
        sys.exit(_BAD_INPUT)


def check_finished(folder: Path, config: TrainConfig, runs: Sequence[Run]) -> None:
    """A finished folder is reused only if it holds exactly these runs with this config."""
    try:
        stored = json.loads((folder / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GvdnError(f"unreadable {folder / 'config.json'}: {exc}") from None
    if stored.get("config") != config.to_dict() or stored.get("runs") != runs_to_json(runs):
        raise GvdnError(f"{folder} holds finished runs of another config or seeds; choose another --out")


def _cost(job: Job) -> int:
    runs = job[1]
    return len(runs) * runs[0].network.n_agents


def train_parallel(jobs: Sequence[Job], config: TrainConfig, *, workers: int, resume: bool,
                   argv: Sequence[str] | None = None, on_progress: Progress | None = None) -> bool:
    """Train each ``(folder, runs)`` job with ``train_folder`` in ``workers`` processes; True when all finished.

    Jobs are balanced by cost (runs x agents), the biggest first. ``on_progress`` hears of
    run-episodes as they are done (a resumed job first reports what it had already done).
    """
    for folder, _ in jobs:
        if not resume and (folder / "checkpoint.npz").exists():
            raise GvdnError(f"{folder} already holds a run: pass --resume to continue it or choose another --out")
    shares: list[list[tuple[int, Job]]] = [[] for _ in range(max(1, min(workers, len(jobs))))]
    for index, job in sorted(enumerate(jobs), key=lambda ij: -_cost(ij[1])):
        min(shares, key=lambda share: sum(_cost(j) for _, j in share)).append((index, job))
    ctx = mp.get_context("spawn")
    progress, stop = ctx.Queue(), ctx.Event()
    argv = None if argv is None else list(argv)
    procs = [ctx.Process(target=_worker, args=(share, config, resume, argv, progress, stop, os.getpid()))
             for share in shares]
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # workers start with Ctrl-C ignored
    try:
        for p in procs:
            p.start()
    finally:
        signal.signal(signal.SIGINT, previous)
    done = [0] * len(jobs)
    errors: list[str] = []
    while any(p.is_alive() for p in procs) or not progress.empty():
        try:
            try:
                message = progress.get(timeout=0.5)
            except queue.Empty:
                continue
            if message[0] == "error":
                errors.append(message[1])
            else:
                _, index, total, test = message
                added, done[index] = total - done[index], total
                if on_progress is not None:
                    on_progress(index, added, test)
        except KeyboardInterrupt:
            if not stop.is_set():
                print("\nstopping: each worker saves a checkpoint after its current episode "
                      "(Ctrl-C again: stop now) ...", file=sys.stderr)
                stop.set()
            else:
                print("\nstopping now: the last checkpoints stand", file=sys.stderr)
                for p in procs:
                    p.terminate()
    for p in procs:
        p.join()
    if errors:
        raise GvdnError(errors[0])
    if any(p.exitcode not in (0, _INTERRUPTED, -signal.SIGTERM) for p in procs):
        raise RuntimeError(f"a training worker failed (exit codes {[p.exitcode for p in procs]})")
    return all(p.exitcode == 0 for p in procs)


# ---- one batch split over processes ------------------------------------------------------------


def shard_folders(out: Path, shards: int) -> list[Path]:
    return [Path(out) / f"shard-{k}" for k in range(shards)]


def split_runs(runs: Sequence[Run], shards: int) -> list[list[Run]]:
    """Contiguous, near-equal parts (the first ones one run longer), in order."""
    size, extra = divmod(len(runs), shards)
    ends = np.cumsum([size + (k < extra) for k in range(shards)])
    return [list(runs[end - size - (k < extra):end]) for k, end in enumerate(ends)]


def train_sharded(out: Path, config: TrainConfig, runs: Sequence[Run], *, shards: int, workers: int,
                  resume: bool, argv: Sequence[str] | None = None,
                  on_progress: Progress | None = None) -> list[RunResult] | None:
    """Train ``runs`` as ``shards`` run folders ``out/shard-K`` in ``workers`` processes, then merge
    them into ``out`` (the one-process layout); returns the results, or None when interrupted."""
    jobs = list(zip(shard_folders(out, shards), split_runs(runs, shards), strict=True))
    if not train_parallel(jobs, config, workers=workers, resume=resume, argv=argv, on_progress=on_progress):
        return None
    return merge_shards(out, [folder for folder, _ in jobs], runs)


def merge_shards(out: Path, folders: Sequence[Path], runs: Sequence[Run]) -> list[RunResult]:
    """Write ``out``'s metrics, CSVs, policies and summary from its finished shard folders, runs renumbered."""
    parts = [load_npz(folder / "metrics.npz", kind="metrics") for folder in folders]
    per_run = ("train_rewards", "train_steps", "loss", "test_rewards")
    arrays = {k: np.concatenate([a[k] for a, _ in parts]) if k in per_run else parts[0][0][k] for k in parts[0][0]}
    save_npz(out / "metrics.npz", arrays, {**parts[0][1], "runs": runs_to_json(runs)}, kind="metrics")
    results, k = [], 0
    for folder, (_, meta) in zip(folders, parts, strict=True):
        for j in range(len(meta["runs"])):
            for kind in ("train", "test"):
                atomic_write_text(out / f"run-{k}_{kind}.csv", (folder / f"run-{j}_{kind}.csv").read_text())
            source = folder / "policies" / f"run-{j}.npz"
            final = load_policy(source).meta["final"]
            (out / "policies").mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(out / "policies" / f"run-{k}.npz", source.read_bytes())
            results.append(RunResult(runs[k], np.array(final["rewards"]), tuple(final["order"]), int(final["steps"])))
            k += 1
    if k != len(runs):
        raise GvdnError(f"the shard folders of {out} hold {k} runs, expected {len(runs)}")
    summary = summarize(results)
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "summary.md", format_summary(summary) + "\n")
    return results

