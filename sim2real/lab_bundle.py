"""What a plan folder carries for the lab: ``run_lab.py`` and a byte-for-byte copy of the ``gvdn_lab`` package,
so that the lab copies one folder and runs ``python3 plan/run_lab.py`` with the Python that has rclpy (the
standard library and numpy only, Python 3.10 or later: nothing to install)."""

from __future__ import annotations

from pathlib import Path

import gvdn_lab

LAB_PACKAGE = "gvdn_lab"
RUN_LAB = "run_lab.py"
RUN_LAB_TEXT = '''#!/usr/bin/env python3
"""Run the plan in this folder on the lab's robots: python3 run_lab.py --help.

Needs the Python that has rclpy (ROS 2 Humble or later: source /opt/ros/<distro>/setup.bash first) and
numpy, nothing else: the executor it runs is the gvdn_lab folder beside this file, the code that
rollout-physics --schedule proved safe in simulation. --dry-run runs it on kinematic robots, without ROS.
"""
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.dont_write_bytecode = True  # the plan folder stays as it was exported
sys.path.insert(0, str(HERE))

from gvdn_lab.cli import main  # noqa: E402

sys.exit(main(plan=HERE))
'''


def lab_files() -> dict[str, bytes]:
    """Each file of the lab bundle by its path in the plan folder: ``run_lab.py`` and ``gvdn_lab/*.py``."""
    package = Path(gvdn_lab.__file__).resolve().parent
    files = {RUN_LAB: RUN_LAB_TEXT.encode()}
    for path in sorted(package.glob("*.py")):
        files[f"{LAB_PACKAGE}/{path.name}"] = path.read_bytes()
    return files
