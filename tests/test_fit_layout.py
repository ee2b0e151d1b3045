"""fit-layout: grid -> map frames fitted to synthetic SLAM-map measurements, the layout it writes, and its refusals."""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from gvdn import load_policy
from gvdn.switch import AGENT_NAMES, COLS, ROWS, is_open
from gvdn_lab.layout import SHARED, GridLayout, MapFrame
from sim2real.fit_layout import Measurement, fit_frame, fit_layout, main, read_measurements
from sim2real.layout import load_layout
from sim2real.rollout import run_rollout

CELLS = [(r, c) for r in range(ROWS) for c in range(COLS) if is_open(r, c)]
GRID = GridLayout()
NOMINAL = np.array([GRID.nominal(*cell) for cell in CELLS])  # (15, 2)
LAB_FRAME = MapFrame(rotation_deg=10.0, translation=(1.0, 0.5))
ROBOT_FRAMES = {"red": MapFrame(10.0, (1.0, 0.5)), "blue": MapFrame(-3.0, (0.2, 0.0)),
                "green": MapFrame(92.0, (-4.0, 7.5)), "yellow": MapFrame(-175.0, (12.0, -3.0))}
SEEDS = range(10)


def _measure(frames: dict[str, MapFrame], seed: int, noise: float = 0.02) -> list[Measurement]:
    """Every open cell of each robot in ``frames``, in its map frame, with Gaussian noise (m, per axis)."""
    rng = np.random.default_rng(seed)
    out = []
    for robot, frame in frames.items():
        mapped = frame.apply(NOMINAL) + rng.normal(0.0, noise, NOMINAL.shape)
        out += [Measurement(robot, r, c, float(x), float(y)) for (r, c), (x, y) in zip(CELLS, mapped, strict=True)]
    return out


def _write_csv(path: Path, measurements: list[Measurement]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["robot", "row", "col", "x", "y"])
        writer.writerows([m.robot, m.row, m.col, repr(m.x), repr(m.y)] for m in measurements)
    return path


def _main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals exit from the parser, with one line too
        return int(exc.code or 0)


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _cell_error(fitted: MapFrame, true: MapFrame) -> float:
    """The largest distance (m) between where the two frames put an open cell's centre."""
    return float(np.hypot(*(fitted.apply(NOMINAL) - true.apply(NOMINAL)).T).max())


# The lab's table: one frame (10 deg, (1.0, 0.5) m), 2 cm noise per axis on each robot's 15 cells, fitted
# as one shared frame from all 60: 5000 seeds gave at most 0.26 deg and 1.8 cm, so 0.5 deg and 2.5 cm at
# every cell hold for any seed. A per-robot frame rests on its 15 cells alone; its spread is what least
# squares predicts for them (tested below: 0.15 deg, 1.2 cm mean at the worst cell), so 2.5 cm at every cell
# fails in about 1 fit in 80 for any fitter; its bounds are about 4 standard deviations instead.
SHARED_BOUNDS = (0.5, 0.025)
PER_ROBOT_BOUNDS = (0.75, 0.04)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("similarity", [False, True])
def test_shared_frame_is_recovered_from_four_robots_measurements(seed: int, similarity: bool) -> None:
    true = MapFrame(10.0, (1.0, 0.5), scale=1.02 if similarity else 1.0)
    fit = fit_layout(_measure(dict.fromkeys(AGENT_NAMES, true), seed), similarity=similarity)
    assert list(fit.frames) == [SHARED]
    frame = fit.frames[SHARED]
    assert _angle_error(frame.rotation_deg, true.rotation_deg) < SHARED_BOUNDS[0]
    assert _cell_error(frame, true) < SHARED_BOUNDS[1]
    assert frame.scale == pytest.approx(true.scale, abs=0.006) if similarity else frame.scale == 1.0
    assert fit.rms == pytest.approx(0.02 * math.sqrt(2), rel=0.3)  # the noise, not a misfit


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("similarity", [False, True])
def test_per_robot_frames_are_recovered(seed: int, similarity: bool) -> None:
    truth = {robot: MapFrame(f.rotation_deg, f.translation, scale=1.02 if similarity else 1.0)
             for robot, f in ROBOT_FRAMES.items()}
    fit = fit_layout(_measure(truth, seed), per_robot=True, similarity=similarity)
    assert set(fit.frames) == set(AGENT_NAMES)
    for robot, true in truth.items():
        assert _angle_error(fit.frames[robot].rotation_deg, true.rotation_deg) < PER_ROBOT_BOUNDS[0]
        assert _cell_error(fit.frames[robot], true) < PER_ROBOT_BOUNDS[1]


