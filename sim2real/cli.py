"""``rollout-physics``: play a grid policy with MuJoCo robots in the lab replica, check it, record it.

    rollout-physics --graph fig2i [--policy PATH] [--out fig2i.rrd] [--cell-size M]
                    [--step-period S] [--seed N] [--strict]

Writes the Rerun recording (``--out``) and a JSON report next to it, prints a progress line per
grid step and a summary table. Bad input: one ``error:`` line and exit status 2; ``--strict``
exits 1 on any collision or divergence.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from gvdn import load_policy
from gvdn.checkpoint import atomic_write_json
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn.policy import shipped_policy_path
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from sim2real.layout import DEFAULT_CELL_SIZE, GridLayout, load_layout
from sim2real.recording import Recorder
from sim2real.rollout import PolicyLike, RolloutConfig, RolloutReport, StepRecord, run_rollout


@dataclass(frozen=True)
class ResolvedPolicy:
    """The policy a run plays, the network it is judged on, and how the run labels the policy."""

    policy: PolicyLike
    network: RelationalNetwork
    label: str
    note: str = ""


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="rollout-physics",
        description="Drive MuJoCo TurtleBot4-like robots through the Switch grid with a trained G-VDN policy; "
        "check timing and collisions; write a Rerun recording and a JSON report.",
    )
    p.add_argument("--graph", help="relational network: preset fig2a..fig2i, a file, or a string such as "
                   "'R->R, B->B' (default: the --policy file's network, else fig2i)")
    p.add_argument("--policy", help="trained policy file from train-grid (default: the preset's shipped policy)")
    p.add_argument("--out", help="recording path (default <graph>.rrd); the report goes to the same name .json")
    p.add_argument("--report", help="JSON report path (default: --out with .json)")
    p.add_argument("--no-record", action="store_true", help="skip the Rerun recording")
    p.add_argument("--cell-size", type=float, help="grid cell size in metres (default 0.8, or the layout file's)")
    p.add_argument("--layout", help="layout TOML: cell size, origin, per-robot calibrated cell coordinates")
    p.add_argument("--step-period", type=float, help="fixed-period mode: start a grid step every S seconds")
    p.add_argument("--step-timeout", type=float, default=15.0, help="barrier mode: give up a step after S s")
    p.add_argument("--record-rate", type=float, default=30.0, help="physics samples per simulated second")
    p.add_argument("--seed", type=int, default=0, help="seed of the robots' start-pose jitter (default 0)")
    p.add_argument("--strict", action="store_true", help="exit 1 on any collision or divergence")
    p.add_argument("--quiet", action="store_true", help="no per-step progress lines")
    return p


def _no_policy(graph: str) -> GvdnError:
    return GvdnError(f"no trained policy for {graph}: train one with train-grid and pass --policy PATH")


def resolve_policy(graph: str | None, policy_path: str | None) -> ResolvedPolicy:
    """The trained policy to run: the ``--policy`` file, else the preset's shipped policy.

    ``graph`` None means the policy file's own network (fig2i without a file). A network
    with no shipped policy (custom, or not shipped yet) raises the "no trained policy" error.
    """
    if policy_path is not None:
        policy = load_policy(policy_path)
        trained_on = policy.network
        if graph is None:
            return ResolvedPolicy(policy, trained_on, f"trained policy {policy_path}")
        network = RelationalNetwork.parse(graph)
        if policy.n_agents != network.n_agents:
            raise GvdnError(
                f"policy {policy_path} has {policy.n_agents} agents but network {graph} has {network.n_agents}"
            )
        note = "" if trained_on == network else f"note: the policy was trained on {trained_on!r}, not on {graph}"
        return ResolvedPolicy(policy, network, f"trained policy {policy_path}", note)
    graph = "fig2i" if graph is None else graph
    network = RelationalNetwork.parse(graph)
    shipped = shipped_policy_path(graph)  # None for a non-preset network or a preset with no shipped policy
    if shipped is None:
        raise _no_policy(graph)
    return ResolvedPolicy(load_policy(shipped), network, f"shipped policy {network.label}")


def _check_writable(path: Path) -> None:
    """Fail early, with one line, when ``path`` cannot be written; creates nothing that stays behind."""
    if path.is_dir() or not path.name:
        raise GvdnError(f"cannot write {path}: it is a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.",
                                         suffix=".probe"):
            pass
    except OSError as exc:
        raise GvdnError(f"cannot write {path}: {exc.strerror or exc}") from None


def _progress(k: int, r: StepRecord) -> None:
    arrivals = " ".join(f"{n}:{a:.2f}s" if a is not None else f"{n}:late" for n, a in r.arrival.items())
    extra = []
    if r.blocked:
        extra.append("blocked " + ",".join(r.blocked))
    if r.followers:
        extra.append("follow " + ",".join(f"{a}<-{b}" for a, b in r.followers))
    if r.contacts:
        extra.append(f"CONTACTS {len(r.contacts)}")
    if r.divergence:
        extra.append("DIVERGED " + ",".join(d["robot"] for d in r.divergence))
    print(f"  step {k:2d}  {r.duration:5.2f}s  moved [{arrivals}]  {'  '.join(extra)}", flush=True)


def summary_table(report: RolloutReport) -> str:
    """The end-of-run table: per robot, grid vs physics; then the totals."""
    names = list(report.grid_arrival_step)
    rows = [("robot", "grid arrival", "physics arrival", "crossing (grid)", "crossing (physics)", "mean move s")]
    for name in names:
        moves = [s.arrival[name] for s in report.steps if s.arrival.get(name) is not None]
        mean = f"{sum(moves) / len(moves):.2f}" if moves else "-"

        def pos(order: list[str], name: str = name) -> str:
            """1-based place of ``name`` in a crossing order, or '-'."""
            return str(order.index(name) + 1) if name in order else "-"

        rows.append((name, str(report.grid_arrival_step[name] or "-"), str(report.physics_arrival_step[name] or "-"),
                     pos(report.grid_crossing_order), pos(report.physics_crossing_order), mean))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    clear = min((s.min_clearance for s in report.steps), default=math.inf)
    wall = min((s.min_wall_clearance for s in report.steps), default=math.inf)
    durations = [s.duration for s in report.steps]
    lines += [
        "",
        f"grid steps {len(report.steps)}   sim time {report.sim_time:.1f} s   wall {report.wall_time:.2f} s   "
        f"real-time factor {report.real_time_factor:.0f}x",
        f"step duration mean {sum(durations) / max(len(durations), 1):.2f} s  max {max(durations, default=0):.2f} s"
        + (f"   late robots {report.late_robots} (period {report.step_period:g} s)" if report.step_period else ""),
        f"collisions {report.collisions} (robot-robot {report.robot_collisions})   divergences {report.divergences}   "
        f"min robot clearance {clear:.3f} m   min wall clearance {wall:.3f} m",
        f"crossing order: grid {', '.join(report.grid_crossing_order) or '(nobody crossed)'} | physics "
        f"{', '.join(report.physics_crossing_order) or '(nobody crossed)'}   "
        f"-> {'AGREES' if report.agrees else 'DIFFERS'} with the grid",
    ]
    if report.warnings:
        lines.append(f"MuJoCo warnings: {report.warnings}")
    return "\n".join(lines)


def run(argv: list[str] | None = None) -> int:
    """``rollout-physics`` itself: returns the exit status (0, or 1 for ``--strict`` failures).

    Bad input raises ``GvdnError`` (or ``OSError``); ``main`` turns those into one line and 2.
    """
    args = _parser().parse_args(argv)
    cell_size = args.cell_size
    layout = (load_layout(args.layout, cell_size=cell_size) if args.layout
              else GridLayout(cell_size=DEFAULT_CELL_SIZE if cell_size is None else cell_size))
    config = RolloutConfig(step_period=args.step_period, step_timeout=args.step_timeout,
                           record_rate=args.record_rate, seed=args.seed)
    resolved = resolve_policy(args.graph, args.policy)
    graph = args.graph if args.graph is not None else (resolved.network.label or "rollout")
    stem = resolved.network.label or "rollout"
    out = None if args.no_record else Path(args.out or f"{stem}.rrd")
    if out is not None:
        _check_writable(out)
    report_path = Path(args.report) if args.report else (out.with_suffix(".json") if out else Path(f"{stem}.json"))
    _check_writable(report_path)

    print(f"rollout-physics: network {stem} ({resolved.network.n_agents} agents), policy: {resolved.label}")
    if resolved.note:
        print(resolved.note)
    mode = f"fixed period {args.step_period:g} s" if args.step_period else "barrier"
    print(f"lab: cell {layout.cell_size:g} m, {mode}, seed {args.seed}"
          + (f", layout {args.layout}" if args.layout else ""))

    prov = provenance(argv)
    recorder = Recorder(out, layout=layout, n_agents=resolved.network.n_agents, name=stem) if out else None
    report = run_rollout(policy=resolved.policy, config=config, layout=layout, hooks=recorder, graph=stem,
                         policy_label=resolved.label, progress=None if args.quiet else _progress)
    if recorder is not None:
        recorder.close()  # written only after a complete rollout, atomically
    report.recording = str(out) if out else None
    doc = report.to_dict()
    # provenance of this run; the rollout options, layout and grid env options are in doc["config"]
    doc["run"] = {**prov, "graph": graph, "policy_file": args.policy, "layout_file": args.layout,
                  "network": resolved.network.to_dict()}
    atomic_write_json(report_path, doc)
    print()
    print(summary_table(report))
    print(f"report: {report_path}")
    if out is not None:
        print(f"recording: {out}   open it with: rerun {out}")
    if args.strict and (report.collisions or report.divergences):
        print(f"strict: {report.collisions} collision(s), {report.divergences} divergence(s)", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    sys.exit(main())
