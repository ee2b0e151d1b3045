"""The lab's robots through ROS 2, with a deadline on every wait: nav2's ``navigate_to_pose`` action through rclpy's
own ``ActionClient``, AMCL's pose and services, the lifecycle nodes' ``get_state``; one executor spins every
robot's node, so one short spin serves the fleet.

Why not nav2_simple_commander's ``BasicNavigator``: its ``goToPose`` waits for the action server for ever and
then for the goal's answer with no timeout, ``cancelTask`` waits for the cancel's answer with no timeout, and
with rclpy's signal handlers off (below) a signal is seen only when such a wait returns, which with a dead
nav2 is never; ``setInitialPose`` publishes a zero covariance, and AMCL with every particle on one point
believes that pose for good. Here nothing waits longer than a spin (``RunnerConfig.period``):

- a goal nav2 does not answer within ``answer_timeout``, or that gets no feedback for ``feedback_timeout``
  while it executes (nav2 sends feedback at its behaviour tree's rate), names the robot's nav2 as dead or
  hung (``faults``), and the run aborts;
- each robot's ``amcl_pose`` (latched: transient local, depth 1) is kept fresh: AMCL publishes only on a
  filter update (0.25 m or 0.2 rad of motion), so a driving robot whose pose is older than a second (a standing
  one: ten seconds) is asked for a no-motion update (``request_nomotion_update``, which updates the filter with
  the odometry since the last one). A pose's age, by its arrival and by its header stamp, is what the runner's
  watchdog reads;
- the initial pose is what a person clicking RViz's 2D Pose Estimate sends (0.5 m and pi/12 rad of
  standard deviation), then AMCL is asked for no-motion updates until its estimate settles, so the
  preflight checks where AMCL found the robot, not the pose it was told;
- rclpy's own signal handlers are not installed (``gvdn_lab.stop`` handles SIGINT, SIGTERM and SIGHUP), so
  ROS is still up to cancel every goal.

API used, in both Humble and Jazzy: rclpy's ``init(signal_handler_options=)``, ``ok``, ``shutdown``,
``node.Node``, ``executors.SingleThreadedExecutor``, ``action.ActionClient`` (``server_is_ready``,
``send_goal_async``, the goal handle's ``accepted``, ``get_result_async``, ``cancel_goal_async``),
``Node.create_subscription``, ``create_publisher``, ``create_client`` (``service_is_ready``, ``call_async``),
``qos``; nav2_msgs' ``NavigateToPose``; action_msgs' ``GoalStatus``; lifecycle_msgs' ``GetState``; std_srvs'
``Empty``; geometry_msgs' ``PoseStamped`` and ``PoseWithCovarianceStamped``.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Generator, Mapping
from dataclasses import dataclass
from typing import Any

from gvdn_lab.errors import GvdnError
from gvdn_lab.executor import ACTIVE, FAILED, IDLE, SUCCEEDED
from gvdn_lab.geometry import position_sigma
from gvdn_lab.runner import RVIZ_SIGMA_XY, RVIZ_SIGMA_YAW, RunnerConfig
from gvdn_lab.stop import StopSignals

REFRESH, IDLE_REFRESH = 1.0, 10.0
"""s: a driving robot whose amcl_pose is older than ``REFRESH`` (a standing one: ``IDLE_REFRESH``) is asked for a
no-motion update. Each forced update resamples AMCL's particles without motion noise: asked every second for a
robot that stands for minutes, they would collapse the cloud into false confidence."""
CANCEL_REFUSED = (1, 2)
"""action_msgs/CancelGoal's ERROR_REJECTED and ERROR_UNKNOWN_GOAL_ID: the goal was not cancelled."""
STALLED = 1.0
"""s between two spins beyond which the runner itself was stalled: nav2's silence is counted from then."""
SETTLED_SPREAD, SETTLED_UPDATES = 0.02, 3
"""AMCL counts as settled once its last ``SETTLED_UPDATES`` estimates lie within this many metres."""
Pending = Generator[None, None, "str | None"]
"""A robot's bring-up step: yields while it waits (the fleet spins meanwhile), returns its problem or None."""


