"""Verifying an exported schedule before anything drives it: a schedule is run only if it is exactly
what ``export-schedule`` makes of its own plan and layout.

A schedule file travels (to the lab, through editors); whatever reads it back checks, in order:
1. its form against the JSON Schema (``sim2real/schemas/schedule.schema.json``, copied into every plan
   folder) where the schema is given and ``jsonschema`` is installed, and in any case the types this
   module reads (integers are integers, coordinates finite numbers), with bounded sizes
   (``MAX_GRID_STEPS``);
2. the plan: each robot's waypoints chain from its start cell, one open neighbouring cell per move,
   at increasing grid steps, with indices and ids in order; its arrival step is where its waypoints
   reach its goal, and the plan ends when the last robot arrives; namespaces and topics agree;
3. the waits: equal, waypoint for waypoint, to the Action Dependency Graph rebuilt from that plan
   (``gvdn_lab.adg.build_graph``, which refuses a cyclic plan): none missing, none extra, no unknown
   waypoint, no wait on oneself;
4. the poses: every cell centre of the layout leaves a robot clear of the cell's walls; each robot's map
   frame is the layout's and every pose is in it (``FRAME_ID``); every waypoint (and start) within
   ``POSE_TOLERANCE`` of where the layout puts that cell in that robot's map, heading within
   ``YAW_TOLERANCE`` of the move's direction, in radians and in degrees alike.

Each failure is one ``GvdnError`` line naming the robot, the waypoint and the field.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from gvdn_lab.adg import build_graph, dispatch_order
from gvdn_lab.crossing import crossing_order
from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import CALIBRATION_TOLERANCE, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES, COLS, GOALS, ROWS, is_open, start_yaw
from gvdn_lab.layout import GridLayout, centre_room, is_finite_number, move_yaw, wrap_angle
from gvdn_lab.safe_files import parse_json

NAMESPACE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
"""A robot's ROS 2 namespace: one ROS name token (it names ``/<namespace>/plan`` and ``<namespace>.csv``)."""
MAX_GRID_STEPS = 1_000
"""The longest plan a schedule may hold: 1000 grid steps are hours in the lab (the paper's episodes are 50
steps), and a schedule is simulated before it is run."""
POSE_TOLERANCE = CALIBRATION_TOLERANCE
"""m: how far a waypoint may lie from its cell's centre in the layout."""
YAW_TOLERANCE = 0.05
"""rad: how far a waypoint's heading may lie from its move's direction."""
FRAME_ID = "map"
"""The ROS frame of every pose in a schedule: each robot's own map (its ``map_frame`` says where it lies)."""


def _where(robot: str, w: Mapping[str, Any] | None = None, key: str | None = None) -> str:
    wid = w.get("id", "?") if isinstance(w, Mapping) else None
    return f"{robot}" + (f"'s waypoint {wid}" if wid is not None else "") + (f" {key}" if key else "")


def _int(value: Any, where: str, *, lo: int = 0, hi: int = MAX_GRID_STEPS) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise GvdnError(f"schedule: {where} must be an integer in {lo}..{hi}, got {value!r:.40}")
    return value


def _number(value: Any, where: str) -> float:
    if not is_finite_number(value):
        raise GvdnError(f"schedule: {where} must be a finite number, got {value!r:.40}")
    return float(value)


def _cell(value: Any, where: str) -> tuple[int, int]:
    if not isinstance(value, list) or len(value) != 2:
        raise GvdnError(f"schedule: {where} must be a [row, col] cell, got {value!r:.40}")
    cell = (_int(value[0], f"{where} row", hi=ROWS - 1), _int(value[1], f"{where} col", hi=COLS - 1))
    if not is_open(*cell):
        raise GvdnError(f"schedule: {where} {list(cell)} is a wall cell")
    return cell


def check_form(doc: Any, *, source: str, schema: str | None) -> None:
    """The JSON Schema's verdict (``schema``: its text), as one line, where ``jsonschema`` is importable (the lab's
    plain Python may lack it: the checks below read every field they use with its type)."""
    if schema is None:
        return
    schema = parse_json(schema, what=f"{source}'s JSON Schema")  # garbage is refused even without jsonschema
    if not isinstance(schema, dict):
        raise GvdnError(f"{source}'s JSON Schema is not a JSON object")
    try:
        import jsonschema
    except ImportError:  # the lab's plain Python: the subset of JSON Schema the schedule's schema uses
        problem = schema_problem(doc, schema, schema, "$")
        if problem:
            raise GvdnError(f"{source}: {problem}") from None
        return
    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(doc))
    if error is not None:
        raise GvdnError(f"{source}: {error.json_path}: {error.message:.200}")


