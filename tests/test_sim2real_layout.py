"""Grid cell <-> world pose, and per-robot calibration tables read from TOML."""

from __future__ import annotations

import json
import math
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from gvdn.errors import GvdnError
from gvdn.switch import COLS, ROWS, is_open
from gvdn_lab.layout import GridLayout, MapFrame, parse_layout
from sim2real.layout import load_layout


def test_nominal_grid_round_trip() -> None:
    layout = GridLayout(cell_size=0.9, origin=(1.0, 2.0))
    assert layout.cell_to_world(0, 0) == pytest.approx([1.0, 2.0])
    assert layout.cell_to_world(1, 3) == pytest.approx([1.0 + 2.7, 2.0 - 0.9])  # row 1 lies south of row 0
    for row in range(ROWS):
        for col in range(COLS):
            x, y = layout.cell_to_world(row, col) + np.array([0.3, -0.3])  # anywhere inside the square
            assert layout.world_to_cell(x, y) == (row, col)
    lo, hi = layout.extent()
    assert hi - lo == pytest.approx([COLS * 0.9, ROWS * 0.9])


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "layout.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_calibration_table_overrides_listed_cells_only(tmp_path: Path) -> None:
    path = _write(tmp_path, 'cell_size = 0.85\norigin = [0.1, 0.0]\n[robots.red]\n"1,1" = [0.97, -0.83]\n'
                            '[robots.blue]\n" 0 , 5 " = [4.31, 0.02]\n')
    layout = load_layout(path)
    assert layout.cell_size == 0.85
    assert layout.cell_to_world(1, 1, robot="red") == pytest.approx([0.97, -0.83])
    assert layout.cell_to_world(1, 1, robot="green") == pytest.approx([0.1 + 0.85, -0.85])
    assert layout.cell_to_world(1, 2, robot="red") == pytest.approx(layout.nominal(1, 2))
    assert layout.cell_to_world(0, 5, robot="blue") == pytest.approx([4.31, 0.02])
    assert load_layout(path, cell_size=0.86).cell_size == 0.86  # the command line wins


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("cell_size = [", "not valid TOML"),
        ("cel_size = 0.8", "unknown key"),
        ("cell_size = -1", "positive"),
        ("cell_size = 0.2", "too small"),
        ("cell_size = 'big'", "finite number"),
        ("origin = [0.0]", "expected [x, y]"),
        ('[robots.purple]\n"1,1" = [0.8, -0.8]', "unknown robot 'purple'"),
        ('[robots.red]\n"one,1" = [0.8, -0.8]', "bad cell key"),
        ('[robots.red]\n"0,3" = [2.4, 0.0]', "is a wall"),
        ('[robots.red]\n"1,9" = [7.2, -0.8]', "off the 3x7 grid"),
        ('[robots.red]\n"1,1" = [0.8, "x"]', "finite number"),
        ('[robots.red]\n"1,1" = [-0.8, 0.8]', "more than half a cell"),
        ("robots = 3", "must be a table"),
        ("[frame]\ntranslation = [1e300, 0.0]", "within 1000 m of zero"),
    ],
)
def test_bad_layout_files_are_refused_clearly(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(GvdnError, match=message.replace("[", r"\[")) as info:
        load_layout(_write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_missing_layout_file(tmp_path: Path) -> None:
    with pytest.raises(GvdnError, match="cannot read layout file"):
        load_layout(tmp_path / "nope.toml")


def test_every_open_cell_maps_inside_its_square() -> None:
    layout = GridLayout()
    for row in range(ROWS):
        for col in range(COLS):
            if is_open(row, col):
                assert layout.world_to_cell(*layout.cell_to_world(row, col, robot="yellow")) == (row, col)


def test_locate_uses_each_robots_calibrated_targets() -> None:
    # red's (1, 5) was measured half a cell east of nominal: on the border with (1, 6)
    layout = parse_layout({"cell_size": 1.2, "robots": {"red": {"1,5": [6.6, -1.2]}}}, strict=False)
    just_past = (6.61, -1.2)  # a robot that stopped 1 cm past its calibrated (1, 5) target
    assert layout.world_to_cell(*just_past) == (1, 6)  # the nominal squares say (1, 6) ...
    assert layout.locate(*just_past, robot="red") == (1, 5)  # ... red's own targets say (1, 5)
    assert layout.locate(*just_past, robot="blue") == (1, 6)  # blue has no table: nominal centres
    assert layout.locate(6.95, -1.2, robot="red") == (1, 6)  # nearer 7.2 than 6.6
    for row in range(3):  # without calibration, locate agrees with the nominal squares on open cells
        for col in range(7):
            if is_open(row, col):
                x, y = layout.nominal(row, col)
                assert layout.locate(x + 0.3, y - 0.2, robot="green") == (row, col)


def test_a_binary_layout_file_is_one_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "layout.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(GvdnError, match="not a UTF-8 text file"):
        load_layout(path)


# --- map frames: each robot's measurements in its own SLAM map -----------------------------------

FRAMED = """cell_size = 0.8
origin = [0.0, 0.0]
[frame]
rotation_deg = 10.0
translation = [1.0, 0.5]
[frames.blue]
rotation_deg = -3.0
translation = [0.2, 0.0]
scale = 1.01
[robots.red]
"1,1" = [%s, %s]
"""


def _framed(tmp_path: Path, red_offset: tuple[float, float] = (0.01, -0.02)) -> GridLayout:
    """A 10-degree shared frame; red measured (1, 1) a little off its nominal centre's image."""
    x, y = MapFrame(10.0, (1.0, 0.5)).apply(GridLayout().nominal(1, 1)) + red_offset
    return load_layout(_write(tmp_path, FRAMED % (repr(float(x)), repr(float(y)))))


def test_a_rotated_map_frame_is_accepted_and_cells_come_back_in_the_world_frame(tmp_path: Path) -> None:
    layout = _framed(tmp_path)
    measured = layout.calibration["red"][(1, 1)]
    assert np.hypot(*(np.array(measured) - layout.nominal(1, 1))) > 0.4  # far off in map coordinates ...
    assert layout.cell_to_world(1, 1, robot="red") == pytest.approx(layout.from_map(measured, "red"))
    world_offset = layout.cell_to_world(1, 1, robot="red") - layout.nominal(1, 1)
    assert world_offset == pytest.approx(MapFrame(-10.0).apply((0.01, -0.02)))  # ... near nominal in the world
    assert layout.cell_to_map(1, 1, robot="red") == pytest.approx(measured)  # ... as measured in red's map
    assert layout.cell_to_world(1, 2, robot="red") == pytest.approx(layout.nominal(1, 2))  # unmeasured: nominal
    assert layout.cell_to_map(1, 2, robot="red") == pytest.approx(layout.to_map(layout.nominal(1, 2), "red"))
    assert layout.frame("red") == layout.frame() == MapFrame(10.0, (1.0, 0.5))  # red uses the shared frame
    assert layout.frame("blue") == MapFrame(-3.0, (0.2, 0.0), 1.01)
    cells, centres = layout.cell_centres("red")
    assert centres[cells.index((1, 1))] == pytest.approx(layout.cell_to_world(1, 1, robot="red"))
    assert layout.locate(*layout.nominal(1, 1), robot="red") == (1, 1)


def test_to_map_and_from_map_are_inverse_and_vectorised() -> None:
    layout = parse_layout({"frame": {"rotation_deg": 33.0, "translation": [2.0, -1.0], "scale": 0.9},
                           "frames": {"green": {"rotation_deg": -120.0}}})
    xy = np.random.default_rng(0).normal(size=(3, 4, 2))
    for robot in (None, "red", "green"):
        mapped = layout.to_map(xy, robot)
        assert mapped.shape == (3, 4, 2)
        assert layout.from_map(mapped, robot) == pytest.approx(xy)
    a = math.radians(33.0)
    assert layout.to_map([1.0, 0.0]) == pytest.approx([2.0 + 0.9 * math.cos(a), -1.0 + 0.9 * math.sin(a)])
    assert layout.to_map([1.0, 0.0], "green") == pytest.approx([math.cos(math.radians(-120)),
                                                                 math.sin(math.radians(-120))])


def test_a_measurement_inconsistent_with_its_frame_is_refused_in_the_world_frame(tmp_path: Path) -> None:
    with pytest.raises(GvdnError, match=r"robots.red: cell \(1, 1\) .* \(world .* more than half a cell"):
        _framed(tmp_path, red_offset=(0.45, 0.0))
    measured = MapFrame(10.0, (1.0, 0.5)).apply(GridLayout().nominal(1, 1))
    with pytest.raises(GvdnError, match="more than half a cell"):  # the same numbers without the frame
        parse_layout({"robots": {"red": {"1,1": measured.tolist()}}})


def test_layout_to_dict_toml_and_pickle_round_trip(tmp_path: Path) -> None:
    layout = _framed(tmp_path)
    doc = layout.to_dict()
    assert json.loads(json.dumps(doc)) == doc
    assert doc["frames"]["*"] == {"rotation_deg": 10.0, "translation": [1.0, 0.5], "scale": 1.0}
    assert doc["frames"]["blue"]["scale"] == 1.01
    assert list(doc["calibration"]["red"]) == ["1,1"]
    assert load_layout(_write(tmp_path, layout.to_toml("a comment\nover two lines"))) == layout
    assert pickle.loads(pickle.dumps(layout)) == layout
    assert pickle.loads(pickle.dumps(GridLayout())) == GridLayout()
    plain = GridLayout(calibration={"red": {(1, 1): (0.8, -0.8)}}, frames={"*": MapFrame(5.0)})
    with pytest.raises(TypeError):
        plain.calibration["red"][(1, 2)] = (1.6, -0.8)  # kept read-only
    assert GridLayout().to_dict() == {"cell_size": 0.8, "origin": [0.0, 0.0], "frames": {}, "calibration": {}}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[frame]\nrotation_deg = 400.0", r"\[frame\]: rotation_deg must be .* \[-360, 360\]"),
        ("[frame]\nrotation_deg = nan", r"\[frame\].rotation_deg: expected a finite number"),
        ("[frame]\nrotation_deg = 'ten'", r"\[frame\].rotation_deg: expected a finite number"),
        ("[frame]\nscale = 2.0", r"\[frame\]: scale must be in \(0.5, 2\)"),
        ("[frame]\nscale = 0.5", r"scale must be in \(0.5, 2\)"),
        ("[frame]\nscale = true", r"\[frame\].scale: expected a finite number"),
        ("[frame]\ntranslation = [1.0]", r"\[frame\].translation: expected \[x, y\]"),
        ("[frame]\ntranslation = [1.0, inf]", r"\[frame\].translation: expected a finite number"),
        ("[frame]\nrotation = 10.0", r"\[frame\]: unknown key\(s\) \['rotation'\]"),
        ("frame = 3", r"\[frame\] must be a table"),
        ("[frames.purple]\nrotation_deg = 1.0", r"frames: unknown robot 'purple'"),
        ('[frames."*"]\nrotation_deg = 1.0', r"frames: unknown robot '\*'"),
        ("frames = 3", r"\[frames\] must be a table"),
        ("[frames]\nblue = 3", r"\[frames.blue\] must be a table"),
        ("[frames.blue]\nscale = 9.0", r"\[frames.blue\]: scale must be in"),
    ],
)
def test_bad_frames_are_refused_naming_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(GvdnError, match=message) as info:
        load_layout(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


@pytest.mark.parametrize(("doc", "message"), [
    ({"cell_size": 1e300}, "larger than a lab"),
    ({"origin": [1e308, 1e308]}, "within 1000 m"),
    ({"robots": {"red": {"1,2": [1.6, -0.2]}}}, "more than half a cell"),  # inside the wall north of it
    ({"cell_size": 1.2, "robots": {"red": {"1,2": [2.75, -1.2], "1,3": [3.25, -1.2]}}}, "measured 0.50 m apart"),
    ({"robots": {"red": {"1,2": [1.9, -0.8]}}}, "closer than 0.05 m to the cell's walls (at most 0.179 m)"),
])
def test_layouts_no_lab_could_have_are_refused(doc: dict, message: str) -> None:
    with pytest.raises(GvdnError, match=re.escape(message)):
        parse_layout(doc)
