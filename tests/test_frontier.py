"""The error budget's measured frontier (``docs/frontier``, made by ``scripts/frontier.py``): every accepted point
holds what the budget promises, every point past it is refused with a named term, and a few points rerun to
the digit at the current code."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest

from gvdn_lab.budget import STALL_RISK, WALL_RISK
from sim2real.lab import mujoco_version_note
from sim2real.sweep.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
FRONTIER = ROOT / "docs" / "frontier" / "frontier.json"


def _script() -> Any:
    spec = importlib.util.spec_from_file_location("frontier", ROOT / "scripts" / "frontier.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows() -> list[dict[str, Any]]:
    return json.loads(FRONTIER.read_text(encoding="utf-8"))["rows"]


def test_every_accepted_point_is_consistent_with_what_the_budget_promises() -> None:
    """No robot-robot contact anywhere (the release rule's guarantee); at each point, the 95 % intervals of the
    completion and wall-contact rates reach at least 95 % and at most the budget's wall risk (a frontier point
    carries the budget's limits by construction); pooled over all points, the same for walls and stalls; past
    the frontier, a named term refuses (unless the field is accepted up to its cap)."""
    rows = _rows()
    assert {r["controller"] for r in rows} == {"create3", "tb4-nav2"} and len(rows) >= 14
    walls = stalls = trials = 0
    for r in rows:
        at, who = r["at"], (r["graph"], r["controller"], r["field"])
        assert at["trials"] >= 30 and at["robot_contact"]["count"] == 0, who
        assert at["completed"]["ci95"][1] >= 0.95 and at["wall_contact"]["ci95"][0] <= WALL_RISK, who
        assert r["refused_by"] or r["past"] is None, who
        walls, trials = walls + at["wall_contact"]["count"], trials + at["trials"]
        stalls += at["trials"] - at["completed"]["count"]
    assert wilson_interval(walls, trials)[0] <= WALL_RISK and wilson_interval(stalls, trials)[0] <= STALL_RISK


def test_the_frontier_records_a_clean_commit() -> None:
    prov = json.loads(FRONTIER.read_text(encoding="utf-8"))["provenance"]
    assert prov["git"]["commit"] and not prov["git"]["dirty"]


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
