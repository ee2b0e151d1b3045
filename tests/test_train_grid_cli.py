"""``train-grid`` end to end: outputs, refusals as one-line errors, Ctrl-C and --resume."""

import fcntl
import json
import os
import pty
import re
import shutil
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest

from gvdn import load_policy
from gvdn.checkpoint import load_npz
from gvdn.cli.train_grid import main

QUICK = ["--episodes", "60", "--test-every", "20", "--buffer-size", "2000", "--quiet"]


def cli(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_outputs_of_a_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, _ = cli(["--graph", "fig2b", "--seeds", "2", "--out", str(out), *QUICK], capsys)
    assert code == 0
    assert "final greedy reward" in stdout and "crossing order" in stdout
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["episodes"] == 60 and record["provenance"]["versions"]["torch"]
    assert "train-grid" in record["provenance"]["command"] or "--graph" in record["provenance"]["command"]
    assert [r["seed"] for r in record["runs"]] == [0, 1]
    arrays, _meta = load_npz(out / "metrics.npz", kind="metrics")
    assert arrays["train_rewards"].shape == (2, 60, 2) and arrays["test_rewards"].shape == (2, 3, 2)
    lines = (out / "run-1_train.csv").read_text().splitlines()
    assert lines[0] == "episode,epsilon,steps,loss,reward_red,reward_blue" and len(lines) == 61
    policy = load_policy(out / "policies" / "run-0.npz")
    assert policy.network.label == "fig2b" and policy.meta["seed"] == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fig2b"]["agents"] == ["red", "blue"] and len(summary["fig2b"]["seeds"]) == 2


def test_help_lists_every_hyper_parameter(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "--target-rule" in text and "--eps-decay-fraction" in text and "minimal-marl" in text


def test_custom_network_string(tmp_path, capsys):
    code, stdout, _ = cli(["--graph", "R->R, R->B:0.5, B->B", "--seeds", "1", "--out", str(tmp_path / "c"),
                           *QUICK], capsys)
    assert code == 0 and "R->R, R->B:0.5, B->B" in stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--graph", "fig2z"], "neither a preset"),
        (["--graph", "fig2b", "--seeds", "0"], "--seeds must be at least 1"),
        (["--graph", "fig2b", "--episodes", "-5"], "episodes must be a positive integer"),
        (["--graph", "fig2b", "--lr", "0"], "lr must be positive"),
        (["--graph", "fig2b", "--lr-end", "-1"], "lr-end must be positive"),
        (["--graph", "fig2b", "--gamma", "1.5"], "gamma"),
        (["--graph", "R->B:1.5"], r"\[0, 1\]"),
        (["--graph", "R->Q"], "unknown agent"),
        (["--graph", "fig2b", "fig2d"], "same number of agents"),
        (["--graph", "missing.toml"], "cannot read"),
        (["--resume"], "--resume needs --out"),
        (["--graph", "fig2b", "--seed-base", "-1"], "--seed-base must be >= 0"),
        (["--graph", "fig2b", "fig2b"], "twice"),
        (["--graph", "fig2b", "--step-cost", "nan"], "step.cost must be a finite"),
        (["--graph", "fig2b", "--max-steps", "100000"], r"max.steps must be an integer in 1\.\.10000"),
        (["--graph", "fig2b", "--checkpoint-every", "0"], "--checkpoint-every"),
        (["--graph", "fig2b", "--workers", "0"], "--workers must be at least 1"),
        (["--graph", "fig2b", "--hidden", "100000"], "GiB of memory"),
        (["--graph", "fig2b", "--buffer-size", "10000000000"], "GiB of memory"),
        (["--graph", ""], "empty network"),
        (["--graph", "R->B:nan"], "NaN"),
        ([], "--graph is required"),
    ],
)
def test_bad_input_is_one_line_error(argv, message, tmp_path, capsys):
    code, _, err = cli([*argv, "--out", str(tmp_path / "x"), "--quiet"] if argv != ["--resume"] else argv, capsys)
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1
    assert re.search(message, err, re.IGNORECASE), err


