"""``sweep-physics``: many physics rollouts per (execution mode, disturbance level), and their statistics.

    sweep-physics --graph fig2i --trials 200 --execution barrier,period:4,period:5,adg \\
                  --disturb moderate,harsh --out sweeps/fig2i [--workers K] [--resume] [--no-record]
                  [--backend ray [--ray-address auto]]

Writes sweep.md / .csv / .json / .png, trials.jsonl and config.json into ``--out`` (see
``sim2real.sweep``). Bad input: one ``error:`` line and exit status 2; Ctrl-C keeps the finished
trials and exits 130 (finish with ``--resume``).
"""

from __future__ import annotations

import argparse
import os

from gvdn.backend import add_backend_flags
from gvdn.cli.common import ArgumentParser, field_docs, optional_float, run_cli
from gvdn.errors import GvdnError
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from sim2real.cli import add_plan_flags
from sim2real.controller import PROFILES
from sim2real.lab import warn_if_untested_mujoco
from sim2real.rollout import RolloutConfig
from sim2real.sweep import SweepConfig, parse_level, parse_mode, run_sweep, split_list


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="sweep-physics",
        description="Run a grid policy many times in the MuJoCo lab for each execution mode and disturbance level "
        "(trial t of every cell uses seed S + t) and tabulate collisions, stalls, makespans and clearances.",
    )
    add_plan_flags(p)
    p.add_argument("--trials", type=int, default=200, help="trials per cell (default 200)")
    p.add_argument("--execution", default="barrier,adg",
                   help="comma-separated modes: barrier, adg, period:P (P s per grid step); default barrier,adg")
    p.add_argument("--disturb", default="moderate",
                   help="comma-separated disturbance levels: nominal, moderate, harsh or TOML files (default moderate)")
    p.add_argument("--out", help="sweep folder (default sweeps/<graph>)")
    p.add_argument("--controller", choices=sorted(PROFILES), default="create3", help="controller profile")
    p.add_argument("--min-clearance", type=float, default=DEFAULT_MIN_CLEARANCE,
                   help=f"clearance (m) below which a trial is unsafe (default {DEFAULT_MIN_CLEARANCE:g})")
    p.add_argument("--step-timeout", type=float, default=RolloutConfig.step_timeout,
                   help=f"{field_docs(RolloutConfig)['step_timeout']} (default {RolloutConfig.step_timeout:g})")
    p.add_argument("--goal-tolerance", type=optional_float, default=None, metavar="FLOAT|none",
                   help=f"{field_docs(RolloutConfig)['goal_tolerance']}")
    p.add_argument("--ignore-error-budget", action="store_true",
                   help=f"{field_docs(RolloutConfig)['ignore_error_budget']}")
    p.add_argument("--workers", type=int, default=_cores(),
                   help="worker processes (default: all cores); with --backend ray the trials go in four Ray "
                        "tasks per CPU of the cluster instead")
    p.add_argument("--seed", type=int, default=0, help="base seed: trial t uses seed S + t (default 0)")
    p.add_argument("--resume", action="store_true", help="finish the interrupted sweep in --out")
    p.add_argument("--no-record", action="store_true", help="skip the worst-trial Rerun recordings")
    add_backend_flags(p)
    return p


def run(argv: list[str] | None = None) -> int:
    """``sweep-physics`` itself; bad input raises ``GvdnError``, which ``main`` turns into one line and 2."""
    args = build_parser().parse_args(argv)
    warn_if_untested_mujoco()
    modes = tuple(parse_mode(m) for m in split_list(args.execution, "--execution"))
    levels = tuple(parse_level(s) for s in split_list(args.disturb, "--disturb"))
    if args.out is None:
        stem = args.graph if args.graph and args.graph.isidentifier() else "sweep"
        args.out = os.path.join("sweeps", stem)
    if not args.out.strip():
        raise GvdnError("--out must name a folder")
    config = SweepConfig(out=args.out, graph=args.graph, policy=args.policy, layout=args.layout,
                         cell_size=args.cell_size, controller=args.controller, min_clearance=args.min_clearance,
                         step_timeout=args.step_timeout, goal_tolerance=args.goal_tolerance,
                         ignore_error_budget=args.ignore_error_budget,
                         trials=args.trials, modes=modes, levels=levels, seed=args.seed, workers=args.workers,
                         resume=args.resume, record=not args.no_record, backend=args.backend,
                         ray_address=args.ray_address)
    return run_sweep(config, argv)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
