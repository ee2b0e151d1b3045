"""The lab replica of the Switch grid in MuJoCo, built with ``mujoco.MjSpec``.

Floor with one tile per open cell, a block on every wall cell, a fence round the grid, a
coloured pad on each goal, and one TurtleBot4-like robot per agent attached from a fresh
robot spec with the name prefix ``<colour>/`` (``red/left_wheel``, ``blue/root``, ...).
``scenery`` describes every box but the robots once, for the spec and the recordings; clearances are read
back from the compiled model (``sim2real.safety.wall_rects``).
``Lab`` wraps the compiled model with name-based handles and vectorised pose/velocity access.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from gvdn.checkpoint import atomic_write_text
from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES, COLS, GOALS, ROWS, STARTS, is_open
from gvdn_lab.facts import DEFAULT_CELL_SIZE
from gvdn_lab.grid import start_yaw
from gvdn_lab.layout import GridLayout

try:  # the repository's top-level models/, installed as the package gvdn_models (editable or not)
    MODELS_DIR = Path(str(resources.files("gvdn_models")))
except ModuleNotFoundError:
    MODELS_DIR = Path("<gvdn_models is not installed>")
ROBOT_XML = MODELS_DIR / "turtlebot4" / "turtlebot4.xml"

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.86, 0.16, 0.16, 1.0),
    "blue": (0.16, 0.35, 0.86, 1.0),
    "green": (0.16, 0.70, 0.25, 1.0),
    "yellow": (0.95, 0.80, 0.10, 1.0),
}
TESTED_MUJOCO = "4.1.0"
"""The MuJoCo release of ``constraints.txt``: the lab XML, every committed physics result and the physics
fingerprints were made with it (a test holds the two equal)."""

# Collision bits: 1 = floor <-> wheels/caster, 2 = robot hulls <-> hulls and walls.
FLOOR_BIT, HULL_BIT = 1, 2


@dataclass(frozen=True)
class LabConfig:
    """Scene options. ``timestep`` is MuJoCo's (s); ``n_robots`` takes the first 2-4 agents."""

    n_robots: int = 4
    cell_size: float = DEFAULT_CELL_SIZE
    origin: tuple[float, float] = (0.0, 0.0)
    wall_height: float = 0.3
    timestep: float = 0.01

    def __post_init__(self) -> None:
        if not 1 <= self.n_robots <= len(AGENT_NAMES):
            raise GvdnError(f"n_robots must be 1-4, got {self.n_robots}")
        if not 0 < self.timestep <= 0.02:
            raise GvdnError(f"timestep must be in (0, 0.02] s, got {self.timestep}")

    @property
    def layout(self) -> GridLayout:
        """The nominal grid layout (cell size, origin) the lab is built on."""
        return GridLayout(cell_size=self.cell_size, origin=self.origin)


def mujoco_version_note() -> str | None:
    """One line for a MuJoCo other than the tested release, else None: physics is deterministic per
    release, so on another one results differ seed for seed from the committed ones (rates do not)."""
    if mujoco.__version__ == TESTED_MUJOCO:
        return None
    return (f"note: MuJoCo {mujoco.__version__} is installed; the committed physics results, the lab XML and the "
            f"physics fingerprints were made with {TESTED_MUJOCO} and differ seed for seed on another release "
            f"(pip install -c constraints.txt gives {TESTED_MUJOCO})")


def warn_if_untested_mujoco() -> None:
    """Say once, as a warning line, that this MuJoCo is not the tested release (the physics CLIs call it)."""
    note = mujoco_version_note()
    if note is not None:
        warnings.warn(note.removeprefix("note: "), stacklevel=2)


def build_robot_spec(*, colour: str = "red") -> mujoco.MjSpec:
    """A fresh spec of the TurtleBot4 model (each attach consumes its own spec)."""
    if not ROBOT_XML.is_file():
        raise GvdnError(f"robot model not found at {ROBOT_XML}: the package gvdn_models (models/) is missing "
                        "or incomplete; reinstall gvdn (pip install -e . in a checkout, or pip install .)")
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML))
    spec.material("marker").rgba = COLOURS[colour]
    return spec


