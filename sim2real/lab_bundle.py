"""What a plan folder carries for the lab: ``run_lab.py`` and a byte-for-byte copy of the ``gvdn_lab`` package,
so that the lab copies one folder and runs ``python3 plan/run_lab.py`` with the Python that has rclpy (the
standard library and numpy only, Python 3.10 or later: nothing to install)."""

from __future__ import annotations

import inspect
from pathlib import Path

import gvdn_lab
from gvdn_lab.errors import GvdnError
from gvdn_lab.plan_manifest import plan_problems, read_plan_files

LAB_PACKAGE = "gvdn_lab"
RUN_LAB = "run_lab.py"
ALLOW_MODIFIED = "--allow-modified-plan"
_RUN_LAB_HEAD = '''#!/usr/bin/env python3
"""Run the plan in this folder on the lab's robots: python3 run_lab.py --help.

Needs the Python that has rclpy (ROS 2 Humble or later: source /opt/ros/<distro>/setup.bash first) and
numpy, nothing else: the executor it runs is the gvdn_lab folder beside this file, the code that
rollout-physics --schedule proved safe in simulation. --dry-run runs it on kinematic robots, without ROS.
Before it imports anything from the plan, it checks every file against the plan's manifest.json.
"""
import sys

if not (sys.flags.isolated or getattr(sys.flags, "safe_path", False)):
    del sys.path[0]  # this folder: nothing in it is imported (a planted pathlib.py) before the manifest check passes

from pathlib import Path  # noqa: E402


'''
_RUN_LAB_TAIL = '''

def run() -> int:
    if Path(__file__).is_symlink():
        print(f"error: {__file__} is a link to {Path(__file__).resolve()}: run that plan folder's own run_lab.py",
              file=sys.stderr)
        return 2
    here = Path(__file__).resolve().parent
    problems = plan_problems(here)
    if problems and "--allow-modified-plan" not in sys.argv[1:]:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"error: {here} is not the plan export-schedule wrote: {problems[0]}{more}; export it again "
              "(--allow-modified-plan runs it anyway, for research)", file=sys.stderr)
        return 2
    sys.dont_write_bytecode = True  # the plan folder stays as it was exported
    sys.path.insert(0, str(here))
    from gvdn_lab.cli import main

    return main(plan=here, modified=problems)


try:
    sys.exit(run())
except KeyboardInterrupt:  # before the runner's own signal handling is in place: nothing has moved
    print("error: interrupted before the run was set up: nothing moved", file=sys.stderr)
    sys.exit(130)
'''
RUN_LAB_TEXT = _RUN_LAB_HEAD + inspect.getsource(plan_problems) + _RUN_LAB_TAIL
"""``run_lab.py``: the manifest check (``gvdn_lab.plan_manifest.plan_problems``'s own source), then the runner."""


def lab_files() -> dict[str, bytes]:
    """Each file of the lab bundle by its path in the plan folder: ``run_lab.py`` and ``gvdn_lab/*.py``."""
    package = Path(gvdn_lab.__file__).resolve().parent
    files = {RUN_LAB: RUN_LAB_TEXT.encode()}
    for path in sorted(package.glob("*.py")):
        files[f"{LAB_PACKAGE}/{path.name}"] = path.read_bytes()
    return files


def is_plan_folder(folder: Path) -> bool:
    """A lab's plan folder: one with ``run_lab.py`` or ``gvdn_lab/`` (a folder holding only a schedule is not)."""
    return (Path(folder) / RUN_LAB).exists() or (Path(folder) / LAB_PACKAGE).exists()


def check_plan_folder(folder: Path) -> None:
    """A lab's plan folder (one with ``run_lab.py`` or ``gvdn_lab/``) is simulated only as exported: every file
    as its manifest says, and its ``gvdn_lab`` the installed one, so the code the simulation proves is the code
    the lab runs; else one ``GvdnError`` line naming the file. A folder holding only a schedule passes."""
    folder = Path(folder)
    if not is_plan_folder(folder):
        return
    problems = plan_problems(folder)
    if not problems:
        code = {name for name in read_plan_files(folder) if name.endswith((".py", ".pyc")) or ("/" in name and
                name.split("/")[0] == LAB_PACKAGE)}
        problems = [f"{name!r} is missing (a plan exported with another gvdn)" if not (folder / name).is_file()
                    else f"{name!r} is not the installed gvdn_lab's" for name, data in lab_files().items()
                    if not (folder / name).is_file() or (folder / name).read_bytes() != data]
        problems += [f"{name!r} is code export does not write" for name in sorted(code - set(lab_files()))]
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise GvdnError(f"{folder} is not the plan export-schedule wrote with this gvdn: {problems[0]}{more}; export "
                        f"it again ({ALLOW_MODIFIED} simulates it anyway, for research)")
