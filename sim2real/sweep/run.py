"""Run (or resume) a sweep into its folder: check or start the folder, map the trials, write the outputs."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gvdn import backend as ray_backend
from gvdn.checkpoint import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    folder_lock,
    read_json_file,
)
from gvdn.cli.common import progress_bar
from gvdn.errors import GvdnError
from gvdn.provenance import provenance
from gvdn_lab.adg import build_graph
from sim2real.lab import Lab, LabConfig
from sim2real.plan import play_grid
from sim2real.rollout import check_passable, error_budget
from sim2real.sweep.config import CONFIG_FILE, SWEEP_FILES, TIMING_KEYS, TRIALS_FILE, SweepConfig
from sim2real.sweep.log import TrialLog, read_trials
from sim2real.sweep.stats import cell_stats, smallest_safe_period
from sim2real.sweep.tables import markdown, plot, to_csv
from sim2real.sweep.trials import TrialRunner, resolve


def _check_folder(config: SweepConfig, out: Path) -> dict[str, Any] | None:
    """Refuse a folder that has a sweep (or, to resume, one without this sweep), writing nothing; returns the
    stored config.json of the sweep to resume, None for a new sweep."""
    if out.exists() and not out.is_dir():
        raise GvdnError(f"--out {out} is a file, not a folder")
    cfg_path = out / CONFIG_FILE
    if config.resume:
        if not os.path.lexists(cfg_path):
            raise GvdnError(f"nothing to resume in {out}: it has no {CONFIG_FILE} (run without --resume to start)")
        stored = read_json_file(cfg_path, what=str(cfg_path), follow_links=False)
        old = stored.get("sweep") if isinstance(stored, dict) else None
        new = json.loads(json.dumps(config.identity()))
        if not isinstance(old, dict):
            raise GvdnError(f"{cfg_path} is not a sweep's config")
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            raise GvdnError(f"cannot resume {out}: this command's sweep differs from {cfg_path} in "
                            f"{', '.join(diff)}; rerun the command that started it (see {cfg_path}) with --resume")
        return stored
    found = [name for name in SWEEP_FILES if os.path.lexists(out / name)]
    if found:
        raise GvdnError(f"{out} already has a sweep ({', '.join(found)}): pass --resume to finish it, "
                        f"or choose another --out")
    return None


def _start_folder(config: SweepConfig, out: Path, argv: Sequence[str] | None) -> dict[str, Any]:
    """Write a new sweep's config.json (the first file of the sweep); returns it."""
    doc = {"sweep": config.identity(), "options": config.to_dict(), "provenance": provenance(argv)}
    atomic_write_json(out / CONFIG_FILE, doc)
    return doc


def run_sweep(config: SweepConfig, argv: Sequence[str] | None = None) -> int:
    """Run (or resume) the sweep into ``config.out``, write its outputs and print its table; returns 0,
    or 130 after Ctrl-C (finished trials kept for ``--resume``)."""

    out = Path(config.out)
    policy, graph, _, n_agents = resolve(config)  # bad --graph / --policy fail here, before anything is written
    layout = config.make_layout()
    probe = Lab(LabConfig(n_robots=n_agents, cell_size=layout.cell_size, origin=layout.origin))
    check_passable(layout, radius=probe.hull_radius, min_clearance=config.min_clearance)
    if not config.ignore_error_budget:  # every level's budget, before a trial runs
        plan = play_grid(policy)
        graph_of_plan = build_graph(plan.trace)
        for level in config.levels:
            for mode in config.modes:
                if mode.execution == "period":
                    continue
                verdict = error_budget(graph_of_plan, plan.trace[0], config=config.rollout(mode, level, 0),
                                       layout=layout, radius=probe.hull_radius)
                if not verdict.ok:
                    raise GvdnError(f"{level.label}: {verdict.describe()} (--ignore-error-budget runs it anyway)")
                break
    del policy, probe
    ray_backend.reach_cluster(backend=config.backend, ray_address=config.ray_address)
    _check_folder(config, out)  # the refusals that need no folder come before one is made
    with contextlib.ExitStack() as stack:
        if config.backend == "ray":  # joined (or started) before the folder is made; the runner uses this Ray
            stack.enter_context(ray_backend.session(address=config.ray_address))
        with folder_lock(out):  # a second sweep-physics on this --out gets one error line
            return _sweep(config, out, graph, argv)


