"""The layers of a rollout's Rerun recording, one ``log_<thing>`` / ``send_<thing>`` function each: the static
scene (grid, lab, robots' bodies, the plots' series), the relational network, the grid steps, the physics
samples, the clearances and the text logs. Timelines: ``grid_step`` (sequence) and ``sim_time`` (duration, s).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from gvdn.relational import RelationalNetwork
from gvdn.switch import ACTION_DELTAS, COLS, GOALS, ROWS, is_open
from gvdn_lab.layout import GridLayout
from sim2real.lab import COLOURS, LabConfig, robot_outline, scenery
from sim2real.safety import SafetyMonitor, lab_wall_rects

SIM_TIME, GRID_STEP = "sim_time", "grid_step"
PAIR_COLOURS = [[128, 0, 160], [255, 140, 0], [0, 150, 150], [140, 90, 40], [230, 90, 170], [110, 130, 0]]
"""One colour per robot pair (6 for 4 robots), none of them a robot's."""
THRESHOLD_COLOUR = [20, 20, 20]
"""The minimum clearance line: black, which no robot and no pair is."""
FINDING_COLOUR = [255, 0, 255, 255]
"""Contacts and findings: magenta, which no robot and no pair is."""
TRAIL_EVERY = 3
"""Every third sample of a robot's path is drawn in its trail."""


def rgb(name: str, alpha: float = 1.0) -> list[int]:
    """A robot's colour as 8-bit RGBA."""
    r, g, b, _ = COLOURS[name]
    return [round(255 * r), round(255 * g), round(255 * b), round(255 * alpha)]


def colours(names: Sequence[str]) -> np.ndarray:
    """(n, 4) uint8: the robots' colours."""
    return np.array([rgb(n) for n in names], dtype=np.uint8)


def time_index(t: Sequence[float] | np.ndarray, k: Sequence[int] | np.ndarray) -> list[rr.TimeColumn]:
    """Both timelines of rows at sim times ``t`` (s) in grid steps ``k``."""
    return [rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=float)),
            rr.TimeColumn(GRID_STEP, sequence=np.asarray(k, dtype=np.int64))]