def import_ros() -> dict[str, Any]:
    """The ROS 2 modules the runner uses; a one-line error where they are not importable."""
    try:
        import rclpy
        from action_msgs.msg import GoalStatus
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from lifecycle_msgs.srv import GetState
        from nav2_msgs.action import NavigateToPose
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import Empty
    except ImportError as exc:
        raise GvdnError(f"ROS 2 is not importable here ({exc}): run on the lab's machine after "
                        "'source /opt/ros/<distro>/setup.bash', or use --dry-run") from None
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    return {"rclpy": rclpy, "Node": Node, "Executor": SingleThreadedExecutor, "ActionClient": ActionClient,
            "NavigateToPose": NavigateToPose, "GoalStatus": GoalStatus, "PoseStamped": PoseStamped,
            "PoseWithCovarianceStamped": PoseWithCovarianceStamped, "GetState": GetState, "Empty": Empty,
            "latched": latched, "no_signal_handlers": SignalHandlerOptions.NO}


def _stamp(node: Any) -> Any:
    return node.get_clock().now().to_msg()


def _quaternion_z_w(yaw: float) -> tuple[float, float]:
    return math.sin(yaw / 2), math.cos(yaw / 2)


@dataclass
class _Goal:
    """One goal sent to nav2, through its answers."""

    sent: float
    send: Any
    """Future of the goal handle."""
    handle: Any = None
    result: Any = None
    """Future of the result, once accepted."""
    cancel: Any = None
    """Future of the cancel's answer, once asked."""
    cancel_asked: float | None = None
    feedback_at: float = math.nan
    ended: bool = False


