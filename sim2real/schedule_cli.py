"""``export-schedule``: a grid policy's plan as a schedule for the real lab (JSON, CSV per robot, ROS 2 bag).

    export-schedule --graph fig2i [--policy FILE] [--layout lab.toml] [--cell-size M]
                    [--controller tb4-nav2] [--disturb harsh] [--namespace red=robot1 ...] --out plan/ [--force]

Plays the policy in the grid (the source of truth), builds its dependency graph and writes into
``--out``: ``schedule.json`` (``gvdn.schedule/1``: per robot its waypoints in its map frame, what
each waits for, and the dispatch order per grid step), ``schedule.schema.json``, ``<namespace>.csv``
per robot and ``bag/``, a ROS 2 bag with a ``nav_msgs/msg/Path`` on ``/<namespace>/plan`` per robot
and the schedule on ``/schedule``. The plan's error budget (``gvdn_lab.budget``) is checked under
``--controller`` and ``--disturb`` (the lab's navigator and its bad day) and written into the schedule,
so that the lab's preflight checks the lab against what was verified; a plan it refuses is not exported.
Bad input: one ``error:`` line and exit status 2, nothing written.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn.policy import shipped_policy_path
from gvdn.provenance import provenance
from gvdn.switch import AGENT_NAMES
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from sim2real.cli import add_plan_flags, resolve_policy
from sim2real.controller import PROFILES
from sim2real.lab import robot_outline
from sim2real.layout import layout_from
from sim2real.plan import play_grid
from sim2real.rollout import check_passable
from sim2real.rollout_config import verify_plan
from sim2real.schedule import build_schedule, check_out, rosbags_version, write_schedule


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="export-schedule",
        description="Export a G-VDN grid policy's plan for the real lab: per-robot waypoints in each robot's map "
        "frame with what each waits for, as JSON (with its JSON Schema), CSV per robot and a ROS 2 bag.",
    )
    add_plan_flags(p)
    p.add_argument("--controller", choices=sorted(PROFILES), default="tb4-nav2",
                   help="the lab's navigator, whose goal tolerance and tracking the plan's error budget assumes "
                        "(TurtleBot4's nav2: tb4-nav2)")
    p.add_argument("--disturb", default="harsh",
                   help="the disturbances the plan's error budget must carry: nominal, moderate, harsh or a TOML file")
    p.add_argument("--namespace", action="append", default=[], metavar="COLOUR=NS",
                   help="a robot's ROS 2 namespace, e.g. red=robot1 (repeatable; default: its colour)")
    p.add_argument("--out", required=True, help="output folder (must be empty or new, unless --force)")
    p.add_argument("--force", action="store_true",
                   help="replace the plan in a non-empty --out as a whole (a folder holding only an exported plan; "
                        "anything else in it is refused, never deleted)")
    return p


def parse_namespaces(items: Sequence[str]) -> dict[str, str]:
    """``["red=robot1", ...]`` -> ``{"red": "robot1"}``; checked further by ``resolve_namespaces``."""
    out: dict[str, str] = {}
    for item in items:
        colour, sep, ns = item.partition("=")
        colour = colour.strip().lower()
        if not sep or not ns.strip():
            raise GvdnError(f"--namespace {item!r}: expected COLOUR=NAMESPACE, e.g. red=robot1")
        if colour not in AGENT_NAMES:
            raise GvdnError(f"--namespace {item!r}: unknown robot {colour!r}; expected one of {list(AGENT_NAMES)}")
        if colour in out:
            raise GvdnError(f"--namespace names {colour} twice")
        out[colour] = ns.strip()
    return out


def summary_lines(schedule: Mapping[str, Any], written: Sequence[Path]) -> list[str]:
    """Per robot: namespace, waypoints, waits and arrival step; the steps with a follower; the files written."""
    rows = [("robot", "namespace", "waypoints", "waits", "arrival step")]
    for name, robot in schedule["robots"].items():
        waits = sum(len(w["wait_for"]) for w in robot["waypoints"])
        rows.append((name, robot["namespace"], str(len(robot["waypoints"])), str(waits),
                     str(robot["arrival_step"] or "never")))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    follows = [f"step {d['step']}: " + ", ".join(f"{f['leader']} before {f['follower']}" for f in d["follows"])
               for d in schedule["dispatch"] if d["follows"]]
    plan = schedule["plan"]
    lines += [f"grid steps {plan['grid_steps']}, {plan['moves']} waypoints, {plan['dependencies']} waits; "
              f"crossing order {', '.join(plan['crossing_order']) or '(nobody crossed)'}",
              "leaders first: " + ("; ".join(follows) if follows else "no step has a follower")]
    lines += ["wrote " + ", ".join(f"{p}/" if p.name == "bag" else str(p) for p in written)]
    return lines


def run(argv: list[str] | None = None) -> int:
    """``export-schedule`` itself; bad input raises ``GvdnError`` (``main`` makes it one line and exit 2)."""
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    check_out(out, force=args.force)  # fail before the work
    namespaces = parse_namespaces(args.namespace)
    layout = layout_from(args.layout, cell_size=args.cell_size)
    check_passable(layout, radius=robot_outline()[0], min_clearance=DEFAULT_MIN_CLEARANCE)
    resolved = resolve_policy(args.graph, args.policy)
    graph = args.graph if args.graph is not None else (resolved.network.label or "schedule")
    policy_file = args.policy if args.policy is not None else shipped_policy_path(graph)
    prov = provenance(argv)
    prov["versions"]["rosbags"] = rosbags_version()
    plan = play_grid(resolved.policy)
    verified = verify_plan(plan.trace, layout, radius=robot_outline()[0], controller=args.controller,
                           disturb=args.disturb)
    schedule = build_schedule(plan, layout, network=resolved.network, graph_name=graph, policy_label=resolved.label,
                              policy_file=policy_file, layout_file=args.layout, namespaces=namespaces, provenance=prov,
                              error_budget=verified)
    written = write_schedule(schedule, out, force=args.force)
    print(f"export-schedule: network {resolved.network.label or graph} ({resolved.network.n_agents} robots), "
          f"policy: {resolved.label}")
    if resolved.note:
        print(resolved.note)
    print(f"lab: cell {layout.cell_size:g} m, " + (f"layout {args.layout}" if args.layout else "default layout")
          + ", waypoints in each robot's map frame")
    print(f"{verified['line']} (under {args.controller}, {args.disturb})")
    print("\n".join(summary_lines(schedule, written)))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
