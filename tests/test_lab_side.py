"""The lab side (``gvdn_lab``) runs where the lab's ROS 2 runs: Python 3.10 or later, the standard library
and numpy, nothing of MuJoCo, torch, gymnasium, gvdn or sim2real."""

from __future__ import annotations

import glob
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAB_SIDE = sorted((ROOT / "gvdn_lab").glob("*.py"))
BLOCKED = ("mujoco", "torch", "gymnasium", "rerun", "scipy", "rosbags", "gvdn", "sim2real")


def python310() -> str | None:
    """A Python 3.10 interpreter on this machine (ROS 2 Humble's version), if there is one."""
    pyenv = sorted(glob.glob(str(Path.home() / ".pyenv/versions/3.10*/bin/python3.10")))
    candidates = [shutil.which("python3.10"), *pyenv]
    for exe in filter(None, candidates):
        done = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
        if done.returncode == 0 and done.stdout.startswith("Python 3.10"):
            return exe
    return None


def test_the_lab_side_imports_with_only_the_standard_library_and_numpy() -> None:
    modules = [f"gvdn_lab.{p.stem}" for p in LAB_SIDE if p.stem != "__init__"]
    code = (
        "import sys\n"
        f"for name in {BLOCKED!r}:\n"
        "    sys.modules[name] = None\n"
        f"for m in {modules!r}:\n"
        "    __import__(m)\n"
        "loaded = sorted(m.split('.')[0] for m in sys.modules if sys.modules[m] is not None)\n"
        f"print(sorted(set(loaded) & set({BLOCKED!r} + ('rclpy',))))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_lab_side_compiles_under_python_3_10() -> None:
    exe = python310()
    if exe is None:
        pytest.skip("no Python 3.10 interpreter on this machine: the lab side's 3.10 syntax is not checked here")
    done = subprocess.run([exe, "-m", "py_compile", *map(str, LAB_SIDE)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