@pytest.mark.parametrize("argv", [["--seeds", "abc"], ["--episodes", "1e3"], ["--bogus"]])
def test_bad_arguments_are_one_line_too(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--graph", "fig2b", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: ") and err.count("\n") == 1 and "--help" in err


def test_existing_folder_resume_and_mismatch(tmp_path, capsys):
    out = tmp_path / "r"
    assert cli(["--graph", "fig2a", "--seeds", "1", "--out", str(out), *QUICK], capsys)[0] == 0
    code, _, err = cli(["--graph", "fig2a", "--seeds", "1", "--out", str(out), *QUICK], capsys)
    assert code == 2 and "--resume" in err
    code, _, err = cli(["--out", str(out), "--resume", "--lr", "0.5", "--quiet"], capsys)
    assert code == 2 and "another config" in err
    code, _, err = cli(["--out", str(out), "--resume", "--graph", "fig2b"], capsys)
    assert code == 2 and "drop --graph" in err
    code, _, err = cli(["--out", str(tmp_path / "empty"), "--resume"], capsys)
    assert code == 2 and "nothing to resume" in err
    (out / "checkpoint.npz").write_bytes(b"garbage")
    code, _, err = cli(["--out", str(out), "--resume", "--quiet"], capsys)
    assert code == 2 and "corrupted" in err


def test_corrupted_or_foreign_policy_files_are_refused(tmp_path):
    from gvdn import GvdnError

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(GvdnError, match="corrupted"):
        load_policy(bad)
    np.savez(tmp_path / "plain.npz", w1=np.zeros(3))
    with pytest.raises(GvdnError, match="not a gvdn"):
        load_policy(tmp_path / "plain.npz")
    with pytest.raises(GvdnError, match="no such file"):
        load_policy(tmp_path / "absent.npz")


def test_policy_with_bad_env_options_is_refused(tmp_path, capsys):
    from gvdn import GvdnError
    from gvdn.checkpoint import save_npz

    out = tmp_path / "run"
    assert cli(["--graph", "fig2a", "--seeds", "1", "--out", str(out), *QUICK], capsys)[0] == 0
    arrays, meta = load_npz(out / "policies" / "run-0.npz", kind="policy")
    for env in ({**meta["env"], "speed": 3}, {**meta["env"], "max_steps": 0}, {**meta["env"], "clock": "yes"}):
        save_npz(tmp_path / "bad.npz", arrays, {**meta, "env": env}, kind="policy")
        with pytest.raises(GvdnError, match="env option"):
            load_policy(tmp_path / "bad.npz")


