"""``--ray-address``: the commands join a Ray cluster started with ``ray start --head``, by its address and
by ``auto``, and give the local processes' results.

A one-node cluster is as far as a test machine goes, but it is the path a real cluster takes: the
command is a Ray client of a head it did not start, and the results travel back through Ray. This
module runs on its own (``ray stop`` ends every Ray process of the user, so no other Ray may be up).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_ray_backend import QUICK, SWEEP, _same_training
from test_sweep_physics import _trials

pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # about 25 s: a head node, two trainings and two sweeps
BIN = Path(sys.executable).parent
HEAD_CPUS = (os.cpu_count() or 1) + 1
"""More CPUs than this machine has, so a command that reports them used the head, not a Ray of its own."""
RAY_TMP = Path(os.environ.get("RAY_TMPDIR", "/tmp")) / "ray"
"""Ray's folder of sessions (one per Ray started on this machine)."""


def _sessions() -> set[str]:
    return {d.name for d in RAY_TMP.glob("session_2*")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(command: str, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    done = subprocess.run([str(BIN / command), *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"})
    assert done.returncode == 0, f"{command} {' '.join(args)}: {done.stderr[-2000:]}"
    return done


@pytest.fixture(scope="module")
def head() -> Iterator[str]:
    """A Ray head node on this machine, as ``ray start --head`` starts one: its address."""
    port = _free_port()
    _run("ray", "start", "--head", "--port", str(port), "--num-cpus", str(HEAD_CPUS), "--include-dashboard",
         "false", "--node-ip-address", "127.0.0.1")
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([str(BIN / "ray"), "stop", "--force"], capture_output=True, timeout=60)


def test_train_grid_joins_a_head_by_address_with_the_local_result(head, tmp_path):
    common = ["--graph", "fig2b", "fig2c", "--seeds", "2", "--workers", "2", *QUICK]
    _run("train-grid", *common, "--out", str(tmp_path / "local"))
    before = _sessions()
    assert before  # the head's
    _run("train-grid", *common, "--backend", "ray", "--ray-address", head, "--out", str(tmp_path / "cluster"))
    assert _sessions() == before  # it joined the head: no Ray of its own was started
    _same_training(tmp_path / "local", tmp_path / "cluster", n_runs=4)
    config = json.loads((tmp_path / "cluster" / "config.json").read_text())
    assert "--ray-address" in config["provenance"]["command"]


def test_sweep_physics_finds_the_head_with_auto(head, tmp_path):
    _run("sweep-physics", *SWEEP, "--workers", "2", "--out", str(tmp_path / "local"))
    done = _run("sweep-physics", *SWEEP, "--backend", "ray", "--ray-address", "auto",
                "--out", str(tmp_path / "cluster"))
    assert f"as Ray tasks on {HEAD_CPUS} CPU(s)" in done.stdout  # one task per CPU of the cluster it joined
    assert _trials(tmp_path / "cluster") == _trials(tmp_path / "local")
    local, cluster = (json.loads((tmp_path / d / "sweep.json").read_text()) for d in ("local", "cluster"))
    assert local["cells"] == cluster["cells"] and local["recordings"] == cluster["recordings"]
    assert cluster["config"]["backend"] == "ray"


def test_without_an_address_a_command_starts_its_own_ray_beside_the_head(head, tmp_path):
    """No ``--ray-address``: a local Ray for the one command, even where a cluster runs on this machine."""
    done = _run("sweep-physics", *SWEEP, "--backend", "ray", "--out", str(tmp_path / "own"))
    assert f"as Ray tasks on {os.cpu_count()} CPU(s)" in done.stdout
