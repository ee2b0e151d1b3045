"""``--backend ray``: the same results as the local worker processes, on a local Ray this module starts
(``ray.init(num_cpus=2)``), and failures, Ctrl-C and ``--resume`` as with processes.

The tests that need Ray are skipped when it is not installed (``pip install 'gvdn[ray]'``);
the ones about a missing Ray run either way.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_sweep_physics import _trials

from gvdn import load_policy
from gvdn.backend import folder_files, write_files
from gvdn.checkpoint import load_npz
from gvdn.cli import reproduce_paper, train_grid
from gvdn.errors import GvdnError
from sim2real import sweep_cli

QUICK = ["--episodes", "60", "--test-every", "20", "--buffer-size", "2000", "--quiet"]
SWEEP = ["--graph", "fig2i", "--trials", "3", "--execution", "barrier,period:4", "--disturb", "moderate"]


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the in-process tests (the CLIs use an initialised Ray as it is)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    yield ray
    ray.shutdown()


def _errors(err: str) -> list[str]:
    return [line for line in err.replace("\r", "\n").splitlines() if line.startswith("error:")]


def _task_pids(name: str) -> list[int]:
    """Ray worker processes running a task of this function (Ray titles them ``ray::<name>``)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if (proc / "cmdline").read_bytes().startswith(f"ray::{name}".encode()):
                    pids.append(int(proc.name))
            except OSError:
                continue
    return pids


def _same_training(a: Path, b: Path, n_runs: int) -> None:
    ma, meta_a = load_npz(a / "metrics.npz", kind="metrics")
    mb, meta_b = load_npz(b / "metrics.npz", kind="metrics")
    assert meta_a == meta_b and ma.keys() == mb.keys()
    for key in ma:
        np.testing.assert_array_equal(ma[key], mb[key], err_msg=key)
    for k in range(n_runs):
        pa, pb = load_policy(a / "policies" / f"run-{k}.npz"), load_policy(b / "policies" / f"run-{k}.npz")
        assert pa.meta["final"] == pb.meta["final"]
        for name in pa.params:
            np.testing.assert_array_equal(pa.params[name], pb.params[name])
        for kind in ("train", "test"):
            assert (a / f"run-{k}_{kind}.csv").read_text() == (b / f"run-{k}_{kind}.csv").read_text()
    assert (a / "summary.json").read_text() == (b / "summary.json").read_text()


# ---- without Ray, and bad flags: one error line ------------------------------------------------------