_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _is_type(value: Any, name: str) -> bool:
    if name == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if name == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, _TYPES[name])


def schema_problem(value: Any, node: Any, root: Mapping[str, Any], where: str) -> str | None:
    """Where ``value`` breaks the JSON Schema ``node`` (None: it does not), for the keywords the schedule's schema
    uses (draft 2020-12: type, const, enum, $ref to $defs, properties, required, additionalProperties,
    propertyNames, min/maxProperties, items, prefixItems, min/maxItems, uniqueItems, oneOf, pattern and the
    numeric bounds): the lab's Python has no jsonschema, and its check must be as strict as the simulation's."""
    if not isinstance(node, Mapping):
        return None
    if "$ref" in node:
        ref = str(node["$ref"])
        if not ref.startswith("#/$defs/") or ref[8:] not in root.get("$defs", {}):
            return f"{where}: the schema's $ref {ref!r:.40} is not one of its $defs"
        problem = schema_problem(value, root["$defs"][ref[8:]], root, where)
        if problem:
            return problem
    types = node.get("type")
    if types is not None:
        names = types if isinstance(types, list) else [types]
        if not any(_is_type(value, t) for t in names):
            return f"{where}: {value!r:.40} is not of type {' or '.join(names)}"
    if "const" in node and value != node["const"]:
        return f"{where}: {value!r:.40} is not {node['const']!r:.40}"
    if "enum" in node and value not in node["enum"]:
        return f"{where}: {value!r:.40} is not one of {node['enum']!r:.80}"
    if "oneOf" in node and sum(schema_problem(value, n, root, where) is None for n in node["oneOf"]) != 1:
        return f"{where}: {value!r:.40} is not exactly one of the schema's choices"
    if isinstance(value, str) and "pattern" in node and re.search(node["pattern"], value) is None:
        return f"{where}: {value!r:.40} does not match {node['pattern']!r:.60}"
    if _is_type(value, "number"):
        for key, ok in (("minimum", lambda b: value >= b), ("maximum", lambda b: value <= b),
                        ("exclusiveMinimum", lambda b: value > b), ("exclusiveMaximum", lambda b: value < b)):
            if key in node and not ok(node[key]):
                return f"{where}: {value!r:.40} breaks {key} {node[key]}"
    if isinstance(value, dict):
        props, extra = node.get("properties", {}), node.get("additionalProperties", True)
        for key in node.get("required", ()):
            if key not in value:
                return f"{where}: {key!r} is missing"
        if not node.get("minProperties", 0) <= len(value) <= node.get("maxProperties", len(value)):
            return f"{where}: {len(value)} keys, outside the schema's bounds"
        for key, item in value.items():
            name = schema_problem(key, node.get("propertyNames"), root, f"{where} key") if "propertyNames" in node \
                else None
            if name:
                return name
            if key in props:
                problem = schema_problem(item, props[key], root, f"{where}.{key}")
            elif extra is False:
                problem = f"{where}: {key!r:.40} is not a key the schema allows"
            else:
                problem = schema_problem(item, extra, root, f"{where}.{key}")
            if problem:
                return problem
    if isinstance(value, list):
        if not node.get("minItems", 0) <= len(value) <= node.get("maxItems", len(value)):
            return f"{where}: {len(value)} items, outside the schema's bounds"
        if node.get("uniqueItems") and len({json.dumps(v, sort_keys=True) for v in value}) != len(value):
            return f"{where}: an item appears twice"
        prefix = node.get("prefixItems", [])
        for k, item in enumerate(value):
            rule = prefix[k] if k < len(prefix) else node.get("items")
            if rule is False:
                return f"{where}: more items than the schema allows"
            problem = schema_problem(item, rule, root, f"{where}[{k}]")
            if problem:
                return problem
    return None


