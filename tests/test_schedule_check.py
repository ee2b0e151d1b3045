"""A schedule is driven only if it is exactly what export-schedule makes of its own plan and layout: each
kind of tampering is one ``error:`` line and exit status 2 from the commands that read schedules."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from gvdn.errors import GvdnError
from gvdn.policy import load_policy
from gvdn_lab.layout import GridLayout
from sim2real.cli import main as rollout_physics
from sim2real.executor import load_schedule
from sim2real.plan import play_grid
from sim2real.schedule import build_schedule


@pytest.fixture(scope="module")
def fig2i() -> dict[str, Any]:
    policy = load_policy("fig2i")
    return build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                          policy_label="shipped", policy_file=None)


def _red(doc: dict[str, Any]) -> list[dict[str, Any]]:
    return doc["robots"]["red"]["waypoints"]


def _with_wait(doc: dict[str, Any], robot: str, k: int, wait: dict[str, Any]) -> None:
    doc["robots"][robot]["waypoints"][k]["wait_for"].append(wait)


def _first_waiting(doc: dict[str, Any]) -> tuple[str, int]:
    return next((r, k) for r, rb in doc["robots"].items() for k, w in enumerate(rb["waypoints"]) if w["wait_for"])


def _first_waiting_waypoint(doc: dict[str, Any]) -> dict[str, Any]:
    robot, k = _first_waiting(doc)
    return doc["robots"][robot]["waypoints"][k]


def _first_wait(doc: dict[str, Any]) -> dict[str, Any]:
    robot, k = _first_waiting(doc)
    return doc["robots"][robot]["waypoints"][k]["wait_for"][0]


def _move_north(doc: dict[str, Any]) -> None:
    for w in _red(doc):
        w["y"] += 0.39


def _layout_moved_with_waypoints(doc: dict[str, Any]) -> None:
    """Red's cell (1, 3) moved 0.30 m towards the corridor's wall in the layout inside, and its waypoints
    into that cell moved to match (each waypoint stays at its layout's centre)."""
    doc["layout"].setdefault("calibration", {})["red"] = {"1,3": [2.4, -0.5]}
    for w in _red(doc):
        if w["to"] == [1, 3]:
            w["y"] = -0.5


def _waypoint_beyond_a_moved_centre(doc: dict[str, Any]) -> None:
    """Red's cell (0, 1) moved to the allowed limit towards the outer wall, and its poses in that cell 4.99 cm
    further (within the pose tolerance of the moved centre): together, a robot against the wall."""
    doc["layout"].setdefault("calibration", {})["red"] = {"0,1": [0.8, 0.179]}
    red = doc["robots"]["red"]
    for w in [red["start"], *red["waypoints"]]:
        if list(w.get("to", w.get("cell"))) == [0, 1]:
            w["y"] = 0.2289


def _empty_waits(doc: dict[str, Any]) -> None:
    for rb in doc["robots"].values():
        for w in rb["waypoints"]:
            w["wait_for"] = []


def _cyclic(doc: dict[str, Any]) -> None:
    """A wait of a robot's first move on a later move of a robot that itself waits for it: a cycle."""
    robot, k = _first_waiting(doc)
    leader = doc["robots"][robot]["waypoints"][k]["wait_for"][0]
    other = doc["robots"][leader["robot"]]["waypoints"]
    _with_wait(doc, leader["robot"], 0, {"robot": robot, "waypoint": f"{robot}#{k}",
                                          "cell": doc["robots"][robot]["waypoints"][k]["from"], "text": "cycle"})
    assert other


def _self_wait(doc: dict[str, Any]) -> None:
    _with_wait(doc, "red", 1, {"robot": "red", "waypoint": "red#0", "cell": _red(doc)[0]["from"], "text": "self"})


def _unknown_waypoint(doc: dict[str, Any]) -> None:
    robot, k = _first_waiting(doc)
    doc["robots"][robot]["waypoints"][k]["wait_for"][0]["waypoint"] = "blue#99"


TAMPERED: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    "moved waypoints": (_move_north, "m from cell"),
    "a layout moved with its waypoints": (_layout_moved_with_waypoints, "closer than 0.05 m to the cell's walls"),
    "a waypoint beyond a moved centre": (_waypoint_beyond_a_moved_centre, "from cell [0, 1]'s nominal centre"),
    "emptied waits": (_empty_waits, "must wait until"),
    "a cyclic wait": (_cyclic, "not require"),
    "a wait on itself": (_self_wait, "waits on itself"),
    "an unknown waypoint": (_unknown_waypoint, "blue#99"),
    "a NaN x": (lambda d: _red(d)[0].update(x=math.nan), "finite"),
    "a yaw of 1e308": (lambda d: _red(d)[0].update(yaw=1e308), "yaw"),
    "x as text": (lambda d: _red(d)[0].update(x="abc"), "x"),
    "a list as arrival_step": (lambda d: d["robots"]["red"].update(arrival_step=[1]), "arrival_step"),
    "a non-integral step": (lambda d: _red(d)[0].update(step=2.5), "step"),
    "10^7 grid steps": (lambda d: d["plan"].update(grid_steps=10**7), "grid_steps"),
    "a moved arrival step": (lambda d: (d["robots"]["red"].update(arrival_step=15),
                                        d["plan"]["arrival_step"].update(red=15)), "reach its goal at step 16"),
    "padded grid steps": (lambda d: d["plan"].update(grid_steps=900), "when the last robot reaches its goal"),
    "a wait naming the wrong robot": (lambda d: _first_wait(d).update(robot="red" if _first_wait(d)["robot"] != "red"
                                                                      else "blue"), "names its robot"),
    "yaw_deg not the yaw": (lambda d: _red(d)[0].update(yaw_deg=_red(d)[0]["yaw_deg"] * 0.9), "yaw_deg"),
    "a map frame not the layout's": (lambda d: d["robots"]["red"].update(
        map_frame={"rotation_deg": 5.0, "translation": [0.0, 0.0], "scale": 1.0}), "map_frame"),
    "a plan topic not its namespace's": (lambda d: d["robots"]["red"].update(plan_topic="/blue/plan"), "plan_topic"),
    "a shared namespace": (lambda d: d["robots"]["blue"].update(namespace="red", plan_topic="/red/plan"),
                           "share the namespace"),
    "a turned start": (lambda d: d["robots"]["red"]["start"].update(yaw=2.0, yaw_deg=math.degrees(2.0)),
                       "start heading"),
    "a wait listed twice": (lambda d: _first_waiting_waypoint(d)["wait_for"].append(
        dict(_first_waiting_waypoint(d)["wait_for"][0])), "twice"),
    "a false crossing order": (lambda d: d["plan"].update(crossing_order=["red", "green", "blue", "yellow"]),
                               "crossing_order"),
    "a false dispatch order": (lambda d: d["dispatch"][0]["order"].reverse(), "dispatch"),
    "a diagonal move": (lambda d: _red(d)[0].update(to=[_red(d)[0]["from"][0] + 1, _red(d)[0]["from"][1] + 1]),
                        "not to a neighbouring cell"),
}