def test_a_15_cell_fits_spread_is_the_least_squares_prediction() -> None:
    """Over 2000 noisy tables of one robot's 15 cells, the rotation's spread is sigma / sqrt(sum |r|^2) and
    each cell's mean squared error sigma^2 (2 / N + |r_k|^2 / sum |r|^2), r from the cells' centroid: the
    fit is as good as its data allow, and its tail above 2.5 cm is that of the noise."""
    sigma, true = 0.02, MapFrame(10.0, (1.0, 0.5))
    r = NOMINAL - NOMINAL.mean(axis=0)
    spread = (r ** 2).sum()
    rng = np.random.default_rng(11)
    rotation, cell_sq = [], []
    for _ in range(2000):
        frame = fit_frame(NOMINAL, true.apply(NOMINAL) + rng.normal(0.0, sigma, NOMINAL.shape))
        rotation.append(frame.rotation_deg - true.rotation_deg)
        cell_sq.append(((frame.apply(NOMINAL) - true.apply(NOMINAL)) ** 2).sum(axis=1))
    predicted_rotation = math.degrees(sigma / math.sqrt(spread))
    assert predicted_rotation == pytest.approx(0.152, abs=0.001)
    assert float(np.std(rotation)) == pytest.approx(predicted_rotation, rel=0.1)
    predicted_cells = sigma ** 2 * (2 / len(NOMINAL) + (r ** 2).sum(axis=1) / spread)
    assert np.mean(cell_sq, axis=0) == pytest.approx(predicted_cells, rel=0.12)
    worst = np.sqrt(np.max(cell_sq, axis=1))
    assert 0.002 < float(np.mean(worst > 0.025)) < 0.03  # the few seeds no fitter could bring under 2.5 cm


@pytest.mark.parametrize("similarity", [False, True])
def test_closed_form_fit_is_the_least_squares_optimum(similarity: bool) -> None:
    rng = np.random.default_rng(3)
    world = NOMINAL[rng.permutation(len(NOMINAL))[:7]]
    mapped = MapFrame(37.0, (-2.0, 3.0), 0.97).apply(world) + rng.normal(0.0, 0.05, world.shape)

    def residual(p: np.ndarray) -> np.ndarray:  # written out, not through MapFrame
        (c, s), scale = (math.cos(p[0]), math.sin(p[0])), p[3] if similarity else 1.0
        x, y = world.T
        return np.concatenate([scale * (c * x - s * y) + p[1] - mapped[:, 0],
                               scale * (s * x + c * y) + p[2] - mapped[:, 1]])

    ref = least_squares(residual, x0=[0.0, 0.0, 0.0, 1.0], xtol=1e-14, ftol=1e-14, gtol=1e-14).x
    frame = fit_frame(world, mapped, similarity=similarity)
    assert frame.rotation_deg == pytest.approx(math.degrees(ref[0]), abs=1e-6)
    assert frame.translation == pytest.approx(ref[1:3], abs=1e-7)
    assert frame.scale == pytest.approx(ref[3] if similarity else 1.0, abs=1e-8)


def test_a_reflected_map_is_fitted_as_a_rotation_with_large_residuals() -> None:
    mirrored = NOMINAL * [1.0, -1.0]  # y flipped: no rigid transform fits
    frame = fit_frame(NOMINAL, mirrored)
    assert np.hypot(*(frame.apply(NOMINAL) - mirrored).T).max() > 0.5


