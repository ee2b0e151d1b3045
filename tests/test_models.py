"""The MJCF models: they compile, have the documented figures, and step stably under random commands."""

from __future__ import annotations

import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gvdn_lab.geometry import wall_clearance
from sim2real.controller import DriveLimits, WaypointController
from sim2real.lab import (
    MODELS_DIR,
    ROBOT_XML,
    TESTED_MUJOCO,
    Lab,
    LabConfig,
    build_lab_spec,
    build_robot_spec,
    mujoco_version_note,
)
from sim2real.safety import lab_wall_rects, wall_rects

MODELS = Path(__file__).resolve().parents[1] / "models"
SCENE = MODELS / "turtlebot4" / "scene.xml"
LIMITS = DriveLimits()


def _load_scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    return model, mujoco.MjData(model)


def _settle(model: mujoco.MjModel, data: mujoco.MjData, seconds: float) -> None:
    mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))


def test_robot_figures() -> None:
    model, data = _load_scene()
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    base = model.body("base").id
    robot_bodies = model.body_rootid == base
    assert model.body_mass[robot_bodies].sum() == pytest.approx(3.945, abs=1e-6)
    assert 2 * model.geom("base_shell").size[0] == pytest.approx(0.342)
    assert 2 * model.geom("hull").size[0] == pytest.approx(0.342)  # the real shell
    hull = model.geom("hull")
    assert hull.pos[2] + hull.size[1] == pytest.approx(0.351)
    assert model.geom("left_wheel").size[0] == pytest.approx(LIMITS.wheel_radius)
    separation = model.body("left_wheel").pos[1] - model.body("right_wheel").pos[1]
    assert separation == pytest.approx(LIMITS.wheel_separation)
    assert model.body_ipos[base][0] > 0.0  # centre of mass ahead of the axle
    caster = model.geom("caster")
    assert caster.condim[0] == 1 and caster.priority[0] > model.geom("floor").priority[0]
    top = model.actuator("left_wheel").ctrlrange[1]
    assert top * LIMITS.wheel_radius == pytest.approx(LIMITS.max_linear, rel=1e-4)
    mujoco.mj_forward(model, data)


def test_robot_file_compiles_on_its_own() -> None:
    model = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    assert model.nu == 2 and model.njnt == 3 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert {model.actuator(i).name for i in range(model.nu)} == {"left_wheel", "right_wheel"}


def test_caster_is_frictionless() -> None:
    model, data = _load_scene()
    _settle(model, data, 0.5)
    data.ctrl[:] = 5.0
    _settle(model, data, 1.0)
    for i in range(data.ncon):
        contact = data.contact[i]
        if "caster" in (model.geom(contact.geom1).name, model.geom(contact.geom2).name):
            force = np.zeros(6)
            mujoco.mj_contactForce(model, data, i, force)
            assert force[0] > 1.0 and np.abs(force[1:3]).max() < 1e-9


