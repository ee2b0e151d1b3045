"""Measure each controller's tracking error: how far off the straight line between cell centres a robot
drives and stops, the error budget's ``tracking`` term (``ControllerProfile.tracking``).

    python scripts/tracking_error.py [--graphs fig2a,...] [--trials 5] [--disturb harsh]

Every shipped policy is driven with the MuJoCo robots under the disturbances given, with localization and
calibration error set to zero (their share of the budget is its sigma term, not this one); for every move,
the largest distance of the true centre from the line from where it started to its cell's centre, from
its start to the next move's release. Prints the largest per controller beside the profile's value.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from gvdn.policy import load_policy, shipped_policy_path
from sim2real.controller import PROFILES
from sim2real.disturbances import load_disturbances
from sim2real.rollout import RolloutConfig, run_rollout


class _Positions:
    """Recording hooks that keep only the robots' true positions."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.xy: list[np.ndarray] = []

    def sample(self, *, t: float, position: np.ndarray, **_: object) -> None:
        self.t.append(t)
        self.xy.append(position[:, :2].copy())

    def __getattr__(self, name: str):  # every other hook: ignored
        return lambda **_: None


def largest_offset(report, positions: _Positions) -> float:
    """m: the largest distance of a robot from the line from where it started each move to the centre of its
    target cell, while it drives the move and stands after it (stopping short along that line is the goal
    tolerance's share of the budget, not this)."""
    times, xy = np.array(positions.t), np.stack(positions.xy)
    layout_centre = report.config["layout"]
    size, origin = layout_centre["cell_size"], np.array(layout_centre["origin"], dtype=float)
    worst = 0.0
    names = list(report.grid_arrival_step)
    by_robot: dict[str, list] = {n: sorted((m for m in report.moves if m.robot == n), key=lambda m: m.index)
                                 for n in names}
    for i, name in enumerate(names):
        moves = by_robot[name]
        for k, m in enumerate(moves):
            if m.started is None:
                continue
            end = moves[k + 1].released if k + 1 < len(moves) and moves[k + 1].released is not None else times[-1]
            seen = xy[(times >= m.started) & (times <= end), i]
            if not len(seen):
                continue
            a, b = seen[0], origin + size * np.array([m.dst[1], -m.dst[0]])  # from where it stood to the centre
            u = (b - a) / np.linalg.norm(b - a)
            off = np.abs((seen - a) @ np.array([-u[1], u[0]]))
            worst = max(worst, float(off.max()))
    return worst


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graphs", default="fig2a,fig2b,fig2c,fig2d,fig2e,fig2f,fig2g,fig2h,fig2i")
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--disturb", default="harsh")
    args = p.parse_args()
    dist = replace(load_disturbances(args.disturb), loc_bias=0.0, loc_noise=0.0, yaw_noise=0.0,
                   calibration_error=0.0)
    for controller, profile in PROFILES.items():
        worst = 0.0
        for graph in args.graphs.split(","):
            policy = load_policy(shipped_policy_path(graph))
            for seed in range(args.trials):
                hooks = _Positions()
                report = run_rollout(policy=policy, config=RolloutConfig(controller=controller, disturbances=dist,
                                                                          seed=seed), hooks=hooks)
                worst = max(worst, largest_offset(report, hooks))
        print(f"{controller}: largest offset from the line {worst:.3f} m (profile tracking {profile.tracking:g} m)")


if __name__ == "__main__":
    main()