class Nav2Robot:
    """One robot: its node's navigate_to_pose client, amcl_pose, initialpose and services; a ``Navigator``."""

    def __init__(self, ros: Mapping[str, Any], node: Any, robot: str, namespace: str, frame: str,
                 config: RunnerConfig) -> None:
        self.ros, self.node, self.robot, self.frame, self.config = ros, node, robot, frame, config
        self.namespace = namespace.strip("/")
        self.action = ros["ActionClient"](node, ros["NavigateToPose"], "navigate_to_pose")
        self.initialpose = node.create_publisher(ros["PoseWithCovarianceStamped"], "initialpose", 10)
        self.nomotion = node.create_client(ros["Empty"], "request_nomotion_update")
        self.states = {name: node.create_client(ros["GetState"], f"{name}/get_state") for name in ("bt_navigator",
                                                                                                   "amcl")}
        node.create_subscription(ros["PoseWithCovarianceStamped"], "amcl_pose", self._on_pose, ros["latched"])
        self.xy_yaw, self.sigma = (math.nan, math.nan, math.nan), math.inf
        self.received, self.arrived, self.stamp = 0, -math.inf, math.nan  # poses taken; monotonic; stamp (s)
        self.offset = math.inf  # the smallest (ROS time at arrival - stamp) seen: the clocks' offset plus delay
        self.goal: _Goal | None = None
        self.stopping: list[_Goal] = []  # goals cancelled, until nav2 confirms
        self.asked: tuple[Any, float] | None = None  # the outstanding no-motion update request
        self.fault: str | None = None
        self.problem: str | None = None
        self.initial_pose_given = False
        self.prior: tuple[float, float] | None = None  # AMCL's pose before the initial pose was sent

    # -- what arrives ----------------------------------------------------------------------------------------
    def _on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.xy_yaw = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        self.sigma = position_sigma(msg.pose.covariance)
        self.received += 1
        self.arrived = time.monotonic()
        self.stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.offset = min(self.offset, self._ros_now() - self.stamp)

    def _on_feedback(self, goal: _Goal) -> Any:
        def callback(message: Any) -> None:
            goal.feedback_at = time.monotonic()
        return callback

    def _ros_now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    # -- the Navigator protocol ------------------------------------------------------------------------------
    def go_to(self, x: float, y: float, yaw: float) -> None:
        if self.goal is not None:  # nav2 preempts it with the new goal; still confirmed as stopped
            self.stopping.append(self.goal)
        goal = self.ros["NavigateToPose"].Goal()
        goal.pose = self.pose_stamped(x, y, yaw)
        now = time.monotonic()
        self.goal = _Goal(sent=now, send=None, feedback_at=now)
        self.goal.send = self.action.send_goal_async(goal, feedback_callback=self._on_feedback(self.goal))

    def status(self) -> str:
        g = self.goal
        if g is None:
            return IDLE
        if g.handle is None:
            if not g.send.done():
                return ACTIVE
            g.handle = g.send.result()
            if g.handle is None or not g.handle.accepted:
                self.goal = None
                return FAILED  # rejected
            g.result, g.feedback_at = g.handle.get_result_async(), time.monotonic()
        if not g.result.done():
            return ACTIVE
        self.goal, g.ended = None, True
        answer = g.result.result()
        if answer is None or answer.status != self.ros["GoalStatus"].STATUS_SUCCEEDED:
            return FAILED
        self.request_pose(force=True)  # AMCL publishes the pose the robot stopped at
        return SUCCEEDED

    def cancel(self) -> None:
        if self.goal is not None:
            self.stopping.append(self.goal)
            self.goal = None
        self._cancel_stopping()

    def pose(self) -> tuple[float, float, float]:
        return self.xy_yaw

    def uncertainty(self) -> float:
        return self.sigma

    def pose_age(self) -> float:
        """s since the robot's pose was new: the larger of its age by arrival and by its header stamp (against the
        clocks' offset seen so far, so two machines' clocks need not agree)."""
        if not self.received:
            return math.inf
        by_stamp = self._ros_now() - self.stamp - self.offset
        return max(time.monotonic() - self.arrived, by_stamp)

    def ready(self) -> str | None:
        if self.problem:
            return self.problem
        if not math.isfinite(self.xy_yaw[0]):
            return (f"no pose on /{self.namespace}/amcl_pose: AMCL publishes none until it has an initial pose "
                    "(RViz's 2D Pose Estimate, or --set-initial-pose)")
        return None

    # -- kept up between spins -------------------------------------------------------------------------------
    def watch(self, heard_since: float = -math.inf) -> None:
        """After a spin: cancels owed, a fresh pose asked for, nav2's silence named (``fault``); silence counts
        from ``heard_since`` at the earliest (when the runner itself was stalled, nothing could be heard)."""
        self._cancel_stopping()
        self.request_pose()
        g, now, cfg = self.goal, time.monotonic(), self.config
        if g is None or self.fault:
            return
        sent, heard = max(g.sent, heard_since), max(g.feedback_at, heard_since)
        silent = None
        if g.handle is None and now - sent > cfg.answer_timeout:
            silent = f"no answer from /{self.namespace}/navigate_to_pose to a goal for {now - sent:.1f} s"
        elif g.handle is not None and now - heard > cfg.feedback_timeout:
            silent = (f"no feedback from /{self.namespace}/navigate_to_pose for {now - heard:.1f} s while it "
                      "drives")
        if silent:
            gone = "" if self.action.server_is_ready() else ", its navigate_to_pose server is gone"
            self.fault = f"{silent}{gone} (its nav2 is dead or hung)"

    def _cancel_stopping(self) -> None:
        self.stopping = [g for g in self.stopping if not (g.handle is not None and not g.handle.accepted) and not (
            g.result is not None and g.result.done() and not (g.cancel is not None and g.cancel.done()))]
        for g in self.stopping:
            if g.result is not None and g.result.done():
                g.ended = True  # its result is in: nothing to cancel
            if g.handle is None and g.send is not None and g.send.done():
                g.handle = g.send.result()  # answered only now: cancel it, and hear how it ends
                if g.handle is not None and g.handle.accepted:
                    g.result = g.handle.get_result_async()
            if g.cancel is None and g.handle is not None and g.handle.accepted and not g.ended:
                g.cancel, g.cancel_asked = g.handle.cancel_goal_async(), time.monotonic()

    def stop_state(self) -> str | None:
        """None once every goal cancelled has ended (its result is in: cancelled, aborted or succeeded) or was
        never accepted, else what is not confirmed. An accepted cancel is not yet a stop: nav2 answers it while
        the goal is still cancelling."""
        waiting = []
        for g in self.stopping:
            refused = g.cancel is not None and g.cancel.done() and getattr(
                g.cancel.result(), "return_code", 1) in CANCEL_REFUSED
            if g.ended or (g.result is not None and g.result.done()):
                if refused:  # it ended all the same: where nav2 took it, not where the runner stopped it
                    waiting.append("stopped only at its goal: nav2 refused to cancel it")
                continue
            if g.handle is not None and not g.handle.accepted:
                continue  # rejected: it never drove
            if g.handle is None:
                waiting.append("its goal was never answered")
            elif g.cancel is None or not g.cancel.done():
                waiting.append("its cancel was not answered")
            elif refused:
                waiting.append(f"nav2 refused to cancel its goal (code {g.cancel.result().return_code})")
            else:
                waiting.append("its goal did not end after nav2 accepted the cancel")
        return "; ".join(sorted(set(waiting))) or None

    def request_pose(self, *, force: bool = False) -> None:
        """Ask AMCL for a no-motion update when the pose is older than ``REFRESH`` (or ``force``), one at a time
        (a request unanswered for ``answer_timeout`` is given up)."""
        now = time.monotonic()
        if self.asked is not None:
            future, at = self.asked
            if not future.done() and now - at < self.config.answer_timeout:
                return
            self.asked = None
        every = REFRESH if self.goal is not None else IDLE_REFRESH
        if (force or now - self.arrived > every) and self.nomotion.service_is_ready():
            self.asked = (self.nomotion.call_async(self.ros["Empty"].Request()), now)

    def pose_stamped(self, x: float, y: float, yaw: float) -> Any:
        """A ``PoseStamped`` at map-frame x, y (m) facing ``yaw`` (rad), stamped now."""
        pose = self.ros["PoseStamped"]()
        pose.header.frame_id, pose.header.stamp = self.frame, _stamp(self.node)
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.z, pose.pose.orientation.w = _quaternion_z_w(yaw)
        return pose

    # -- bring-up steps (generators: the fleet runs every robot's at once) ----------------------------------
    def await_server(self, deadline: float) -> Pending:
        while not self.action.server_is_ready():
            if time.monotonic() > deadline:
                return f"no navigate_to_pose action server in /{self.namespace} (is nav2 running there?)"
            yield
        return None

    def await_active(self, name: str, deadline: float) -> Pending:
        """None once the lifecycle node ``name`` in the robot's namespace reports the state active."""
        client, label = self.states[name], None
        while True:
            if not client.service_is_ready():
                if time.monotonic() > deadline:
                    return f"{name} in /{self.namespace} is not active (no answer to get_state in time)"
                yield
                continue
            asked = time.monotonic()
            future = client.call_async(self.ros["GetState"].Request())
            while not future.done() and time.monotonic() - asked < self.config.answer_timeout:
                yield
            if future.done() and future.result() is not None:
                label = future.result().current_state.label
                if label == "active":
                    return None
            if time.monotonic() > deadline:
                return (f"{name} in /{self.namespace} is {label}, not active" if label else
                        f"{name} in /{self.namespace} is not active (no answer to get_state in time)")
            pause = time.monotonic() + 0.2
            while time.monotonic() < pause:
                yield

    def await_fresh_pose(self) -> Pending:
        """A pose AMCL published after answering a no-motion update asked now (a latched pose may be hours old, and
        discovery may deliver it late); without one, what is wrong (no pose at all: ``ready`` names it)."""
        start = time.monotonic()
        end = start + self.config.answer_timeout  # its own bound: nav2 was found active within the preflight's
        future, before = None, self.received
        while time.monotonic() < end:
            if future is None:
                before = self.received
                self.request_pose(force=True)  # the one outstanding request, made now or already made
                future = self.asked[0] if self.asked is not None else None  # None: the service is not up yet
            elif future.done() and self.received > before:
                return None  # answered, and a pose published since it was asked
            yield
        if not math.isfinite(self.xy_yaw[0]):
            return None
        return (f"AMCL in /{self.namespace} published no pose after a no-motion update within {end - start:.1f} s: "
                "its last pose may be old (is AMCL running there?)")

    def give_initial_pose(self, x: float, y: float, yaw: float, deadline: float) -> Pending:
        """Send the start pose as RViz does (again each second until AMCL has taken it: a publish before discovery
        is lost), then no-motion updates until AMCL's estimate settles; the preflight then checks where AMCL
        found the robot."""
        self.initial_pose_given = True
        msg = self.ros["PoseWithCovarianceStamped"]()
        msg.header.frame_id = self.frame
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = _quaternion_z_w(yaw)
        cov = [0.0] * 36
        cov[0] = cov[7] = RVIZ_SIGMA_XY ** 2
        cov[35] = RVIZ_SIGMA_YAW ** 2
        msg.pose.covariance = cov
        taken, next_send, seen = False, 0.0, self.received
        while not taken:
            now = time.monotonic()
            if now > deadline:
                return f"AMCL in /{self.namespace} did not take the initial pose ({x:.2f}, {y:.2f}) in time"
            if now >= next_send:
                msg.header.stamp = _stamp(self.node)
                self.initialpose.publish(msg)
                next_send, seen = now + 1.0, self.received
            # AMCL answers an initial pose with its filter reset around it: as wide as the covariance sent
            taken = self.received > seen and self.sigma >= RVIZ_SIGMA_XY / 2
            yield
        estimates: list[tuple[float, float, float]] = []
        while True:
            if time.monotonic() > deadline:
                spread = _spread(estimates[-SETTLED_UPDATES:])
                return (f"AMCL in /{self.namespace} did not settle after its initial pose in time (sigma "
                        f"{self.sigma:.3f} m, its last estimates {spread:.3f} m apart)")
            seen = self.received
            self.request_pose(force=True)
            while self.received == seen and time.monotonic() <= deadline:
                yield
            estimates.append((self.xy_yaw[0], self.xy_yaw[1], self.sigma))
            last = estimates[-SETTLED_UPDATES:]
            if len(last) == SETTLED_UPDATES and _spread(last) < SETTLED_SPREAD and \
                    max(e[2] for e in last) - min(e[2] for e in last) < SETTLED_SPREAD / 2:
                return None