def test_top_speed_and_raw_turn_rate() -> None:
    model, data = _load_scene()
    _settle(model, data, 0.5)
    data.ctrl[:] = model.actuator("left_wheel").ctrlrange[1]
    speeds = []
    for _ in range(round(3.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        speeds.append(np.hypot(*data.qvel[:2]))
    assert max(speeds) <= LIMITS.max_linear * 1.02
    assert np.mean(speeds[-100:]) == pytest.approx(LIMITS.max_linear, rel=0.02)


@pytest.mark.parametrize("timestep", [0.002, 0.01])
def test_random_wheel_commands_are_stable(timestep: float) -> None:
    model, data = _load_scene()
    model.opt.timestep = timestep
    rng = np.random.default_rng(1)
    top = model.actuator("left_wheel").ctrlrange[1]
    _settle(model, data, 0.3)
    heights, tilts, speeds = [], [], []
    for _ in range(40):  # 8 s: a new random command every 0.2 s
        data.ctrl[:] = rng.uniform(-top, top, 2)
        for _ in range(round(0.2 / timestep)):
            mujoco.mj_step(model, data)
            heights.append(data.qpos[2])
            up = data.xmat[model.body("base").id].reshape(3, 3)[:, 2]
            tilts.append(np.degrees(np.arccos(np.clip(up[2], -1, 1))))
            speeds.append(np.hypot(*data.qvel[:2]))
    assert not data.warning.number.any(), data.warning.number
    assert np.isfinite(data.qpos).all()
    assert max(np.abs(heights)) < 0.005  # never hops
    assert max(tilts) < 5.0
    assert max(speeds) <= LIMITS.max_linear * 1.05


def test_controller_keeps_turn_rate_and_acceleration_limits() -> None:
    """Through the controller (as through the Create 3 firmware) the robot respects every limit."""
    lab = Lab(LabConfig(n_robots=1))
    ctrl = WaypointController(n_robots=1)
    rng = np.random.default_rng(2)
    dt = 0.05
    substeps = round(dt / lab.model.opt.timestep)
    lab.reset(np.array([[0.4, -0.8, 0.0]]))
    prev_v, measured = 0.0, []
    for _ in range(12):  # random targets inside the western room, clear of the walls
        ctrl.set_target(0, rng.uniform([0.0, -1.5], [0.8, -0.1]))
        for _ in range(120):
            poses = lab.poses()
            v, w = ctrl.update(poses, dt)
            assert 0.0 <= v[0] <= LIMITS.max_linear and abs(w[0]) <= LIMITS.max_angular
            assert abs(v[0] - prev_v) <= LIMITS.max_linear_accel * dt + 1e-9
            prev_v = v[0]
            left, right = ctrl.wheel_speeds(v, w)
            assert max(abs(left[0]), abs(right[0])) <= LIMITS.max_wheel_speed + 1e-9
            lab.set_wheel_speeds(left, right)
            lab.step(substeps)
            measured.append(lab.velocities(lab.poses()[:, 2])[0])
    measured = np.array(measured)
    assert not lab.contacts()
    assert np.abs(measured[:, 1]).max() <= LIMITS.max_angular * 1.05
    assert measured[:, 0].max() <= LIMITS.max_linear * 1.02
    # Commands never reverse (asserted above); turning in place with the centre of mass ahead of the
    # axle lets the axle's centre drift back by a centimetre or two per second, no more.
    assert measured[:, 0].min() >= -0.03


@pytest.mark.parametrize(("n_robots", "cell_size"), [(2, 0.8), (3, 0.9), (4, 0.75), (4, 1.2)])
def test_lab_compiles_with_prefixed_robots_and_steps(n_robots: int, cell_size: float) -> None:
    lab = Lab(LabConfig(n_robots=n_robots, cell_size=cell_size))
    model = lab.model
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.nu == 2 * n_robots
    for name in lab.names:
        for part in ("left_wheel", "right_wheel"):
            assert model.actuator(f"{name}/{part}").trnid[0] == model.joint(f"{name}/{part}").id
        assert model.geom(f"{name}/hull").size[0] == pytest.approx(0.171)
    # each robot's marker keeps its own colour: attach copied one fresh spec per robot
    colours = {tuple(model.mat_rgba[model.material(f"{n}/marker").id]) for n in lab.names}
    assert len(colours) == n_robots
    walls = sum(model.geom(g).name.startswith("wall_") for g in range(model.ngeom))
    assert walls == 6 + 4  # the six blocks beside the bridge, and the four sides of the fence
    rng = np.random.default_rng(3)
    for _ in range(20):
        lab.set_wheel_speeds(*rng.uniform(-2.0, 2.0, (2, n_robots)))
        lab.step(10)
    assert not lab.warnings()
    assert np.abs(lab.positions3()[:, 2]).max() < 0.005


@pytest.mark.parametrize(("cell_size", "origin"), [(0.8, (0.0, 0.0)), (0.9, (1.5, -2.0))])
def test_wall_clearance_is_the_compiled_models_distance(cell_size: float, origin: tuple[float, float]) -> None:
    """The clearances a run is judged on (``safety.wall_rects``) are MuJoCo's own hull-to-wall distances."""
    lab = Lab(LabConfig(n_robots=1, cell_size=cell_size, origin=origin))
    model, data, layout = lab.model, lab.data, lab.config.layout
    hull = model.geom("red/hull").id
    walls = np.flatnonzero(lab.geom_is_wall)
    rects = wall_rects(model)
    np.testing.assert_array_equal(lab_wall_rects(layout), rects)  # the lab built for a layout alone: the same walls
    assert len(rects) == len(walls)  # every wall block and fence side, nothing else
    _, centres = layout.cell_centres()
    offsets = 0.3 * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [-1, -1], [0.5, -1]])
    signs = set()
    for xy in (centres[:, None, :] + offsets[None]).reshape(-1, 2):  # every cell, centre and out towards its sides
        lab.reset(np.array([[*xy, 0.7]]))
        compiled = min(mujoco.mj_geomDistance(model, data, hull, int(g), 10.0, None) for g in walls)
        # exact when clear; MuJoCo finds a penetration's depth iteratively, to about 1e-7 m
        tolerance = 1e-9 if compiled >= 0 else 1e-6
        assert wall_clearance(xy[None], rects, lab.hull_radius)[0] == pytest.approx(compiled, abs=tolerance), xy
        signs.add(compiled >= 0)
    assert signs == {True, False}  # shells clear of every wall, and shells into a wall block or the fence


def test_robot_spec_is_fresh_each_time() -> None:
    a, b = build_robot_spec(colour="red"), build_robot_spec(colour="blue")
    a.material("marker").rgba = [0.0, 0.0, 0.0, 1.0]  # changing one spec leaves the next one as built
    assert tuple(build_robot_spec(colour="red").material("marker").rgba) != (0.0, 0.0, 0.0, 1.0)
    assert tuple(a.material("marker").rgba) != tuple(b.material("marker").rgba)
    assert ROBOT_XML.is_file()