def log_network(rec: rr.RecordingStream, net: RelationalNetwork, names: Sequence[str]) -> None:
    """The relational network: a graph (node = agent, edge i -> j with its weight) and the matrix as text."""
    names = list(names[: net.n_agents])
    angle = np.linspace(np.pi / 2, np.pi / 2 + 2 * np.pi, len(names), endpoint=False)
    c = net.team_weights
    rec.log("network", rr.GraphNodes(node_ids=list(names), positions=np.column_stack([np.cos(angle),
                                                                                      -np.sin(angle)]) * 120,
                                     colors=[rgb(n) for n in names],
                                     labels=[f"{n} (c={c[i]:g})" for i, n in enumerate(names)]), static=True)
    w = net.weights
    edges = [(names[i], names[j]) for i in range(len(names)) for j in range(len(names)) if w[i, j] > 0 and i != j]
    rec.log("network", rr.GraphEdges(edges=edges, graph_type="directed"), static=True)
    rows = [f"| {names[i]} | " + " | ".join(f"{w[i, j]:g}" for j in range(len(names))) + " |"
            for i in range(len(names))]
    text = (f"# Relational network {net.label or ''}\n\nweights[i][j]: agent i is vested in agent j "
            "(self-loops on the diagonal); team weight c_j = sum_i w_ij.\n\n| i \\ j | "
            + " | ".join(names) + " |\n|" + "---|" * (len(names) + 1) + "\n" + "\n".join(rows)
            + "\n\nc = " + ", ".join(f"{n} {c[i]:g}" for i, n in enumerate(names)))
    rec.log("network_table", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def send_clearances(rec: rr.RecordingStream, st: dict[str, np.ndarray], names: Sequence[str], *,
                    layout: GridLayout, radius: float, min_clearance: float) -> None:
    """Clearance per robot pair and per robot to the walls (true poses, real shell) with the threshold line."""
    index = time_index(st["t"], st["step"])
    xy = st["position"][..., :2]  # (T, n, 2)
    monitor = SafetyMonitor(n=len(names), radius=radius, rects=lab_wall_rects(layout), min_clearance=min_clearance)
    pairs = list(zip(monitor.pi, monitor.pj, strict=True))
    clear = [monitor.clearances(p) for p in xy]
    pair = np.array([c[0] for c in clear]).reshape(len(clear), -1)
    wall = np.array([c[1] for c in clear])
    for p, (a, b) in enumerate(pairs):
        label = f"{names[a]}-{names[b]}"
        rec.log(f"plots/clearance/robots/{label}", rr.SeriesLines(names=[label],
                                                                  colors=[PAIR_COLOURS[p % len(PAIR_COLOURS)]]),
                static=True)
        rec.send_columns(f"plots/clearance/robots/{label}", indexes=index,
                         columns=rr.Scalars.columns(scalars=pair[:, p]))
    for i, name in enumerate(names):
        rec.log(f"plots/clearance/walls/{name}", rr.SeriesLines(names=[name], colors=[rgb(name)]), static=True)
        rec.send_columns(f"plots/clearance/walls/{name}", indexes=index,
                         columns=rr.Scalars.columns(scalars=wall[:, i]))
    ends = time_index(st["t"][[0, -1]], st["step"][[0, -1]])
    for group in ("robots", "walls"):
        path = f"plots/clearance/{group}/threshold"
        rec.log(path, rr.SeriesLines(names=[f"min clearance {min_clearance:g} m"], colors=[THRESHOLD_COLOUR],
                                     widths=[2.5]), static=True)
        rec.send_columns(path, indexes=ends, columns=rr.Scalars.columns(scalars=[min_clearance] * 2))


def send_log(rec: rr.RecordingStream, entity: str, rows: Sequence[tuple[float, int, str, str]]) -> None:
    """A text log of (sim time, grid step, text, level) rows."""
    if rows:
        t, k, text, level = zip(*rows, strict=True)
        rec.send_columns(entity, indexes=time_index(t, k), columns=rr.TextLog.columns(text=list(text),
                                                                                      level=list(level)))


def send_contacts(rec: rr.RecordingStream, contacts: Sequence[tuple[float, int, np.ndarray]]) -> None:
    """Each contact point (sim time, grid step, world position (3,)) in the 3D view: large, labelled, in a colour
    no robot has."""
    if contacts:
        t, k, where = zip(*contacts, strict=True)
        rec.send_columns("world/contacts", indexes=time_index(t, k),
                         columns=rr.Points3D.columns(positions=np.stack(where), radii=np.full(len(where), 0.06),
                                                     colors=np.tile([FINDING_COLOUR], (len(where), 1)).astype(np.uint8),
                                                     labels=[f"contact {x:.1f} s" for x in t]))


def send_findings(rec: rr.RecordingStream, findings: Sequence[tuple[str, str, float, float]]) -> None:
    """Each finding as a plottable signal: ``plots/findings/<kind>/<who>`` is 1 from its start to its end and 0
    around it (``findings``: kind (contact, clearance), who (``red-blue``, ``red-wall``), start, end in s)."""
    by_entity: dict[str, list[tuple[float, float]]] = {}
    for kind, who, start, end in findings:
        by_entity.setdefault(f"plots/findings/{kind}/{who}", []).append((start, end))
    for entity, spans in sorted(by_entity.items()):
        times, values = [0.0], [0.0]
        for start, end in sorted(spans):  # a step up and down (a series keeps one value per time: 1 ms apart)
            times += [max(start - 1e-3, times[-1] + 1e-6), start, end, end + 1e-3]
            values += [0.0, 1.0, 1.0, 0.0]
        rec.log(entity, rr.SeriesLines(names=[entity.split("/", 2)[2]], colors=[FINDING_COLOUR]), static=True)
        rec.send_columns(entity, indexes=[rr.TimeColumn(SIM_TIME, duration=times)],
                         columns=rr.Scalars.columns(scalars=values))


def log_scene(rec: rr.RecordingStream, layout: GridLayout, names: Sequence[str]) -> None:
    """What does not move: the grid's cells, walls and goals, the lab's floor, tiles, walls and goal pads,
    each robot's body and heading arrow, and the plots' series (names and colours)."""
    cells = [(r, c) for r in range(ROWS) for c in range(COLS)]
    open_cells = [(c, r) for r, c in cells if is_open(r, c)]
    walls = [(c, r) for r, c in cells if not is_open(r, c)]
    rec.log("grid/cells", rr.Boxes2D(centers=open_cells, half_sizes=[[0.5, 0.5]] * len(open_cells),
                                     colors=[[200, 200, 190]]), static=True)
    rec.log("grid/walls", rr.Boxes2D(centers=walls, half_sizes=[[0.5, 0.5]] * len(walls),
                                     colors=[[115, 84, 56]], labels=["wall"] * len(walls)), static=True)
    goals = [(GOALS[i][1], GOALS[i][0]) for i in range(len(names))]
    rec.log("grid/goals", rr.Boxes2D(centers=goals, half_sizes=[[0.4, 0.4]] * len(goals),
                                     colors=[rgb(n, 0.6) for n in names],
                                     labels=[f"{n} goal" for n in names]), static=True)
    lo, hi = layout.extent()
    mid = (lo + hi) / 2
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/floor", rr.Boxes3D(centers=[[mid[0], mid[1], -0.005]],
                                      half_sizes=[[(hi - lo)[0] / 2, (hi - lo)[1] / 2, 0.005]],
                                      colors=[[70, 70, 75]], fill_mode="solid"), static=True)
    blocks = scenery(LabConfig(n_robots=len(names), cell_size=layout.cell_size, origin=layout.origin))
    for entity, kinds, extra in (
            ("world/cells", ("tile",), {"colors": [[200, 200, 190]]}),
            ("world/walls", ("wall", "fence"), {"colors": [[115, 84, 56]]}),
            ("world/goals", ("goal",), {"colors": [rgb(n) for n in names],
                                        "labels": [f"{n} goal" for n in names]})):
        drawn = [b for b in blocks if b.kind in kinds]
        rec.log(entity, rr.Boxes3D(centers=[b.pos for b in drawn], half_sizes=[b.size for b in drawn],
                                   fill_mode="solid", **extra), static=True)
    radius, height = robot_outline()
    for name in names:
        rec.log(f"world/robots/{name}/body",
                rr.Cylinders3D(lengths=[height], radii=[radius], centers=[[0, 0, height / 2]],
                               colors=[rgb(name)], fill_mode="solid", labels=[name]), static=True)
        rec.log(f"world/robots/{name}/heading",
                rr.Arrows3D(origins=[[0, 0, height + 0.01]], vectors=[[0.25, 0, 0]],
                            colors=[[255, 255, 255]]), static=True)
        for part in ("linear_velocity", "angular_velocity"):
            rec.log(f"plots/{part}/{name}", rr.SeriesLines(colors=[rgb(name)], names=[name]), static=True)
        for side, dark in (("left", 1.0), ("right", 0.55)):
            shade = [round(c * dark) for c in rgb(name)[:3]]
            rec.log(f"plots/wheel_speed/{name}/{side}", rr.SeriesLines(colors=[shade], names=[f"{name} {side}"]),
                    static=True)


