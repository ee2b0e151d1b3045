"""Run folders: train a batch of runs with checkpoints, resume, provenance and outputs.

Layout of a run folder::

    config.json        the exact config, the runs (network, seed), versions, git commit, command
    checkpoint.npz     full trainer state (saved periodically and on Ctrl-C; ``--resume`` reads it)
    metrics.npz        all runs' training and test rewards per episode
    run-K_train.csv    per run: episode, epsilon, steps, loss, each agent's training reward
    run-K_test.csv     per run: the greedy test rewards every ``test_every`` episodes
    policies/run-K.npz the final greedy policy of run K (``load_policy``)
    summary.json/.md   the final table

``gvdn.parallel`` trains a batch split over processes as ``shard-K`` run folders inside one,
and merges them into this layout. ``RunFolder`` is the one place that spells it and reads config.json.
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from gvdn.checkpoint import atomic_write_json, atomic_write_text, load_npz, read_json_file, save_npz
from gvdn.config import TrainConfig, as_int
from gvdn.errors import GvdnError
from gvdn.policy import GridPolicy, save_policy
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from gvdn.trainer import BatchTrainer, Run, TrainingDiverged

CHECKPOINT_KIND = "checkpoint"
MIN_SEEDS_FOR_CI = 5
"""Fewer seeds than this get their range in a summary instead of a t interval (2 seeds: +-12.7 SEM)."""


def mean_ci(values: np.ndarray, *, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the t-distribution confidence interval over axis 0."""
    values = np.asarray(values, dtype=np.float64)
    mean = values.mean(axis=0)
    n = values.shape[0]
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    sem = values.std(axis=0, ddof=1) / np.sqrt(n)
    return mean, sem * stats.t.ppf(0.5 + confidence / 2, n - 1)


def runs_to_json(runs: Sequence[Run]) -> list[dict[str, Any]]:
    return [{"network": r.network.to_dict(), "seed": r.seed} for r in runs]


def runs_from_json(data: list[dict[str, Any]]) -> list[Run]:
    return [Run(RelationalNetwork(d["network"]["weights"], d["network"]["names"], label=d["network"]["label"],
                                  warn=False), as_int(d["seed"], "seed")) for d in data]


# ---- the layout ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RunRecord:
    """What a run folder's config.json records."""

    config: TrainConfig
    runs: list[Run]
    shards: int
    """How many ``shard-K`` folders train the runs (1: this folder itself)."""
    provenance: Any
    """How the folder was last started or resumed (``gvdn.provenance``), as stored."""


@dataclass(frozen=True)
class RunFolder:
    """A run folder: the path of each of its files, and the reading of its record (config.json)."""

    path: Path

    @property
    def config(self) -> Path:
        return self.path / "config.json"

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoint.npz"

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.npz"

    @property
    def summary(self) -> Path:
        """Written last: a folder that has it is finished."""
        return self.path / "summary.json"

    @property
    def summary_md(self) -> Path:
        return self.path / "summary.md"

    def run_csv(self, k: int, kind: str) -> Path:
        """Run ``k``'s ``train`` or ``test`` rewards."""
        return self.path / f"run-{k}_{kind}.csv"

    def policy(self, k: int) -> Path:
        return self.path / "policies" / f"run-{k}.npz"

    def shard(self, k: int) -> Path:
        return self.path / f"shard-{k}"

    @property
    def holds_run(self) -> bool:
        """A checkpoint here or in a shard folder: only a resume may go on with it."""
        return self.checkpoint.exists() or any(self.path.glob("shard-*/checkpoint.npz"))

    def write_config(self, *, config: TrainConfig, runs: Sequence[Run], provenance: dict[str, Any],
                     shards: int | None = None) -> None:
        """Write the record ``read_config`` reads, atomically (``shards`` only for a sharded folder)."""
        record: dict[str, Any] = {"config": config.to_dict(), "runs": runs_to_json(runs)}
        if shards is not None:
            record["shards"] = shards
        record["provenance"] = provenance
        atomic_write_json(self.config, record)

    def read_config(self) -> RunRecord:
        """The record of config.json, validated; missing or corrupted is one ``GvdnError`` line."""
        if not self.config.is_file():
            raise GvdnError(f"nothing to resume in {self.path} (no config.json)")
        stored = read_json_file(self.config, follow_links=False)
        try:
            config, runs = TrainConfig.from_dict(stored["config"]), runs_from_json(stored["runs"])
            shards = as_int(stored.get("shards", 1), "shards")
        except (KeyError, TypeError, ValueError) as exc:
            raise GvdnError(f"corrupted {self.config}: {exc}") from None
        if not 1 <= shards <= len(runs):
            raise GvdnError(f"corrupted {self.config}: {shards} shards for {len(runs)} runs")
        return RunRecord(config, runs, shards, stored.get("provenance"))


# ---- checkpoints ---------------------------------------------------------------------