def test_exported_lab_xml_compiles() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODELS / "switch_lab" / "switch_lab.xml"))
    assert model.nu == 8 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_exported_lab_xml_is_current() -> None:
    """The committed XML is the tested MuJoCo's export (each release writes MJCF its own way)."""
    note = mujoco_version_note()
    if note is not None:
        pytest.skip(note)
    path = MODELS / "switch_lab" / "switch_lab.xml"
    assert path.read_text(encoding="utf-8") == build_lab_spec(LabConfig()).to_xml()


def test_the_tested_mujoco_is_the_pinned_one() -> None:
    pins = dict(line.split("==") for line in (MODELS.parent / "constraints.txt").read_text().splitlines()
                if "==" in line and not line.startswith("#"))
    assert pins["mujoco"] == TESTED_MUJOCO
    assert (mujoco_version_note() is None) == (mujoco.__version__ == TESTED_MUJOCO)
    if mujoco.__version__ != TESTED_MUJOCO:
        assert TESTED_MUJOCO in mujoco_version_note() and mujoco.__version__ in mujoco_version_note()


def test_models_are_packaged_as_gvdn_models() -> None:
    """models/ is installed as the package gvdn_models, so a non-editable install finds the MJCF files."""
    root = MODELS.parent
    assert MODELS_DIR.resolve() == MODELS.resolve()  # the editable install maps gvdn_models to models/
    setuptools = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert setuptools["package-dir"]["gvdn_models"] == "models"
    listed = set(setuptools["packages"])
    on_disk = {".".join(p.parent.relative_to(root).parts) for top in ("gvdn", "gvdn_lab", "sim2real")
               for p in (root / top).rglob("__init__.py")}
    on_disk |= {"gvdn_models." + p.name for p in MODELS.iterdir() if p.is_dir() and not p.name.startswith("_")}
    assert on_disk | {"gvdn_models"} == listed, "pyproject.toml's packages must list every package folder"
    data = setuptools["package-data"]
    for path in MODELS.rglob("*"):
        if path.is_file() and path.suffix in (".xml", ".md", ".stl", ".obj", ".png"):
            package = "gvdn_models." + path.parent.name
            assert path.suffix in {Path(g).suffix for g in data.get(package, [])}, f"{path} is not package data"


@pytest.mark.parametrize(("cell_size", "origin"), [(0.8, (0.0, 0.0)), (0.9, (1.5, -2.0))])
def test_a_pose_beyond_the_fence_is_never_clear_of_it(cell_size: float, origin: tuple[float, float]) -> None:
    """A reported pose past the thin fence (a localization jump, a wrong map frame) counts as inside a wall."""
    lab = Lab(LabConfig(n_robots=1, cell_size=cell_size, origin=origin))
    rects, (lo, hi) = wall_rects(lab.model), lab.config.layout.extent()
    mid = (lo + hi) / 2
    beyond = [(mid[0], hi[1] + d) for d in (0.06, 0.25, 1.0, 5.0)] + [(lo[0] - d, mid[1]) for d in (0.3, 2.0)]
    beyond += [(hi[0] + 0.5, hi[1] + 0.5), (lo[0] - 3.0, lo[1] - 3.0), (hi[0] + 0.1, lo[1] - 0.1)]
    clearance = wall_clearance(np.array(beyond), rects, lab.hull_radius)
    assert (clearance <= -lab.hull_radius + 1e-9).all(), dict(zip(beyond, clearance, strict=True))


def test_each_shared_fact_is_defined_once() -> None:
    """The robot's radius is the MJCF hull's; the configs' defaults are the facts; no module but
    gvdn_lab/facts.py spells the shell's figures as numbers."""
    import io
    import tokenize

    from gvdn_lab import facts
    from gvdn_lab.executor import ExecutorConfig
    from gvdn_lab.layout import GridLayout
    from sim2real.rollout import RolloutConfig

    model = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    assert model.geom("hull").size[0] == pytest.approx(facts.ROBOT_RADIUS, abs=1e-12)
    assert ExecutorConfig().radius == facts.ROBOT_RADIUS
    assert ExecutorConfig().min_clearance == RolloutConfig().min_clearance == facts.DEFAULT_MIN_CLEARANCE
    assert LabConfig().cell_size == GridLayout().cell_size == facts.DEFAULT_CELL_SIZE
    passable = round(2 * (facts.ROBOT_RADIUS + facts.DEFAULT_MIN_CLEARANCE), 3)
    shell = {facts.ROBOT_RADIUS, 2 * facts.ROBOT_RADIUS, passable}
    stray = []
    for path in sorted([*(MODELS.parent / "sim2real").rglob("*.py"), *(MODELS.parent / "gvdn_lab").rglob("*.py")]):
        if path.name == "facts.py":
            continue
        for tok in tokenize.generate_tokens(io.StringIO(path.read_text(encoding="utf-8")).readline):
            if tok.type == tokenize.NUMBER and "." in tok.string and float(tok.string.replace("_", "")) in shell:
                stray.append(f"{path.name}:{tok.start[0]} {tok.string}")
    assert not stray, f"the shell's figures belong in gvdn_lab/facts.py: {stray}"
