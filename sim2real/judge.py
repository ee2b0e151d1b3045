"""The verdict on a simulated run, from its execution's records and the true poses: each release audited,
each robot-robot interval attributed, a stall named robot by robot, the final cells checked, and the
``RolloutReport`` that ``rollout-physics`` prints and sweeps tabulate."""

from __future__ import annotations

import time

import numpy as np

from gvdn.switch import AGENT_NAMES, COLS
from gvdn_lab.crossing import crossing_order
from gvdn_lab.facts import SETTLED_SPEED
from sim2real.release import Rule
from sim2real.report import MoveRecord, RolloutReport, Stall, send_intervals, send_moves, send_steps, step_records
from sim2real.run import DRIVING, IDLE, PAUSED, Run
from sim2real.safety import Interval


def attribute(run: Run, iv: Interval, *, by_dependencies: bool = True) -> str:
    """What brought two robots of a robot-robot interval together: a move released into a cell the other robot
    had not truly left (its shell still overlapping the cell at the release, as audited: the release rule
    failed, which must not happen), or robots in adjacent cells, with no dependency between the moves they
    were on or with it met (the leaver truly out when the waiter went): the error budget's domain.
    ``by_dependencies``: whether the graph's dependencies released the moves (not so for a clock's)."""
    a, b = (run.names.index(w) for w in iv.who)

    def move_at(i: int) -> MoveRecord | None:
        """Robot i's latest move released by the interval's start (in progress, or done: it stands)."""
        recs = [r for (k, _), r in run.records.items()
                if k == i and r.released is not None and r.released <= iv.start + 1e-9]
        return max(recs, key=lambda r: r.index) if recs else None

    def driving(m: MoveRecord | None) -> bool:
        return m is not None and (m.done is None or m.done > iv.start)

    ma, mb = move_at(a), move_at(b)
    met = ""
    if by_dependencies:
        for (w, mw), o in (((a, ma), b), ((b, mb), a)):
            if not driving(mw):
                continue
            for dep in run.graph.deps.get((w, mw.index), ()):
                if dep.before.robot != o:
                    continue
                clear = mw.leaver_clearance
                if clear is None or clear < 0:  # released while the leaver had not truly left: the rule failed
                    still = ("" if clear is None else
                             f" while {run.names[o]}'s shell still overlapped it by {-clear:.3f} m")
                    return (f"released move: {run.names[w]}'s move into {dep.cell}{still} (released "
                            f"{mw.released:.2f} s)")
                met = f"; {run.names[w]} was released after {run.names[o]} had left {dep.cell} by {clear:.3f} m"

    def where(i: int, m: MoveRecord | None) -> str:
        if m is None:
            return f"{run.names[i]} in its start cell"
        return f"{run.names[i]} into {tuple(m.dst)}" if driving(m) else f"{run.names[i]} in {tuple(m.dst)}"

    kind = "the dependency met" if met else "no dependency"
    return f"adjacent cells, {kind}: {where(a, ma)}, {where(b, mb)}{met}"



def stall(run: Run, rule: Rule, reason: str) -> None:
    """The run cannot finish: name each unfinished robot, what it waits for or cannot reach, since when."""
    poses = run.lab.poses()
    vel = run.lab.velocities(poses[:, 2])
    robots = []
    for i in range(run.n):
        m = run.next_move[i]
        if run.nav[i] != IDLE:
            move = run.moves[i][m - 1]
            away = float(np.hypot(*(poses[i, :2] - run.cells.true_xy(i, move.dst))))
            state = (f"has not reached {move.dst} ({away:.2f} m away)" if run.nav[i] in (DRIVING, PAUSED)
                     else f"has not started its move to {move.dst}")
            since = run.records[(i, move.index)].released
        elif m < len(run.moves[i]):
            gate = rule.due(i, run.moves[i][m])
            if gate is not None:
                state, since = f"waits for {gate}", run.last_progress
            else:
                state, since = f"waits: {'; '.join(run.blocking[i][1]) or 'nothing'}", run.blocking[i][0]
        elif abs(vel[i, 0]) >= run.ctrl.config.settle_speed or abs(vel[i, 1]) >= run.ctrl.config.settle_turn:
            state = f"is not settled (moving at {vel[i, 0]:.2f} m/s, {vel[i, 1]:.2f} rad/s)"
            since = run.last_progress
        else:
            continue
        robots.append({"robot": run.names[i], "state": state, "since": since or 0.0,
                       "next_move": m, "step": run.moves[i][min(m, len(run.moves[i]) - 1)].step
                       if run.moves[i] else 0})
    run.stall = Stall(time=run.t, since=run.last_progress, reason=reason, robots=robots)
    run.event("ERROR", f"STALL: {reason}: {run.stall.describe()}")