def test_an_exported_schedule_passes(fig2i: dict[str, Any], tmp_path: Path) -> None:
    (tmp_path / "schedule.json").write_text(json.dumps(fig2i), encoding="utf-8")
    assert load_schedule(tmp_path) == json.loads(json.dumps(fig2i))


@pytest.mark.parametrize("case", list(TAMPERED))
def test_a_tampered_schedule_is_refused_in_one_line(fig2i: dict[str, Any], tmp_path: Path, case: str) -> None:
    tamper, needle = TAMPERED[case]
    doc = copy.deepcopy(fig2i)
    tamper(doc)
    (tmp_path / "schedule.json").write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(GvdnError) as caught:
        load_schedule(tmp_path)
    message = str(caught.value)
    assert "\n" not in message and needle in message, message


def test_a_robot_given_twice_is_refused(fig2i: dict[str, Any], tmp_path: Path) -> None:
    """JSON keeps the last of a repeated key silently; a schedule with a robot twice is refused."""
    text = json.dumps(fig2i)
    red = json.dumps(fig2i["robots"]["red"])
    (tmp_path / "schedule.json").write_text(text.replace('"robots": {', f'"robots": {{"red": {red}, ', 1),
                                            encoding="utf-8")
    with pytest.raises(GvdnError, match="appears twice"):
        load_schedule(tmp_path)