def executed_cells(start: Sequence[tuple[int, int]], moves: Sequence[Any], names: Sequence[str]) -> tuple[
        list[float], list[int], list[list[tuple[int, int]]]]:
    """Where the executed run has each agent on the grid: at time 0 (step 0) its start cell, and from each move's
    ``done`` on (that move's step) its destination; a move never done never moves it. Returns the event times,
    their grid steps and the (n,) cells (row, col) at each."""
    cells = [tuple(c) for c in start]
    times, steps, states = [0.0], [0], [list(cells)]
    for m in sorted((m for m in moves if m.done is not None), key=lambda m: (m.done, m.step)):
        cells[names.index(m.robot)] = tuple(m.dst)
        times.append(float(m.done))
        steps.append(int(m.step))
        states.append(list(cells))
    return times, steps, states


def send_grid(rec: rr.RecordingStream, rows: Sequence[dict[str, Any]], names: Sequence[str],
              moves: Sequence[Any] = ()) -> None:
    """The grid on the executed run's clock: ``grid/agents`` where the run has each agent (``executed_cells``),
    ``grid/moves`` an arrow per move from its release to its end; the grid's own plan beside it, on the grid's
    clock: ``grid/plan`` (translucent halos) the cells each step's plan leads to from that step's start,
    ``grid/blocked`` its blocked moves; ``world/targets`` each step's waypoints. ``rows``: one per grid step
    (``Recorder.grid_step``)."""
    if not rows:
        return
    n, colour = len(names), colours(names)
    times, steps, states = executed_cells(rows[0]["before"], moves, names)
    agents = np.array([[(c, r) for r, c in state] for state in states], dtype=float).reshape(-1, 2)
    rec.send_columns("grid/agents", indexes=time_index(times, steps), columns=rr.Points2D.columns(
        positions=agents, colors=np.tile(colour, (len(states), 1)), radii=np.full(len(agents), 0.3),
        labels=[name[0].upper() for _ in states for name in names]).partition([n] * len(states)))
    # an arrow for each move while it is under way (released, not yet done)
    marks = sorted({float(t) for m in moves for t in (m.released, m.done) if t is not None})
    origins, vectors, move_colours, lengths = [], [], [], []
    for t in marks:
        going = [m for m in moves if m.released is not None and m.released <= t and (m.done is None or t < m.done)]
        for m in going:
            (r0, c0), (r1, c1) = m.src, m.dst
            origins.append((c0, r0))
            vectors.append((c1 - c0, r1 - r0))
            move_colours.append(colour[names.index(m.robot)])
        lengths.append(len(going))
    if marks:
        step_at = [max([m.step for m in moves if m.released is not None and m.released <= t], default=0)
                   for t in marks]
        rec.send_columns("grid/moves", indexes=time_index(marks, step_at), columns=rr.Arrows2D.columns(
            origins=np.array(origins, dtype=float).reshape(-1, 2),
            vectors=np.array(vectors, dtype=float).reshape(-1, 2),
            colors=np.array(move_colours, dtype=np.uint8).reshape(-1, 4)).partition(lengths))
    index = time_index([g["t"] for g in rows], [g["k"] for g in rows])
    plan = np.array([[(c, r) for r, c in g["after"]] for g in rows], dtype=float).reshape(-1, 2)
    faint = colour.copy()
    faint[:, 3] = 70  # translucent: the plan's halo around (or ahead of) the executed agent
    rec.send_columns("grid/plan", indexes=index, columns=rr.Points2D.columns(
        positions=plan, colors=np.tile(faint, (len(rows), 1)), radii=np.full(len(plan), 0.42),
        labels=[f"{name[0]} plan" for _ in rows for name in names]).partition([n] * len(rows)))
    b_origins, b_vectors, b_labels, b_lengths = [], [], [], []
    for g in rows:
        for i in g["blocked"]:
            dr, dc = ACTION_DELTAS[int(g["actions"][i])]
            b_origins.append((g["before"][i][1], g["before"][i][0]))
            b_vectors.append((0.5 * dc, 0.5 * dr))
            b_labels.append(f"{names[i]} blocked")
        b_lengths.append(len(g["blocked"]))
    rec.send_columns("grid/blocked", indexes=index, columns=rr.Arrows2D.columns(
        origins=np.array(b_origins, dtype=float).reshape(-1, 2),
        vectors=np.array(b_vectors, dtype=float).reshape(-1, 2),
        colors=np.tile([[255, 40, 40, 255]], (len(b_labels), 1)).astype(np.uint8),
        labels=b_labels).partition(b_lengths))
    targets = np.concatenate([np.column_stack([g["targets"], np.full(n, 0.02)]) for g in rows])
    rec.send_columns("world/targets", indexes=index, columns=rr.Points3D.columns(
        positions=targets, colors=np.tile(colour, (len(rows), 1))).partition([n] * len(rows)))