@pytest.mark.slow  # a few seconds: the full tier runs it
@pytest.mark.parametrize("module", ["gvdn.cli.train_grid", "gvdn.cli.reproduce_paper", "sim2real.sweep_cli"])
def test_backend_ray_without_ray_installed_is_one_error_line(module, tmp_path):
    code = ("import sys; sys.modules['ray'] = None\n"  # a Python where `import ray` fails
            f"from {module} import main\nsys.exit(main(sys.argv[1:]))")
    argv = ["--graph", "fig2a", "--workers", "2", *QUICK] if module.endswith("train_grid") else \
        ["--seeds", "1", "--quiet"] if module.endswith("reproduce_paper") else ["--graph", "fig2a", "--trials", "1"]
    done = subprocess.run([sys.executable, "-c", code, *argv, "--out", str(tmp_path / "o"), "--backend", "ray"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.splitlines() == ["error: --backend ray needs Ray, which is not installed: "
                                        "pip install 'gvdn[ray]'"]
    assert not (tmp_path / "o").exists()


def test_bad_backend_flags_are_one_error_line(tmp_path, capsys):
    out = str(tmp_path / "o")
    assert train_grid.main(["--graph", "fig2a", "--out", out, "--ray-address", "auto", *QUICK]) == 2
    assert capsys.readouterr().err == "error: --ray-address needs --backend ray\n"
    with pytest.raises(SystemExit):
        train_grid.main(["--graph", "fig2a", "--out", out, "--backend", "slurm", *QUICK])
    assert capsys.readouterr().err.startswith("error: argument --backend: invalid choice")
    if _ray_installed():
        assert train_grid.main(["--graph", "fig2a", "--out", out, "--backend", "ray", *QUICK]) == 2
        assert capsys.readouterr().err == ("error: --backend ray runs the --workers K shard folders as Ray tasks: "
                                           "give --workers 2 or more\n")
    assert not (tmp_path / "o").exists()


def _ray_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def test_files_travel_as_bytes_and_stay_in_their_folder(tmp_path):
    src = tmp_path / "src"
    (src / "policies").mkdir(parents=True)
    (src / "summary.json").write_text("{}")
    (src / "policies" / "run-0.npz").write_bytes(b"\x00\x01")
    files = folder_files(folder=src)
    assert files == {"policies/run-0.npz": b"\x00\x01", "summary.json": b"{}"}
    write_files(folder=tmp_path / "dst", files=files)
    assert folder_files(folder=tmp_path / "dst") == files
    for bad in ("../escape", "/abs"):
        with pytest.raises(GvdnError, match="outside its folder"):
            write_files(folder=tmp_path / "dst", files={bad: b""})
    assert not (tmp_path / "escape").exists()


# ---- the same results as the processes ------------------------------------------------------------


@pytest.mark.slow
def test_train_grid_on_ray_is_the_two_process_result(local_ray, tmp_path, capsys):
    args = ["--graph", "fig2b", "--seeds", "3", "--workers", "2", *QUICK]
    assert train_grid.main([*args, "--out", str(tmp_path / "local")]) == 0
    assert train_grid.main([*args, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    assert "in 2 Ray task(s)" in capsys.readouterr().out
    _same_training(tmp_path / "local", tmp_path / "ray", 3)
    for k in (0, 1):  # each task's own folder came back whole, checkpoint included
        assert sorted(folder_files(folder=tmp_path / "ray" / f"shard-{k}")) == \
            sorted(folder_files(folder=tmp_path / "local" / f"shard-{k}"))


@pytest.mark.slow
def test_reproduce_paper_on_ray_gives_the_process_table(local_ray, tmp_path):
    args = ["--seeds", "1", "--episodes", "20", "--test-every", "10", "--buffer-size", "2000", "--quiet"]
    assert reproduce_paper.main([*args, "--out", str(tmp_path / "local")]) == 0
    assert reproduce_paper.main([*args, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    a, b = (json.loads((tmp_path / d / "table1.json").read_text()) for d in ("local", "ray"))
    assert a.pop("seconds") > 0 and b.pop("seconds") > 0
    assert a == b
    assert (tmp_path / "local" / "orders.csv").read_text() == (tmp_path / "ray" / "orders.csv").read_text()


@pytest.mark.slow
def test_sweep_on_ray_is_the_local_table_and_recordings_come_back(local_ray, tmp_path, capsys):
    assert sweep_cli.main([*SWEEP, "--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    assert sweep_cli.main([*SWEEP, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    assert "as Ray tasks on 2 CPU(s)" in capsys.readouterr().out
    local, ray = (json.loads((tmp_path / d / "sweep.json").read_text()) for d in ("local", "ray"))
    assert local["cells"] == ray["cells"] and local["recordings"] == ray["recordings"]
    assert all(r["same_as_sweep"] for r in ray["recordings"])
    assert _trials(tmp_path / "local") == _trials(tmp_path / "ray")
    for made in ray["recordings"]:
        assert (tmp_path / "ray" / made["file"]).stat().st_size > 1000
    assert ray["config"]["backend"] == "ray"


# ---- a killed task, Ctrl-C and --resume ------------------------------------------------------------


def _wait_for_tasks(name: str, n: int, timeout: float = 90) -> list[int]:
    deadline = time.monotonic() + timeout
    while len(pids := _task_pids(name)) < n and time.monotonic() < deadline:
        time.sleep(0.05)
    return pids


def _meanwhile(action) -> threading.Thread:
    """Run ``action`` beside the command this test runs in its main thread (as a user's Ctrl-C or a
    node's failure comes while a command runs)."""
    thread = threading.Thread(target=action, daemon=True)
    thread.start()
    return thread


@pytest.mark.slow
def test_a_killed_sweep_task_keeps_the_finished_trials_and_resume_finishes(local_ray, tmp_path, capsys):
    out = tmp_path / "s"
    argv = ["--graph", "fig2a", "--trials", "24", "--execution", "adg", "--disturb", "nominal", "--out", str(out),
            "--no-record", "--backend", "ray"]
    log = out / "trials.jsonl"

    def kill_a_running_task() -> None:
        deadline = time.monotonic() + 90
        while not (log.exists() and log.stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(_wait_for_tasks("_ray_trials", 1)[0], signal.SIGKILL)

    killer = _meanwhile(kill_a_running_task)
    assert sweep_cli.main(argv) == 2
    killer.join()
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and "Ray sweep task failed" in errors[0] and "--resume" in errors[0]
    kept = len(log.read_text().splitlines())
    assert 1 <= kept < 24
    assert sweep_cli.main([*argv, "--resume"]) == 0
    assert f"{kept} done, {24 - kept} to run" in capsys.readouterr().out
    assert len(log.read_text().splitlines()) == 24


@pytest.mark.slow
def test_ctrl_c_and_a_killed_task_on_ray_lose_nothing_and_resume_reaches_the_straight_result(local_ray, tmp_path,
                                                                                              capsys):
    common = ["--graph", "fig2c", "--seeds", "2", "--episodes", "200", "--test-every", "50", "--buffer-size", "2000",
              "--quiet"]
    assert train_grid.main([*common, "--out", str(tmp_path / "straight")]) == 0  # one process
    cut = tmp_path / "cut"

    def ctrl_c() -> None:  # every task stops after its episode and sends its checkpoint back
        if len(_wait_for_tasks("_ray_share", 2)) == 2:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGINT)

    stopper = _meanwhile(ctrl_c)
    assert train_grid.main([*common, "--out", str(cut), "--workers", "2", "--backend", "ray"]) == 130
    stopper.join()
    err = capsys.readouterr().err
    assert "--resume" in err and "Traceback" not in err and not _errors(err), err
    episodes = [load_npz(cut / f"shard-{k}" / "checkpoint.npz", kind="checkpoint")[1]["episode"] for k in (0, 1)]
    assert all(0 < e < 200 for e in episodes), episodes

    def kill_one() -> None:  # resumed on Ray, one task killed: the other one's folder comes back
        pids = _wait_for_tasks("_ray_share", 2)
        time.sleep(0.3)
        os.kill(pids[0], signal.SIGKILL)

    killer = _meanwhile(kill_one)
    assert train_grid.main(["--out", str(cut), "--resume", "--quiet", "--backend", "ray"]) == 2
    killer.join()
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and "Ray training task failed" in errors[0] and "--resume" in errors[0]
    # and --resume (here with local processes) finishes with the uninterrupted result
    assert train_grid.main(["--out", str(cut), "--resume", "--quiet"]) == 0
    _same_training(tmp_path / "straight", cut, 2)