def _spread(estimates: list[tuple[float, float, float]]) -> float:
    """The largest distance (m) between two of the estimates."""
    return max((math.hypot(a[0] - b[0], a[1] - b[1]) for a in estimates for b in estimates), default=math.inf)


class Ros2Fleet:
    """Every robot of a schedule on ROS 2: ``rclpy.init`` without its signal handlers, one node per robot
    (``gvdn_<robot>`` in its namespace), one executor for all. ``bring_up`` checks every robot at once (nav2's
    server, its lifecycle nodes active, a fresh or initial pose) within ``config.nav2_timeout``."""

    def __init__(self, schedule: Mapping[str, Any], config: RunnerConfig, stop: StopSignals | None = None) -> None:
        self.ros, self.config, self.stop = import_ros(), config, stop or StopSignals()
        rclpy = self.ros["rclpy"]
        rclpy.init(signal_handler_options=self.ros["no_signal_handlers"])  # signals are gvdn_lab.stop's
        self.executor = self.ros["Executor"]()
        self.robots: dict[str, Nav2Robot] = {}
        self.last_spin, self.heard_since = time.monotonic(), -math.inf
        try:
            for name, doc in schedule["robots"].items():
                namespace = str(doc["namespace"]).strip("/")
                node = self.ros["Node"](f"gvdn_{name}", namespace=namespace)
                self.executor.add_node(node)
                frame = str(doc["start"]["frame"])  # FRAME_ID: checked
                self.robots[name] = Nav2Robot(self.ros, node, name, namespace, frame, config)
        except BaseException:
            self.shutdown()
            raise

    def bring_up(self, schedule: Mapping[str, Any], *, set_initial_pose: bool) -> None:
        """Each robot's problem (``Nav2Robot.problem``) after its checks, all run at once."""
        deadline = time.monotonic() + self.config.nav2_timeout

        def steps(name: str, robot: Nav2Robot) -> Pending:
            problem = yield from robot.await_server(deadline)
            for node in ("bt_navigator", "amcl"):
                problem = problem or (yield from robot.await_active(node, deadline))
            if problem:
                return problem
            start = schedule["robots"][name]["start"]
            if set_initial_pose:
                yield from robot.await_fresh_pose()  # where AMCL has it now, if anywhere
                robot.prior = (robot.xy_yaw[0], robot.xy_yaw[1]) if math.isfinite(robot.xy_yaw[0]) else None
                return (yield from robot.give_initial_pose(float(start["x"]), float(start["y"]), float(start["yaw"]),
                                                           deadline))
            return (yield from robot.await_fresh_pose())

        running = {name: steps(name, robot) for name, robot in self.robots.items()}
        while running:
            for name, step in list(running.items()):
                try:
                    next(step)
                except StopIteration as done:
                    self.robots[name].problem = done.value
                    del running[name]
            self.sleep(0.02)

    def sleep(self, seconds: float) -> None:
        """Spin every robot's node for ``seconds`` (never longer than a stop signal's next check), then keep each
        robot up (``Nav2Robot.watch``)."""
        start = time.monotonic()
        if start - self.last_spin > STALLED:  # this process was stopped or starved: what nav2 said is still queued
            self.heard_since = start
        end = start + seconds
        while True:
            self.stop.check()
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.05))
        self.last_spin = time.monotonic()
        for robot in self.robots.values():
            robot.watch(self.heard_since)

    def faults(self) -> dict[str, str]:
        """The robots whose nav2 is dead or hung, and why."""
        return {name: robot.fault for name, robot in self.robots.items() if robot.fault}

    def halt(self, bound: float) -> dict[str, str]:
        """Cancel every goal and wait at most ``bound`` s for nav2 to confirm; each robot's state: ``stopped``, or
        what was not confirmed (the operator must stop that robot by hand)."""
        for robot in self.robots.values():
            with contextlib.suppress(Exception):
                robot.cancel()
        end = time.monotonic() + bound
        while time.monotonic() < end and any(r.stop_state() for r in self.robots.values()):
            try:
                self.executor.spin_once(timeout_sec=0.05)
                for robot in self.robots.values():
                    robot._cancel_stopping()
            except Exception:
                time.sleep(0.05)
        return {name: robot.stop_state() or "stopped" for name, robot in self.robots.items()}


    def shutdown(self) -> None:
        """Destroy the nodes and shut rclpy down (safe to call twice)."""
        for robot in self.robots.values():
            with contextlib.suppress(Exception):  # shutting down: nothing more to do for it
                robot.action.destroy()
                self.executor.remove_node(robot.node)
                robot.node.destroy_node()
        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=1.0)
        self.robots = {}
        rclpy = self.ros["rclpy"]
        if rclpy.ok():
            rclpy.shutdown()
