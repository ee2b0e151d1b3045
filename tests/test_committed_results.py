"""The committed physics results: the READMEs quote them exactly, they say what made them, and a few of
their trials rerun to the digit at the current code with the pinned MuJoCo."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path
from typing import Any

import pytest

from sim2real.cli import main as rollout_physics
from sim2real.lab import TESTED_MUJOCO, mujoco_version_note
from sim2real.sweep import TIMING_KEYS

ROOT = Path(__file__).resolve().parents[1]
PHYSICS = ROOT / "results" / "physics"
SWEEPS = ("fig2i", "fig2i-tb4-nav2")
STRESS = ("long-delays-tb4-nav2", "long-delays-create3",
          *(f"worse-{g}-{c}" for c in ("create3", "tb4-nav2") for g in ("fig2e", "fig2h", "fig2i")))


def _results_docs() -> Any:
    spec = importlib.util.spec_from_file_location("results_docs", ROOT / "scripts" / "results_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _trials(name: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (PHYSICS / name / "trials.jsonl").read_text(encoding="utf-8").splitlines()]


def test_the_readmes_quote_the_committed_results() -> None:
    """Every results block of README.md and sim2real/README.md equals its rendering from results/physics/."""
    docs = _results_docs()
    for doc in docs.DOCS:
        text = doc.read_text(encoding="utf-8")
        names = docs.BLOCK.findall(text)
        assert names, f"{doc} has no results blocks"
        _, changed = docs.render(text)
        assert not changed, f"{doc.name}: blocks {changed} differ from the files: run python scripts/results_docs.py"
    assert {m[1] for doc in docs.DOCS for m in docs.BLOCK.findall(doc.read_text(encoding="utf-8"))} == set(docs.BLOCKS)


@pytest.mark.parametrize("source", [*(f"{s}/config.json" for s in SWEEPS), "nominal/table.json",
                                    *(f"stress/{s}/config.json" for s in STRESS)])
def test_each_result_records_a_clean_commit_and_the_pinned_mujoco(source: str) -> None:
    prov = json.loads((PHYSICS / source).read_text(encoding="utf-8"))["provenance"]
    assert prov["versions"]["mujoco"] == TESTED_MUJOCO, source
    assert prov["git"]["commit"] and not prov["git"]["dirty"], source


def _rerun(tmp_path: Path, args: list[str]) -> dict[str, Any]:
    report = tmp_path / "r.json"
    assert rollout_physics([*args, "--no-record", "--quiet", "--report", str(report), "--force"]) == 0
    return json.loads(report.read_text(encoding="utf-8"))["summary"]


def _as_reported(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary less its timing, floats to the report's 4 digits."""
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in summary.items() if k not in TIMING_KEYS}


@pytest.mark.slow
@pytest.mark.parametrize(("sweep", "mode", "level", "seed"), [
    ("fig2i", "adg", "harsh", 36), ("fig2i", "period:4", "moderate", 3), ("fig2i", "barrier", "harsh", None),
    ("fig2i-tb4-nav2", "adg", "harsh", None)])
def test_committed_trials_rerun_to_the_digit(tmp_path: Path, sweep: str, mode: str, level: str,
                                             seed: int | None) -> None:
    """``rollout-physics`` with a trial's mode, level and seed gives its committed summary (seed None: the
    cell's worst trial)."""
    note = mujoco_version_note()
    if note is not None:
        pytest.skip(note)
    if seed is None:
        cell = next(c for c in json.loads((PHYSICS / sweep / "sweep.json").read_text())["cells"]
                    if c["mode"] == mode and c["level"] == level)
        seed = cell["worst_seed"]
    trial = next(t for t in _trials(sweep) if (t["mode"], t["level"], t["seed"]) == (mode, level, seed))
    config = json.loads((PHYSICS / sweep / "config.json").read_text())["sweep"]
    execution = ["--execution", "period", "--step-period", mode.split(":")[1]] if ":" in mode else ["--execution", mode]
    args = ["--graph", config["graph"], *execution, "--disturb", level, "--seed", str(seed),
            "--controller", config["rollout"]["controller"]]
    assert _as_reported(_rerun(tmp_path, args)) == _as_reported(trial["summary"])


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["fig2a", "fig2i"])
def test_the_nominal_table_reruns_to_the_digit(tmp_path: Path, preset: str) -> None:
    note = mujoco_version_note()
    if note is not None:
        pytest.skip(note)
    row = next(r for r in json.loads((PHYSICS / "nominal" / "table.json").read_text())["rows"]
               if r["preset"] == preset)
    for name, flags in (("barrier", ["--execution", "barrier"]), ("adg", []),
                        ("adg, tb4-nav2", ["--controller", "tb4-nav2"])):
        got = _rerun(tmp_path, ["--graph", preset, *flags])
        want = _as_reported(row["runs"][name])
        for key in ("makespan", "min_robot_clearance", "min_wall_clearance", "collisions"):
            assert got[key] == want[key], (name, key)