def _sweep(config: SweepConfig, out: Path, graph: str, argv: Sequence[str] | None) -> int:
    """``run_sweep`` in the locked folder: the trials still to run, then the outputs."""
    stored = _check_folder(config, out)  # again, now that this process holds the folder
    log_path = out / TRIALS_FILE
    done = read_trials(log_path, config) if config.resume else {}
    todo = [task for task in config.tasks()
            if (config.modes[task[1]].label, config.levels[task[2]].label, task[0]) not in done]
    total = len(config.tasks())
    workers = min(config.workers, max(len(todo), 1))
    where = "Ray tasks" if config.backend == "ray" else f"{workers} worker(s)"
    print(f"sweep-physics: {graph}, {len(config.modes)} mode(s) x {len(config.levels)} level(s) x "
          f"{config.trials} trials = {total}; {len(done)} done, {len(todo)} to run, {where} -> {out}",
          flush=True)
    started = time.perf_counter()
    log: TrialLog | None = None
    bar = None
    try:
        with TrialRunner(config, workers) as runner:  # Ray is reached and the workers start before the first write
            if stored is None:
                stored = _start_folder(config, out, argv)
            log = TrialLog(log_path)
            bar = progress_bar(total=total, initial=len(done), unit="trial", desc="sweep", dynamic_ncols=True,
                               file=sys.stderr)
            workers = runner.workers  # with Ray: the cluster's CPUs
            digest = config.digest
            for rec in runner.map([(task, None) for task in todo]):
                rec = log.append({"sweep": digest, **rec})  # whose trial it is, checked on resume
                done[(rec["mode"], rec["level"], rec["trial"])] = rec
                bar.update()
            elapsed = time.perf_counter() - started
            bar.close()
            cells = [cell_stats(m, lv, sorted((done[(m.label, lv.label, t)] for t in range(config.trials)),
                                              key=lambda r: r["trial"]))
                     for m in config.modes for lv in config.levels]
            recordings = _record_worst(config, cells, runner, out, done) if config.record else []
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if stored is None:
            print("error: interrupted before the first trial: nothing was written", file=sys.stderr)
        else:
            print(f"error: interrupted: {len(done)} of {total} trials are kept in {log_path}; "
                  f"rerun the same command with --resume to finish", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    ran = len(todo)
    safe = smallest_safe_period(config, cells)
    prov = provenance(argv)
    timing = {"trials_run": ran, "workers": workers, "wall_s": elapsed,
              "trials_per_s": ran / elapsed if ran and elapsed > 0 else None}
    doc = {"graph": graph, "config": config.to_dict(), "provenance": prov, "started_by": stored.get("provenance"),
           "cells": cells, "smallest_safe_period": safe, "recordings": recordings, "timing": timing}
    atomic_write_json(out / "sweep.json", doc)
    atomic_write_text(out / "sweep.csv", to_csv(cells))
    table = markdown(config, cells, safe, prov["command"], graph)
    atomic_write_text(out / "sweep.md", table)
    atomic_write_bytes(out / "sweep.png", plot(config, cells, graph))
    print()
    print(table, end="")
    rate = f", {timing['trials_per_s']:.2f} trials/s" if timing["trials_per_s"] else ""
    where = f"as Ray tasks on {workers} CPU(s)" if config.backend == "ray" else f"with {workers} worker(s)"
    print(f"{ran} trials in {elapsed:.1f} s {where}{rate}; outputs in {out}")
    return 0


def _record_worst(config: SweepConfig, cells: list[dict[str, Any]], runner: TrialRunner, out: Path,
                  done: dict[tuple[str, str, int], dict[str, Any]]) -> list[dict[str, Any]]:
    """Re-run each cell's worst trial with a recorder (a trial depends only on its seed, so it is the same
    trial); warns if its summary differs from the sweep's record."""
    jobs, meta = [], []
    for c in cells:
        m = next(i for i, mode in enumerate(config.modes) if mode.label == c["mode"])
        lv = next(i for i, level in enumerate(config.levels) if level.label == c["level"])
        path = out / f"worst-{config.modes[m].slug}-{config.levels[lv].label}.rrd"
        jobs.append(((c["worst_trial"], m, lv), str(path)))
        meta.append((c, path))
    print(f"recording the worst trial of each of {len(jobs)} cell(s)", flush=True)
    made = []
    recs = {(r["mode"], r["level"], r["trial"]): r for r in runner.map(jobs)}
    for c, path in meta:
        key = (c["mode"], c["level"], c["worst_trial"])
        same = _without_timing(recs[key]["summary"]) == _without_timing(done[key]["summary"])
        if not same:
            print(f"warning: the recorded re-run of {key[0]} / {key[1]} trial {key[2]} differs from the sweep's",
                  file=sys.stderr)
        made.append({"mode": c["mode"], "level": c["level"], "trial": c["worst_trial"], "seed": c["worst_seed"],
                     "file": path.name, "same_as_sweep": same})
    return made


def _without_timing(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}