def _plan_trace(doc: Mapping[str, Any]) -> tuple[np.ndarray, list[str]]:
    """(T + 1, n, 2) the cells of each robot after each grid step, from the waypoints, checked as a plan."""
    robots = list(doc["robots"])
    if sorted(robots) == sorted(AGENT_NAMES[: len(robots)]) and tuple(robots) != AGENT_NAMES[: len(robots)]:
        raise GvdnError(f"schedule: robots are listed as {robots}, not in colour order "
                        f"{list(AGENT_NAMES[: len(robots)])} (were its keys re-sorted by a tool? export it again)")
    if tuple(robots) != AGENT_NAMES[: len(robots)] or not 2 <= len(robots) <= len(AGENT_NAMES):
        raise GvdnError(f"schedule: robots {robots!r:.80} are not the first 2-4 of {list(AGENT_NAMES)}")
    steps = _int(doc["plan"]["grid_steps"], "plan grid_steps")
    trace = np.zeros((steps + 1, len(robots), 2), dtype=np.int64)
    for i, robot in enumerate(robots):
        r = doc["robots"][robot]
        cell = _cell(r["start"]["cell"], _where(robot, None, "start cell"))
        waypoints = r["waypoints"]
        if not isinstance(waypoints, list) or len(waypoints) > steps:
            raise GvdnError(f"schedule: {robot}'s waypoints must be a list of at most grid_steps ({steps}) moves")
        arrival = r["arrival_step"]
        if arrival is not None:
            _int(arrival, _where(robot, None, "arrival_step"), hi=steps)
        if doc["plan"]["arrival_step"].get(robot) != arrival:
            raise GvdnError(f"schedule: {robot}'s arrival_step {arrival!r:.20} differs from the plan's "
                            f"{doc['plan']['arrival_step'].get(robot)!r:.20}")
        last_step, k = 0, 0
        for t in range(steps + 1):
            if k < len(waypoints):
                w = waypoints[k]
                if not isinstance(w, Mapping):
                    raise GvdnError(f"schedule: {robot}'s waypoint {k} is not an object")
                step = _int(w["step"], _where(robot, w, "step"), lo=1, hi=steps)
                if step <= last_step:
                    raise GvdnError(f"schedule: {_where(robot, w)} is at step {step}, not after step {last_step}")
                if t == step:
                    if w["id"] != f"{robot}#{k}" or _int(w["index"], _where(robot, w, "index")) != k:
                        raise GvdnError(f"schedule: {robot}'s waypoint {k} has id {w['id']!r:.30} and index "
                                        f"{w['index']!r:.10}; expected {robot}#{k} and {k}")
                    src, dst = _cell(w["from"], _where(robot, w, "from")), _cell(w["to"], _where(robot, w, "to"))
                    if abs(src[0] - dst[0]) + abs(src[1] - dst[1]) != 1:
                        raise GvdnError(f"schedule: {_where(robot, w)} goes from {list(src)} to {list(dst)}, not to a "
                                        "neighbouring cell")
                    if src != cell:
                        raise GvdnError(f"schedule: {_where(robot, w)} starts at {list(src)}, but {robot} is at "
                                        f"{list(cell)} then")
                    cell, last_step, k = dst, step, k + 1
            trace[t, i] = cell
        reached = waypoints[-1]["step"] if waypoints and tuple(waypoints[-1]["to"]) == GOALS[i] else None
        if arrival != reached:
            raise GvdnError(f"schedule: {robot}'s arrival_step is {arrival!r:.20}, but its waypoints "
                            + (f"reach its goal at step {reached}" if reached else "never reach its goal"))
        _check_namespace(robot, r)
    namespaces = [doc["robots"][r]["namespace"] for r in robots]
    shared = sorted({ns for ns in namespaces if namespaces.count(ns) > 1})
    if shared:
        raise GvdnError(f"schedule: robots share the namespace(s) {shared}: each robot needs its own")
    arrivals = [doc["robots"][r]["arrival_step"] for r in robots]
    if None not in arrivals and steps != max(arrivals):
        raise GvdnError(f"schedule: plan grid_steps is {steps}, but the plan ends at step {max(arrivals)}, "
                        "when the last robot reaches its goal")
    return trace, robots


