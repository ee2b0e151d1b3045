"""The README's workflow, as written: the hand-off commands that need no lab run one after the other in a
fresh folder, each reading what the one before wrote."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAB_ONLY = ("python3 plan/run_lab.py",)
"""Steps that need the lab's ROS 2 machine; the README names the command to run instead."""
LONG = ("train-grid", "sweep-physics", "rollout-physics --policy")
"""Steps with a test of their own (training and sweeps take minutes)."""


def workflow_commands() -> list[str]:
    """The commands of the README's workflow block, comments dropped."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## The workflow", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the workflow section has a bash block"
    return [line.split("  #")[0].strip() for line in block[1].splitlines() if line.strip()]


def test_lab_only_steps_name_what_to_run_instead() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8").split("## The workflow", 1)[1]
    for line in text.splitlines():
        if any(line.split("  #")[0].strip() == step for step in LAB_ONLY):
            assert "lab only" in line and "without a lab" in line, line


@pytest.mark.slow
def test_the_hand_off_runs_as_the_readme_writes_it(tmp_path: Path) -> None:
    (tmp_path / "scripts").symlink_to(ROOT / "scripts")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    ran = []
    for command in workflow_commands():
        if command in LAB_ONLY or any(step in command for step in LONG):
            continue
        words = shlex.split(command)
        if words[0] in ("python", "python3"):
            words[0] = sys.executable
        done = subprocess.run(words, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{command}: {done.stderr[-2000:]}"
        ran.append(words[0 if words[0] != sys.executable else 1])
    assert ran == ["scripts/example_cells.py", "fit-layout", "export-schedule", "plan/run_lab.py", "rollout-physics",
                   "scripts/example_bag.py", "compare-run"]
    for made in ("cells.csv", "lab.toml", "plan/schedule.json", "lab_run/lab_run.json", "fig2i-schedule.json",
                 "fig2i-schedule.rrd", "lab_bag/metadata.yaml", "compare-lab_bag.json", "compare-lab_bag.rrd"):
        assert (tmp_path / made).exists(), made


@pytest.mark.slow
def test_the_quick_start_prints_what_the_readme_shows(tmp_path: Path) -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8").split("## Quick start", 1)[1]
    shown = next(body for lang, body in re.findall(r"```(\w*)\n(.*?)```", text, re.S) if not lang).splitlines()
    done = subprocess.run([str(Path(sys.executable).with_name("rollout-physics")), "--graph", "fig2i"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    printed = done.stdout.splitlines()
    for line in shown:
        if line == "...":
            continue
        if line.startswith("recording: "):  # the viewer hint depends on the display
            line = line.split("   ")[0]
        assert any(p.startswith(line) for p in printed), line