def send_physics(rec: rr.RecordingStream, st: dict[str, np.ndarray] | None, names: Sequence[str], *,
                 ends: Sequence[dict[str, Any]], trail_upto: Sequence[int]) -> None:
    """Robot transforms, trails and the time series (less the velocity plots for reported poses); ``ends``:
    each finished grid step's time, step and duration, ``trail_upto``: the samples taken by then."""
    if st is not None:
        index = time_index(st["t"], st["step"])
        pos, quat = st["position"], st["quat"]
        for i, name in enumerate(names):
            rec.send_columns(f"world/robots/{name}", indexes=index, columns=rr.Transform3D.columns(
                translation=pos[:, i], quaternion=quat[:, i]))
            if "forward" not in st:
                continue
            rec.send_columns(f"plots/linear_velocity/{name}", indexes=index,
                             columns=rr.Scalars.columns(scalars=st["forward"][:, i]))
            rec.send_columns(f"plots/angular_velocity/{name}", indexes=index,
                             columns=rr.Scalars.columns(scalars=st["yaw_rate"][:, i]))
            for s, side in enumerate(("left", "right")):
                rec.send_columns(f"plots/wheel_speed/{name}/{side}", indexes=index,
                                 columns=rr.Scalars.columns(scalars=st["wheels"][:, i, s]))
        n = len(names)
        if n > 1:
            a, b = np.triu_indices(n, 1)
            gaps = np.linalg.norm(pos[:, a, :2] - pos[:, b, :2], axis=-1).min(axis=1)
            rec.send_columns("plots/min_distance", indexes=index, columns=rr.Scalars.columns(scalars=gaps))
        if ends:  # each robot's path so far at the end of every grid step, thinned
            thin = pos[::TRAIL_EVERY].copy()
            thin[..., 2] = 0.01
            strips = [thin[: -(-upto // TRAIL_EVERY), i] for upto in trail_upto for i in range(n)]
            rec.send_columns("world/trails", indexes=time_index([e["t"] for e in ends], [e["k"] for e in ends]),
                             columns=rr.LineStrips3D.columns(
                                 strips=strips, colors=np.tile(colours(names), (len(ends), 1))
                             ).partition([n] * len(ends)))
    if ends:
        rec.send_columns("plots/step_duration", indexes=time_index([e["t"] for e in ends], [e["k"] for e in ends]),
                         columns=rr.Scalars.columns(scalars=np.array([e["duration"] for e in ends])))