@pytest.mark.parametrize("case", ["moved waypoints", "emptied waits"])
def test_rollout_physics_refuses_a_tampered_schedule(fig2i: dict[str, Any], tmp_path: Path, capsys,
                                                     case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    doc = copy.deepcopy(fig2i)
    TAMPERED[case][0](doc)
    (tmp_path / "plan").mkdir()
    (tmp_path / "plan" / "schedule.json").write_text(json.dumps(doc), encoding="utf-8")
    assert rollout_physics(["--schedule", "plan", "--strict", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == [tmp_path / "plan"]  # nothing written


def test_the_checks_hold_without_jsonschema(fig2i: dict[str, Any], tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """The lab's Python may lack jsonschema: the plan, wait and pose checks still refuse on their own."""
    import sys

    monkeypatch.setitem(sys.modules, "jsonschema", None)
    for case in ("moved waypoints", "a NaN x", "x as text", "a non-integral step", "an unknown waypoint",
                 "a list as arrival_step", "a yaw of 1e308", "10^7 grid steps", "yaw_deg not the yaw",
                 "padded grid steps", "a plan topic not its namespace's"):
        tamper, _ = TAMPERED[case]
        doc = copy.deepcopy(fig2i)
        tamper(doc)
        (tmp_path / "schedule.json").write_text(json.dumps(doc), encoding="utf-8")
        with pytest.raises(GvdnError) as caught:
            load_schedule(tmp_path)
        assert "\n" not in str(caught.value), case


def test_the_lab_side_reads_and_checks_a_schedule_without_mujoco(fig2i: dict[str, Any], tmp_path: Path) -> None:
    """The executor, the schedule check and their geometry import with MuJoCo absent (the lab's machine)."""
    import subprocess
    import sys

    (tmp_path / "schedule.json").write_text(json.dumps(fig2i), encoding="utf-8")
    bad = copy.deepcopy(fig2i)
    _move_north(bad)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "schedule.json").write_text(json.dumps(bad), encoding="utf-8")
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "from gvdn_lab.executor import ScheduleExecutor\nfrom sim2real.executor import load_schedule\n"
        "from gvdn.errors import GvdnError\n"
        f"doc = load_schedule({str(tmp_path)!r})\n"
        "try:\n"
        f"    load_schedule({str(tmp_path / 'bad')!r})\n"
        "except GvdnError as exc:\n"
        "    print('refused:', exc)\n"
        "assert 'mujoco' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
        "print(len(doc['robots']), 'robots')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "refused: schedule: red's waypoint red#0" in done.stdout and "4 robots" in done.stdout


@pytest.mark.parametrize("spoil", [
    lambda d: d.update(extra=1), lambda d: d.update(graph=7), lambda d: d.update(policy="x"),
    lambda d: d["robots"]["red"].update(extra=1), lambda d: d["robots"]["red"]["start"].update(frame="odom"),
    lambda d: d["layout"].update(frames=[]), lambda d: d["robots"]["red"]["waypoints"][0].update(zzz=1),
    lambda d: d["plan"]["arrival_step"].update(purple=3), lambda d: d["network"].update(weights="w")])
def test_the_lab_sides_schema_check_refuses_what_jsonschema_refuses(fig2i: dict[str, Any], spoil) -> None:
    """The lab's Python has no jsonschema: its own subset of JSON Schema (``schema_problem``) is as strict on the
    schedule's schema, and passes what jsonschema passes."""
    import copy

    import jsonschema

    from gvdn_lab.schedule_check import schema_problem
    from sim2real.schedule import schema_text

    schema = json.loads(schema_text())
    doc = json.loads(json.dumps(fig2i))
    assert schema_problem(doc, schema, schema, "$") is None and jsonschema.Draft202012Validator(schema).is_valid(doc)
    bad = copy.deepcopy(doc)
    spoil(bad)
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)
    assert schema_problem(bad, schema, schema, "$") is not None