def _check_namespace(robot: str, r: Mapping[str, Any]) -> None:
    ns = r["namespace"]
    if not isinstance(ns, str) or not NAMESPACE.fullmatch(ns):
        raise GvdnError(f"schedule: {robot}'s namespace {ns!r:.40} is not a single ROS name")
    if r["plan_topic"] != f"/{ns}/plan":
        raise GvdnError(f"schedule: {robot}'s plan_topic {r['plan_topic']!r:.40} is not /{ns}/plan")


def check_waits(doc: Mapping[str, Any], trace: np.ndarray, robots: list[str]) -> None:
    """Every waypoint's ``wait_for`` equals the dependency graph rebuilt from the plan."""
    graph = build_graph(trace)
    for i, robot in enumerate(robots):
        for move, w in zip(graph.moves[i], doc["robots"][robot]["waypoints"], strict=True):
            waits = w["wait_for"]
            if not isinstance(waits, list) or not all(isinstance(d, Mapping) for d in waits):
                raise GvdnError(f"schedule: {_where(robot, w, 'wait_for')} must be a list of waits")
            want = {(d.before.name, d.cell) for d in graph.deps.get((i, move.index), ())}
            got = set()
            for d in waits:
                cell = _cell(d.get("cell"), _where(robot, w, "wait_for cell"))
                wid = d.get("waypoint")
                if isinstance(wid, str) and d.get("robot") != wid.split("#")[0]:
                    raise GvdnError(f"schedule: {_where(robot, w)} waits for {wid!r:.30} but names its robot "
                                    f"{d.get('robot')!r:.20}")
                if wid == w["id"] or (isinstance(wid, str) and wid.split("#")[0] == robot):
                    raise GvdnError(f"schedule: {_where(robot, w)} waits on itself ({wid})")
                got.add((wid, cell))
            if len(got) != len(waits):
                raise GvdnError(f"schedule: {_where(robot, w)} lists a wait twice")
            for wid, cell in sorted(got - want, key=str):
                raise GvdnError(f"schedule: {_where(robot, w)} waits for {wid!r:.30} to leave {cell}, which the "
                                "plan does not require (an unknown waypoint, or waits not from this plan)")
            for wid, cell in sorted(want - got):
                raise GvdnError(f"schedule: {_where(robot, w)} must wait until {wid} has left {cell} (the plan's "
                                "dependency graph), but its wait_for lacks it")


def check_plan_summary(doc: Mapping[str, Any], trace: np.ndarray) -> None:
    """The plan's summary (crossing order, counts) and the dispatch order are those of its own moves."""
    graph = build_graph(trace)
    plan = doc["plan"]
    want = {"crossing_order": list(crossing_order(trace)), "moves": sum(len(ms) for ms in graph.moves),
            "dependencies": len(graph.edges)}
    for key, value in want.items():
        if plan[key] != value:
            raise GvdnError(f"schedule: plan {key} is {plan[key]!r:.60}, but its moves give {value!r:.60}")
    if doc["dispatch"] != dispatch_order(graph, len(trace) - 1):
        raise GvdnError("schedule: dispatch is not the leader-first order of the plan's moves")


def check_layout(layout: GridLayout, robots: Any) -> None:
    """Every cell centre the layout gives a robot leaves its shell clear of the cell's walls by the minimum
    clearance: within ``cell / 2 - ROBOT_RADIUS - DEFAULT_MIN_CLEARANCE`` of the nominal centre, in the world.
    A layout inside a schedule travels with it; a centre moved towards a wall (and the waypoints moved to
    match) must not reach a lab."""
    room = centre_room(layout.cell_size)
    for robot in robots:
        cells, centres = layout.cell_centres(robot)
        for cell, xy in zip(cells, centres, strict=True):
            off = float(np.hypot(*(np.asarray(xy) - layout.nominal(*cell))))
            if off > room + 1e-9:
                raise GvdnError(f"schedule: the layout puts {robot}'s cell {list(cell)} {off:.3f} m from its nominal "
                                f"centre, where a {2 * ROBOT_RADIUS:.3f} m robot is closer than "
                                f"{DEFAULT_MIN_CLEARANCE:g} m to the cell's walls (at most {room:.3f} m): "
                                "re-measure it and re-export the schedule")