def save_checkpoint(path: Path, trainer: BatchTrainer) -> None:
    """Save the trainer's full state with its config and runs, atomically (uncompressed: it is saved often)."""
    state = trainer.state()
    meta = {"config": trainer.config.to_dict(), "runs": runs_to_json(trainer.runs), "episode": state["episode"],
            "rng_states": state["rng_states"]}
    save_npz(path, state["arrays"], meta, kind=CHECKPOINT_KIND, compress=False)


def config_differences(saved: dict[str, Any], config: TrainConfig, *, saved_as: str) -> str:
    """``key: saved (saved_as) vs now`` for every field where ``config`` differs from ``saved``."""
    return "; ".join(f"{k}: {saved.get(k)!r} ({saved_as}) vs {v!r}" for k, v in config.to_dict().items()
                     if saved.get(k) != v)


def load_checkpoint(path: Path, trainer: BatchTrainer) -> None:
    """Restore ``trainer`` from ``path``; refuses a checkpoint of another config or other runs."""
    arrays, meta = load_npz(path, kind=CHECKPOINT_KIND, follow_links=False)
    if not isinstance(meta.get("config"), dict):
        raise GvdnError(f"corrupted checkpoint {path}: its header holds no config")
    if meta["config"] != trainer.config.to_dict():
        diff = config_differences(meta["config"], trainer.config, saved_as="checkpoint")
        raise GvdnError(f"checkpoint {path} was made with another config ({diff})")
    if meta.get("runs") != runs_to_json(trainer.runs):
        raise GvdnError(f"checkpoint {path} is for other runs (networks, agent count or seeds differ)")
    try:
        trainer.load_state({"arrays": arrays, "rng_states": meta["rng_states"], "episode": meta["episode"]})
    except (KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise GvdnError(f"corrupted checkpoint {path}: {exc}") from None


# ---- Ctrl-C ------------------------------------------------------------------------------


class StopRequest:
    """First Ctrl-C asks the loop to stop at the next episode boundary; a second one aborts."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> StopRequest:
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        signal.signal(signal.SIGINT, self._previous)


# ---- the whole job -----------------------------------------------------------------------


@dataclass(frozen=True)
class RunResult:
    """Final greedy outcome of one run."""

    run: Run
    rewards: np.ndarray
    """(N,) undiscounted episode reward of each agent, greedy."""
    order: tuple[str, ...]
    """Colour names in bridge-crossing order."""
    steps: int


@dataclass(frozen=True)
class BatchResult:
    """What ``train_folder`` returns: the trainer, final results (empty if interrupted) and timing."""

    trainer: BatchTrainer
    results: list[RunResult]
    interrupted: bool
    seconds: float
    episodes_trained: int
    """Episodes per run trained by this call (less than ``episodes`` after a resume)."""


def train_folder(out: Path, config: TrainConfig, runs: Sequence[Run], *, resume: bool = False,
                 checkpoint_every_s: float = 60.0, argv: Sequence[str] | None = None,
                 on_episode: Callable[[BatchTrainer], None] | None = None,
                 should_stop: Callable[[], bool] | None = None) -> BatchResult:
    """Train ``runs`` into the folder ``out``; Ctrl-C saves a checkpoint that ``resume`` continues.

    ``should_stop`` (asked after every episode) stops the same way as Ctrl-C.
    """
    out = Path(out)
    folder = RunFolder(out)
    if not resume and folder.checkpoint.exists():
        raise GvdnError(f"{out} already holds a run: pass --resume to continue it or choose another --out")
    if resume and not folder.checkpoint.exists():
        raise GvdnError(f"nothing to resume in {out} (no checkpoint.npz)")
    trainer = BatchTrainer(config, runs)
    if resume:
        load_checkpoint(folder.checkpoint, trainer)
    made_by = provenance(argv)
    if resume and folder.config.exists():
        made_by["resumed_from"] = folder.read_config().provenance
    folder.write_config(config=config, runs=runs, provenance=made_by)
    start, last_save, first = time.perf_counter(), time.perf_counter(), trainer.episode
    saved = trainer.episode if resume else None  # the episode of the checkpoint on disk
    interrupted = False
    with StopRequest() as stop:
        while not trainer.done:
            try:
                trainer.train_episode()
            except TrainingDiverged as exc:  # keep the last good checkpoint, write no outputs
                kept = (f"the last good checkpoint (episode {saved}) is kept in {folder.checkpoint}"
                        if saved is not None else "no checkpoint was saved")
                raise GvdnError(f"{exc}; {kept}") from None
            if on_episode is not None:
                on_episode(trainer)
            if stop.requested or (should_stop is not None and should_stop()):
                interrupted = True
                break
            if time.perf_counter() - last_save > checkpoint_every_s:
                save_checkpoint(folder.checkpoint, trainer)
                last_save, saved = time.perf_counter(), trainer.episode
        save_checkpoint(folder.checkpoint, trainer)
    results = [] if interrupted else finish_folder(out, trainer, made_by)
    return BatchResult(trainer, results, interrupted, time.perf_counter() - start, trainer.episode - first)


def final_results(trainer: BatchTrainer) -> list[RunResult]:
    """Each run's final greedy episode: rewards, crossing order and length."""
    episode = trainer.greedy_episode()
    return [RunResult(run, episode.totals[k], episode.order(k), int(episode.steps[k]))
            for k, run in enumerate(trainer.runs)]


def finish_folder(out: Path, trainer: BatchTrainer, prov: dict[str, Any]) -> list[RunResult]:
    """Write metrics, CSVs, final policies and the summary of a finished batch."""
    m, cfg, folder = trainer.metrics, trainer.config, RunFolder(out)
    names = trainer.runs[0].network.names
    save_npz(folder.metrics, m, {"runs": runs_to_json(trainer.runs), "agents": list(names)}, kind="metrics")
    results = final_results(trainer)
    for k, res in enumerate(results):
        header = "episode,epsilon,steps,loss," + ",".join(f"reward_{n}" for n in names)
        rows = [f"{e},{m['epsilon'][e]:.6g},{m['train_steps'][k, e]},{m['loss'][k, e]:.6g},"
                + ",".join(f"{x:.6g}" for x in m["train_rewards"][k, e]) for e in range(cfg.episodes)]
        atomic_write_text(folder.run_csv(k, "train"), "\n".join([header, *rows]) + "\n")
        header = "episode," + ",".join(f"reward_{n}" for n in names)
        rows = [f"{ep}," + ",".join(f"{x:.6g}" for x in m["test_rewards"][k, i])
                for i, ep in enumerate(m["test_episodes"])]
        atomic_write_text(folder.run_csv(k, "test"), "\n".join([header, *rows]) + "\n")
        policy = GridPolicy(params=trainer.agent_params(k), network=res.run.network, options=cfg.options,
                            meta={"config": cfg.to_dict(), "seed": res.run.seed, "provenance": prov,
                                  "final": {"rewards": res.rewards.tolist(), "order": list(res.order),
                                            "steps": res.steps}})
        save_policy(folder.policy(k), policy)
    summary = summarize(results)
    atomic_write_json(folder.summary, summary)
    atomic_write_text(folder.summary_md, format_summary(summary) + "\n")
    return results


def summarize(results: Sequence[RunResult]) -> dict[str, Any]:
    """Per network: each agent's final greedy reward, mean and 95 % CI over its seeds, and every seed's order."""
    groups: dict[str, list[RunResult]] = {}
    for res in results:
        net = res.run.network
        label = net.label or net.to_string()
        key = next((k for k, g in groups.items() if g[0].run.network == net), None)
        if key is None:
            key = label if label not in groups else f"{label} ({net.to_string()})"
        groups.setdefault(key, []).append(res)
    out = {}
    for label, group in groups.items():
        rewards = np.stack([r.rewards for r in group])
        mean, ci = mean_ci(rewards)
        out[label] = {
            "network": group[0].run.network.to_string(),
            "agents": list(group[0].run.network.names),
            "mean": mean.round(4).tolist(),
            "ci95": np.nan_to_num(ci).round(4).tolist(),
            "collective_mean": float(rewards.sum(axis=1).mean().round(4)),
            "seeds": [{"seed": r.run.seed, "rewards": r.rewards.round(4).tolist(), "order": list(r.order)}
                      for r in group],
        }
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as Markdown tables (also readable in a terminal)."""
    lines = []
    for label, s in summary.items():
        n = len(s["seeds"])
        spread = "mean ± 95% CI" if n >= MIN_SEEDS_FOR_CI else "mean, the seeds' range"
        lines += [f"### {label}  ({s['network']})", "", f"| agent | final greedy reward ({spread}) |", "|---|---|"]
        per_agent = np.array([d["rewards"] for d in s["seeds"]], dtype=float).reshape(n, -1)
        for i, (a, m, c) in enumerate(zip(s["agents"], s["mean"], s["ci95"], strict=True)):
            if n >= MIN_SEEDS_FOR_CI:
                lines.append(f"| {a} | {m:.2f} ± {c:.2f} |")
            else:  # a t interval over 2-4 seeds is wider than the reward's whole range
                lo, hi = per_agent[:, i].min(), per_agent[:, i].max()
                lines.append(f"| {a} | {m:.2f} (seeds range {lo:.2f} to {hi:.2f}; a CI needs {MIN_SEEDS_FOR_CI} "
                             "or more seeds) |")
        lines += [f"| collective | {s['collective_mean']:.2f} |", "", "| seed | rewards | crossing order |",
                  "|---|---|---|"]
        lines += [f"| {d['seed']} | {', '.join(f'{x:.2f}' for x in d['rewards'])} | "
                  f"{' → '.join(d['order']) or '(none crossed)'} |" for d in s["seeds"]]
        lines.append("")
    return "\n".join(lines).rstrip()


def config_from_overrides(base: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``base`` with the user's flags applied; bad values raise ``GvdnError`` (the config validates itself)."""
    try:
        return dataclasses.replace(base, **overrides)
    except TypeError as exc:
        raise GvdnError(str(exc)) from None