@functools.cache
def robot_outline() -> tuple[float, float]:
    """(radius, height) in m of the robot as drawn in recordings, read from the MJCF model.

    The radius is the Create 3 base shell's (0.171 m); the height is the top of the collision
    hull (0.351 m, the standard TurtleBot4).
    """
    model = build_robot_spec().compile()
    hull = model.geom("hull")
    return float(model.geom("base_shell").size[0]), float(hull.pos[2] + hull.size[1])


def quat_yaw(*, w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Heading (rad) of quaternions given by their components (any shape): a robot's yaw on the floor."""
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def forward_speed(*, velocity: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Speed along the heading ``yaw`` (...,) of world velocities ``velocity`` (..., >= 2): vx, vy first."""
    return velocity[..., 0] * np.cos(yaw) + velocity[..., 1] * np.sin(yaw)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]  # MuJoCo order: w, x, y, z


WALL_RGBA = (0.45, 0.33, 0.22, 1.0)
FENCE_THICKNESS = 0.05


@dataclass(frozen=True)
class Block:
    """One box of the lab's scenery: ``pos`` its centre and ``size`` its half sizes (m), as in MuJoCo.

    ``kind``: tile (one per open cell), wall (one per wall cell), fence (round the grid) or goal (a
    robot's pad); walls and fences are solid to the robots' hulls, tiles and pads only drawn.
    """

    name: str
    kind: str
    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]

    @property
    def solid(self) -> bool:
        """Whether a robot's hull collides with it."""
        return self.kind in ("wall", "fence")


def scenery(config: LabConfig) -> list[Block]:
    """Every box of the lab but the robots, in the spec's order: the one description of the lab's geometry
    that the MuJoCo spec and the recordings are built from (clearances read it back from the compiled model:
    ``sim2real.safety.wall_rects``)."""
    layout, cell, half_height = config.layout, config.cell_size, config.wall_height / 2
    blocks = []
    for row in range(ROWS):
        for col in range(COLS):
            x, y = (float(v) for v in layout.nominal(row, col))
            if is_open(row, col):
                blocks.append(Block(f"tile_{row}_{col}", "tile", (x, y, 0.0005),
                                    (cell / 2 - 0.015, cell / 2 - 0.015, 0.0005), (0.78, 0.78, 0.74, 1.0)))
            else:
                blocks.append(Block(f"wall_{row}_{col}", "wall", (x, y, half_height),
                                    (cell / 2, cell / 2, half_height), WALL_RGBA))
    lo, hi = layout.extent()
    centre = (lo + hi) / 2
    thick = FENCE_THICKNESS
    width, height = hi - lo
    fences = {
        "north": ((centre[0], hi[1] + thick / 2), (width / 2 + thick, thick / 2)),
        "south": ((centre[0], lo[1] - thick / 2), (width / 2 + thick, thick / 2)),
        "east": ((hi[0] + thick / 2, centre[1]), (thick / 2, height / 2)),
        "west": ((lo[0] - thick / 2, centre[1]), (thick / 2, height / 2)),
    }
    for side, (xy, half) in fences.items():
        blocks.append(Block(f"wall_fence_{side}", "fence", (float(xy[0]), float(xy[1]), half_height),
                            (float(half[0]), float(half[1]), half_height), WALL_RGBA))
    for agent in range(config.n_robots):
        name = AGENT_NAMES[agent]
        x, y = (float(v) for v in layout.nominal(*GOALS[agent]))
        blocks.append(Block(f"goal_{name}", "goal", (x, y, 0.0015), (cell * 0.32, cell * 0.32, 0.0005),
                            (*COLOURS[name][:3], 0.8)))
    return blocks


def build_lab_spec(config: LabConfig) -> mujoco.MjSpec:
    """The whole lab as an uncompiled spec (export it with ``spec.to_xml()``)."""
    layout = config.layout
    spec = mujoco.MjSpec()
    spec.modelname = "switch_lab"
    spec.compiler.degree = False
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = config.timestep
    spec.option.noslip_iterations = 2  # wheels that stand still do not creep (models/turtlebot4/README.md)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    lo, hi = layout.extent()
    centre = (lo + hi) / 2
    spec.stat.center = [centre[0], centre[1], 0.2]
    spec.stat.extent = float(np.linalg.norm(hi - lo))

    world = spec.worldbody
    world.add_light(
        name="sun", pos=[centre[0], centre[1], 4.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], pos=[centre[0], centre[1], 0],
        rgba=[0.25, 0.25, 0.28, 1], contype=FLOOR_BIT, conaffinity=FLOOR_BIT,
    )
    solid = {"contype": HULL_BIT, "conaffinity": HULL_BIT, "group": 0}
    visual = {"contype": 0, "conaffinity": 0, "group": 2}
    for block in scenery(config):
        world.add_geom(name=block.name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(block.pos), size=list(block.size),
                       rgba=list(block.rgba), **(solid if block.solid else visual))
    for agent in range(config.n_robots):
        name = AGENT_NAMES[agent]
        x, y = layout.nominal(*STARTS[agent])
        frame = world.add_frame(name=f"{name}_start", pos=[x, y, 0.0], quat=_yaw_quat(start_yaw(agent)))
        robot = build_robot_spec(colour=name)
        robot.option.timestep = config.timestep  # the parent's options win; match them to attach silently
        robot.option.noslip_iterations = spec.option.noslip_iterations
        spec.attach(robot, prefix=f"{name}/", frame=frame)
    return spec


class Lab:
    """A compiled lab with name-based handles for each robot.

    Pose arrays are (n_robots, 3) = x, y, yaw (world, m and rad); velocity arrays are
    (n_robots, 2) = forward speed (m/s, along the heading) and yaw rate (rad/s).
    """

    def __init__(self, config: LabConfig) -> None:
        self.config = config
        self.spec = build_lab_spec(config)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.names = AGENT_NAMES[: config.n_robots]
        model = self.model
        roots = [model.joint(f"{n}/root") for n in self.names]
        self._qpos = np.array([j.qposadr[0] for j in roots])
        self._qvel = np.array([j.dofadr[0] for j in roots])
        self._qpos_idx = self._qpos[:, None] + np.arange(7)  # (n, 7): x y z qw qx qy qz
        self._qvel_idx = self._qvel[:, None] + np.arange(6)  # (n, 6): vx vy vz wx wy wz
        self._left = np.array([model.actuator(f"{n}/left_wheel").id for n in self.names])
        self._right = np.array([model.actuator(f"{n}/right_wheel").id for n in self.names])
        self._wheel_qvel = np.array(
            [[model.joint(f"{n}/{side}_wheel").dofadr[0] for side in ("left", "right")] for n in self.names]
        )
        # one gather each for a recording sample: x y z qx qy qz qw, and vx vy yaw-rate left right
        self._state_qpos = self._qpos_idx[:, [0, 1, 2, 4, 5, 6, 3]]
        self._state_qvel = np.column_stack([self._qvel_idx[:, [0, 1, 5]], self._wheel_qvel])
        # geom names, and geom id -> is a wall, for classifying contacts
        self.geom_names = [model.geom(g).name for g in range(model.ngeom)]
        self.geom_is_wall = np.array([name.startswith("wall_") for name in self.geom_names])
        # geom id -> robot index for each robot's collision hull (-1 for every other geom)
        hulls = {model.geom(f"{n}/hull").id: i for i, n in enumerate(self.names)}
        self.geom_hull_robot = np.array([hulls.get(g, -1) for g in range(model.ngeom)])
        self._wheel_geoms = np.array([[model.geom(f"{n}/{side}_wheel").id for side in ("left", "right")]
                                      for n in self.names])
        self._floor = model.geom("floor").id
        self._friction = model.geom_friction.copy()  # as compiled; reset restores it
        self.hull_radius = float(model.geom(f"{self.names[0]}/hull").size[0])
        self.max_wheel_speed = float(model.actuator(f"{self.names[0]}/left_wheel").ctrlrange[1])
        mujoco.mj_forward(model, self.data)

    def reset(self, poses: np.ndarray) -> None:
        """Put every robot at ``poses`` (n, 3), at rest, wheels stopped, on the floor as compiled."""
        self.model.geom_friction[:] = self._friction
        mujoco.mj_resetData(self.model, self.data)
        qpos = self.data.qpos
        for i, (x, y, yaw) in enumerate(np.asarray(poses, dtype=float)):
            a = self._qpos[i]
            qpos[a : a + 3] = (x, y, 0.0)
            qpos[a + 3 : a + 7] = _yaw_quat(yaw)
        mujoco.mj_forward(self.model, self.data)

    def poses(self) -> np.ndarray:
        """(n, 3) x, y, yaw of each robot's base."""
        q = self.data.qpos[self._qpos_idx]
        out = np.empty((len(q), 3))
        out[:, :2] = q[:, :2]
        out[:, 2] = quat_yaw(w=q[:, 3], x=q[:, 4], y=q[:, 5], z=q[:, 6])
        return out

    def positions3(self) -> np.ndarray:
        """(n, 3) base positions x, y, z."""
        return self.data.qpos[self._qpos_idx[:, :3]]

    def velocities(self, yaw: np.ndarray) -> np.ndarray:
        """(n, 2) forward speed and yaw rate, given the current yaws (n,)."""
        qv = self.data.qvel[self._qvel_idx]
        out = np.empty((len(qv), 2))
        out[:, 0] = forward_speed(velocity=qv, yaw=yaw)
        out[:, 1] = qv[:, 5]  # free joint: linear velocity in the world frame, angular in the body frame
        return out

    def robot_state(self) -> dict[str, np.ndarray]:
        """The robots' state now as fresh plain arrays, ``Recorder.sample``'s keywords: ``position`` (n, 3),
        ``quat`` (n, 4) x, y, z, w, ``velocity`` (n, 2) world vx, vy, ``yaw_rate`` (n,), ``wheels`` (n, 2) rad/s.

        Two gathers and no arithmetic (a few microseconds at the record rate); the recorder derives
        the forward speeds of all samples at once.
        """
        q = self.data.qpos[self._state_qpos]
        v = self.data.qvel[self._state_qvel]
        return {"position": q[:, :3], "quat": q[:, 3:], "velocity": v[:, :2], "yaw_rate": v[:, 2], "wheels": v[:, 3:]}

    def wheel_speeds(self) -> np.ndarray:
        """(n, 2) measured left, right wheel speeds (rad/s)."""
        return self.data.qvel[self._wheel_qvel].copy()

    def set_wheel_speeds(self, left: np.ndarray, right: np.ndarray) -> None:
        """Command wheel speeds (rad/s), each (n,)."""
        self.data.ctrl[self._left] = left
        self.data.ctrl[self._right] = right

    def step(self, n: int) -> None:
        """Advance the physics by ``n`` MuJoCo steps (commands held)."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def contacts(self) -> list[tuple[str, int, int, float, np.ndarray, str, str]]:
        """Current contacts of a robot's hull with another hull or a wall, classified by geom pair:
        (kind, robot a, robot b or -1, penetration depth m >= 0, position (3,), geom names)."""
        ncon = self.data.ncon
        if ncon == 0:
            return []
        con = self.data.contact
        g1, g2 = con.geom1[:ncon], con.geom2[:ncon]
        h1, h2 = self.geom_hull_robot[g1], self.geom_hull_robot[g2]
        out = []
        for k in np.flatnonzero((h1 >= 0) | (h2 >= 0)):
            a, b = int(h1[k]), int(h2[k])
            depth = max(0.0, -float(con.dist[k]))
            names = (self.geom_names[g1[k]], self.geom_names[g2[k]])
            if a >= 0 and b >= 0 and a != b:
                out.append(("robot-robot", min(a, b), max(a, b), depth, con.pos[k].copy(), *names))
            elif self.geom_is_wall[g1[k]] or self.geom_is_wall[g2[k]]:
                out.append(("robot-wall", max(a, b), -1, depth, con.pos[k].copy(), *names))
        return out

    def set_floor_friction(self, factors: np.ndarray) -> None:
        """Scale the sliding friction under each robot's wheels by ``factors`` (n,) (a dusty or waxed floor).

        MuJoCo takes the larger friction of the two geoms in contact, so the floor's own is lowered
        to the smallest factor and each robot's wheels carry their factor.
        """
        base = float(self._friction[self._wheel_geoms[0, 0], 0])
        self.model.geom_friction[self._floor, 0] = base * float(np.min(factors))
        for i, f in enumerate(factors):
            self.model.geom_friction[self._wheel_geoms[i], 0] = base * float(f)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far (name -> count), empty when healthy."""
        return {
            mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(self.data.warning.number) if n > 0
        }


def export_lab_xml(path: str | Path, config: LabConfig | None = None) -> Path:
    """Write the lab (default options) as a standalone MJCF file, e.g. models/switch_lab/switch_lab.xml."""
    path = Path(path)
    atomic_write_text(path, build_lab_spec(config or LabConfig()).to_xml())
    return path
