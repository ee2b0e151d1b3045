"""sweep-physics: Wilson intervals, determinism over workers, resume, bad input, worst-trial recordings.

Real MuJoCo rollouts, kept small: fig2i (4 robots) with 3 trials of two modes at one level.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from scipy.stats import binomtest

from gvdn.errors import GvdnError
from gvdn_lab.layout import GridLayout
from sim2real import sweep
from sim2real.rollout import RolloutConfig, run_rollout
from sim2real.sweep_cli import main

SMALL = ["--graph", "fig2i", "--trials", "3", "--execution", "barrier,period:4", "--disturb", "moderate"]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _errors(err: str) -> list[str]:
    return [line for line in err.replace("\r", "\n").splitlines() if line.startswith("error:")]


def _cells(folder: Path) -> list[dict]:
    return json.loads((folder / "sweep.json").read_text())["cells"]


def _trials(folder: Path) -> dict[tuple, dict]:
    """trials.jsonl by (mode, level, trial), without the machine-speed fields."""
    out = {}
    for line in (folder / "trials.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rec.pop("wall_s")
        rec["summary"].pop("real_time_factor")
        out[(rec["mode"], rec["level"], rec["trial"])] = rec
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small sweep, one worker, with the worst-trial recordings."""
    out = tmp_path_factory.mktemp("sweep") / "ref"
    assert main([*SMALL, "--out", str(out), "--workers", "1"]) == 0
    return out


# --- statistics ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("k", "n", "lo", "hi"), [(0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634),
                                                  (10, 10, 0.7225, 1.0), (0, 200, 0.0, 0.0188)])
def test_wilson_known_values(k: int, n: int, lo: float, hi: float) -> None:
    got = sweep.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


@pytest.mark.parametrize(("k", "n"), [(0, 1), (1, 3), (7, 40), (199, 200), (37, 1000)])
def test_wilson_matches_scipy(k: int, n: int) -> None:
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert sweep.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_parse_mode() -> None:
    assert sweep.parse_mode("barrier").label == "barrier"
    assert sweep.parse_mode(" period:4.0 ").label == "period:4"
    assert sweep.parse_mode("period:2.5").slug == "period2.5"


def test_smallest_safe_period() -> None:
    config = sweep.SweepConfig(out="x", trials=1, modes=tuple(map(sweep.parse_mode, ("period:5", "period:3", "adg"))),
                               levels=(sweep.parse_level("moderate"), sweep.parse_level("harsh")))

    def cell(mode: str, level: str, collisions: int, violations: int = 0, stalls: int = 0) -> dict:
        return {"mode": mode, "level": level, "collision": {"count": collisions},
                "clearance_violation": {"count": violations}, "stall": {"count": stalls}}

    cells = [cell("period:5", "moderate", 0), cell("period:3", "moderate", 0), cell("adg", "moderate", 0),
             cell("period:5", "harsh", 0, violations=1), cell("period:3", "harsh", 2), cell("adg", "harsh", 0)]
    safe = sweep.smallest_safe_period(config, cells)
    assert safe == {"moderate": 3.0, "harsh": None}
    cells[1] = cell("period:3", "moderate", 0, stalls=1)  # collision-free only because it deadlocks: not safe
    assert sweep.smallest_safe_period(config, cells) == {"moderate": 5.0, "harsh": None}
    assert "harsh none of those tried (5, 3)" in sweep.safe_period_line(config, safe)


# --- the lab reused across trials -----------------------------------------------------------------------------
@pytest.mark.slow  # a few seconds: the full tier runs it
def test_reused_lab_is_bit_identical_to_a_fresh_one() -> None:
    """The sweep reuses one compiled lab per process; the rollout scales its floor friction, so the lab's
    model must be put back each trial. Harsh, then nominal (no friction change), then moderate."""
    config = sweep.SweepConfig(out="x", graph="fig2a", trials=3, modes=(sweep.parse_mode("adg"),),
                               levels=tuple(map(sweep.parse_level, ("harsh", "nominal", "moderate"))))
    sweep.trials._init(config, in_worker=False)
    for t, lv in ((0, 0), (1, 1), (2, 2)):
        rec = sweep.run_trial((t, 0, lv))
        fresh = run_rollout(policy=sweep.trials._CTX.policy, layout=GridLayout(), graph="fig2a",
                            config=RolloutConfig(execution="adg", seed=t, disturbances=config.levels[lv].disturbances))
        expect = {k: sweep.trials._clean(v) for k, v in fresh.summary().items() if k != "real_time_factor"}
        got = {k: v for k, v in rec["summary"].items() if k != "real_time_factor"}
        assert got == expect, config.levels[lv].label
    assert len(sweep.trials._CTX.labs) == 1  # it was the same lab