def final_checks(run: Run) -> None:
    """Every robot that finished its moves must stand still in its final cell."""
    poses = run.lab.poses()
    vel = run.lab.velocities(poses[:, 2])
    cells = run.cells.cells_of(poses[:, :2])
    final = run.plan.trace[-1]
    for i in range(run.n):
        if run.next_move[i] < len(run.moves[i]) or run.nav[i] != IDLE:
            continue
        r, c = map(int, final[i])
        moving = abs(vel[i, 0]) > SETTLED_SPEED
        if int(cells[i]) != r * COLS + c or moving:
            reason = "not settled at the end" if int(cells[i]) == r * COLS + c else f"not in {(r, c)} at the end"
            off = float(np.hypot(*(poses[i, :2] - run.cells.true_xy(i, (r, c)))))
            run.divergence.append({"robot": run.names[i], "step": run.plan.n_steps, "reason": reason,
                                    "distance": off, "time": run.t})

def build_report(run: Run, rule: Rule, *, graph: str, policy_label: str, wall_start: float) -> RolloutReport:
    """The report of a finished run (``sim2real.report.RolloutReport``), each robot-robot interval attributed."""
    cfg, n = run.config, run.n
    for iv in (*run.safety.contacts.all(), *run.safety.violations.all()):
        if iv.kind == "robot-robot" and not iv.cause:
            iv.cause = attribute(run, iv, by_dependencies=rule.uses_dependencies)
    rule.finish()  # what the moves never released waited for
    steps = step_records(run.plan, run.records, execution=cfg.execution, step_start=rule.step_start,
                         step_period=cfg.step_period)
    if run.hooks is not None:
        send_steps(run.hooks, run.plan, steps, target=run.cells.believed_xy)
        send_moves(run.hooks, sorted(run.records.values(), key=lambda m: (m.step, AGENT_NAMES.index(m.robot))))
        send_intervals(run.hooks, run.safety)
    done = [m.done for m in run.records.values()]
    makespan = max(done) if done and all(d is not None for d in done) else None
    if not done:
        makespan = 0.0
    grid_trace = run.plan.trace
    physics_trace = np.stack([np.stack(divmod(c, COLS), axis=-1) for c in run.physics_trace])
    moves = sorted(run.records.values(), key=lambda m: (m.step, AGENT_NAMES.index(m.robot)))
    return RolloutReport(
        graph=graph, policy=policy_label, n_agents=n, mode=cfg.label, controller=cfg.controller,
        cell_size=run.layout.cell_size, step_period=cfg.step_period, seed=cfg.seed, steps=steps, moves=moves,
        contacts=run.safety.contacts.all(), violations=run.safety.violations.all(), stall=run.stall,
        grid_arrival_step=dict(run.plan.arrival_step), physics_arrival_step=run.physics_arrival,
        arrival_time=run.arrival_time,
        grid_crossing_order=list(crossing_order(grid_trace, n)),
        physics_crossing_order=list(crossing_order(physics_trace, n)),
        divergence=run.divergence, min_pair_clearance=run.safety.min_pair,
        min_wall_clearance=run.safety.min_wall, makespan=makespan, sim_time=run.t,
        wall_time=time.perf_counter() - wall_start, warnings=run.lab.warnings(),
        min_clearance=cfg.min_clearance,
        disturbance={"ranges": cfg.disturbances.to_dict(),
                     **(run.dist.summary() if run.dist is not None else {})},
        error_budget={} if run.budget is None else {
            "holds": run.budget.ok, "clearance": run.budget.clearance, "need": run.budget.need,
            "certified": run.budget.certified, "where": run.budget.where, "line": run.budget.describe(),
            "terms": {t.name: {"value": t.value, "need": t.need, "holds": t.holds, "where": t.where}
                      for t in run.budget.terms},
            "errors": run.budget.budget.errors.to_dict()},
        dependencies=[{"robot": AGENT_NAMES[d.after.robot], "step": d.after.step, "move": d.after.index,
                       "waits_for": AGENT_NAMES[d.before.robot], "leaving": list(d.cell),
                       "their_move": d.before.index} for d in run.graph.edges],
    )