def test_written_layout_loads_round_trips_and_maps_cells_home(tmp_path: Path) -> None:
    csv_path = _write_csv(tmp_path / "cells.csv", _measure(ROBOT_FRAMES, seed=1, noise=0.005))
    out = tmp_path / "lab.toml"
    assert main(["--measured", str(csv_path), "--per-robot", "--out", str(out)]) == 0
    layout = load_layout(out)
    fit = fit_layout(read_measurements(csv_path), per_robot=True)
    assert layout == fit.layout()
    for robot, frame in fit.frames.items():
        assert layout.frame(robot) == frame  # bit-exact through TOML
        for (r, c), centre in zip(CELLS, NOMINAL, strict=True):
            assert np.hypot(*(layout.cell_to_world(r, c, robot=robot) - centre)) < 0.025
            assert layout.locate(*centre, robot=robot) == (r, c)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("# written by: fit-layout --measured ") and "RMS residual" in text.splitlines()[1]


def test_noisy_measurements_land_where_the_true_frame_puts_them() -> None:
    measurements = _measure(ROBOT_FRAMES, seed=4)  # 2 cm noise: the measured cells are off nominal by the noise
    layout = fit_layout(measurements, per_robot=True).layout()
    for m in measurements:
        true_world = ROBOT_FRAMES[m.robot].invert((m.x, m.y))
        assert np.hypot(*(layout.cell_to_world(m.row, m.col, robot=m.robot) - true_world)) < PER_ROBOT_BOUNDS[1]
        assert layout.cell_to_map(m.row, m.col, robot=m.robot) == pytest.approx([m.x, m.y])


def test_rollout_on_a_fitted_per_robot_layout_agrees_with_the_grid() -> None:
    layout = fit_layout(_measure(ROBOT_FRAMES, seed=0), per_robot=True).layout()
    report = run_rollout(policy=load_policy("fig2i"), layout=layout)
    assert report.contacts == []
    assert report.grid_crossing_order == report.physics_crossing_order