def _must_not_pass_quotes() -> list[list[str]]:
    """The console lines sim2real/README.md quotes under "Verdicts that must not pass", per example."""
    text = (ROOT / "sim2real" / "README.md").read_text(encoding="utf-8")
    section = text.split("### Verdicts that must not pass", 1)[1].split("\n### ", 1)[0]
    examples = [" ".join(item.split()) for item in section.split("\n- ")[1:3]]  # 0.22 m and 0.25 m north
    return [re.findall(r"`((?:UNSAFE|STALLED)[^`]+)`", e) for e in examples]


@pytest.mark.slow  # a few rollouts: the full tier runs it
@pytest.mark.parametrize(("north", "example"), [(0.22, 0), (0.25, 1)])
def test_the_must_not_pass_examples_print_what_the_readme_quotes(tmp_path: Path, capsys, north: float,
                                                                 example: int) -> None:
    layout = tmp_path / "north.toml"
    layout.write_text("[robots.blue]\n" + "".join(f'"1,{c}" = [{0.8 * c:.1f}, {-0.8 + north:.2f}]\n'
                                                  for c in (2, 3, 4)))
    assert rollout_physics(["--graph", "fig2i", "--layout", str(layout), "--no-record", "--quiet"]) == 2
    assert "error: error budget fails: walls: blue" in capsys.readouterr().err  # refused before anything moves
    rollout_physics(["--graph", "fig2i", "--layout", str(layout), "--no-record", "--quiet",
                     "--report", str(tmp_path / "r.json"), "--ignore-error-budget"])
    printed = capsys.readouterr().out
    quotes = _must_not_pass_quotes()[example]
    assert quotes
    for quote in quotes:
        for part in quote.split("..."):
            assert part.strip() in printed, part


def test_the_stress_sweeps_hold_what_the_release_rule_promises() -> None:
    """With harsh localization and long delays: no release into a cell the leaver's true shell still
    overlapped, no robot-robot clearance below the margin, and harsh trials complete; beyond the budget
    (localization worse than harsh): no robot-robot contact."""
    for name in STRESS:
        trials = _trials(f"stress/{name}")
        assert trials and all(t["summary"]["robot_robot_collisions"] == 0 for t in trials), name
        assert all(t["summary"]["overlapping_releases"] == 0 for t in trials), name  # beyond the budget too
        if name.startswith("long-delays"):
            assert all(t["summary"]["min_robot_clearance"] >= 0.05 for t in trials), name
            harsh = [t for t in trials if t["level"] == "harsh"]
            assert sum(t["summary"]["completed"] for t in harsh) >= 0.95 * len(harsh), name


def test_the_release_rule_costs_at_most_a_fifth_of_the_makespan_at_harsh() -> None:
    """fig2i adg at harsh, both controllers: at least 95 % of the trials complete, and the makespan's median is
    at most 20 % above the baseline rule's."""
    baseline = json.loads((PHYSICS / "baseline-release-rule.json").read_text())["sweeps"]
    for name in ("fig2i", "fig2i-tb4-nav2"):
        cell = next(c for c in json.loads((PHYSICS / name / "sweep.json").read_text())["cells"]
                    if (c["mode"], c["level"]) == ("adg", "harsh"))
        assert cell["completed"] >= 0.95 * cell["trials"], name
        assert cell["makespan_p50"] <= 1.2 * baseline[name]["cells"]["adg harsh"]["makespan_p50"], name


@pytest.mark.slow
def test_a_stress_trial_reruns_to_the_digit(tmp_path: Path) -> None:
    note = mujoco_version_note()
    if note is not None:
        pytest.skip(note)
    name = "worse-fig2i-tb4-nav2"
    cell = json.loads((PHYSICS / "stress" / name / "sweep.json").read_text())["cells"][0]
    trial = next(t for t in _trials(f"stress/{name}") if t["seed"] == cell["worst_seed"])
    args = ["--graph", "fig2i", "--controller", "tb4-nav2", "--disturb",
            str(PHYSICS / "stress" / "worse_than_harsh.toml"), "--ignore-error-budget", "--seed", str(trial["seed"])]
    assert _as_reported(_rerun(tmp_path, args)) == _as_reported(trial["summary"])
