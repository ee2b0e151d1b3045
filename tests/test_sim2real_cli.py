"""``rollout-physics`` end to end: outputs, summary, and one-line errors with a non-zero exit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import viewer
from rerun.chunk import RrdReader

from gvdn import RelationalNetwork, SwitchOptions, load_policy
from gvdn.cli import train_grid
from gvdn.errors import GvdnError
from gvdn.policy import GridPolicy, save_policy
from sim2real import cli
from sim2real.cli import build_parser, main
from sim2real.lab import Lab
from sim2real.plan import PlanPolicy
from sim2real.recording import viewer_hint

ROLLOUT = str(Path(sys.executable).parent / "rollout-physics")

CLI = Path(sys.executable).with_name("rollout-physics")


def _random_policy(path: Path, *, graph: str, seed: int = 0, max_steps: int = 10) -> Path:
    network = RelationalNetwork.preset(graph)
    n, d, h = network.n_agents, 3, 8
    rng = np.random.default_rng(seed)
    shapes = {"w1": (n, d, h), "b1": (n, 1, h), "w2": (n, h, h), "b2": (n, 1, h), "w3": (n, h, 5), "b3": (n, 1, 5)}
    params = {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}
    save_policy(path, GridPolicy(params=params, network=network, options=SwitchOptions(max_steps=max_steps)))
    return path


SHIPPED_FIG2I = Path(str(resources.files("gvdn.policies"))) / "fig2i.npz"


@pytest.fixture(scope="module")
def trained_fig2c(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real policy from the real trainer (300 episodes: seconds; full observability, as shipped policies)."""
    out = tmp_path_factory.mktemp("train") / "fig2c"
    code = train_grid.main(["--graph", "fig2c", "--seeds", "1", "--episodes", "300", "--full-observable",
                            "--out", str(out), "--quiet"])
    assert code == 0
    return out / "policies" / "run-0.npz"


@pytest.fixture(scope="module")
def fig2a_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _random_policy(tmp_path_factory.mktemp("policy") / "fig2a.npz", graph="fig2a")


def _viewer_hint(out: Path) -> str:
    """The recording line's hint, as this machine gets it: with a display, ``rerun FILE``."""
    return f"rerun --web-viewer {out}" if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) else f"rerun {out}"