def test_cli_prints_frame_residuals_and_flags_outliers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    measurements = _measure(dict.fromkeys(AGENT_NAMES, LAB_FRAME), seed=2, noise=0.005)
    bad = measurements[20]
    measurements[20] = Measurement(bad.robot, bad.row, bad.col, bad.x + 0.08, bad.y)  # a mis-measured cell
    out = tmp_path / "sub" / "lab.toml"
    argv = ["--measured", str(_write_csv(tmp_path / "cells.csv", measurements)), "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rotation = re.search(r"shared +rotation +([-+.\d]+) deg .* scale 1\.00000", printed)
    assert rotation is not None and float(rotation[1]) == pytest.approx(10.0, abs=0.2)
    flagged = [line for line in printed.splitlines() if "<-- ABOVE 50 mm" in line]
    assert len(flagged) == 1 and f"{bad.robot}" in flagged[0] and f"({bad.row},{bad.col})" in flagged[0]
    assert "RMS residual" in printed and "1 above the 50 mm threshold" in printed
    assert load_layout(out).frame("green").rotation_deg == pytest.approx(10.0, abs=0.2)
    assert main([*argv, "--threshold", "0.1"]) == 0
    assert "0 above the 100 mm threshold" in capsys.readouterr().out


HEADER = "robot,row,col,x,y\n"
GOOD = "".join(f"red,{r},{c},{0.8 * c:g},{-0.8 * r:g}\n" for r, c in CELLS)


@pytest.mark.parametrize(
    ("content", "extra", "message"),
    [
        (None, [], "no such file (measure each robot's cell centres on its map, or, to try without a lab: "
                   "python scripts/example_cells.py --out"),
        ("", [], "is empty"),
        (HEADER, [], "is empty"),
        (b"\xff\xfe\x00robot", [], "not a UTF-8 text file"),
        ("robot,row,col,x\nred,1,1,0.8,-0.8\n", [], "bad header"),
        ("robot,row,column,x,y\n" + GOOD, [], "bad header"),
        ("red,1,1,0.8,-0.8\n" + GOOD, [], "bad header"),
        (HEADER + "red,1,1,0.8\n" + GOOD, [], "expected 5 values"),
        (HEADER + "red,1,1,abc,-0.8\n", [], "x: expected a number"),
        (HEADER + "red,1,1,nan,-0.8\n", [], "finite"),
        (HEADER + "red,1,1,0.8,inf\n", [], "finite"),
        (HEADER + "red,1,1,1e308,-0.8\n" + GOOD[GOOD.index("\n") + 1:], [], "not within 1000 m"),
        (HEADER + GOOD.replace("red,1,3,2.4", "red,1,3,-2400"), [], "not within 1000 m"),
        (HEADER + "red,1.5,1,0.8,-0.8\n", [], "row: expected an integer"),
        (HEADER + "purple,1,1,0.8,-0.8\n", [], "unknown robot 'purple'"),
        (HEADER + "red,0,3,2.4,0\n", [], "wall or off the 3x7 grid"),
        (HEADER + "red,1,9,7.2,-0.8\n", [], "wall or off the 3x7 grid"),
        (HEADER + "red,-1,0,0,0.8\n", [], "wall or off the 3x7 grid"),
        (HEADER + GOOD + "red,1,1,0.81,-0.8\n", [], "measured twice"),
        (HEADER + "red,1,1,0.8,-0.8\nred,1,2,1.6,-0.8\n", [], "at least 3 measured cells, got 2"),
        (HEADER + "".join(f"red,1,{c},{0.8 * c:g},-0.8\n" for c in range(7)), [], "collinear"),
        (HEADER + GOOD + "blue,1,1,0.8,-0.8\nblue,1,2,1.6,-0.8\n", ["--per-robot"], "blue's frame needs at least 3"),
        (HEADER + GOOD.replace("red,1,3,2.4,-0.8", "red,1,3,3.9,-0.8"), [], "more than half a cell"),
        (HEADER + GOOD.replace("-", ""), [], "more than half a cell"),  # y sign lost: a mirror image
        (HEADER + "".join(f"red,{r},{c},{3 * c},{-3 * r}\n" for r, c in CELLS), ["--similarity"], "implausible"),
        (HEADER + GOOD, ["--threshold", "0"], "--threshold must be a positive"),
        (HEADER + GOOD, ["--origin", "1"], "--origin"),
        (HEADER + GOOD, ["--origin", "1,nan"], "--origin"),
        (HEADER + GOOD, ["--cell-size", "0.1"], "too small"),
        (HEADER + GOOD, ["--out", "cells.csv"], "is the measurements file"),
    ],
)
def test_bad_input_is_one_error_line_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | bytes | None, extra: list[str], message: str
) -> None:
    path = tmp_path / "cells.csv"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content, encoding="utf-8")
    out = tmp_path / "lab.toml"
    extra = [str(path) if arg == "cells.csv" else arg for arg in extra]
    assert _main(["--measured", str(path), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err
    assert list(tmp_path.iterdir()) == ([path] if content is not None else [])


def test_a_folder_is_not_a_measurements_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--measured", str(tmp_path), "--out", str(tmp_path / "lab.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot read measurements file") and err.count("\n") == 1
    assert not (tmp_path / "lab.toml").exists()


def test_the_example_measurements_script_feeds_fit_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``scripts/example_cells.py`` writes what a lab measures; fit-layout recovers the map it drew."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "example_cells.py"
    subprocess.run([sys.executable, str(script), "--out", str(tmp_path / "cells.csv"), "--rotation", "-25",
                    "--offset", "3.0", "-1.5"], check=True, capture_output=True)
    measured = read_measurements(tmp_path / "cells.csv")
    assert len(measured) == 4 * len(CELLS) and {m.robot for m in measured} == set(AGENT_NAMES)
    assert main(["--measured", str(tmp_path / "cells.csv"), "--out", str(tmp_path / "lab.toml")]) == 0
    frame = load_layout(tmp_path / "lab.toml").frames[SHARED]
    assert frame.rotation_deg == pytest.approx(-25.0, abs=0.5)
    np.testing.assert_allclose(frame.translation, (3.0, -1.5), atol=0.025)


def test_out_that_is_a_folder_is_named_as_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cells = tmp_path / "cells.csv"
    cells.write_text(HEADER + GOOD, encoding="utf-8")
    folder = tmp_path / "layouts"
    folder.mkdir()
    assert _main(["--measured", str(cells), "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: --out {folder} is a folder; name the layout file to write, e.g. {folder / 'lab.toml'}\n")
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("kind", ["link", "fifo"])
def test_out_that_is_a_link_or_fifo_is_refused_not_replaced(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                            kind: str) -> None:
    cells = tmp_path / "cells.csv"
    cells.write_text(HEADER + GOOD, encoding="utf-8")
    out, kept = tmp_path / "lab.toml", tmp_path / "kept.toml"
    kept.write_text("# theirs\n", encoding="utf-8")
    if kind == "link":
        out.symlink_to(kept)
    else:
        os.mkfifo(out)
    mode = os.lstat(out).st_mode
    assert _main(["--measured", str(cells), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot write --out {out}: it is ") and err.count("\n") == 1, err
    assert os.lstat(out).st_mode == mode and kept.read_text(encoding="utf-8") == "# theirs\n"


@pytest.mark.parametrize("source", ["fifo", "/dev/zero"])
def test_measured_that_is_a_fifo_or_a_device_is_refused_without_reading(tmp_path: Path, source: str) -> None:
    from test_reliability import _run_bounded, fifo, one_error_line

    argv = ["--measured", "", "--out", str(tmp_path / "lab.toml")]
    if source == "/dev/zero":
        argv[1] = source
        result = _run_bounded("sim2real.fit_layout", argv)
        assert result.returncode == 2 and "character device" in one_error_line(result.stderr)
    else:
        with fifo(tmp_path / "cells.csv") as pipe:
            argv[1] = str(pipe)
            result = _run_bounded("sim2real.fit_layout", argv)
        assert result.returncode == 2 and "FIFO" in one_error_line(result.stderr)
    assert not (tmp_path / "lab.toml").exists()


def test_example_cells_refuses_a_fifo_or_bad_numbers_in_one_line(tmp_path: Path) -> None:
    script = Path(__file__).resolve().parents[1] / "scripts" / "example_cells.py"
    os.mkfifo(tmp_path / "fifo")
    for extra in (["--out", str(tmp_path / "fifo")], ["--out", str(tmp_path / "c.csv"), "--noise", "nan"]):
        done = subprocess.run([sys.executable, str(script), *extra], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and done.stderr.startswith("error: ") and done.stderr.count("\n") == 1, done.stderr
    assert not (tmp_path / "c.csv").exists()


def test_files_the_tools_did_not_write_are_not_replaced_without_force(tmp_path: Path) -> None:
    """Real measurements and a hand-written layout stay: example_cells.py and fit-layout refuse to replace
    them (fit-layout may replace a layout it wrote itself: a refit)."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "example_cells.py"
    measured, mine = tmp_path / "cells.csv", tmp_path / "mine.toml"
    measured.write_text("robot,row,col,x,y\n", encoding="utf-8")
    mine.write_text("cell_size = 0.8\n", encoding="utf-8")
    done = subprocess.run([sys.executable, str(script), "--out", str(measured)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "--force" in done.stderr and measured.read_text() == "robot,row,col,x,y\n"
    made = subprocess.run([sys.executable, str(script), "--out", str(measured), "--force"], capture_output=True,
                          text=True, timeout=60)
    assert made.returncode == 0
    assert main(["--measured", str(measured), "--out", str(mine)]) == 2 and mine.read_text() == "cell_size = 0.8\n"
    lab = tmp_path / "lab.toml"
    assert main(["--measured", str(measured), "--out", str(lab)]) == 0
    assert main(["--measured", str(measured), "--out", str(lab)]) == 0  # its own layout: refitted
    assert main(["--measured", str(measured), "--out", str(mine), "--force"]) == 0
    # a layout it wrote, edited by hand since (its recorded digest no longer matches), or a forged header
    edited = lab.read_text().replace("cell_size = 0.8", "cell_size = 0.81")
    lab.write_text(edited)
    assert main(["--measured", str(measured), "--out", str(lab)]) == 2 and lab.read_text() == edited
    assert main(["--measured", str(measured), "--out", str(lab), "--force"]) == 0
    noted = lab.read_text().replace("# written by:", "# NOTE: approved, keep\n# written by:", 1)
    noted = "# written by: fit-layout" + noted.split("# written by: fit-layout", 1)[1].replace(
        "\n", "\n# NOTE: approved, keep\n", 1)
    lab.write_text(noted)  # a comment added to its header is an edit too
    assert main(["--measured", str(measured), "--out", str(lab)]) == 2 and lab.read_text() == noted
    forged = tmp_path / "forged.toml"
    forged.write_text("# written by: fit-layout\nmy notes\n")
    assert main(["--measured", str(measured), "--out", str(forged)]) == 2
    assert forged.read_text() == "# written by: fit-layout\nmy notes\n"
