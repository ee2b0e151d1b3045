"""Grid cell <-> world pose: a nominal square grid, optionally measured per robot in its own map frame.

World (grid) frame: x east (grid columns), y north (row 0 is the northern row), z up; metres. The
MuJoCo lab is built in it. ``origin`` is the world (x, y) of cell (0, 0)'s centre. The paper's lab
localized each robot by SLAM on a map and measured each cell's coordinates in that map, and each
robot may have its own map: a ``MapFrame`` (``map = s * R(theta) * world + t``), shared or per robot,
says where a map lies, and ``calibration`` holds the measured tables (``{robot: {(row, col): (x, y)}}``,
in that robot's map frame; cells missing from a table use the nominal grid). Without frames the
map is the world frame, as in older layout files. ``parse_layout`` reads the parsed document;
``sim2real.layout`` reads it from a file.

TOML layout file::

    cell_size = 0.8          # metres, optional (default 0.8)
    origin = [0.0, 0.0]      # world x, y of cell (0, 0), optional
    [frame]                  # optional shared map frame: map = scale * R(rotation) * world + translation
    rotation_deg = 10.0
    translation = [1.0, 0.5]
    scale = 1.0              # optional; 1 for a rigid transform
    [frames.blue]            # optional: blue's own map (overrides [frame] for blue)
    rotation_deg = -3.0
    translation = [0.2, 0.0]
    [robots.red]             # optional per-robot measured cell centres, in red's map frame
    "1,1" = [1.81, -0.29]    # "row,col" = [x, y]
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import DEFAULT_CELL_SIZE, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES, COLS, ROWS, is_open

MAX_CELL_SIZE = 5.0  # m: a lab, not a stadium
MAX_COORDINATE = 1000.0  # m: any map a lab's SLAM makes
SHARED = "*"
"""The ``frames`` key of the map frame shared by every robot without its own."""
_CELL_KEY = re.compile(r"^\s*(\d+)\s*,\s*(\d+)\s*$")
_TOP_KEYS = {"cell_size", "origin", "frame", "frames", "robots"}
_FRAME_KEYS = {"rotation_deg", "translation", "scale"}

Cell = tuple[int, int]
Calibration = Mapping[str, Mapping[Cell, tuple[float, float]]]


@dataclass(frozen=True)
class MapFrame:
    """A similarity transform from the world (grid) frame to a map frame: ``map = s * R(theta) * world + t``."""

    rotation_deg: float = 0.0
    translation: tuple[float, float] = (0.0, 0.0)
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rotation_deg) and -360 <= self.rotation_deg <= 360):
            raise GvdnError(f"rotation_deg must be a number of degrees in [-360, 360], got {self.rotation_deg}")
        if len(self.translation) != 2 or not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE
                                                  for v in self.translation):
            raise GvdnError(f"translation must be a finite [x, y] in metres within {MAX_COORDINATE:g} m of zero, "
                            f"got {list(self.translation)}")
        if not (math.isfinite(self.scale) and 0.5 < self.scale < 2):
            raise GvdnError(f"scale must be in (0.5, 2) (1 for a rigid transform), got {self.scale}")
        for name, value in (("rotation_deg", float(self.rotation_deg)), ("scale", float(self.scale)),
                            ("translation", (float(self.translation[0]), float(self.translation[1])))):
            object.__setattr__(self, name, value)  # plain floats: JSON- and TOML-ready

    @property
    def matrix(self) -> np.ndarray:
        """(2, 2) ``s * R(theta)``."""
        a = math.radians(self.rotation_deg)
        c, s = math.cos(a), math.sin(a)
        return self.scale * np.array([[c, -s], [s, c]])

    def apply(self, xy: Any) -> np.ndarray:
        """World (..., 2) -> map (..., 2)."""
        return np.asarray(xy, dtype=float) @ self.matrix.T + self.translation

    def invert(self, xy: Any) -> np.ndarray:
        """Map (..., 2) -> world (..., 2)."""
        return (np.asarray(xy, dtype=float) - self.translation) @ np.linalg.inv(self.matrix).T

    def to_dict(self) -> dict[str, Any]:
        return {"rotation_deg": self.rotation_deg, "translation": list(self.translation), "scale": self.scale}


IDENTITY = MapFrame()


def _check_robot(robot: object, where: str, *, shared: bool = False) -> None:
    if robot not in AGENT_NAMES and not (shared and robot == SHARED):
        raise GvdnError(f"{where}: unknown robot {robot!r}; expected one of {list(AGENT_NAMES)}")


@dataclass(frozen=True)
class GridLayout:
    """Where each grid cell is in the lab, for each robot.

    ``cell_size`` > 0 (m) and ``origin`` (x, y of cell (0, 0)) give the nominal grid; a
    robot's calibration table, when present, overrides the centres it lists. The table is in
    that robot's map frame (``frames[robot]``, else ``frames["*"]``, else the world frame).
    Every ``*_world`` / ``cell_centres`` / ``locate`` answer is in the world frame.
    """

    cell_size: float = DEFAULT_CELL_SIZE
    origin: tuple[float, float] = (0.0, 0.0)
    calibration: Calibration = field(default_factory=lambda: MappingProxyType({}))
    frames: Mapping[str, MapFrame] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise GvdnError(f"cell size must be a positive number of metres, got {self.cell_size}")
        if self.cell_size < 2 * ROBOT_RADIUS:
            raise GvdnError(f"cell size {self.cell_size} m is too small: smaller than a {2 * ROBOT_RADIUS:g} m robot")
        if self.cell_size > MAX_CELL_SIZE:
            raise GvdnError(f"cell size {self.cell_size:g} m is larger than a lab ({MAX_CELL_SIZE:g} m at most)")
        if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in self.origin):
            raise GvdnError(f"origin {list(self.origin)} must be finite and within {MAX_COORDINATE:g} m of zero")
        for robot in self.calibration:
            _check_robot(robot, "layout calibration")
        for robot, frame in self.frames.items():
            _check_robot(robot, "layout frames", shared=True)
            if not isinstance(frame, MapFrame):
                raise GvdnError(f"layout frames[{robot!r}] must be a MapFrame, got {type(frame).__name__}")
        # plain floats, read-only copies (plain dicts are accepted too, so a pickled layout can be rebuilt)
        object.__setattr__(self, "cell_size", float(self.cell_size))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "calibration", MappingProxyType(
            {robot: MappingProxyType({(int(r), int(c)): (float(x), float(y)) for (r, c), (x, y) in table.items()})
             for robot, table in self.calibration.items()}))
        object.__setattr__(self, "frames", MappingProxyType(dict(self.frames)))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as plain dicts (``MappingProxyType`` is not picklable), e.g. for a sweep's worker processes."""
        calibration = {robot: dict(table) for robot, table in self.calibration.items()}
        return GridLayout, (self.cell_size, self.origin, calibration, dict(self.frames))

    def frame(self, robot: str | None = None) -> MapFrame:
        """The map frame ``robot``'s measurements are in: its own, else the shared one, else the world frame."""
        shared = self.frames.get(SHARED, IDENTITY)
        return shared if robot is None else self.frames.get(robot, shared)

    def to_map(self, xy: Any, robot: str | None = None) -> np.ndarray:
        """World (..., 2) -> ``robot``'s map frame (..., 2)."""
        return self.frame(robot).apply(xy)

    def from_map(self, xy: Any, robot: str | None = None) -> np.ndarray:
        """``robot``'s map frame (..., 2) -> world (..., 2)."""
        return self.frame(robot).invert(xy)

    def nominal(self, row: int, col: int) -> np.ndarray:
        """(2,) world x, y of a cell's centre on the nominal grid."""
        return np.array([self.origin[0] + col * self.cell_size, self.origin[1] - row * self.cell_size])

    def cell_to_map(self, row: int, col: int, robot: str | None = None) -> np.ndarray:
        """(2,) ``robot``'s map x, y of cell (row, col): as measured, else the nominal centre's image."""
        table = self.calibration.get(robot, {}) if robot is not None else {}
        if (row, col) in table:
            return np.array(table[(row, col)], dtype=float)
        return self.to_map(self.nominal(row, col), robot)

    def cell_to_world(self, row: int, col: int, *, robot: str | None = None) -> np.ndarray:
        """(2,) world x, y where ``robot`` should stand in cell (row, col): its measurement, mapped back, or nominal."""
        table = self.calibration.get(robot, {}) if robot is not None else {}
        if (row, col) in table:
            return self.from_map(table[(row, col)], robot)
        return self.nominal(row, col)

    def cell_centres(self, robot: str | None = None) -> tuple[list[Cell], np.ndarray]:
        """The open cells, and (C, 2) world x, y where ``robot`` stands in each (its calibration, else nominal)."""
        cells = [(r, c) for r in range(ROWS) for c in range(COLS) if is_open(r, c)]
        return cells, np.array([self.cell_to_world(r, c, robot=robot) for r, c in cells])

    def locate(self, x: float, y: float, *, robot: str | None = None) -> Cell:
        """The open cell whose centre for ``robot`` (calibrated, else nominal) is nearest to world (x, y).

        This is the cell a robot counts as being in; with calibration tables it can differ
        from ``world_to_cell``'s nominal square near a cell's border.
        """
        cells, centres = self.cell_centres(robot)
        return cells[int(np.argmin(np.hypot(*(centres - (x, y)).T)))]

    def world_to_cell(self, x: float, y: float) -> Cell:
        """The nominal cell whose square contains (x, y) (it may be a wall or off the grid)."""
        col = round((x - self.origin[0]) / self.cell_size)
        row = round((self.origin[1] - y) / self.cell_size)
        return int(row), int(col)

    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of the grid's south-west and north-east outer corners, each (2,)."""
        half = self.cell_size / 2
        lo = self.nominal(ROWS - 1, 0) - half
        hi = self.nominal(0, COLS - 1) + half
        return lo, hi

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: cell size, origin, frames (``"*"`` = shared) and calibration tables (map frame)."""
        return {"cell_size": self.cell_size, "origin": list(self.origin),
                "frames": {robot: frame.to_dict() for robot, frame in self.frames.items()},
                "calibration": {robot: {f"{r},{c}": list(xy) for (r, c), xy in table.items()}
                                for robot, table in self.calibration.items()}}

    def to_toml(self, comment: str = "") -> str:
        """This layout as a TOML file ``load_layout`` reads back to an equal layout; ``comment`` heads it."""
        lines = [f"# {line}" for line in comment.splitlines()]
        lines += [f"cell_size = {self.cell_size!r}", f"origin = {_toml_pair(self.origin)}"]
        for robot, frame in self.frames.items():
            lines += ["", "[frame]" if robot == SHARED else f"[frames.{robot}]",
                      f"rotation_deg = {frame.rotation_deg!r}", f"translation = {_toml_pair(frame.translation)}",
                      f"scale = {frame.scale!r}"]
        for robot, table in self.calibration.items():
            lines += ["", f"[robots.{robot}]", *(f'"{r},{c}" = {_toml_pair(xy)}' for (r, c), xy in table.items())]
        return "\n".join(lines) + "\n"


def wrap_angle(a: float) -> float:
    """``a`` (rad) in (-pi, pi]: west is pi (180 degrees), never -pi."""
    wrapped = math.atan2(math.sin(a), math.cos(a))
    return math.pi if wrapped <= -math.pi + 1e-12 else wrapped


def move_yaw(layout: GridLayout, robot: str, src: Sequence[int], dst: Sequence[int]) -> float:
    """Heading (rad, counter-clockwise from the map's x axis) of a move from ``src`` to ``dst`` in ``robot``'s map.

    The grid direction (world frame: x east = columns, y north = decreasing rows) rotated by the
    robot's map frame rotation.
    """
    dx, dy = dst[1] - src[1], src[0] - dst[0]
    return wrap_angle(math.atan2(dy, dx) + math.radians(layout.frame(robot).rotation_deg))


def _toml_pair(xy: tuple[float, float]) -> str:
    return f"[{float(xy[0])!r}, {float(xy[1])!r}]"


def is_finite_number(value: object) -> bool:
    """An int or float (not a bool) that is finite as a float (an integer beyond any float is not)."""
    try:
        return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    except OverflowError:
        return False


def _number(value: object, where: str) -> float:
    if not is_finite_number(value):
        raise GvdnError(f"{where}: expected a finite number, got {value!r:.40}")
    return float(value)


def _pair(value: object, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise GvdnError(f"{where}: expected [x, y], got {value!r}")
    return _number(value[0], where), _number(value[1], where)


def _table(value: object, where: str, what: str) -> Mapping[str, object]:
    if not isinstance(value, Mapping):
        raise GvdnError(f"{where} must be a table of {what}")
    return value


def _parse_frame(doc: object, where: str) -> MapFrame:
    table = _table(doc, where, "rotation_deg, translation, scale")
    unknown = set(table) - _FRAME_KEYS
    if unknown:
        raise GvdnError(f"{where}: unknown key(s) {sorted(unknown)}; expected {sorted(_FRAME_KEYS)}")
    rotation = _number(table.get("rotation_deg", 0.0), f"{where}.rotation_deg")
    translation = _pair(table.get("translation", [0.0, 0.0]), f"{where}.translation")
    scale = _number(table.get("scale", 1.0), f"{where}.scale")
    try:
        return MapFrame(rotation_deg=rotation, translation=translation, scale=scale)
    except GvdnError as exc:
        raise GvdnError(f"{where}: {exc}") from None


def centre_room(cell_size: float) -> float:
    """m: how far a cell's centre may lie from its nominal one with a robot standing there still the minimum
    clearance from the cell's walls (``cell / 2 - ROBOT_RADIUS - DEFAULT_MIN_CLEARANCE``): the one bound a layout,
    an export and the lab's check all hold a measured centre to."""
    return cell_size / 2 - ROBOT_RADIUS - DEFAULT_MIN_CLEARANCE


def parse_layout(doc: Mapping[str, object], *, source: str = "layout", strict: bool = True) -> GridLayout:
    """Validate a parsed layout document (the TOML's tables) into a ``GridLayout``. A measured centre beyond
    ``centre_room`` is refused unless not ``strict`` (a simulation of a bad calibration)."""
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise GvdnError(f"{source}: unknown key(s) {sorted(unknown)}; expected {sorted(_TOP_KEYS)}")
    cell_size = _number(doc.get("cell_size", DEFAULT_CELL_SIZE), f"{source}: cell_size")
    origin = _pair(doc.get("origin", [0.0, 0.0]), f"{source}: origin")
    frames: dict[str, MapFrame] = {}
    if "frame" in doc:
        frames[SHARED] = _parse_frame(doc["frame"], f"{source}: [frame]")
    for robot, table in _table(doc.get("frames", {}), f"{source}: [frames]", "per-robot frame tables").items():
        _check_robot(robot, f"{source}: frames")
        frames[robot] = _parse_frame(table, f"{source}: [frames.{robot}]")
    nominal = GridLayout(cell_size=cell_size, origin=origin, frames=frames)
    calibration: dict[str, dict[Cell, tuple[float, float]]] = {}
    for robot, table in _table(doc.get("robots", {}), f"{source}: [robots]", "per-robot tables").items():
        _check_robot(robot, f"{source}: robots")
        cells: dict[Cell, tuple[float, float]] = {}
        for key, value in _table(table, f"{source}: [robots.{robot}]", '"row,col" = [x, y]').items():
            match = _CELL_KEY.match(key)
            if match is None:
                raise GvdnError(f"{source}: robots.{robot}: bad cell key {key!r}; expected \"row,col\" such as \"1,3\"")
            cell = (int(match[1]), int(match[2]))
            if not is_open(*cell):
                raise GvdnError(f"{source}: robots.{robot}: cell {cell} is a wall or off the 3x7 grid")
            xy = _pair(value, f"{source}: robots.{robot}.\"{key}\"")
            world, centre = nominal.from_map(xy, robot), nominal.nominal(*cell)
            off = float(np.hypot(*(world - centre)))
            in_world = "" if nominal.frame(robot) == IDENTITY else f" (world {world.round(3).tolist()})"
            if off > cell_size / 2:
                raise GvdnError(
                    f"{source}: robots.{robot}: cell {cell} at {list(xy)}{in_world} is {off:.2f} m from its nominal "
                    f"centre {centre.round(3).tolist()}, more than half a cell (swapped x/y, wrong origin or frame?)"
                )
            if strict and off > centre_room(cell_size) + 1e-9:
                raise GvdnError(
                    f"{source}: robots.{robot}: cell {cell} at {list(xy)}{in_world} is {off:.3f} m from its nominal "
                    f"centre, where a {2 * ROBOT_RADIUS:.3f} m robot is closer than {DEFAULT_MIN_CLEARANCE:g} m to the "
                    f"cell's walls (at most {centre_room(cell_size):.3f} m): re-measure it")
            for other, other_xy in cells.items():
                gap = float(np.hypot(*(np.subtract(xy, other_xy))))
                if gap < cell_size / 2:
                    raise GvdnError(f"{source}: robots.{robot}: cells {other} and {cell} are measured {gap:.2f} m "
                                    f"apart, less than half a cell (a copy-paste slip?)")
            cells[cell] = xy
        calibration[robot] = cells
    return GridLayout(cell_size=cell_size, origin=origin, calibration=calibration, frames=frames)
