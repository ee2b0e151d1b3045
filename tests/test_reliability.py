"""Holes found by an adversarial pass: hand-edited or hostile files and numbers are one-line errors."""

import contextlib
import json
import os
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gvdn.checkpoint import folder_lock
from gvdn.cli.train_grid import main as train_grid
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError

TINY = ["--episodes", "20", "--test-every", "10", "--buffer-size", "500", "--hidden", "8", "--seeds", "1",
        "--quiet"]


def cli(main, argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.fixture
def finished_run(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = cli(train_grid, ["--graph", "fig2b", "--out", str(out), *TINY], capsys)
    assert code == 0, err
    return out


# ---- 1. integral floats in config.json ----------------------------------------------------


def test_resume_accepts_integral_floats_and_refuses_fractions(finished_run, capsys):
    path = finished_run / "config.json"
    record = json.loads(path.read_text())
    record["config"]["episodes"], record["config"]["hidden"] = 20.0, 8.0
    record["runs"][0]["seed"] = 0.0
    path.write_text(json.dumps(record))
    code, _, err = cli(train_grid, ["--out", str(finished_run), "--resume", "--quiet"], capsys)
    assert code == 0, err
    for key, value in (("episodes", 20.5), ("hidden", True), ("lr", "0.001")):
        record = json.loads(path.read_text())
        good = record["config"][key]
        record["config"][key] = value
        path.write_text(json.dumps(record))
        code, _, err = cli(train_grid, ["--out", str(finished_run), "--resume", "--quiet"], capsys)
        assert code == 2 and key.replace("_", "-") in one_error_line(err)
        record["config"][key] = good
        path.write_text(json.dumps(record))


def test_config_fields_are_typed():
    assert TrainConfig(episodes=800.0).episodes == 800 and isinstance(TrainConfig(episodes=800.0).episodes, int)
    assert TrainConfig(episodes=800.0) == TrainConfig(episodes=800)
    for bad in ({"episodes": 800.5}, {"episodes": float("nan")}, {"batch_size": True}, {"lr": "1e-3"},
                {"double_q": 1}, {"lr_end": False}):
        with pytest.raises(GvdnError):
            TrainConfig(**bad)
    assert TrainConfig(lr_end=None).lr_end is None and TrainConfig(lr=1).lr == 1.0


# ---- 5. divergence to NaN -----------------------------------------------------------------


def test_diverging_training_stops_naming_the_episode_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    from gvdn.experiment import load_checkpoint, runs_from_json
    from gvdn.trainer import BatchTrainer

    out = tmp_path / "nan"
    code, _, err = cli(train_grid, ["--graph", "fig2b", "--out", str(out), *TINY, "--lr", "1e30", "--lr-end",
                                    "none", "--warmup-episodes", "3", "--checkpoint-every", "1e-9"], capsys)
    assert code == 2
    line = one_error_line(err)
    assert "diverged at episode 4" in line and "last good checkpoint (episode 3)" in line
    assert not (out / "summary.json").exists() and not (out / "policies").exists()
    record = json.loads((out / "config.json").read_text())
    trainer = BatchTrainer(TrainConfig.from_dict(record["config"]), runs_from_json(record["runs"]))
    load_checkpoint(out / "checkpoint.npz", trainer)  # the good state, which validates
    assert trainer.episode == 3


@pytest.mark.parametrize(("flag", "value"), [("--step-cost", "-1e308"), ("--step-cost", "1e37"),
                                             ("--lr", "1e39"), ("--lr-end", "1e39"), ("--grad-clip", "1e39")])
def test_options_that_overflow_float32_are_refused_up_front(tmp_path, capsys, flag, value):
    out = tmp_path / "o"
    code, _, err = cli(train_grid, ["--graph", "fig2b", "--out", str(out), *TINY, f"{flag}={value}"], capsys)
    assert code == 2 and flag[2:] in one_error_line(err) and "float32" in err
    assert not out.exists()


# ---- 6. hostile files ------------------------------------------------------------------------


def _parse_in_subprocess(spec: str, tmp_path) -> subprocess.CompletedProcess:
    """``train-grid --graph spec`` in a child with a memory cap and a timeout, so a regression
    (reading /dev/zero, blocking on a FIFO) fails the test instead of hanging or exhausting the machine."""
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_DATA, (2 * 2**30, 2 * 2**30)); "
            "from gvdn.cli.train_grid import main; "
            f"sys.exit(main(['--graph', sys.argv[1], '--out', sys.argv[2], *{TINY!r}]))")
    return subprocess.run([sys.executable, "-c", code, spec, str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow  # a few seconds: the full tier runs it
@pytest.mark.parametrize("kind", ["device", "fifo"])
def test_graph_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    if kind == "device":
        spec = "/dev/zero"
    else:
        spec = str(tmp_path / "pipe.toml")
        os.mkfifo(spec)
    result = _parse_in_subprocess(spec, tmp_path)
    assert result.returncode == 2 and "not a regular file" in one_error_line(result.stderr)


@pytest.mark.parametrize(("name", "text"), [
    ("deep.json", '{"weights": ' + "[" * 200_000 + "]" * 200_000 + "}"),
    ("deep.toml", "weights = " + "[" * 100_000 + "]" * 100_000 + "\n"),
    ("big.toml", 'edges = "R->B"\n' + "# padding\n" * 200_000),
])
def test_deep_or_huge_network_files_are_one_line(tmp_path, capsys, name, text):
    path = tmp_path / name
    path.write_text(text)
    code, _, err = cli(train_grid, ["--graph", str(path), "--out", str(tmp_path / "out"), *TINY], capsys)
    assert code == 2 and ("nested too deeply" in err or "larger than 1024 KiB" in err)
    one_error_line(err)


def test_deeply_nested_config_json_is_one_line(finished_run, capsys):
    (finished_run / "config.json").write_text("[" * 200_000 + "]" * 200_000)
    code, _, err = cli(train_grid, ["--out", str(finished_run), "--resume", "--quiet"], capsys)
    assert code == 2 and "nested too deeply" in one_error_line(err)


# ---- 7. non-finite observations ------------------------------------------------------------


def test_policy_refuses_non_finite_or_non_numeric_observations():
    from gvdn import Switch, load_policy

    policy = load_policy("fig2b")
    env = Switch(n_agents=2, **policy.env_kwargs)
    obs, _ = env.reset()
    assert policy.act(obs).shape == (2,)
    for value in (np.nan, np.inf, -np.inf):
        bad = obs.copy()
        bad[1, 0] = value
        with pytest.raises(GvdnError, match="observations must be finite"):
            policy.act(bad)
        with pytest.raises(GvdnError, match="observations must be finite"):
            policy.act(np.stack([obs, bad]))
    with pytest.raises(GvdnError, match="array of numbers"):
        policy.act([["a", "b"], ["c", "d"]])


@pytest.mark.slow
@pytest.mark.parametrize("tool", ["train-grid", "reproduce-paper"])
def test_a_second_process_on_the_same_folder_is_refused(tmp_path, tool):
    exe = str(Path(sys.executable).with_name(tool))
    out = tmp_path / "out"
    args = ["--out", str(out), "--episodes", "100000", "--quiet"] + (["--graph", "fig2a", "--seeds", "1"]
                                                                       if tool == "train-grid" else ["--seeds", "1"])
    first = subprocess.Popen([exe, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not ((out / ".lock").exists() and (out / ".lock").read_text().strip() == str(first.pid)):
            assert time.monotonic() < deadline and first.poll() is None, "the first process never took the lock"
            time.sleep(0.05)
        second = subprocess.run([exe, *args], capture_output=True, text=True, check=False)
        assert second.returncode == 2 and second.stderr.count("\n") == 1
        assert second.stderr.startswith(f"error: {out} is in use by another process (pid {first.pid})")
    finally:
        first.kill()
        first.wait()
    with folder_lock(out):  # the lock died with the killed process
        pass


def test_a_huge_seed_count_is_refused_before_the_run_list_is_built(capsys):
    # building 10^8 runs first took minutes and gigabytes; the memory check now comes before it
    code, _, err = cli(train_grid, ["--graph", "fig2a", "--seeds", "100000000", "--out", "/nonexistent/x"], capsys)
    assert code == 2 and "100000000 run(s) of this config need about" in one_error_line(err)


def test_a_killed_writers_temporary_files_are_removed_with_the_next_lock(tmp_path):
    stale = tmp_path / ".checkpoint.npz.abc123.tmp"
    stale.write_bytes(b"\0" * 1024)
    kept = tmp_path / "checkpoint.npz"
    kept.write_bytes(b"x")
    with folder_lock(tmp_path):
        assert not stale.exists() and kept.exists()


def test_two_identical_runs_have_bit_identical_arrays(tmp_path, capsys):
    for name in ("a", "b"):
        assert train_grid(["--graph", "fig2a", *TINY, "--out", str(tmp_path / name)]) == 0
    script = Path(__file__).resolve().parents[1] / "scripts" / "compare_runs.py"
    same = subprocess.run([sys.executable, str(script), str(tmp_path / "a"), str(tmp_path / "b")],
                          capture_output=True, text=True, check=False)
    assert same.returncode == 0 and "bit-identical" in same.stdout and "DIFFERS" not in same.stdout
    assert train_grid(["--graph", "fig2a", *TINY, "--seed-base", "1", "--out", str(tmp_path / "c")]) == 0
    other = subprocess.run([sys.executable, str(script), str(tmp_path / "a"), str(tmp_path / "c")],
                           capture_output=True, text=True, check=False)
    assert other.returncode == 1 and "DIFFERS" in other.stdout


HELP_PARSERS = ["gvdn.cli.train_grid:build_parser", "gvdn.cli.reproduce_paper:build_parser",
                "gvdn.cli.design_network:build_parser", "sim2real.cli:build_parser", "sim2real.sweep_cli:build_parser",
                "sim2real.fit_layout:build_parser", "sim2real.schedule_cli:build_parser",
                "sim2real.compare:build_parser"]


@pytest.mark.parametrize("where", HELP_PARSERS)
def test_help_shows_each_default_once_and_no_markup(where: str) -> None:
    import importlib
    import re

    module, name = where.split(":")
    text = getattr(importlib.import_module(module), name)().format_help()
    assert "``" not in text and "(default: None)" not in text and "(README)" not in text
    for entry in re.split(r"\n  (?=-)", text):  # one flag's help at a time
        flat = " ".join(entry.split())
        assert len(re.findall(r"[\[(]default\b", flat)) <= 1, flat


def test_a_summary_of_few_seeds_gives_their_range_not_a_meaningless_interval() -> None:
    from gvdn.experiment import MIN_SEEDS_FOR_CI, format_summary, mean_ci

    def summary(rewards: list[list[float]]) -> dict:
        mean, ci = mean_ci(np.array(rewards))
        return {"fig2b": {"network": "R->R, R->B, B->B", "agents": ["red", "blue"], "mean": mean.tolist(),
                          "ci95": ci.tolist(), "collective_mean": float(np.sum(rewards, axis=1).mean()),
                          "seeds": [{"seed": k, "rewards": r, "order": ["blue", "red"]}
                                    for k, r in enumerate(rewards)]}}

    two = format_summary(summary([[-5.0, 4.4], [0.6, 4.4]]))
    assert "±" not in two and "| red | -2.20 (seeds range -5.00 to 0.60; a CI needs 5 or more seeds) |" in two
    many = [[3.9 + 0.1 * (k % 2), 4.4] for k in range(MIN_SEEDS_FOR_CI)]
    table = format_summary(summary(many))
    half = float(table.split("| red | ")[1].split(" ± ")[1].split(" |")[0])
    assert 0 < half < 0.1  # a real interval, narrower than the seeds' spread


# ---- 8. links, special files and FIFOs; nested and huge files ------------------------------


@contextlib.contextmanager
def fifo(path: Path) -> Iterator[Path]:
    """A FIFO at ``path`` that cannot hang a test: while it exists, a thread opens its write end whenever a
    reader is blocked on it (and closes it at once), so a regression that opens it to read gets an empty
    file and fails its assertion instead of waiting for ever. Fixed code never opens it."""
    os.mkfifo(path)
    stop = threading.Event()

    def unblock() -> None:
        while not stop.is_set():
            try:
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)  # succeeds only while someone reads it
            except OSError:
                stop.wait(0.05)
                continue
            os.close(fd)

    thread = threading.Thread(target=unblock, daemon=True)
    thread.start()
    try:
        yield path
    finally:
        stop.set()
        thread.join(timeout=5)


def _as_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


def _special(path: Path) -> Path:
    """A character device (a copy of /dev/null's node) where root may make one, else a FIFO."""
    if _as_root():
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    else:
        os.mkfifo(path)
    return path


def test_a_link_planted_as_the_lock_is_refused_and_its_target_untouched(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    code, _, err = cli(train_grid, ["--graph", "fig2b", "--out", str(out), *TINY], capsys)
    assert code == 2 and ".lock" in one_error_line(err) and "symbolic link" in err
    assert victim.read_text() == "precious" and not (out / "config.json").exists()


@pytest.mark.parametrize("where", ["policies", "summary.json", "config.json"])
def test_a_link_inside_an_output_folder_is_refused_and_nothing_is_written_through_it(tmp_path, capsys, where):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "run"
    out.mkdir()
    (out / where).symlink_to(elsewhere if where == "policies" else elsewhere / where,
                             target_is_directory=where == "policies")
    code, _, err = cli(train_grid, ["--graph", "fig2b", "--out", str(out), *TINY], capsys)
    assert code == 2 and "symbolic link" in one_error_line(err) and where in err
    assert list(elsewhere.iterdir()) == [] and (out / where).is_symlink()


@pytest.mark.parametrize("target", ["link", "special"])
def test_an_atomic_write_never_replaces_or_follows_what_is_not_a_regular_file(tmp_path, target):
    from gvdn.checkpoint import atomic_write_json

    kept = tmp_path / "kept.json"
    kept.write_text("{}")
    path = tmp_path / "out.json"
    if target == "link":
        path.symlink_to(kept)
    else:
        _special(path)
    mode = os.lstat(path).st_mode
    with pytest.raises(GvdnError, match="cannot write"):
        atomic_write_json(path, {"x": 1})
    assert os.lstat(path).st_mode == mode and kept.read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.json", "out.json"]  # no temporary file left


def test_a_report_that_is_a_device_or_fifo_is_refused_not_replaced(tmp_path, capsys):
    from sim2real.cli import main as rollout

    report = _special(tmp_path / "report.json")
    mode = os.lstat(report).st_mode
    # --force: past the check for another run's report, down to the writer itself
    code, _, err = cli(rollout, ["--graph", "fig2a", "--no-record", "--report", str(report), "--force"], capsys)
    assert code == 2 and "not a regular file" in one_error_line(err) and str(report) in err
    assert os.lstat(report).st_mode == mode


def _commands(tmp_path: Path, layout: str, disturb: str) -> dict[str, tuple]:
    from sim2real.cli import main as rollout
    from sim2real.schedule_cli import main as export

    return {"rollout-physics --layout": (rollout, ["--graph", "fig2a", "--no-record", "--layout", layout]),
            "export-schedule --layout": (export, ["--graph", "fig2a", "--layout", layout,
                                                  "--out", str(tmp_path / "plan")]),
            "rollout-physics --disturb": (rollout, ["--graph", "fig2a", "--no-record", "--disturb", disturb])}


@pytest.mark.parametrize("command", ["rollout-physics --layout", "export-schedule --layout",
                                     "rollout-physics --disturb"])
def test_a_fifo_as_a_layout_or_disturbance_file_is_refused_without_waiting(tmp_path, capsys, command):
    with fifo(tmp_path / "pipe.toml") as pipe:
        main, argv = _commands(tmp_path, str(pipe), str(pipe))[command]
        code, _, err = cli(main, argv, capsys)
    assert code == 2 and "FIFO" in one_error_line(err) and "not a regular file" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.toml"]


def _run_bounded(module: str, argv: list[str]) -> subprocess.CompletedProcess:
    """``module``'s main(argv) in a child with a memory cap and a timeout, so a regression (reading /dev/zero
    to the end) fails the test instead of exhausting the machine."""
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_DATA, (2 * 2**30, 2 * 2**30)); "
            f"from {module} import main; sys.exit(main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)


def test_dev_zero_as_a_layout_is_refused_without_reading_it(tmp_path):
    result = _run_bounded("sim2real.schedule_cli", ["--graph", "fig2a", "--layout", "/dev/zero",
                                                    "--out", str(tmp_path / "plan")])
    assert result.returncode == 2 and "character device" in one_error_line(result.stderr)


@pytest.mark.parametrize("where", ["layout", "disturbance"])
def test_deeply_nested_toml_is_one_line(tmp_path, capsys, where):
    from sim2real.cli import main as rollout

    path = tmp_path / "deep.toml"
    key = "origin" if where == "layout" else "slowdown"
    path.write_text(f"{key} = " + "[" * 100_000 + "]" * 100_000 + "\n")
    flag = "--layout" if where == "layout" else "--disturb"
    code, _, err = cli(rollout, ["--graph", "fig2a", "--no-record", flag, str(path)], capsys)
    assert code == 2 and "nested too deeply" in one_error_line(err) and where in err


def test_the_readers_refuse_links_in_output_folders_and_never_open_fifos(tmp_path):
    from gvdn.checkpoint import load_npz, read_bytes_file, read_json_file, sha256_file

    real = tmp_path / "real.json"
    real.write_text('{"a": 1}')
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert read_json_file(link) == {"a": 1}  # an input named by the user may be a link
    with pytest.raises(GvdnError, match="symbolic link"):
        read_json_file(link, follow_links=False)  # a file in an output folder may not
    with fifo(tmp_path / "pipe") as pipe:
        for reader in (lambda: read_bytes_file(pipe), lambda: sha256_file(pipe),
                       lambda: load_npz(pipe, kind="policy")):
            with pytest.raises(GvdnError, match="FIFO"):
                reader()
    big = tmp_path / "big"
    with big.open("wb") as f:
        f.truncate(2**30)  # sparse: a GiB that is never read
    with pytest.raises(GvdnError, match="larger than"):
        read_bytes_file(big, max_bytes=2**20)


HUGE = "9" * 5000  # more digits than Python turns into an int


@pytest.mark.slow  # four subprocesses
@pytest.mark.parametrize(("name", "text", "flag"), [
    ("d.toml", f'base = "moderate"\nslowdown = {HUGE}\n', "--disturb"),
    ("l.toml", f"cell_size = {HUGE}\n", "--layout"),
    ("n.json", f'{{"weights": [[{HUGE}]]}}', "--graph"),
    ("n2.json", '{"weights": [[1, 0], [0, 1]], "weights": [[0, 0], [0, 0]]}', "--graph"),
])
def test_huge_integers_and_repeated_keys_are_one_line(tmp_path, name, text, flag):
    """An integer literal past Python's digit limit, or a key given twice (JSON keeps the last silently)."""
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    done = subprocess.run([sys.executable, "-c", "import sys; from sim2real.cli import main; "
                           f"sys.exit(main([{flag!r}, {str(path)!r}, '--no-record', '--quiet', '--report', "
                           f"{str(tmp_path / 'r.json')!r}]))"], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("error: ") and done.stderr.count("\n") == 1, done.stderr
    assert not (tmp_path / "r.json").exists()


def test_huge_integers_and_repeated_keys_are_one_gvdn_error():
    from gvdn.checkpoint import parse_json, parse_toml

    with pytest.raises(GvdnError, match="appears twice"):
        parse_json('{"robots": {"red": 1, "red": 2}}', what="schedule")
    for parse, text in ((parse_json, f'{{"grid_steps": {HUGE}}}'), (parse_toml, f"slowdown = {HUGE}")):
        with pytest.raises(GvdnError) as caught:
            parse(text, what="input")
        assert "\n" not in str(caught.value) and len(str(caught.value)) < 400