def _train_grid(*args: str) -> subprocess.Popen:
    """train-grid in a subprocess whose stderr is a terminal (a pty), so that it draws its progress bar;
    read it with ``_read_terminal``."""
    terminal, child = pty.openpty()
    fcntl.ioctl(child, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a 0-column pty hides the bar
    proc = subprocess.Popen([sys.executable, "-m", "gvdn.cli.train_grid", *args], stdout=subprocess.PIPE,
                            stderr=child, text=True)
    os.close(child)
    proc.terminal = terminal  # type: ignore[attr-defined]
    return proc


def _read_terminal(proc: subprocess.Popen, *, timeout: float = 120.0) -> str:
    """What ``proc`` wrote to its terminal until it exited (its stdout is consumed too)."""
    proc.communicate(timeout=timeout)
    seen = b""
    try:
        while chunk := os.read(proc.terminal, 4096):  # type: ignore[attr-defined]
            seen += chunk
    except OSError:  # EIO: the terminal's other end is closed
        pass
    os.close(proc.terminal)  # type: ignore[attr-defined]
    return seen.decode(errors="replace")


def _trained(stderr: str) -> int:
    """The most run-episodes the progress bar has shown so far (0 before any)."""
    return max((int(n) for n in re.findall(r"(\d+)/\d+ \[", stderr)), default=0)


def _wait_until_trained(proc: subprocess.Popen, *, at_least: int, timeout: float = 120.0) -> str:
    """Read ``proc``'s stderr until its progress bar shows ``at_least`` run-episodes; returns what was read."""
    seen, deadline = "", time.time() + timeout
    while _trained(seen) < at_least:
        try:
            chunk = os.read(proc.terminal, 4096).decode(errors="replace")  # type: ignore[attr-defined]
        except OSError:  # the terminal closed: the process ended
            chunk = ""
        if not chunk or time.time() > deadline:
            raise AssertionError(f"training never reached {at_least} run-episodes: {seen[-300:]!r}")
        seen += chunk
    return seen


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_saves_and_resume_reaches_the_uninterrupted_result(tmp_path, workers):
    common = ["--graph", "fig2c", "--seeds", "2", "--episodes", "400", "--test-every", "50",
              "--buffer-size", "5000", "--target-rule", "except", "--quiet"]
    straight = _train_grid(*common, "--out", str(tmp_path / "straight"))  # one process
    interrupted = _train_grid(*[a for a in common if a != "--quiet"], "--out", str(tmp_path / "cut"),
                              "--checkpoint-every", "1000", "--workers", workers)  # its progress bar is watched
    # the folders that hold checkpoints: the run folder itself, or one per worker
    folders = [tmp_path / "cut"] if workers == "1" else [tmp_path / "cut" / f"shard-{k}" for k in range(2)]
    seen = _wait_until_trained(interrupted, at_least=100)  # of 2 x 400: well inside the run
    interrupted.send_signal(signal.SIGINT)
    err = seen + _read_terminal(interrupted)
    assert interrupted.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    _read_terminal(straight, timeout=300)
    assert straight.returncode == 0
    for folder in folders:
        _, meta = load_npz(folder / "checkpoint.npz", kind="checkpoint")
        assert 0 < meta["episode"] < 400, "interrupt came too late to test resuming"
    resumed = subprocess.run([sys.executable, "-m", "gvdn.cli.train_grid", "--out", str(tmp_path / "cut"),
                              "--resume", "--quiet"], capture_output=True, text=True, timeout=300,
                             env={**os.environ})
    assert resumed.returncode == 0, resumed.stderr
    a, _ = load_npz(tmp_path / "straight" / "metrics.npz", kind="metrics")
    b, _ = load_npz(tmp_path / "cut" / "metrics.npz", kind="metrics")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    pa, pb = (load_policy(Path(tmp_path / d / "policies" / "run-1.npz")) for d in ("straight", "cut"))
    for k in pa.params:
        np.testing.assert_array_equal(pa.params[k], pb.params[k])


@pytest.mark.slow
def test_workers_split_the_runs_and_give_the_one_process_result(tmp_path, capsys):
    args = ["--graph", "fig2b", "--seeds", "3", *QUICK]
    assert cli([*args, "--out", str(tmp_path / "one")], capsys)[0] == 0
    code, stdout, _ = cli([*args, "--out", str(tmp_path / "two"), "--workers", "2"], capsys)
    assert code == 0 and "in 2 process(es)" in stdout
    one, two = tmp_path / "one", tmp_path / "two"
    assert json.loads((two / "config.json").read_text())["shards"] == 2
    assert [len(load_npz(two / f"shard-{k}" / "metrics.npz", kind="metrics")[1]["runs"]) for k in (0, 1)] == [2, 1]
    a, meta_a = load_npz(one / "metrics.npz", kind="metrics")
    b, meta_b = load_npz(two / "metrics.npz", kind="metrics")
    assert meta_a == meta_b and a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for k in range(3):
        pa, pb = load_policy(one / "policies" / f"run-{k}.npz"), load_policy(two / "policies" / f"run-{k}.npz")
        assert pa.meta["seed"] == pb.meta["seed"] == k and pa.meta["final"] == pb.meta["final"]
        for name in pa.params:
            np.testing.assert_array_equal(pa.params[name], pb.params[name])
        for kind in ("train", "test"):
            assert (one / f"run-{k}_{kind}.csv").read_text() == (two / f"run-{k}_{kind}.csv").read_text()
    assert (one / "summary.json").read_text() == (two / "summary.json").read_text()


@pytest.mark.slow
def test_sharded_folder_refusals(tmp_path, capsys):
    sharded, single = tmp_path / "sharded", tmp_path / "single"
    assert cli(["--graph", "fig2a", "--seeds", "2", "--out", str(sharded), "--workers", "2", *QUICK], capsys)[0] == 0
    code, _, err = cli(["--graph", "fig2a", "--seeds", "2", "--out", str(sharded), "--workers", "2", *QUICK], capsys)
    assert code == 2 and "--resume" in err
    code, _, err = cli(["--graph", "fig2a", "--seeds", "2", "--out", str(sharded), *QUICK], capsys)  # one process
    assert code == 2 and "--resume" in err
    stored = (sharded / "config.json").read_text()
    code, _, err = cli(["--out", str(sharded), "--resume", "--episodes", "90", "--quiet"], capsys)
    assert code == 2 and "another config" in err and (sharded / "config.json").read_text() == stored
    assert cli(["--out", str(sharded), "--resume", "--quiet"], capsys)[0] == 0  # finished: merged again
    assert cli(["--graph", "fig2a", "--seeds", "1", "--out", str(single), *QUICK], capsys)[0] == 0
    code, _, err = cli(["--out", str(single), "--resume", "--workers", "2", "--quiet"], capsys)
    assert code == 2 and "one process" in err
    # a finished shard whose record no longer matches, and a corrupted shard checkpoint
    record = json.loads((sharded / "shard-1" / "config.json").read_text())
    (sharded / "shard-1" / "config.json").write_text(json.dumps({**record, "runs": []}))
    code, _, err = cli(["--out", str(sharded), "--resume", "--quiet"], capsys)
    assert code == 2 and err.count("\n") == 1 and "another config or seeds" in err
    (sharded / "shard-1" / "summary.json").unlink()
    (sharded / "shard-1" / "checkpoint.npz").write_bytes(b"garbage")
    code, _, err = cli(["--out", str(sharded), "--resume", "--quiet"], capsys)
    assert code == 2 and err.count("\n") == 1 and "corrupted" in err


@pytest.mark.slow
def test_ctrl_c_while_workers_start_is_not_lost(tmp_path):
    out = tmp_path / "early"
    args = ["--graph", "fig2b", "--seeds", "2", "--episodes", "300", "--test-every", "50", "--buffer-size", "2000",
            "--quiet"]
    for _ in range(3):  # the window is between the run folder's record and the workers' first episode
        shutil.rmtree(out, ignore_errors=True)
        proc = _train_grid(*[a for a in args if a != "--quiet"], "--out", str(out), "--workers", "2")
        deadline = time.time() + 120
        while not (out / "config.json").exists() and time.time() < deadline:
            time.sleep(0.001)
        proc.send_signal(signal.SIGINT)
        err = _read_terminal(proc)
        if _trained(err) == 0:  # interrupted before any worker trained an episode: the case under test
            break
    else:
        pytest.fail("three tries could not interrupt train-grid before its workers trained")
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert not (out / "summary.json").exists()
    resumed = subprocess.run([sys.executable, "-m", "gvdn.cli.train_grid", "--out", str(out), "--resume", "--quiet"],
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert len(json.loads((out / "summary.json").read_text())["fig2b"]["seeds"]) == 2


def test_the_closing_lines_name_the_policies_and_the_command_that_drives_the_robots(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["--graph", "fig2a", "--seeds", "1", "--episodes", "20", "--test-every", "10",
                 "--hidden", "8", "--out", str(out), "--quiet"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == f"  rollout-physics --policy {out}/policies/run-0.npz --graph fig2a"
    assert (out / "policies" / "run-0.npz").is_file()
