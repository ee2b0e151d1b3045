"""Load an exported schedule (``export-schedule``) for the executor (``gvdn_lab.executor``): read it, verify
it (``gvdn_lab.schedule_check``) and give back its grid plan."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import read_json_file
from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES, NOOP
from gvdn_lab.executor import SCHEDULE_FILE, SCHEMA, layout_of
from gvdn_lab.schedule_check import verify_schedule
from sim2real.lab_bundle import check_plan_folder
from sim2real.plan import GridPlan
from sim2real.schemas import schema_text


def load_schedule(path: str | Path, *, allow_modified: bool = False) -> dict[str, Any]:
    """``schedule.json`` in the folder ``path`` (or the file ``path`` itself), checked to be a whole
    ``gvdn.schedule/1`` exactly as export-schedule makes it of its own plan and layout
    (``gvdn_lab.schedule_check``); a lab's plan folder also as its manifest says, with this gvdn's
    ``gvdn_lab`` (``sim2real.lab_bundle.check_plan_folder``; not with ``allow_modified``). Anything else is one
    ``GvdnError`` line."""
    path = Path(path)
    if not allow_modified:
        check_plan_folder(path if path.is_dir() else path.parent)  # a plan's schedule.json is its plan's
    file = path / SCHEDULE_FILE if path.is_dir() else path
    if not os.path.lexists(file):
        raise GvdnError(f"no schedule at {path}" + (f" (no {SCHEDULE_FILE} in it)" if path.is_dir() else ""))
    doc = read_json_file(file, what=f"schedule {file}")
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise GvdnError(f"{file} is not a {SCHEMA} schedule (export-schedule writes one)")
    try:
        layout = layout_of(doc)
        RelationalNetwork(doc["network"]["weights"], doc["network"]["names"], warn=False)
    except GvdnError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise GvdnError(f"{file}: malformed schedule ({exc!r:.80})") from None
    verify_schedule(doc, layout, source=str(file), schema=schema_text())
    return doc


def plan_of(schedule: Mapping[str, Any]) -> GridPlan:
    """The grid plan a schedule was made from: each robot's start cell and its moves by grid step.

    Raises ``GvdnError`` for a schedule whose waypoints do not chain (a waypoint not starting where the
    last one ended) or whose robots are not the first agents in colour order.
    """
    robots = list(schedule["robots"])
    if tuple(robots) != AGENT_NAMES[: len(robots)]:
        raise GvdnError(f"schedule robots {robots} are not the first {len(robots)} of {list(AGENT_NAMES)}")
    steps = int(schedule["plan"]["grid_steps"])
    trace = np.zeros((steps + 1, len(robots), 2), dtype=np.int64)
    for i, r in enumerate(robots):
        cell = list(schedule["robots"][r]["start"]["cell"])
        by_step = {int(w["step"]): w for w in schedule["robots"][r]["waypoints"]}
        for t in range(steps + 1):
            w = by_step.get(t)
            if w is not None:
                if list(w["from"]) != cell:
                    raise GvdnError(f"schedule: {w['id']} starts at {w['from']}, but {r} is at {cell} then")
                cell = list(w["to"])
            trace[t, i] = cell
    arrival = {r: schedule["plan"]["arrival_step"].get(r) for r in robots}
    return GridPlan(trace=trace, actions=np.full((steps, len(robots)), NOOP, dtype=np.int64),
                    blocked=[[] for _ in range(steps)], arrival_step=arrival)
