"""The release rule with confidence (``gvdn_lab.adg.has_left``) and the error budget (``gvdn_lab.budget``):
a waiter goes only when the leaver's move is done and it is confirmed clear; a plan whose side-by-side
robots cannot be kept apart is refused before anything moves."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gvdn import load_policy
from gvdn.errors import GvdnError
from gvdn_lab.adg import Dwell, build_graph, has_left
from gvdn_lab.budget import ErrorBudget, check_error_budget
from gvdn_lab.error_model import ErrorModel
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.geometry import position_sigma
from gvdn_lab.layout import GridLayout
from sim2real.disturbances import LEVELS, Disturbances
from sim2real.judge import attribute
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, _Execution, error_budget, run_rollout
from sim2real.safety import Interval

WORSE_THAN_HARSH = Disturbances(loc_bias=0.12, loc_noise=0.03, yaw_noise=0.1, calibration_error=0.05)
PRESETS = [f"fig2{c}" for c in "abcdefghi"]


# --- the rule --------------------------------------------------------------------------------------------
def _left(leaver: tuple[float, float], *, done: bool = True, sigma: float = 0.0) -> bool:
    """A waiter at (-0.8, 0) enters the cell at the origin; the leaver stands at ``leaver``."""
    return has_left(np.array(leaver), np.array([-0.8, 0.0]), np.zeros(2), leaver_done=done, cell_size=0.8,
                    radius=ROBOT_RADIUS, margin=0.05, sigma=sigma)


def test_a_leaver_counts_only_once_its_move_is_done() -> None:
    assert _left((0.8, 0.0))
    assert not _left((0.8, 0.0), done=False)  # far enough, but its move is not completed
    assert not _left((3.0, 0.0), done=False)


def test_a_leaver_must_be_clear_by_the_margin_plus_three_sigma() -> None:
    gap = 0.7 - 2 * ROBOT_RADIUS  # 0.358 m between the shells at the end of the waiter's path
    assert _left((0.7, 0.0), sigma=(gap - 0.05) / 3 - 1e-6)
    assert not _left((0.7, 0.0), sigma=(gap - 0.05) / 3 + 1e-6)
    assert not _left((0.7, 0.0), sigma=math.inf)  # no covariance yet: never confirmed


def test_a_leaver_must_be_out_of_the_cell_by_three_of_its_own_sigmas() -> None:
    at = 0.4 + ROBOT_RADIUS + 0.06  # out of the cell by 0.06 m, far from the waiter's path at (-0.8, 0) -> (0, 0)
    args = dict(leaver_done=True, cell_size=0.8, radius=ROBOT_RADIUS, margin=0.05)
    assert has_left(np.array([at, 0.0]), np.array([-0.8, 0.0]), np.zeros(2), leaver_sigma=0.0199, **args)
    assert not has_left(np.array([at, 0.0]), np.array([-0.8, 0.0]), np.zeros(2), leaver_sigma=0.0201, **args)
    assert not has_left(np.array([at - 0.07, 0.0]), np.array([-0.8, 0.0]), np.zeros(2), **args)  # overlaps it


def test_a_confirmation_counts_once_it_has_held_for_the_dwell_without_a_break() -> None:
    dwell = Dwell(0.5)
    assert not dwell.held("k", True, 0.0) and not dwell.held("k", True, 0.45)
    assert dwell.held("k", True, 0.5)
    assert not dwell.held("k", False, 0.55)  # one failed test starts it over
    assert not dwell.held("k", True, 0.6) and not dwell.held("k", True, 1.05) and dwell.held("k", True, 1.1)
    assert Dwell(0.0).held("j", True, 3.0) and not Dwell(0.0).held("j", False, 3.0)
    with pytest.raises(GvdnError, match="dwell"):
        Dwell(math.nan)


def test_the_whole_path_counts_not_only_the_cell() -> None:
    # beside the waiter's way in, out of the cell it enters, but 0.04 m from the path itself
    assert not _left((-0.65, 2 * ROBOT_RADIUS + 0.04))
    assert _left((-0.65, 2 * ROBOT_RADIUS + 0.06))


def test_position_sigma_is_the_larger_axis_of_the_covariance() -> None:
    cov = [0.0] * 36
    cov[0], cov[7] = 0.04**2, 0.01**2
    assert position_sigma(cov) == pytest.approx(0.04)
    cov[1] = cov[6] = 0.0003  # correlated: the ellipse's major axis is longer than either variance says
    assert position_sigma(cov) > 0.04
    assert position_sigma([math.nan] * 36) == math.inf


# --- the budget ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("graph", PRESETS)
def test_the_budget_holds_for_the_shipped_levels_and_both_controllers(graph: str) -> None:
    plan = play_grid(load_policy(graph))
    g = build_graph(plan.trace)
    for controller in ("create3", "tb4-nav2"):
        for name, level in LEVELS.items():
            verdict = error_budget(g, plan.trace[0], config=RolloutConfig(controller=controller, disturbances=level),
                                   layout=GridLayout(), radius=ROBOT_RADIUS)
            assert verdict.ok, (controller, name, verdict.describe())
        worse = error_budget(g, plan.trace[0], config=RolloutConfig(controller=controller,
                                                                     disturbances=WORSE_THAN_HARSH),
                             layout=GridLayout(), radius=ROBOT_RADIUS)
        assert not worse.ok


def test_the_budget_judges_the_plans_own_approach_directions() -> None:
    plan = play_grid(load_policy("fig2i"))
    g = build_graph(plan.trace)
    tight = check_error_budget(g, plan.trace[0], ErrorBudget(cell_size=0.8, errors=ErrorModel(goal_tolerance=0.25,
                                                                                              tracking=0.0)))
    # a robot stopped 0.25 m short beside another's way in: 0.8 - 0.25 - 2 r, not 0.8 - 2 x 0.25 - 2 r
    assert 0.8 - 0.25 - 2 * ROBOT_RADIUS - 0.03 < tight.clearance <= 0.8 - 0.25 - 2 * ROBOT_RADIUS + 1e-9
    assert "standing in" in tight.where and "driving" in tight.where


def test_a_failing_budget_is_one_line_with_the_numbers_and_what_to_change() -> None:
    plan = play_grid(load_policy("fig2i"))
    nav2 = RolloutConfig(controller="tb4-nav2", goal_tolerance=0.25, disturbances=LEVELS["harsh"])
    verdict = error_budget(build_graph(plan.trace), plan.trace[0], config=nav2, layout=GridLayout(),
                           radius=ROBOT_RADIUS)
    line = verdict.describe()
    assert not verdict.ok and "\n" not in line
    assert line.startswith("error budget fails: separation: ") and "m between shells" in line and "m needed" in line
    assert f"nav2's xy_goal_tolerance <= {verdict.max_tolerance:.3f} m (now 0.25 m)" in line
    fixed = error_budget(build_graph(plan.trace), plan.trace[0], layout=GridLayout(), radius=ROBOT_RADIUS,
                         config=RolloutConfig(controller="tb4-nav2", goal_tolerance=verdict.max_tolerance,
                                              disturbances=LEVELS["harsh"]))
    assert fixed.ok and 0.05 <= verdict.max_tolerance < 0.08  # the profile uses 0.05 m
    worse = error_budget(build_graph(plan.trace), plan.trace[0],
                         config=RolloutConfig(disturbances=WORSE_THAN_HARSH), layout=GridLayout(), radius=ROBOT_RADIUS)
    assert "sigma 0.133 m each" in worse.describe() and set(worse.failing) >= {"separation", "walls", "liveness"}


def _budget(disturbances: Disturbances, controller: str = "create3", graph: str = "fig2i", **config: object):
    plan = play_grid(load_policy(graph))
    return error_budget(build_graph(plan.trace), plan.trace[0], layout=GridLayout(), radius=ROBOT_RADIUS,
                        config=RolloutConfig(controller=controller, disturbances=disturbances, **config))


def test_the_budget_names_each_term_that_breaks_and_by_how_much() -> None:
    # each field alone, past the frontier, breaks its own term
    cases = {"walls": Disturbances(loc_bias=0.06),  # a standing Create 3 follows its bias into a wall
             "liveness": Disturbances(calibration_error=0.05),  # two robots' centres of one cell differ for good
             "heading": Disturbances(yaw_noise=0.6),  # 3 x 0.6 rad: past 90 degrees, a robot circles its goal
             "timing": Disturbances(slowdown=0.98)}  # a robot at 2 % of its speed takes minutes for a cell
    for term, disturbances in cases.items():
        verdict = _budget(disturbances)
        assert term in verdict.failing, (term, verdict.describe())
        failed = verdict.term(term)
        assert f"{term}: {failed.where}: " in verdict.describe()
    walls = _budget(cases["walls"]).term("walls")
    assert walls.value > walls.need and "tightest 0.219 m from a wall as planned" in walls.detail
    live = _budget(cases["liveness"]).term("liveness")
    assert live.value > 0.5 and "of runs stall, at most 3 % accepted" in live.detail


def test_white_noise_stops_a_robot_short_and_so_breaks_liveness_before_an_equal_slow_bias() -> None:
    # the same sigma: a slow bias drifts and so is confirmed in the end; white noise stops it short for good
    assert _budget(Disturbances(loc_bias=0.05), controller="tb4-nav2").term("liveness").holds
    assert not _budget(Disturbances(loc_noise=0.05), controller="tb4-nav2").term("liveness").holds
    # a bias that decorrelates within the dwell is white noise
    assert not _budget(Disturbances(loc_bias=0.05, loc_bias_tau=0.05), controller="tb4-nav2").term("liveness").holds


def test_the_walls_term_counts_both_walls_of_the_corridor_and_the_planned_distance() -> None:
    plan = play_grid(load_policy("fig2i"))
    model = ErrorModel(goal_tolerance=0.02, tracking=0.02, loc_bias=0.05)
    walls = check_error_budget(build_graph(plan.trace), plan.trace[0], ErrorBudget(cell_size=0.8, errors=model)).term(
        "walls")
    assert walls.holds and "tightest 0.219 m from a wall as planned" in walls.detail
    wider = check_error_budget(build_graph(plan.trace), plan.trace[0], ErrorBudget(cell_size=0.9, errors=model)).term(
        "walls")
    assert wider.value < walls.value / 10  # 5 cm more room each side: a far rarer excursion
    worse = _budget(Disturbances(loc_bias=0.06)).term("walls")
    assert not worse.holds and "of runs touch a wall, at most 0.5 % accepted" in worse.detail


def test_a_robot_placed_off_its_start_cell_counts_in_the_budget() -> None:
    plan = play_grid(load_policy("fig2i"))
    model = ErrorModel(goal_tolerance=0.05, tracking=0.04, loc_bias=0.02)
    placed = [check_error_budget(build_graph(plan.trace), plan.trace[0], ErrorBudget(
        cell_size=0.8, errors=model, start_offsets=(off, 0.0, 0.0, 0.0))).term("walls") for off in (0.0, 0.15, 0.2)]
    assert placed[0].value < 1e-6 < placed[1].value and not placed[2].holds  # red may stand 0.15-0.2 m nearer a wall
    assert placed[2].where == "red standing in (0, 1)" and "tightest 0.029 m from a wall as planned" in placed[2].detail


def test_heading_drift_is_the_pursuit_curves_and_a_right_angle_never_arrives() -> None:
    model = ErrorModel(goal_tolerance=0.02, tracking=0.0, heading=0.1)
    d = 0.3  # 3 sigma
    assert model.drift(0.8) == pytest.approx(0.8 * math.sin(d) * math.exp(-d / math.tan(d)))
    assert model.drift(0.8) == pytest.approx(0.8 * 0.3 / math.e, rel=0.1)  # small angles: L d / e
    # the spiral meets the tolerance circle tan(d) ln(L / tol) round from where it aimed
    assert model.stop_offset(0.8) == pytest.approx(0.02 * math.sin(math.tan(d) * math.log(0.8 / 0.02)))
    assert ErrorModel(goal_tolerance=0.02, tracking=0.0, heading=0.53).drift(0.8) == math.inf


def test_the_standard_levels_keep_their_stall_risk_low_and_the_certificate_is_printed() -> None:
    for controller in ("create3", "tb4-nav2"):
        for level in ("moderate", "harsh"):
            verdict = _budget(LEVELS[level], controller=controller)
            assert verdict.ok and verdict.term("liveness").value < 0.03
            assert verdict.certified >= verdict.budget.margin
            assert f"certified {verdict.certified:.3f} m apart at 3 sigma" in verdict.describe()


@pytest.mark.slow  # a subprocess and two rollouts: the full tier runs it
def test_rollout_refuses_a_failing_budget_unless_told_to_ignore_it(tmp_path) -> None:
    cmd = [sys.executable, "-m", "sim2real.cli", "--graph", "fig2a", "--controller", "tb4-nav2",
           "--goal-tolerance", "0.25", "--disturb", "harsh", "--no-record", "--quiet",
           "--report", str(tmp_path / "r.json")]
    refused = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.startswith("error: error budget fails")
    assert len(refused.stderr.strip().splitlines()) == 1 and not (tmp_path / "r.json").exists()
    with pytest.raises(GvdnError, match="--ignore-error-budget runs it anyway"):
        run_rollout(policy=load_policy("fig2a"), config=RolloutConfig(disturbances=WORSE_THAN_HARSH))
    report = run_rollout(policy=load_policy("fig2a"),
                         config=RolloutConfig(disturbances=WORSE_THAN_HARSH, ignore_error_budget=True, seed=1))
    assert report.error_budget["holds"] is False and report.error_budget["line"].startswith("error budget fails")


# --- the audit -------------------------------------------------------------------------------------------
def test_every_release_is_audited_on_the_true_poses_and_harsh_releases_none_into_an_occupied_cell() -> None:
    report = run_rollout(policy=load_policy("fig2i"), config=RolloutConfig(disturbances=LEVELS["harsh"], seed=3))
    waited = {(d["robot"], d["move"]) for d in report.dependencies}
    audited = {(m.robot, m.index) for m in report.moves if m.leaver_clearance is not None}
    assert audited == waited and report.completed
    assert report.overlapping_releases == 0 and report.summary()["overlapping_releases"] == 0
    assert min(m.leaver_clearance for m in report.moves if m.leaver_clearance is not None) > 0


def test_a_robot_robot_interval_is_attributed_to_a_released_move_or_to_adjacent_cells() -> None:
    plan = play_grid(load_policy("fig2i"))
    execution = _Execution(plan=plan, graph=build_graph(plan.trace), config=RolloutConfig(), layout=GridLayout(),
                           hooks=None, lab=None)
    execution.execute()
    run = execution.run
    dep = run.graph.edges[0]  # a move that waited for another robot to leave its cell
    waiter, leaver = run.names[dep.after.robot], run.names[dep.before.robot]
    released = run.records[(dep.after.robot, dep.after.index)].released
    iv = Interval(kind="robot-robot", who=[waiter, leaver], start=released + 0.1, end=released + 0.2, value=0.0,
                  position=[0.0, 0.0, 0.0])
    rec = run.records[(dep.after.robot, dep.after.index)]
    assert rec.leaver_clearance > 0  # the leaver was truly out: robots side by side, the budget's domain
    assert attribute(run, iv).startswith("adjacent cells, the dependency met: ")
    assert attribute(run, iv).endswith(f"; {waiter} was released after {leaver} had left {dep.cell} by "
                                       f"{rec.leaver_clearance:.3f} m")
    rec.leaver_clearance = -0.02  # as if released while the leaver's shell still overlapped the cell
    assert attribute(run, iv) == (f"released move: {waiter}'s move into {dep.cell} while {leaver}'s shell still "
                                  f"overlapped it by 0.020 m (released {released:.2f} s)")
    iv = Interval(kind="robot-robot", who=["red", "yellow"], start=0.5, end=0.6, value=0.0, position=[0.0, 0.0, 0.0])
    assert attribute(run, iv).startswith("adjacent cells, no dependency")


@pytest.mark.slow  # a subprocess: the full tier runs it
def test_the_readme_quotes_the_refusal_as_rollout_physics_prints_it(tmp_path) -> None:
    text = (Path(__file__).parents[1] / "sim2real" / "README.md").read_text()
    block = text.split("$ rollout-physics --controller tb4-nav2 --goal-tolerance 0.25 --disturb harsh\n")[1]
    quoted = block.split("\n")[0]
    printed = subprocess.run([sys.executable, "-m", "sim2real.cli", "--controller", "tb4-nav2", "--goal-tolerance",
                              "0.25", "--disturb", "harsh"], capture_output=True, text=True, cwd=tmp_path)
    assert printed.returncode == 2 and printed.stderr.strip() == quoted


def test_an_unknown_uncertainty_confirms_nothing() -> None:
    args = dict(leaver_done=True, cell_size=0.8, radius=ROBOT_RADIUS, margin=0.05, confidence=0.0)
    far = np.array([3.0, 0.0])
    assert has_left(far, np.array([-0.8, 0.0]), np.zeros(2), **args)
    assert not has_left(far, np.array([-0.8, 0.0]), np.zeros(2), leaver_sigma=math.inf, **args)
    assert not has_left(far, np.array([-0.8, 0.0]), np.zeros(2), sigma=math.nan, **args)


@pytest.mark.slow  # two rollouts: the full tier runs it
def test_a_rotated_map_frame_drives_the_same_robots() -> None:
    """Waypoint headings are in each robot's map frame: a rotated frame must not turn nav2's final heading."""
    from gvdn_lab.layout import parse_layout
    from sim2real.rollout import run_schedule
    from sim2real.schedule import build_schedule

    policy = load_policy("fig2a")
    plan = play_grid(policy)
    reports = []
    for layout in (GridLayout(), parse_layout({"cell_size": 0.8, "frame": {"rotation_deg": -90.0,
                                                                           "translation": [1.0, 2.0]}})):
        schedule = build_schedule(plan, layout, network=policy.network, graph_name="fig2a", policy_label="",
                                  policy_file=None)
        reports.append(run_schedule(schedule=schedule, config=RolloutConfig(controller="tb4-nav2")))
    plain, rotated = reports
    assert rotated.agrees and rotated.makespan == pytest.approx(plain.makespan, abs=0.2)