def test_the_viewer_hint_fits_the_machine(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "rerun --web-viewer x.rrd" in viewer_hint("x.rrd") and "no display" in viewer_hint("x.rrd")
    monkeypatch.setenv("DISPLAY", ":0")
    assert viewer_hint("x.rrd") == "open it with: rerun x.rrd"
    monkeypatch.setattr(sys, "platform", "darwin")
    monkeypatch.delenv("DISPLAY")
    assert viewer_hint("x.rrd") == "open it with: rerun x.rrd"


@pytest.mark.slow  # trains a policy first (6 s): the full tier runs it
def test_a_policy_from_train_grid_drives_the_robots(trained_fig2c: Path, tmp_path: Path) -> None:
    policy = load_policy(trained_fig2c)
    assert policy.env_kwargs["full_observable"]
    out = tmp_path / "fig2c.rrd"
    result = subprocess.run([str(CLI), "--policy", str(trained_fig2c), "--out", str(out), "--quiet"],
                            capture_output=True, text=True, check=False, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"network fig2c (2 agents), policy: trained policy {trained_fig2c}" in result.stdout
    assert _viewer_hint(out) in result.stdout
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["recording"] == str(out) and out.stat().st_size > 10_000
    assert report["config"]["env"] == policy.env_kwargs  # the grid env was built from the policy's options
    assert report["summary"]["collisions"] == 0 and report["summary"]["divergences"] == 0
    run = report["run"]
    assert run["policy_file"] == str(trained_fig2c) and report["config"]["record_rate"] == 30.0
    assert "--policy" in run["command"] and run["versions"]["mujoco"] and "git" in run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig2c.json", "fig2c.rrd"]  # no temporary files left


@pytest.mark.skipif(not SHIPPED_FIG2I.is_file(), reason="gvdn/policies/fig2i.npz is not shipped yet")
def test_console_script_uses_the_shipped_fig2i_policy(tmp_path: Path) -> None:
    out = tmp_path / "fig2i.rrd"
    result = subprocess.run([str(CLI), "--graph", "fig2i", "--out", str(out)], capture_output=True, text=True,
                            check=False, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "policy: shipped policy fig2i" in result.stdout and _viewer_hint(out) in result.stdout
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["policy"] == "shipped policy fig2i"
    assert report["config"]["env"] == load_policy("fig2i").env_kwargs
    assert report["summary"]["collisions"] == 0
    assert out.stat().st_size > 10_000


def test_a_network_without_a_trained_policy_is_refused(capsys, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["--graph", "R->R, B->B"]) == 2
    err = capsys.readouterr().err
    assert err == "error: no trained policy for R->R, B->B: train one with train-grid and pass --policy PATH\n"
    if not SHIPPED_FIG2I.is_file():
        assert main(["--graph", "fig2i"]) == 2
        assert capsys.readouterr().err == ("error: no trained policy for fig2i: train one with train-grid and pass "
                                           "--policy PATH\n")
    assert list(tmp_path.iterdir()) == []


def test_trained_policy_file_and_fixed_period(tmp_path: Path, fig2a_policy: Path) -> None:
    report = tmp_path / "r.json"
    code = main(["--graph", "fig2a", "--policy", str(fig2a_policy), "--no-record", "--report", str(report),
                 "--step-period", "5", "--quiet"])
    assert code == 0
    doc = json.loads(report.read_text())
    assert doc["policy"].startswith("trained policy") and doc["mode"] == "period:5"
    assert doc["recording"] is None and doc["config"]["step_period"] == 5.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--graph", "fig9z"], "fig9z"),
        (["--cell-size", "-1"], "cell size"),
        (["--cell-size", "0"], "cell size"),
        (["--cell-size", "nan"], "cell size"),
        (["--step-period", "0"], "step-period"),
        (["--step-period", "-1"], "step-period"),
        (["--step-timeout", "inf"], "step-timeout"),
        (["--record-rate", "0"], "record-rate"),
        (["--record-rate", "inf"], "record-rate"),
        (["--seed", "-3"], "seed"),
        (["--execution", "period"], "needs --step-period"),
        (["--execution", "adg", "--step-period", "4"], "period of --execution period"),
        (["--execution", "graph"], "invalid choice"),
        (["--controller", "nav3"], "invalid choice"),
        (["--disturb", "stormy"], "unknown disturbance level"),
        (["--disturb", "/nonexistent/d.toml"], "cannot read disturbance file"),
        (["--min-clearance", "-0.1"], "min-clearance"),
        (["--cell-size", "0.43"], "too small"),
        (["--out", "same.json", "--report", "same.json"], "both be written"),
        (["--layout", "/nonexistent/layout.toml"], "cannot read layout"),
        (["--layout", "BINARY"], "not a UTF-8 text file"),
        (["--out", "/nonexistent/dir/x.rrd"], "cannot write"),
        (["--out", "/proc/x.rrd"], "cannot write /proc/x.rrd"),
        (["--report", "/proc/x.json", "--no-record"], "cannot write /proc/x.json"),
        (["--out", "."], "cannot write"),
        (["--policy", "/nonexistent/p.npz"], ""),
        (["--policy", "BINARY"], ""),
    ],
)
def test_bad_input_is_one_line_and_non_zero(args: list[str], message: str, capsys, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch, fig2a_policy: Path) -> None:
    monkeypatch.chdir(tmp_path)
    binary = tmp_path / "binary.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    args = [str(binary) if a == "BINARY" else a for a in args]
    if "--policy" not in args:
        args = ["--policy", str(fig2a_policy), *args]
    if "--graph" not in args:
        args = ["--graph", "fig2a", *args]
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own refusals (bad choices) exit from the parser, with one line too
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["binary.bin"]  # nothing written, not even empty files


def test_policy_of_another_agent_count_is_refused(tmp_path: Path, capsys) -> None:
    policy = _random_policy(tmp_path / "four.npz", graph="fig2i")
    assert main(["--graph", "fig2a", "--policy", str(policy), "--no-record"]) == 2
    err = capsys.readouterr().err
    assert "4 agents" in err and "2" in err and err.count("\n") == 1


def test_bad_layout_file_is_refused(tmp_path: Path, capsys, fig2a_policy: Path) -> None:
    layout = tmp_path / "lab.toml"
    layout.write_text('[robots.red]\n"0,3" = [2.4, 0.0]\n')
    assert main(["--policy", str(fig2a_policy), "--layout", str(layout), "--no-record"]) == 2
    assert "is a wall" in capsys.readouterr().err


def test_strict_exits_non_zero_on_a_collision(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    # As if fig2a shipped a policy that plays the optimal plan (red crosses first, through (1, 2)).
    monkeypatch.setattr(cli, "shipped_policy_path", lambda name: Path(name))
    monkeypatch.setattr(cli, "load_policy", lambda path: PlanPolicy.optimal(RelationalNetwork.preset(str(path))))
    layout = tmp_path / "lab.toml"  # red's calibrated bridge cell is inside the wall north of it
    layout.write_text('[robots.red]\n"1,2" = [1.6, -0.45]\n')
    args = ["--graph", "fig2a", "--layout", str(layout), "--step-timeout", "8", "--quiet",
            "--out", str(tmp_path / "bad.rrd")]
    assert main(args) == 2  # the budget sees red's cell in the wall
    assert "error budget fails: walls: red" in capsys.readouterr().err
    args.append("--ignore-error-budget")
    assert main(args) == 0  # reported, but not fatal without --strict
    out = capsys.readouterr().out
    assert "UNSAFE contact robot-wall: red" in out and "STALLED" in out and "AGREES" not in out
    assert "robot-wall" in (tmp_path / "bad.json").read_text()
    entities = {chunk.entity_path for chunk in RrdReader(tmp_path / "bad.rrd").store().stream()}
    assert "/world/contacts" in entities and "/safety" in entities
    assert main([*args, "--strict"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("strict: ") and "contact(s)" in err and "stall" in err


def test_strict_fails_a_near_miss_and_names_the_robot(tmp_path: Path, capsys) -> None:
    layout = tmp_path / "lab.toml"  # blue's corridor cells measured 0.22 m north: it passes 8 mm from the wall
    layout.write_text("[robots.blue]\n" + "".join(f'"1,{c}" = [{0.8 * c:.1f}, -0.58]\n' for c in (2, 3, 4)))
    args = ["--graph", "fig2i", "--layout", str(layout), "--no-record", "--quiet", "--report", str(tmp_path / "r.json"),
            "--ignore-error-budget"]  # the budget refuses it (walls): run it to judge it
    assert main([*args, "--strict"]) == 1
    captured = capsys.readouterr()
    line = next(x for x in captured.out.splitlines() if x.startswith("UNSAFE"))
    assert line.startswith("UNSAFE clearance robot-wall: blue,") and "steps 4-7" in line and "clearance 0.00" in line
    assert "AGREES" not in captured.out and "clearance violation(s)" in captured.err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["summary"]["unsafe"] and doc["violations"][0]["who"] == ["blue"]


@pytest.mark.slow  # a few seconds: the full tier runs it
def test_execution_modes_controllers_and_disturbances_from_the_command_line(tmp_path: Path, capsys) -> None:
    custom = tmp_path / "slow.toml"
    custom.write_text('base = "moderate"\nslowdown = 0.25\n')
    runs = {"adg": ["--execution", "adg"], "period": ["--step-period", "6"],
            "nav2": ["--controller", "tb4-nav2", "--disturb", str(custom), "--seed", "2"]}
    docs = {}
    for name, extra in runs.items():
        report = tmp_path / f"{name}.json"
        assert main(["--graph", "fig2i", "--no-record", "--quiet", "--report", str(report), *extra]) == 0
        docs[name] = json.loads(report.read_text())
        assert "verdict: SAFE" in capsys.readouterr().out
    assert docs["adg"]["mode"] == "adg" and docs["period"]["mode"] == "period:6"
    assert docs["nav2"]["controller"] == "tb4-nav2" and docs["nav2"]["disturbance"]["ranges"]["slowdown"] == 0.25
    assert docs["nav2"]["config"]["disturbances"]["latency"] == 0.5  # the rest from the moderate level
    assert docs["adg"]["summary"]["makespan"] < docs["period"]["summary"]["makespan"]


def test_a_failed_rollout_leaves_no_files(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch,
                                          fig2a_policy: Path) -> None:
    def broken(**kwargs):
        kwargs["hooks"].event(t=0.0, step=1, text="started", level="INFO")
        raise GvdnError("the policy returned nonsense")

    monkeypatch.setattr(cli, "run_rollout", broken)
    assert main(["--policy", str(fig2a_policy), "--out", str(tmp_path / "x.rrd"), "--quiet"]) == 2
    assert capsys.readouterr().err == "error: the policy returned nonsense\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow  # a few seconds: the full tier runs it
def test_piping_into_head_ends_quietly(tmp_path: Path) -> None:
    result = subprocess.run(f"'{CLI}' --graph fig2i --no-record --report r.json | head -1", shell=True,
                            capture_output=True, text=True, check=False, cwd=tmp_path)
    assert result.stdout.startswith("rollout-physics: network fig2i") and result.stdout.count("\n") == 1
    assert "error" not in result.stderr and "Traceback" not in result.stderr


def test_a_policy_files_label_never_chooses_where_outputs_go(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "elsewhere"
    target.mkdir()
    policy = load_policy(_random_policy(tmp_path / "p.npz", graph="fig2a"))
    evil = GridPolicy(params=policy.params, options=policy.options,
                      network=RelationalNetwork(policy.network.weights, label=str(target / "settings")))
    save_policy(tmp_path / "evil.npz", evil)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["--policy", str(tmp_path / "evil.npz"), "--quiet"]) == 0
    assert list(target.iterdir()) == [] and sorted(p.name for p in work.iterdir()) == ["rollout-evil.json",
                                                                                 "rollout-evil.rrd"]


@pytest.mark.parametrize(("args", "message"), [(["--cell-size", "1e300"], "larger than a lab"),
                                               (["--step-period", "1e6"], "0.1-600 s"),
                                               (["--step-timeout", "1e6"], "(0, 600] s")])
def test_physical_quantities_are_bounded(args: list[str], message: str, capsys, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["--graph", "fig2i", "--no-record", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err
    assert list(tmp_path.iterdir()) == []


def test_a_recording_that_cannot_be_written_keeps_the_report(tmp_path: Path, capsys,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    def full_disk(self) -> None:
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(cli.Recorder, "close", full_disk)
    out = tmp_path / "f.rrd"
    assert main(["--graph", "fig2i", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot write the recording {out}") and err.count("\n") == 1
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["recording"] is None and doc["summary"]["agrees_with_grid"] and not out.exists()


def test_mujoco_warnings_fail_the_run(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Lab, "warnings", lambda self: {"mjWARN_BADQACC": 2})
    assert main(["--graph", "fig2a", "--no-record", "--quiet", "--report", str(tmp_path / "r.json")]) == 1
    assert "FAILED: MuJoCo warnings {'mjWARN_BADQACC': 2}" in capsys.readouterr().err


@pytest.mark.slow  # a few rollouts: the full tier runs it
def test_an_exported_schedule_runs_with_the_same_report_as_its_policy(tmp_path: Path, capsys) -> None:
    from sim2real.schedule_cli import main as export

    assert export(["--graph", "fig2i", "--out", str(tmp_path / "plan")]) == 0
    capsys.readouterr()
    args = ["--no-record", "--quiet", "--disturb", "moderate", "--seed", "2"]
    assert main(["--schedule", str(tmp_path / "plan"), *args, "--report", str(tmp_path / "s.json")]) == 0
    assert "verdict: SAFE and AGREES" in capsys.readouterr().out
    assert main(["--graph", "fig2i", *args, "--report", str(tmp_path / "p.json")]) == 0
    from_schedule, from_policy = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("s", "p"))
    for key in ("moves", "contacts", "violations", "arrival_time", "min_pair_clearance", "min_wall_clearance",
                "physics_crossing_order", "makespan"):
        assert from_schedule[key] == from_policy[key], key
    assert from_schedule["run"]["schedule_file"] == str(tmp_path / "plan")
    assert main(["--schedule", str(tmp_path / "plan"), "--graph", "fig2i"]) == 2
    assert capsys.readouterr().err == "error: --schedule brings its own plan, layout and execution: drop --graph\n"


@pytest.mark.slow  # a subprocess: the full tier runs it
def test_recordings_get_the_umasks_permissions_like_every_other_output(tmp_path: Path) -> None:
    out = tmp_path / "f.rrd"
    script = (f"import os, sys; os.umask(0o022); from sim2real.cli import main; "
              f"sys.exit(main(['--graph', 'fig2a', '--policy', {str(SHIPPED_FIG2I.with_name('fig2a.npz'))!r}, "
              f"'--out', {str(out)!r}, '--quiet']))")
    assert subprocess.run([sys.executable, "-c", script], capture_output=True, check=False).returncode == 0
    assert out.stat().st_mode & 0o777 == 0o644 == out.with_suffix(".json").stat().st_mode & 0o777


def test_different_runs_get_different_default_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     capsys) -> None:
    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args
    cases = {(): "fig2i", ("--disturb", "harsh", "--seed", "36"): "fig2i-harsh-s36",
             ("--execution", "period", "--step-period", "4"): "fig2i-period4",
             ("--controller", "tb4-nav2", "--layout", "my lab.toml"): "fig2i-my_lab-tb4-nav2",
             ("--schedule", "plan/"): "fig2i-schedule"}
    for flags, name in cases.items():
        ns = args(["--graph", "fig2i", *flags] if "--schedule" not in flags else list(flags))
        config = cli.RolloutConfig(**cli.dataclass_overrides(ns, cli.RolloutConfig))
        assert cli.run_name("fig2i", ns, config) == name


def test_outputs_of_another_run_are_not_replaced_without_force(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                capsys) -> None:
    monkeypatch.chdir(tmp_path)
    base = ["--graph", "fig2a", "--policy", str(_random_policy(tmp_path / "p.npz", graph="fig2a")), "--quiet"]
    assert main([*base, "--out", "x.rrd"]) == 0
    assert main([*base, "--out", "x.rrd", "--strict"]) == 0  # the same run again: rewritten
    made = (tmp_path / "x.json").read_bytes()
    capsys.readouterr()
    assert main([*base, "--out", "x.rrd", "--seed", "3"]) == 2  # another run into the same files
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x.json holds another run" in err and "--force" in err
    assert json.loads((tmp_path / "x.json").read_bytes())["run"] == json.loads(made)["run"]
    assert main([*base, "--out", "x.rrd", "--seed", "3", "--force"]) == 0
    assert "--seed 3" in json.loads((tmp_path / "x.json").read_text())["run"]["command"]
    assert main([*base, "--out", "y.rrd", "--no-record"]) == 0  # --out still names the report
    assert (tmp_path / "y.json").exists() and not (tmp_path / "y.rrd").exists()


def test_the_same_command_over_a_changed_input_file_is_another_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.toml").write_text("slowdown = 0.0\n", encoding="utf-8")
    args = ["--graph", "fig2a", "--policy", str(_random_policy(tmp_path / "p.npz", graph="fig2a")),
            "--disturb", "d.toml", "--no-record", "--quiet"]
    assert main(args) == 0 and main(args) == 0  # the same run again: rewritten
    (tmp_path / "d.toml").write_text('base = "harsh"\n', encoding="utf-8")
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "over other input files (--disturb changed)" in err and err.count("\n") == 1
    assert main([*args, "--force"]) == 0


# --- the live view ----------------------------------------------------------------------------------------
@pytest.mark.slow  # a viewer and a rollout: the full tier runs it
def test_connect_sends_the_recording_to_a_running_viewer(tmp_path: Path) -> None:
    """A receiver as a viewer is one (``rerun --port P --save``) gets what the .rrd file holds."""
    out = tmp_path / "fig2i.rrd"
    with viewer.receiver(tmp_path / "got.rrd") as url:
        assert main(["--graph", "fig2i", "--quiet", "--out", str(out), "--connect", url]) == 0
    same = subprocess.run([str(viewer.RERUN), "rrd", "compare", "--unordered", str(tmp_path / "got.rrd"), str(out)],
                          capture_output=True, text=True, timeout=120)
    assert same.returncode == 0, same.stderr[-2000:]


@pytest.mark.parametrize(("flags", "message"), [
    (["--spawn", "--serve"], "choose one"),
    (["--connect", "localhost:9876"], "a Rerun gRPC URL"),
    (["--no-record", "--connect"], "--no-record writes no recording to show"),
    (["--connect", "rerun+http://127.0.0.1:1/proxy"], "no Rerun viewer answers at rerun+http://127.0.0.1:1/proxy"),
    (["--connect", "rerun+http://127.0.0.1:99999/proxy"], "a Rerun gRPC URL"),
    (["--spawn"], "--spawn needs a display"),
])
def test_live_view_flags_are_checked_before_anything_runs(tmp_path: Path, capsys, flags: list[str],
                                                          message: str) -> None:
    assert main(["--graph", "fig2i", "--quiet", "--out", str(tmp_path / "x.rrd"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.slow  # a rollout and a viewer that never answers
def test_a_viewer_that_never_answers_costs_neither_the_recording_nor_the_verdict(tmp_path: Path) -> None:
    """--connect to a port that takes the connection and never answers: the .rrd, the report and the verdict are
    all written, the view's failure is one warning line, and the command ends by itself."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    port, accepted = server.getsockname()[1], []
    threading.Thread(target=lambda: accepted.extend(server.accept() for _ in range(4)), daemon=True).start()
    out = tmp_path / "fig2i.rrd"
    started = time.monotonic()
    done = subprocess.run([ROLLOUT, "--graph", "fig2i", "--quiet", "--out", str(out),
                           "--connect", f"rerun+http://127.0.0.1:{port}/proxy"], capture_output=True, text=True,
                          timeout=120)
    server.close()
    assert done.returncode == 0 and time.monotonic() - started < 60
    assert "verdict: SAFE" in done.stdout and out.is_file() and out.with_suffix(".json").is_file()
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "did not take the recording" in warnings[0] and str(out) in warnings[0]


@pytest.mark.slow  # a rollout served until Ctrl-C
def test_serve_keeps_serving_the_recording_until_ctrl_c(tmp_path: Path) -> None:
    """--serve prints the URL that opens the recording, and serves exactly the .rrd until Ctrl-C: a receiver that
    connects after the run gets what the file holds."""
    from sim2real.live import GRPC_PORT, WEB_PORT, _port_free

    if not (_port_free(GRPC_PORT) and _port_free(WEB_PORT)):
        pytest.skip(f"ports {GRPC_PORT} and {WEB_PORT} are taken on this machine")
    out = tmp_path / "fig2i.rrd"
    proc = subprocess.Popen([ROLLOUT, "--graph", "fig2i", "--quiet", "--out", str(out),
                             "--serve"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not line.startswith("serving the recording at "):
            line = proc.stdout.readline()
        assert f"http://localhost:{WEB_PORT}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{GRPC_PORT}%2Fproxy" in line
        import urllib.request

        with urllib.request.urlopen(f"http://localhost:{WEB_PORT}/", timeout=10) as page:
            assert page.status == 200
        got = tmp_path / "got.rrd"
        receiver = viewer.start(["--port", str(viewer.free_port()), f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy",
                                 "--save", str(got)])
        time.sleep(8)
        viewer.stop(receiver)
        same = subprocess.run([str(viewer.RERUN), "rrd", "compare", "--unordered", str(got), str(out)],
                              capture_output=True, text=True, timeout=120)
        assert same.returncode == 0, same.stderr[-2000:]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not _port_free(GRPC_PORT):
        time.sleep(0.1)
    assert _port_free(GRPC_PORT) and _port_free(WEB_PORT)  # Rerun's server went with the command


@pytest.mark.slow  # a rollout: the full tier runs it
def test_the_recording_opens_on_the_verdict_with_colours_that_tell_apart(tmp_path: Path) -> None:
    """What a person needs to judge the run is in the recording: the verdict document (verdict, options,
    makespan, clearances); each robot pair has a colour of its own, and the threshold and findings one no robot
    or pair has."""
    from sim2real.rerun_layers import COLOURS, FINDING_COLOUR, PAIR_COLOURS, THRESHOLD_COLOUR

    out = tmp_path / "fig2i.rrd"
    assert main(["--graph", "fig2i", "--quiet", "--out", str(out)]) == 0
    text, pair_colours = None, {}
    reader = RrdReader(out)
    assert reader.blueprints()
    for chunk in reader.store().stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/verdict":
            text = batch.column("TextDocument:text").to_pylist()[0][0]
        if chunk.entity_path.startswith("/plots/clearance/robots/") and "SeriesLines:colors" in batch.schema.names:
            pair_colours[chunk.entity_path] = batch.column("SeriesLines:colors").to_pylist()[0][0]
    assert text.startswith("# verdict: SAFE and AGREES") and "| makespan | 63.3 s |" in text
    assert "| min robot clearance | 0.437 m |" in text and "| execution | adg |" in text
    pairs = {k: v for k, v in pair_colours.items() if not k.endswith("threshold")}
    assert len(pairs) == 6 and len(set(pairs.values())) == 6
    robots = {tuple(round(255 * c) for c in rgb[:3]) for rgb in COLOURS.values()}
    assert not robots & {tuple(c) for c in (*PAIR_COLOURS, THRESHOLD_COLOUR, FINDING_COLOUR[:3])}


def test_findings_are_plottable_signals(tmp_path: Path) -> None:
    import rerun as rr

    from sim2real.rerun_layers import send_findings

    rec = rr.RecordingStream("test")
    rec.set_sinks(rr.FileSink(str(tmp_path / "f.rrd")))
    send_findings(rec, [("contact", "red-blue", 2.0, 2.5), ("clearance", "red-wall", 1.0, 3.0)])
    rec.flush()
    rec.disconnect()
    series = {}
    for chunk in RrdReader(tmp_path / "f.rrd").store().stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            series[chunk.entity_path] = [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
    assert series == {"/plots/findings/contact/red-blue": [0.0, 0.0, 1.0, 1.0, 0.0],
                      "/plots/findings/clearance/red-wall": [0.0, 0.0, 1.0, 1.0, 0.0]}
    times = {}
    for chunk in RrdReader(tmp_path / "f.rrd").store().stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            times[chunk.entity_path] = [t.total_seconds() for t in batch.column("sim_time").to_pylist()]
    assert times["/plots/findings/contact/red-blue"] == pytest.approx([0.0, 1.999, 2.0, 2.5, 2.501])


@pytest.mark.slow  # a rollout served to a headless Chromium
def test_a_browser_opens_the_served_recording_on_its_views(tmp_path: Path) -> None:
    """What a user sees: headless Chromium opens the URL --serve prints, and the screenshot shows the recording's
    views (the four robots' colours in the grid and the lab), not Rerun's welcome screen."""
    import browser
    from matplotlib.image import imread

    from sim2real.lab import COLOURS
    from sim2real.live import GRPC_PORT, WEB_PORT, _port_free

    if not browser.available():
        pytest.skip("no chromium and chromedriver here (apt-get install chromium chromium-driver)")
    if not (_port_free(GRPC_PORT) and _port_free(WEB_PORT)):
        pytest.skip(f"ports {GRPC_PORT} and {WEB_PORT} are taken on this machine")
    proc = subprocess.Popen([ROLLOUT, "--graph", "fig2i", "--quiet", "--out", str(tmp_path / "fig2i.rrd"), "--serve"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while not line.startswith("serving the recording at "):
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        url = line.split()[4]
        with browser.browser() as screenshot:
            shot = imread(screenshot(url, tmp_path / "shot.png"))[..., :3]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    for name, colour in COLOURS.items():
        near = (np.abs(shot - np.array(colour[:3])) < 0.08).all(axis=-1).sum()
        assert near > 200, (name, near)  # each robot's colour covers its grid disc and its body in the lab


def test_serve_on_a_taken_port_is_refused_before_the_simulation(tmp_path: Path, capsys) -> None:
    import socket

    from sim2real.live import GRPC_PORT, _port_free

    if not _port_free(GRPC_PORT):
        pytest.skip(f"port {GRPC_PORT} is taken on this machine already")
    with socket.socket() as held:
        held.bind(("0.0.0.0", GRPC_PORT))
        held.listen(1)
        assert main(["--graph", "fig2i", "--quiet", "--out", str(tmp_path / "x.rrd"), "--serve"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--serve needs port {GRPC_PORT}" in err and not (tmp_path / "x.json").exists()
