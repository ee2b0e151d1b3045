"""The error budget's measured frontier (``docs/frontier``, made by ``scripts/frontier.py``): every accepted point
holds what the budget promises, every point past it is refused with a named term, and a few points rerun to
the digit at the current code."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest

from gvdn_lab.budget import WALL_RISK
from sim2real.lab import mujoco_version_note

ROOT = Path(__file__).resolve().parents[1]
FRONTIER = ROOT / "docs" / "frontier" / "frontier.json"


def _script() -> Any:
    spec = importlib.util.spec_from_file_location("frontier", ROOT / "scripts" / "frontier.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows() -> list[dict[str, Any]]:
    return json.loads(FRONTIER.read_text(encoding="utf-8"))["rows"]


def test_every_accepted_point_holds_what_the_budget_promises() -> None:
    """No robot-robot contact (the release rule's guarantee), completion of at least 95 %, and wall contacts no
    more often than the budget accepts (a frontier point carries that risk by construction: its 95 % interval
    must include it); past the frontier, a named term refuses."""
    rows = _rows()
    assert {r["controller"] for r in rows} == {"create3", "tb4-nav2"} and len(rows) >= 14
    for r in rows:
        at, who = r["at"], (r["graph"], r["controller"], r["field"])
        assert at["trials"] >= 30 and at["robot_contact"]["count"] == 0, who
        assert at["completed"]["rate"] >= 0.95, who
        assert at["wall_contact"]["ci95"][0] <= WALL_RISK, who
        assert r["refused_by"] or r["past"] is None, who  # None: accepted up to the field's cap


def test_the_table_is_the_json_rendered() -> None:
    script = _script()
    doc = json.loads(FRONTIER.read_text(encoding="utf-8"))
    assert (FRONTIER.parent / "frontier.md").read_text(encoding="utf-8") == script.table(doc["rows"], doc["commands"])


@pytest.mark.slow
@pytest.mark.parametrize("which", [("create3", "loc_bias"), ("tb4-nav2", "loc_bias+yaw_noise")])
def test_a_frontier_point_reruns_to_the_digit(which: tuple[str, str]) -> None:
    note = mujoco_version_note()
    if note is not None:
        pytest.skip(note)
    script = _script()
    row = next(r for r in _rows() if (r["controller"], r["field"]) == which)
    assert script.last_accepted(row["graph"], row["controller"], row["field"]) == row["accepted"]
    past = script.budget_of(row["graph"], row["controller"], script.point(row["field"], row["past"]))
    assert past.failing == row["refused_by"]
    for recorded in row["trials"][:2]:
        got = script.trial((row["graph"], row["controller"], row["field"], row["accepted"], recorded["seed"], False))
        assert json.loads(json.dumps(got)) == recorded