# --- whole sweeps ---------------------------------------------------------------------------------------------
@pytest.mark.slow  # the sweep fixture takes 8 s: the fast tier stays under 2 minutes
def test_outputs(reference: Path) -> None:
    names = {p.name for p in reference.iterdir()}
    assert {"config.json", "trials.jsonl", "sweep.json", "sweep.csv", "sweep.md", "sweep.png"} <= names
    doc = json.loads((reference / "sweep.json").read_text())
    assert [(c["mode"], c["level"]) for c in doc["cells"]] == [("barrier", "moderate"), ("period:4", "moderate")]
    for c in doc["cells"]:
        assert c["trials"] == 3
        assert c["collision"]["ci95"] == list(sweep.wilson_interval(c["collision"]["count"], 3))
        assert c["makespan_p50"] is None or c["makespan_p50"] <= c["makespan_p95"]
    assert doc["cells"][0]["late_move"] is None and doc["cells"][1]["late_move"] is not None
    assert "moderate" in doc["smallest_safe_period"]
    cfg = json.loads((reference / "config.json").read_text())
    assert cfg["sweep"]["modes"] == ["barrier", "period:4"] and cfg["sweep"]["trials"] == 3
    assert cfg["provenance"]["command"].endswith(" ".join([*SMALL, "--out", str(reference), "--workers", "1"]))
    assert cfg["provenance"]["versions"]["mujoco"]
    md = (reference / "sweep.md").read_text()
    assert md.count("\n| ") == 3 and "smallest safe period" in md and "--execution barrier,period:4" in md
    assert (reference / "sweep.csv").read_text().splitlines()[0].startswith("mode,level,trials,completed")
    assert (reference / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    seeds = {(r["trial"], r["seed"]) for r in _trials(reference).values()}
    assert seeds == {(0, 0), (1, 1), (2, 2)}  # the same seeds in every cell


@pytest.mark.slow  # the sweep fixture takes 8 s: the fast tier stays under 2 minutes
def test_worst_trial_recordings(reference: Path) -> None:
    from rerun.chunk import RrdReader

    doc = json.loads((reference / "sweep.json").read_text())
    assert len(doc["recordings"]) == 2
    for made, cell in zip(doc["recordings"], doc["cells"], strict=True):
        assert made["trial"] == cell["worst_trial"] and made["same_as_sweep"]
        path = reference / made["file"]
        assert path.name == f"worst-{cell['mode'].replace(':', '')}-{cell['level']}.rrd"
        assert len(RrdReader(path).recordings()) >= 1


@pytest.mark.slow  # about 3 s: the fast tier stays under 2 minutes
def test_two_workers_give_the_same_table(reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(capsys, *SMALL, "--out", str(tmp_path / "w2"), "--workers", "2", "--no-record")
    assert rc == 0 and "2 worker(s)" in out
    assert _cells(tmp_path / "w2") == _cells(reference)
    assert _trials(tmp_path / "w2") == _trials(reference)
    assert not list((tmp_path / "w2").glob("*.rrd"))


@pytest.mark.slow  # about 3 s: the fast tier stays under 2 minutes
def test_resume_after_a_torn_write(reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two finished trials and half of a third (an interrupted write): --resume runs the other four
    and gives the uninterrupted sweep's table."""
    out = tmp_path / "cut"
    out.mkdir()
    shutil.copy(reference / "config.json", out / "config.json")
    lines = (reference / "trials.jsonl").read_text().splitlines(keepends=True)
    (out / "trials.jsonl").write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    rc, text, err = _run(capsys, *SMALL, "--out", str(out), "--workers", "1", "--no-record", "--resume")
    assert rc == 0, err
    assert "2 done, 4 to run" in text
    assert _cells(out) == _cells(reference)
    assert _trials(out) == _trials(reference)
    assert len((out / "trials.jsonl").read_text().splitlines()) == 6
    # all done: a second --resume runs nothing and writes the same table
    rc, text, _ = _run(capsys, *SMALL, "--out", str(out), "--workers", "1", "--no-record", "--resume")
    assert rc == 0 and "6 done, 0 to run" in text and _cells(out) == _cells(reference)


@pytest.mark.parametrize("bad", [
    lambda r: {**r, "seed": r["seed"] + 1},
    lambda r: {**r, "trial": 7},
    lambda r: {**r, "mode": "../../etc"},
    lambda r: {**r, "summary": {**r["summary"], "collisions": "0"}},
    lambda r: {**r, "summary": {**r["summary"], "completed": 1}},
    lambda r: {**r, "extra": 1},
    lambda r: {**r, "sweep": "0123456789abcdef"},  # a trial of another sweep (another graph, policy, level...)
    lambda r: [r],
])
@pytest.mark.slow  # the sweep fixture takes 8 s: the fast tier stays under 2 minutes
def test_resume_refuses_a_bad_record(bad, reference: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copy(reference / "config.json", tmp_path / "config.json")
    lines = (reference / "trials.jsonl").read_text().splitlines()
    lines[1] = json.dumps(bad(json.loads(lines[1])))
    (tmp_path / "trials.jsonl").write_text("\n".join(lines) + "\n")
    rc, _, err = _run(capsys, *SMALL, "--out", str(tmp_path), "--no-record", "--resume")
    assert rc == 2
    assert _errors(err) == [line for line in err.splitlines() if line] and len(_errors(err)) == 1
    assert "line 2" in err


@pytest.mark.slow  # the sweep fixture takes 8 s: the fast tier stays under 2 minutes
def test_resume_refuses_another_config(reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copytree(reference, tmp_path / "s")
    for change, field in ((["--trials", "4"], "trials"), (["--seed", "1"], "seed"),
                          (["--disturb", "harsh"], "levels"), (["--execution", "barrier"], "modes"),
                          (["--controller", "tb4-nav2"], "rollout")):
        argv = [*SMALL, *change, "--out", str(tmp_path / "s"), "--resume"]
        rc, _, err = _run(capsys, *argv)
        assert rc == 2 and len(err.splitlines()) == 1 and field in err, (change, err)


def _toml(tmp_path: Path, text: str) -> str:
    path = tmp_path / "level.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(("argv", "says"), [
    (["--execution", "period"], "needs its period"),
    (["--execution", "period:0"], "positive"),
    (["--execution", "period:-2"], "positive"),
    (["--execution", "period:abc"], "positive"),
    (["--execution", "period:inf"], "positive"),
    (["--execution", "foo"], "unknown execution mode"),
    (["--execution", "barrier,"], "empty"),
    (["--execution", "adg,barrier,adg"], "more than once"),
    (["--execution", "period:4,period:4.0"], "more than once"),
    (["--disturb", "calm"], "unknown disturbance level"),
    (["--disturb", "moderate,moderate"], "more than once"),
    (["--trials", "0"], "--trials"),
    (["--trials", "-5"], "--trials"),
    (["--trials", "many"], "--trials"),
    (["--workers", "0"], "--workers"),
    (["--seed", "-1"], "--seed"),
    (["--controller", "roomba"], "--controller"),
    (["--min-clearance", "0.7"], "--min-clearance"),
    (["--graph", "fig9z"], "fig9z"),
    (["--policy", "/nonexistent/policy.npz"], "policy"),
    (["--cell-size", "0.41"], "too small"),
    (["--execution", "adg,period:1e6"], "--step-period"),  # a later mode, checked before the first trial runs
    (["--trials", "300000000"], "more than a sweep runs"),
    (["--trials", "60000", "--execution", "adg,barrier"], "= 120000 trials"),
])
def test_bad_input_is_one_error_line(argv: list[str], says: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--graph", "fig2i", "--trials", "3", "--execution", "adg", "--disturb", "moderate"]
    try:
        rc, _, err = _run(capsys, *base, *argv, "--out", str(tmp_path / "s"))
    except SystemExit as exc:  # argparse
        rc, err = exc.code, capsys.readouterr().err
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("error:") and says in err, err
    assert not (tmp_path / "s").exists()  # nothing was started


def test_bad_disturbance_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for text, says in (("slowdown = [", "not valid TOML"), ("speed = 2", "unknown disturbance field"),
                       ("slowdown = 1.5", "below 1")):
        rc, _, err = _run(capsys, "--trials", "1", "--disturb", _toml(tmp_path, text), "--out", str(tmp_path / "s"))
        assert rc == 2 and len(err.splitlines()) == 1 and says in err, err
    rc, _, err = _run(capsys, "--trials", "1", "--disturb", str(tmp_path / "missing.toml"), "--out", str(tmp_path))
    assert rc == 2 and len(err.splitlines()) == 1 and "cannot read" in err


@pytest.mark.slow  # the sweep fixture takes 8 s: the fast tier stays under 2 minutes
def test_refuses_a_folder_with_a_sweep_and_an_empty_resume(reference: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _run(capsys, *SMALL, "--out", str(reference))
    assert rc == 2 and len(err.splitlines()) == 1 and "already has a sweep" in err and "--resume" in err
    rc, _, err = _run(capsys, *SMALL, "--out", str(tmp_path / "none"), "--resume")
    assert rc == 2 and len(err.splitlines()) == 1 and "nothing to resume" in err
    assert not (tmp_path / "none").exists()
    (tmp_path / "file").write_text("")
    rc, _, err = _run(capsys, *SMALL, "--out", str(tmp_path / "file"))
    assert rc == 2 and len(err.splitlines()) == 1 and "is a file" in err


@pytest.mark.slow
def test_ctrl_c_keeps_finished_trials_and_resume_finishes(tmp_path: Path) -> None:
    """A real Ctrl-C (SIGINT to the process group, as a terminal sends it) with two workers: exit 130,
    one error line, the finished trials on disk; --resume runs only the rest."""
    out = tmp_path / "s"
    argv = [sys.executable, "-m", "sim2real.sweep_cli", "--graph", "fig2a", "--trials", "12", "--execution", "adg",
            "--disturb", "nominal", "--out", str(out), "--workers", "2", "--no-record"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "trials.jsonl"
    deadline = time.monotonic() + 60
    while not (log.exists() and log.stat().st_size > 0) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    errors = _errors(err)
    assert len(errors) == 1 and "--resume" in errors[0]
    kept = len(log.read_text().splitlines())
    assert 1 <= kept < 12
    done = subprocess.run([*argv, "--resume"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"{kept} done, {12 - kept} to run" in done.stdout
    assert len(log.read_text().splitlines()) == 12
    assert _cells(out)[0]["trials"] == 12
    assert math.isfinite(_cells(out)[0]["makespan_p50"])


QUICK = ["--graph", "fig2a", "--trials", "1", "--execution", "adg", "--disturb", "nominal", "--workers", "1",
         "--no-record"]


def test_a_sweep_folder_in_use_by_another_process_is_refused(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from gvdn.checkpoint import folder_lock

    out = tmp_path / "s"
    with folder_lock(out):  # another sweep-physics holds it (flock: a second open file is refused)
        rc, _, err = _run(capsys, *QUICK, "--out", str(out))
    assert rc == 2 and _errors(err) == [e for e in err.splitlines() if e] and "in use by another process" in err
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # no config.json, no trials


def test_a_link_in_the_sweep_folder_is_refused_and_nothing_is_written_through_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, outside = tmp_path / "s", tmp_path / "outside.jsonl"
    out.mkdir()
    (out / "trials.jsonl").symlink_to(outside)  # dangling: writing through it would create outside.jsonl
    rc, _, err = _run(capsys, *QUICK, "--out", str(out))
    assert rc == 2 and len(_errors(err)) == 1 and "trials.jsonl" in err
    assert not os.path.lexists(outside) and not (out / "config.json").exists()
    with pytest.raises(GvdnError, match="symbolic link"):
        sweep.TrialLog(out / "trials.jsonl")
    assert not os.path.lexists(outside)


def _config(tmp_path: Path, **kw: object) -> sweep.SweepConfig:
    return sweep.SweepConfig(out=str(tmp_path / "s"), graph="fig2a", levels=(sweep.parse_level("nominal"),), **kw)


def test_a_trial_log_that_is_a_fifo_or_a_link_is_refused_on_resume(tmp_path: Path) -> None:
    from test_reliability import fifo

    config = _config(tmp_path, trials=3)
    with fifo(tmp_path / "trials.jsonl") as pipe, pytest.raises(GvdnError, match="FIFO"):
        sweep.read_trials(pipe, config)
    real = tmp_path / "real.jsonl"
    real.write_text("")
    (tmp_path / "link.jsonl").symlink_to(real)
    with pytest.raises(GvdnError, match="symbolic link"):
        sweep.read_trials(tmp_path / "link.jsonl", config)
    deep = tmp_path / "deep.jsonl"
    deep.write_text("[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(GvdnError, match=r"line 1 .*nested too deeply"):
        sweep.read_trials(deep, config)


def test_trials_are_bounded_before_anything_is_built(tmp_path: Path) -> None:
    with pytest.raises(GvdnError, match="more than a sweep runs"):
        _config(tmp_path, trials=300_000_000)
    with pytest.raises(GvdnError, match="more than a sweep runs"):
        _config(tmp_path, trials=sweep.MAX_TRIALS // 2 + 1, modes=(sweep.Mode("adg"), sweep.Mode("barrier")))
    assert _config(tmp_path, trials=sweep.MAX_TRIALS, modes=(sweep.Mode("adg"),)).trials == sweep.MAX_TRIALS


def test_every_mode_is_checked_before_the_first_trial(tmp_path: Path) -> None:
    with pytest.raises(GvdnError, match="step-period"):
        _config(tmp_path, modes=(sweep.Mode("adg"), sweep.parse_mode("period:1e6")))


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("address", "says"), [("nonsense", "expected auto or HOST:PORT"),
                                               ("host:99999", "expected auto or HOST:PORT"),
                                               ("unreachable", "cannot reach the Ray cluster")])
def test_a_bad_or_unreachable_ray_address_is_one_line_before_anything_is_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str, says: str) -> None:
    pytest.importorskip("ray")
    if address == "unreachable":
        address = f"127.0.0.1:{_free_port()}"  # nothing listens there
    start = time.monotonic()
    rc, _, err = _run(capsys, *QUICK, "--backend", "ray", "--ray-address", address, "--out", str(tmp_path / "s"))
    assert rc == 2 and err.count("\n") == 1 and err.startswith("error:") and says in err, err
    assert not (tmp_path / "s").exists() and time.monotonic() - start < 10


def test_step_timeout_reaches_every_trial_and_is_checked_first(tmp_path: Path, capsys) -> None:
    """--step-timeout is each trial's no-progress limit: with 1 s a trial whose robots wait longer stalls,
    and a bad value is refused before the folder exists."""
    rc, _, err = _run(capsys, "--graph", "fig2i", "--trials", "1", "--execution", "adg", "--disturb", "nominal",
                      "--step-timeout", "0", "--out", str(tmp_path / "bad"), "--no-record")
    assert rc == 2 and "--step-timeout" in err and not (tmp_path / "bad").exists()
    rc, _, err = _run(capsys, "--graph", "fig2i", "--trials", "1", "--execution", "period:4", "--disturb", "harsh",
                      "--step-timeout", "1e6", "--out", str(tmp_path / "bad"), "--no-record")
    assert rc == 2 and "(0, 600] s" in err and not (tmp_path / "bad").exists()  # a stalled trial would never end
    out = tmp_path / "s"
    rc, _, err = _run(capsys, "--graph", "fig2i", "--trials", "1", "--execution", "adg", "--disturb", "nominal",
                      "--step-timeout", "1", "--out", str(out), "--no-record", "--workers", "1")
    assert rc == 2 and "error budget fails: timing" in err  # one move takes longer than 1 s
    assert _run(capsys, "--graph", "fig2i", "--trials", "1", "--execution", "adg", "--disturb", "nominal",
                "--step-timeout", "1", "--out", str(out), "--no-record", "--workers", "1",
                "--ignore-error-budget")[0] == 0
    config = json.loads((out / "config.json").read_text())
    assert config["sweep"]["rollout"]["step_timeout"] == 1.0
    assert _cells(out)[0]["stall"]["count"] == 1  # red waits 25 s in its room: stalled with a 1 s limit
