"""The plan folder and the lab runner's files, attacked as a hostile or careless hand would: the lab runs only the
plan export wrote (its manifest), reads only regular, bounded files, and writes only into its own run folder,
never through a link; every refusal is one line and exit 2, before anything moves."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gvdn import load_policy
from gvdn.policy import shipped_policy_path
from gvdn_lab.cli import default_out
from gvdn_lab.errors import GvdnError
from gvdn_lab.layout import GridLayout
from gvdn_lab.plan_manifest import manifest_text, read_plan_files
from gvdn_lab.runner import RunnerConfig
from sim2real.cli import main as rollout_main
from sim2real.plan import play_grid
from sim2real.schedule import build_schedule, write_schedule


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    policy = load_policy("fig2i")
    schedule = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                              policy_label="shipped policy fig2i", policy_file=shipped_policy_path("fig2i"))
    out = tmp_path_factory.mktemp("export") / "plan"
    write_schedule(schedule, out)
    return out


@pytest.fixture
def plan(exported: Path, tmp_path: Path) -> Path:
    """A fresh copy of the exported plan for one test to spoil."""
    copy = tmp_path / "plan"
    shutil.copytree(exported, copy, symlinks=True)
    return copy


def _run(plan: Path, *args: str, script: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(script or plan / "run_lab.py"), "--dry-run", "--speed", "5", *args],
                          capture_output=True, text=True, timeout=60, cwd=plan.parent)


def _refused(done: subprocess.CompletedProcess, *parts: str) -> None:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert all(p in lines[0] for p in parts), lines[0]
    assert "Traceback" not in done.stderr


def _edit_schedule(plan: Path, change) -> None:
    doc = json.loads((plan / "schedule.json").read_text())
    change(doc)
    (plan / "schedule.json").write_text(json.dumps(doc, indent=2) + "\n")


def _reseal(plan: Path) -> None:
    """What a careful hand would do after its edit: rewrite the manifest to match."""
    (plan / "manifest.json").write_text(manifest_text(read_plan_files(plan)))


# -- the plan's code and data are what export wrote ------------------------------------------------------------

def test_a_copy_of_the_executor_edited_to_skip_every_wait_is_refused_before_anything_moves(plan: Path) -> None:
    source = (plan / "gvdn_lab" / "executor.py").read_text()
    (plan / "gvdn_lab" / "executor.py").write_text(source.replace('waits = self.waypoints[r][k]["wait_for"]',
                                                                  "waits = []"))
    _refused(_run(plan), "is not the plan export-schedule wrote: 'gvdn_lab/executor.py' was changed")
    assert not (plan / "lab_runs").exists()


@pytest.mark.parametrize("spoil", ["added line", *(pytest.param(spoil, marks=pytest.mark.slow) for spoil in (
    "added file", "bytecode", "manifest gone", "manifest garbage"))])
def test_any_change_to_the_plan_folder_is_named(plan: Path, spoil: str) -> None:
    if spoil == "added line":
        with open(plan / "gvdn_lab" / "facts.py", "a") as f:
            f.write("CONFIDENCE = 0.0\n")
        want = "'gvdn_lab/facts.py' was changed"
    elif spoil == "added file":
        (plan / "gvdn_lab" / "sitecustomize.py").write_text("")
        want = "'gvdn_lab/sitecustomize.py' was added"
    elif spoil == "bytecode":  # a .pyc beside its source would be loaded instead of it
        (plan / "gvdn_lab" / "__pycache__").mkdir()
        (plan / "gvdn_lab" / "__pycache__" / "adg.cpython-310.pyc").write_bytes(b"\0")
        want = "'gvdn_lab/__pycache__/adg.cpython-310.pyc' was added"
    elif spoil == "manifest gone":
        (plan / "manifest.json").unlink()
        want = "manifest.json: No such file or directory"
    else:
        (plan / "manifest.json").write_text('{"schema": "gvdn.plan_manifest/1", "files": []}')
        want = "manifest.json is not a gvdn plan manifest"
    _refused(_run(plan), want)


def test_a_modified_plan_runs_only_when_told_and_the_report_says_so(plan: Path) -> None:
    with open(plan / "red.csv", "a") as f:
        f.write("# a note\n")
    done = _run(plan, "--allow-modified-plan", "--preflight-only", "--out", str(plan.parent / "run"))
    assert done.returncode == 0, done.stderr
    report = json.loads((plan.parent / "run" / "lab_run.json").read_text())
    assert report["modified_plan"] == ["'red.csv' was changed"] and "research only" in done.stdout


def test_the_simulation_refuses_a_plan_whose_lab_code_is_not_the_installed_one(plan: Path, capsys) -> None:
    """rollout-physics --schedule plan/ proves the installed executor; a plan carrying another (even with its
    manifest rewritten to match) is refused, naming the file."""
    with open(plan / "gvdn_lab" / "adg.py", "a") as f:
        f.write("\n")
    assert rollout_main(["--schedule", str(plan), "--out", str(plan.parent / "x.rrd")]) == 2
    assert "'gvdn_lab/adg.py' was changed" in capsys.readouterr().err
    _reseal(plan)
    assert rollout_main(["--schedule", str(plan), "--out", str(plan.parent / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert "'gvdn_lab/adg.py' is not the installed gvdn_lab's" in err and err.count("\n") == 1


def test_a_consistent_hand_edit_turning_a_map_frame_is_caught_by_the_manifest(plan: Path) -> None:
    def turn(doc: dict) -> None:
        doc["robots"]["red"]["map_frame"]["rotation_deg"] = 15.0
    _edit_schedule(plan, turn)
    _refused(_run(plan), "'schedule.json' was changed")


def test_a_runner_that_is_a_link_into_another_plan_is_refused(plan: Path, tmp_path: Path) -> None:
    (tmp_path / "elsewhere").mkdir()
    link = tmp_path / "elsewhere" / "run_lab.py"
    link.symlink_to(plan / "run_lab.py")
    _refused(_run(plan, script=link), "is a link to", "run that plan folder's own run_lab.py")


# -- every field the runner reads is checked by the lab itself -------------------------------------------------

@pytest.mark.parametrize("frame", ["odom", *(pytest.param(f, marks=pytest.mark.slow) for f in ("", 7))])
def test_a_start_frame_other_than_map_is_refused_by_the_lab_side_check(plan: Path, frame: object) -> None:
    """Without jsonschema (the lab's Python) and with the schema file gone, the lab's own check still reads it."""
    def change(doc: dict) -> None:
        doc["robots"]["red"]["start"]["frame"] = frame
    _edit_schedule(plan, change)
    (plan / "schedule.schema.json").unlink()
    _refused(_run(plan, "--allow-modified-plan"), f"red start frame is {frame!r}, not 'map'")


def test_a_namespace_with_a_trailing_newline_is_refused(plan: Path) -> None:
    def change(doc: dict) -> None:
        doc["robots"]["red"]["namespace"] = "red\n"
        doc["robots"]["red"]["plan_topic"] = "/red\n/plan"
    _edit_schedule(plan, change)
    (plan / "schedule.schema.json").unlink()  # the lab's own check, as where jsonschema is not installed
    _refused(_run(plan, "--allow-modified-plan"), "red's namespace 'red\\n' is not a single ROS name")


def test_a_key_given_twice_in_the_schedule_is_refused(plan: Path) -> None:
    text = (plan / "schedule.json").read_text()
    (plan / "schedule.json").write_text(text.replace('"schema": "gvdn.schedule/1",',
                                                     '"schema": "gvdn.schedule/1", "schema": "gvdn.schedule/1",', 1))
    _refused(_run(plan, "--allow-modified-plan"), "the key 'schema' appears twice in one object")


# -- the runner reads only regular, bounded files -------------------------------------------------------------

def test_a_fifo_as_the_schedule_or_the_plan_never_blocks(plan: Path, tmp_path: Path) -> None:
    (plan / "schedule.json").unlink()
    os.mkfifo(plan / "schedule.json")
    start = time.monotonic()
    _refused(_run(plan), "'schedule.json' is not a regular file")
    _refused(_run(plan, "--allow-modified-plan"), "it is a FIFO (named pipe), not a regular file")
    os.mkfifo(tmp_path / "fifo")
    _refused(_run(plan, "--allow-modified-plan", "--plan", str(tmp_path / "fifo")), "a FIFO (named pipe)")
    _refused(_run(plan, "--allow-modified-plan", "--plan", "/dev/zero"), "a character device, not a regular file")
    assert time.monotonic() - start < 30


def test_a_huge_schema_file_is_refused_without_reading_it(plan: Path) -> None:
    with open(plan / "schedule.schema.json", "wb") as f:
        f.truncate(1536 * 2**20)  # 1.5 GB, sparse: its size says it all
    _refused(_run(plan, "--allow-modified-plan"), "schedule schema", "is larger than 1024 KiB")


FLAGS = ["--nav2-timeout", "--start-tolerance", "--goal-tolerance", "--pose-timeout", "--answer-timeout",
         "--progress-timeout", "--goal-timeout", "--feedback-timeout"]
VALUES = ["nan", "inf", "-1", "1e300"]


@pytest.mark.parametrize("flag", [FLAGS[0], *(pytest.param(f, marks=pytest.mark.slow) for f in FLAGS[1:])])
def test_every_bound_of_the_runner_is_a_bounded_number(plan: Path, flag: str) -> None:
    _refused(_run(plan, flag, VALUES[FLAGS.index(flag) % len(VALUES)]), flag, "must be a number in [")
    for value in VALUES:  # every value for every bound, in the runner's own config
        with pytest.raises(GvdnError, match=f"^{flag} must be a number in"):
            RunnerConfig(**{flag[2:].replace("-", "_"): float(value)})


# -- the runner writes only into its own run folder, never through a link -------------------------------------

@pytest.mark.parametrize("planted", ["link", *(pytest.param(k, marks=pytest.mark.slow) for k in (
    "dangling link", "fifo"))])
def test_the_run_log_is_never_written_through_a_link_nor_into_a_fifo(plan: Path, tmp_path: Path, planted: str) -> None:
    out, outside = tmp_path / "run", tmp_path / "outside.log"
    out.mkdir()
    if planted == "fifo":
        os.mkfifo(out / "lab_run.log")
    else:
        if planted == "link":
            outside.write_text("keep\n")
        (out / "lab_run.log").symlink_to(outside)
    _refused(_run(plan, "--out", str(out)), "lab_run.log")
    assert (outside.read_text() == "keep\n") if planted == "link" else not outside.exists()


@pytest.mark.parametrize("kind", ["file", *(pytest.param(k, marks=pytest.mark.slow) for k in (
    "fifo", "device", "dangling link"))])
def test_an_out_that_is_not_a_folder_is_one_line(plan: Path, tmp_path: Path, kind: str) -> None:
    out = tmp_path / "out"
    if kind == "file":
        out.write_text("")
    elif kind == "fifo":
        os.mkfifo(out)
    elif kind == "device":
        out = Path("/dev/null")
    else:
        out.symlink_to(tmp_path / "nowhere")
    _refused(_run(plan, "--out", str(out)), "--out")


def test_a_lab_runs_link_cannot_send_the_report_outside_the_plan(plan: Path, tmp_path: Path) -> None:
    (tmp_path / "outside").mkdir()
    (plan / "lab_runs").symlink_to(tmp_path / "outside")
    _refused(_run(plan), "lab_runs is a symbolic link: a plan's lab runs stay in the plan")
    assert not any((tmp_path / "outside").iterdir())


def test_the_report_follows_the_umask_as_every_output_does(plan: Path) -> None:
    done = _run(plan, "--preflight-only", "--out", str(plan.parent / "run"))
    assert done.returncode == 0, done.stderr
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(plan.parent / "run" / "lab_run.json").st_mode) == 0o666 & ~umask


def test_two_runs_started_in_the_same_second_get_two_folders(plan: Path) -> None:
    first, second = default_out(plan), default_out(plan)
    assert first != second and first.is_dir() and second.is_dir() and first.parent == second.parent == plan / "lab_runs"
    with pytest.raises(GvdnError, match="exists already"):
        from gvdn_lab.safe_files import make_output_folder
        make_output_folder(first, exclusive=True)


def test_a_report_never_overwrites_the_commands_own_input(plan: Path, capsys) -> None:
    """Not even with --force: rollout-physics --report plan/schedule.json, or any output inside the plan."""
    before = (plan / "schedule.json").read_bytes()
    for flag, target in (("--report", plan / "schedule.json"), ("--out", plan / "x.rrd")):
        assert rollout_main(["--schedule", str(plan), flag, str(target), "--force"]) == 2
        err = capsys.readouterr().err
        assert f"{flag} {target} would overwrite" in err and "an input of this command" in err and err.count("\n") == 1
    assert (plan / "schedule.json").read_bytes() == before and not (plan / "x.rrd").exists()


def test_compare_runs_report_never_overwrites_the_lab_run_it_reads(plan: Path, tmp_path: Path, capsys) -> None:
    from sim2real.compare import main as compare_main

    lab_run = tmp_path / "lab_run.json"
    lab_run.write_text("{}")
    assert compare_main(["--lab-run", str(lab_run), "--schedule", str(plan), "--report", str(lab_run), "--force",
                         "--no-record"]) == 2
    assert "would overwrite --lab-run" in capsys.readouterr().err and lab_run.read_text() == "{}"


def test_export_writes_only_plans_its_own_check_accepts(tmp_path: Path, capsys) -> None:
    """A layout with a centre 0.3 m off (under half a cell, beyond the wall clearance's 0.179 m) is refused before
    anything is written, by the one bound the loader, export and the lab's check share; a schedule whose layout
    the lab's check would refuse is refused by export itself."""
    from sim2real.schedule_cli import main as export_main

    layout = tmp_path / "lab.toml"
    layout.write_text('[robots.red]\n"1,2" = [1.9, -0.8]\n')
    assert export_main(["--graph", "fig2i", "--layout", str(layout), "--out", str(tmp_path / "plan")]) == 2
    err = capsys.readouterr().err
    assert "robots.red: cell (1, 2) at [1.9, -0.8] is 0.300 m from its nominal centre, where a 0.342 m robot is " \
        "closer than 0.05 m to the cell's walls (at most 0.179 m)" in err and err.count("\n") == 1
    assert not (tmp_path / "plan").exists()


def test_a_schedule_whose_keys_a_tool_re_sorted_is_named_as_such(plan: Path) -> None:
    doc = json.loads((plan / "schedule.json").read_text())
    (plan / "schedule.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    (plan / "schedule.schema.json").unlink()  # the lab's own check, as where jsonschema is not installed
    _refused(_run(plan, "--allow-modified-plan"), "not in colour order", "were its keys re-sorted by a tool?")


# -- the hostile pass's finds ------------------------------------------------------------------------------------

@pytest.mark.parametrize("planted", ["pathlib.py", pytest.param("hashlib.pyc", marks=pytest.mark.slow)])
def test_nothing_planted_beside_the_runner_runs_before_the_manifest_check(plan: Path, tmp_path: Path,
                                                                         planted: str) -> None:
    """Python puts a script's folder first on its path: a plan's own pathlib.py (or a bare .pyc) would be imported
    by run_lab.py's first line. The runner drops its folder from the path first, so the file is only refused."""
    marker = tmp_path / "ran"
    code = f"open({str(marker)!r}, 'w').close()\n"
    if planted.endswith(".py"):
        (plan / planted).write_text(code)
    else:
        import py_compile

        (tmp_path / "hashlib.py").write_text(code)
        py_compile.compile(str(tmp_path / "hashlib.py"), cfile=str(plan / planted), doraise=True)
    _refused(_run(plan, "--preflight-only"), f"'{planted}' was added")
    assert not marker.exists()


def test_another_plans_schedule_given_with_plan_is_checked_against_its_own_manifest(plan: Path, exported: Path,
                                                                                   tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(exported, other)

    def nudge(doc: dict) -> None:
        doc["robots"]["red"]["waypoints"][0]["x"] += 0.04
    _edit_schedule(other, nudge)
    _refused(_run(plan, "--preflight-only", "--plan", str(other)), f"--plan {other} is not a plan export-schedule "
             "wrote", "'schedule.json' was changed")
    done = _run(plan, "--preflight-only", "--plan", str(exported), "--out", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr  # an intact plan runs with another plan's (intact) runner


def test_a_plans_schedule_given_as_a_file_is_checked_as_its_plan(plan: Path, capsys) -> None:
    with open(plan / "red.csv", "a") as f:
        f.write("\n")
    assert rollout_main(["--schedule", str(plan / "schedule.json"), "--out", str(plan.parent / "x.rrd")]) == 2
    assert "'red.csv' was changed" in capsys.readouterr().err


def test_outputs_never_land_inside_a_plan_named_by_its_schedule_file(exported: Path, tmp_path: Path, capsys) -> None:
    plan = tmp_path / "plan"
    shutil.copytree(exported, plan)
    assert rollout_main(["--schedule", str(plan / "schedule.json"), "--report",
                         str(plan / "gvdn_lab" / "rp.json")]) == 2
    assert "would overwrite a file in --schedule" in capsys.readouterr().err
    assert not (plan / "gvdn_lab" / "rp.json").exists()


def test_extra_code_listed_in_a_rewritten_manifest_is_refused_by_the_simulation(plan: Path, capsys) -> None:
    (plan / "gvdn_lab" / "extra.py").write_text("")
    _reseal(plan)
    assert rollout_main(["--schedule", str(plan), "--out", str(plan.parent / "x.rrd")]) == 2
    assert "'gvdn_lab/extra.py' is code export does not write" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["x", pytest.param("cell_size", marks=pytest.mark.slow)])
def test_an_integer_beyond_any_float_is_one_line(plan: Path, where: str) -> None:
    def change(doc: dict) -> None:
        if where == "x":
            doc["robots"]["red"]["start"]["x"] = 10 ** 400
        else:
            doc["layout"]["cell_size"] = 10 ** 400
    _edit_schedule(plan, change)
    _refused(_run(plan, "--allow-modified-plan", "--preflight-only"), "got 1000000000")


def test_folders_nested_too_deeply_in_a_plan_are_one_line(plan: Path) -> None:
    depth, fds = 1100, [os.open(plan, os.O_RDONLY)]
    try:
        for _ in range(depth):  # made (and removed) one level at a time: pathlib and shutil would recurse
            os.mkdir("a", dir_fd=fds[-1])
            fds.append(os.open("a", os.O_RDONLY, dir_fd=fds[-1]))
        _refused(_run(plan, "--preflight-only"), "nest too deeply")
    finally:
        while len(fds) > 1:
            os.close(fds.pop())
            os.rmdir("a", dir_fd=fds[-1])
        os.close(fds.pop())


@pytest.mark.slow
def test_a_run_folder_in_use_by_another_run_is_refused(plan: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = subprocess.Popen([sys.executable, str(plan / "run_lab.py"), "--dry-run", "--speed", "0.2", "--out",
                              str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (out / "lab_run.log").exists():
            time.sleep(0.05)
        time.sleep(0.3)
        _refused(_run(plan, "--preflight-only", "--out", str(out)), "is in use by another process")
    finally:
        first.send_signal(2)
        first.communicate(timeout=30)


@pytest.mark.parametrize("out", ["", *(pytest.param(o, marks=pytest.mark.slow) for o in ("plan/gvdn_lab", "plan"))])
def test_a_run_writes_only_into_the_plans_lab_runs_or_outside_it(plan: Path, out: str) -> None:
    _refused(_run(plan, "--preflight-only", "--out", str(plan.parent / out) if out else ""), "--out")
    assert not (plan / "gvdn_lab" / "lab_run.json").exists()


def test_a_heading_beyond_pi_is_refused_by_the_lab_side_check(plan: Path) -> None:
    import math

    def turn(doc: dict) -> None:
        doc["robots"]["red"]["waypoints"][0]["yaw"] += 2 * math.pi
    _edit_schedule(plan, turn)
    (plan / "schedule.schema.json").unlink()
    _refused(_run(plan, "--allow-modified-plan", "--preflight-only"), "is not within pi")


def test_a_trial_log_with_a_key_given_twice_is_refused(tmp_path: Path) -> None:
    from sim2real import sweep

    config = sweep.SweepConfig(out=str(tmp_path), graph="fig2b", trials=2, levels=(sweep.parse_level("nominal"),),
                               modes=(sweep.parse_mode("adg"),))
    (tmp_path / "trials.jsonl").write_text('{"sweep": "x", "sweep": "y"}\n')
    with pytest.raises(GvdnError, match="appears twice"):
        sweep.read_trials(tmp_path / "trials.jsonl", config)