def check_poses(doc: Mapping[str, Any], layout: GridLayout) -> None:
    """Every waypoint and start pose at its cell's centre in the robot's map, facing along its move."""
    check_layout(layout, doc["robots"])
    if doc["frame"] != FRAME_ID:
        raise GvdnError(f"schedule: frame is {doc['frame']!r:.40}, not {FRAME_ID!r}")
    for robot, r in doc["robots"].items():
        frame = layout.frame(robot).to_dict()
        if r["map_frame"] != frame:
            raise GvdnError(f"schedule: {robot}'s map_frame {r['map_frame']!r:.80} is not the layout's {frame!r:.80}")
        items = [(r["start"], tuple(r["start"]["cell"]), None)]
        items += [(w, tuple(w["to"]), (tuple(w["from"]), tuple(w["to"]))) for w in r["waypoints"]]
        for w, cell, move in items:
            where = _where(robot, w if move else None, None if move else "start")
            if w["frame"] != FRAME_ID:  # the frame the runner stamps each goal with
                raise GvdnError(f"schedule: {where} frame is {w['frame']!r:.40}, not {FRAME_ID!r} (each robot's map)")
            x, y = _number(w["x"], f"{where} x"), _number(w["y"], f"{where} y")
            yaw = _number(w["yaw"], f"{where} yaw")
            yaw_deg = _number(w["yaw_deg"], f"{where} yaw_deg")
            if not (abs(yaw) <= math.pi + 1e-9 and abs(yaw_deg) <= 180 + 1e-6):
                raise GvdnError(f"schedule: {where} yaw {yaw:.4g} rad ({yaw_deg:.4g} deg) is not within pi (180 "
                                "degrees), as export writes headings")
            if abs(wrap_angle(math.radians(yaw_deg) - yaw)) > 1e-4:
                raise GvdnError(f"schedule: {where} yaw_deg {yaw_deg:.4g} is not its yaw {yaw:.4g} rad in degrees")
            want = layout.cell_to_map(*cell, robot=robot)
            off = math.hypot(x - want[0], y - want[1])
            world = layout.from_map(np.array([x, y]), robot)
            room = centre_room(layout.cell_size)
            astray = float(np.hypot(*(np.asarray(world) - layout.nominal(*cell))))
            if off <= POSE_TOLERANCE and astray > room + 1e-9:  # the tolerance must not add to a moved centre
                raise GvdnError(f"schedule: {where} puts {robot} {astray:.3f} m from cell {list(cell)}'s nominal "
                                f"centre, where a {2 * ROBOT_RADIUS:.3f} m robot is closer than "
                                f"{DEFAULT_MIN_CLEARANCE:g} m to the cell's walls (at most {room:.3f} m)")
            if off > POSE_TOLERANCE:
                raise GvdnError(f"schedule: {where} is at ({x:.3f}, {y:.3f}), {off:.3f} m from cell {list(cell)}'s "
                                f"centre ({want[0]:.3f}, {want[1]:.3f}) in {robot}'s map (more than "
                                f"{POSE_TOLERANCE:g} m): re-export it from the layout")
            if move is None:  # the start: facing the goal's side of the grid, in the robot's map
                i = AGENT_NAMES.index(robot)
                heading = wrap_angle(start_yaw(i) + math.radians(layout.frame(robot).rotation_deg))
                if abs(wrap_angle(yaw - heading)) > YAW_TOLERANCE:
                    raise GvdnError(f"schedule: {where} yaw {yaw:.4g} rad is not the start heading {heading:.3f} rad")
            if move is not None:
                heading = move_yaw(layout, robot, *move)
                if abs(wrap_angle(yaw - heading)) > YAW_TOLERANCE:
                    raise GvdnError(f"schedule: {where} yaw {yaw:.4g} rad is not its move's heading {heading:.3f} rad")


def verify_schedule(doc: Any, layout: GridLayout, *, source: str, schema: str | None = None) -> np.ndarray:
    """Check ``doc`` (the parsed JSON of ``schedule.json``, whose ``layout`` is ``layout``) as the module
    docstring says, against the JSON Schema text ``schema`` where given; returns its plan's cell trace
    (T + 1, n, 2)."""
    check_form(doc, source=source, schema=schema)
    try:
        trace, robots = _plan_trace(doc)
        check_waits(doc, trace, robots)
        check_plan_summary(doc, trace)
        check_poses(doc, layout)
    except (KeyError, TypeError, AttributeError) as exc:
        raise GvdnError(f"{source}: malformed schedule (missing or mistyped {exc!s:.60})") from None
    return trace
