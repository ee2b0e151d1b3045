"""Write an example lab bag: an exported schedule run in MuJoCo, recorded as the lab records its robots.

To try ``compare-run`` without a lab: the schedule is played in MuJoCo (``rollout-physics --schedule``'s
run) and each robot's true pose is written, in its map frame, on ``/<ns>/amcl_pose`` and ``/tf``, as
``ros2 bag record`` would store them. Known errors make the comparison show something: ``--shift``
moves a robot's reported poses (as a localization bias does), ``--delay`` stamps them later (a robot
that started late):

    export-schedule --graph fig2i --out plan/
    python scripts/example_bag.py --schedule plan/ --out lab_bag/     # blue +0.05 m in x, green 2 s late
    compare-run --bag lab_bag/ --schedule plan/                        # finds both
"""

from __future__ import annotations

import os

import numpy as np

from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn_lab.executor import layout_of
from sim2real.executor import load_schedule
from sim2real.pose_bag import TOPICS, PoseTrace, write_pose_bag
from sim2real.rollout import RolloutConfig, run_schedule

START_NS = 1_700_000_000 * 10**9
"""The bag's first stamp (ns since the epoch): any fixed instant; compare-run counts from a bag's first pose."""


def _per_robot(text: str, *, width: int, what: str) -> dict[str, tuple[float, ...]]:
    """``blue:0.05,0;green:...`` -> {robot: numbers}; ``none`` for nothing."""
    if text.strip().lower() == "none":
        return {}
    out = {}
    for item in text.split(";"):
        robot, _, numbers = item.partition(":")
        try:
            values = tuple(float(v) for v in numbers.split(","))
        except ValueError:
            raise GvdnError(f"{what}: expected ROBOT:{','.join(['N'] * width)}, got {item!r}") from None
        if len(values) != width or not all(np.isfinite(values)) or max(abs(v) for v in values) > 100:
            raise GvdnError(f"{what}: expected ROBOT:{','.join(['N'] * width)} with |N| <= 100, got {item!r}")
        out[robot.strip()] = values
    return out


def run(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="example_bag.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--schedule", required=True, help="export-schedule's folder (or its schedule.json)")
    p.add_argument("--out", required=True, help="the bag folder to write (must not exist)")
    p.add_argument("--shift", default="blue:0.05,0", help="ROBOT:DX,DY in metres (world frame), ';'-separated, "
                   "or none (default blue:0.05,0)")
    p.add_argument("--delay", default="green:2.0", help="ROBOT:SECONDS its poses are stamped late, or none "
                   "(default green:2.0)")
    p.add_argument("--topics", default="amcl,tf", help="amcl, tf or amcl,tf (default: both, as the lab records)")
    p.add_argument("--rate", type=float, default=10.0, help="poses per second per robot (default 10, as AMCL)")
    p.add_argument("--seed", type=int, default=0, help="the simulation's seed (default 0)")
    args = p.parse_args(argv)
    schedule = load_schedule(args.schedule)
    if os.path.lexists(args.out):
        raise GvdnError(f"--out {args.out} exists; a bag is written into a new folder")
    shift = _per_robot(args.shift, width=2, what="--shift")
    delay = _per_robot(args.delay, width=1, what="--delay")
    robots = list(schedule["robots"])
    unknown = sorted((set(shift) | set(delay)) - set(robots))
    if unknown:
        raise GvdnError(f"no robot {', '.join(unknown)} in the schedule (it has {', '.join(robots)})")
    if not 1 <= args.rate <= 100:
        raise GvdnError(f"--rate must be 1-100 Hz, got {args.rate}")
    topics = tuple(t.strip() for t in args.topics.split(","))
    if not topics or any(t not in TOPICS for t in topics):
        raise GvdnError(f"--topics must be amcl, tf or amcl,tf, got {args.topics!r}")
    trace = PoseTrace()
    report = run_schedule(schedule=schedule, config=RolloutConfig(seed=args.seed), hooks=trace)
    if not report.completed:
        raise GvdnError("the simulated run of this schedule did not complete; nothing to record")
    layout, t, poses = layout_of(schedule), trace.t, trace.poses
    end = t[-1] + max((d[0] for d in delay.values()), default=0.0)
    grid = np.arange(0.0, end, 1.0 / args.rate)
    map_poses = {}
    for i, robot in enumerate(robots):
        late = delay.get(robot, (0.0,))[0]
        at = grid - late  # the simulated instant each stamp reports, interpolated as a pose estimate is
        x, y = (np.interp(at, t, poses[:, i, j]) for j in (0, 1))
        xy = np.column_stack([x, y]) + np.array(shift.get(robot, (0.0, 0.0)))
        yaw = np.interp(at, t, np.unwrap(poses[:, i, 2])) + np.radians(layout.frame(robot).rotation_deg)
        map_poses[robot] = np.column_stack([layout.to_map(xy, robot), yaw])
    write_pose_bag(args.out, schedule, times=grid, map_poses=map_poses, start_ns=START_NS, topics=topics)
    print(f"wrote {args.out}: {len(robots)} robots x {len(grid)} poses at {args.rate:g} Hz on {', '.join(topics)}; "
          f"shifted {args.shift}, delayed {args.delay}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
