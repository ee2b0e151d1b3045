"""The robots behind the stand-in ROS 2 API: one per namespace of the JSON file ``GVDN_STANDIN_WORLD``.

Each robot has a true pose and an AMCL estimate of it, and a nav2 that drives the *estimate* to each goal
(so a robot whose AMCL believes a wrong pose drives the whole plan that far off). What the real stack does
that a runner must survive is modelled, on the robot's time since its first accepted goal:

- nav2's ``navigate_to_pose`` answers a goal, a cancel or a result request 20 ms later, sends feedback every
  0.1 s while a goal executes, and answers nothing once it is dead (``"nav2_dies": s``: the server leaves the
  graph and the robot stops, as a Create 3 does without ``cmd_vel``) or hung (``"nav2_hangs": s``: the server
  is still listed, the robot drives on, nothing is answered, not even a cancel);
- ``"stall": m`` stops the robot that far short of its goal number ``"stall_goal"`` (default 0) with the goal
  left active and feedback still flowing (nav2 retrying its recoveries);
- AMCL publishes ``amcl_pose`` (latched) only on a filter update: 0.25 m or 0.2 rad of motion, or a
  ``request_nomotion_update``; it publishes nothing until it has a pose (``"localized": false``). An
  ``initialpose`` resets the filter around the pose given, as wide as its covariance says; each update then
  pulls the estimate towards the truth (when the particles cover it) and narrows it. A zero covariance puts
  every particle on one point: AMCL believes that pose for good (nav2's ``recovery_alpha`` defaults are 0).
  ``"amcl_dies": s`` stops AMCL (no pose, no service answers); ``"bias": [x, y]`` m is its estimate's error.
- ``"raise_after": s``: the next ``spin_once`` raises an ``RCLError``, once;
- ``"stamps_freeze": s``: every ``amcl_pose`` from then on carries the same header stamp (poses keep arriving,
  none is new).

Also ``"nav2": false`` (no nav2 at all), ``"active": false`` (lifecycle nodes inactive) and ``"reject": true``
(every goal rejected), ``"cancel_refused": true`` (every cancel rejected, the goal goes on) and
``"faults_from_start": true`` (the fault times count from the world's start, not the first goal). Every
request the runner makes and every goal's end is appended to the JSON-lines
file ``GVDN_STANDIN_LOG``.
"""

import json
import math
import os
import time

LATENCY, FEEDBACK_PERIOD, CANCEL_TIME = 0.02, 0.1, 0.1
UPDATE_MIN_D, UPDATE_MIN_A = 0.25, 0.2  # AMCL's defaults (nav2_amcl)
DISCOVERY = 0.3  # s: what a new publisher sends before its subscriber has matched is lost
_ROBOTS = {}


class Goal:
    def __init__(self, robot, x, y, yaw):
        self.robot, self.x, self.y, self.yaw = robot, x, y, yaw
        self.state = "sent"  # sent, executing, canceling, succeeded, canceled, aborted, rejected
        self.index, self.cancel_at = None, None


class Robot:
    def __init__(self, ns, doc):
        self.ns = ns
        self.x, self.y, self.yaw = float(doc["x"]), float(doc["y"]), float(doc.get("yaw", 0.0))
        self.speed, self.base_sigma = float(doc.get("speed", 1.0)), float(doc.get("sigma", 0.02))
        self.nav2, self.active = bool(doc.get("nav2", True)), bool(doc.get("active", True))
        self.reject = bool(doc.get("reject", False))
        self.cancel_refused = bool(doc.get("cancel_refused", False))
        self.from_start = bool(doc.get("faults_from_start", False))
        self.loaded = time.monotonic()
        self.faults = {k: float(doc[k]) for k in ("nav2_dies", "nav2_hangs", "amcl_dies", "raise_after",
                                                  "stamps_freeze") if k in doc}
        self.frozen = None
        self.stall, self.stall_goal = doc.get("stall"), int(doc.get("stall_goal", 0))
        bias = doc.get("bias", [0.0, 0.0])
        localized = bool(doc.get("localized", True))
        self.err = [float(bias[0]), float(bias[1])] if localized else None  # estimate - truth
        self.sigma = self.base_sigma if localized else None
        self.collapsed = False
        self.goals, self.current, self.accepted = [], None, 0
        self.first_goal = None
        self.last, self.at_update = time.monotonic(), (self.x, self.y, self.yaw)
        self.published, self.serial = None, 0
        self.raised = False
        if localized:
            self.publish()

    # -- what is alive ---------------------------------------------------------------------------------------
    def since_first_goal(self):
        """s on the faults' clock: since the first accepted goal (or, with ``"faults_from_start"``, since the world
        was loaded, so that a fault can strike during the preflight)."""
        if self.from_start:
            return time.monotonic() - self.loaded
        return -math.inf if self.first_goal is None else time.monotonic() - self.first_goal

    def _past(self, fault):
        return fault in self.faults and self.since_first_goal() >= self.faults[fault]

    def nav2_listed(self):
        """The action server is in the ROS graph."""
        return self.nav2 and not self._past("nav2_dies")

    def nav2_answers(self):
        return self.nav2_listed() and not self._past("nav2_hangs")

    def amcl_alive(self):
        return not self._past("amcl_dies")

    def take_error(self):
        if "raise_after" in self.faults and not self.raised and self._past("raise_after"):
            self.raised = True
            return True
        return False

    # -- AMCL ------------------------------------------------------------------------------------------------
    def estimate(self):
        return self.x + self.err[0], self.y + self.err[1]

    def publish(self):
        self.serial += 1
        ex, ey = self.estimate()
        stamp = time.time_ns()
        if self._past("stamps_freeze"):  # a relay republishing one old message, a stopped sensor clock
            self.frozen = self.frozen or stamp
            stamp = self.frozen
        self.published = (ex, ey, self.yaw, 0.0 if self.collapsed else self.sigma, stamp, self.serial)

    def filter_update(self):
        if self.err is None or not self.amcl_alive():
            return
        if not self.collapsed:
            if math.hypot(*self.err) <= 3 * self.sigma:  # the particles cover the truth: they gather on it
                self.err = [e * 0.3 for e in self.err]
            self.sigma = max(self.base_sigma, self.sigma * 0.5)
        self.at_update = (self.x, self.y, self.yaw)
        self.publish()

    def initial_pose(self, x, y, cov):
        if not self.amcl_alive():
            return
        self.sigma = math.sqrt(max(cov[0], cov[7], 0.0))
        self.collapsed = self.sigma < 1e-3
        self.err = [x - self.x, y - self.y]
        self.at_update = (self.x, self.y, self.yaw)
        self.publish()

    # -- nav2 ------------------------------------------------------------------------------------------------
    def send_goal(self, x, y, yaw):
        goal = Goal(self, x, y, yaw)
        self.goals.append(goal)
        return goal

    def answer_goal(self, goal):
        """The server takes a sent goal (once it answers): accept (preempting the current one) or reject."""
        self.advance()
        if self.reject or not self.active:
            goal.state = "rejected"
            return False
        if self.current is not None and self.current.state == "executing":
            self.current.state = "aborted"  # preempted
            log({"robot": "/" + self.ns, "call": "goal_end", "state": "preempted"})
        goal.state, goal.index, self.current = "executing", self.accepted, goal
        self.accepted += 1
        if self.first_goal is None:
            self.first_goal = time.monotonic()
        return True

    def cancel_goal(self, goal):
        """The server's answer to a cancel: 0 (accepted: the goal ends CANCEL_TIME later, as a robot brakes) or
        1 (``"cancel_refused"``: rejected, the goal goes on)."""
        self.advance()
        if self.cancel_refused:
            return 1
        if goal.state == "executing":
            goal.state, goal.cancel_at = "canceling", time.monotonic() + CANCEL_TIME
        return 0

    def advance(self):
        now = time.monotonic()
        dt, self.last = now - self.last, now
        for g in self.goals:
            if g.state == "canceling" and now >= g.cancel_at and self.nav2_answers():
                g.state = "canceled"
                log({"robot": "/" + self.ns, "call": "goal_end", "state": "canceled"})
        goal = self.current
        if goal is not None and goal.state == "executing" and self.nav2_listed() and self.err is not None:
            ex, ey = self.estimate()  # nav2 drives where AMCL believes the robot is
            d = math.hypot(goal.x - ex, goal.y - ey)
            short = float(self.stall) if self.stall is not None and goal.index == self.stall_goal else 0.0
            step = min(self.speed * dt, max(d - short, 0.0))
            if d > 1e-12:
                self.x += (goal.x - ex) / d * step
                self.y += (goal.y - ey) / d * step
            if d - step <= 1e-9 and short == 0.0:
                self.yaw, goal.state = goal.yaw, "succeeded"
                log({"robot": "/" + self.ns, "call": "goal_end", "state": "succeeded"})
        px, py, pyaw = self.at_update
        turned = abs(math.remainder(self.yaw - pyaw, 2 * math.pi))
        if math.hypot(self.x - px, self.y - py) >= UPDATE_MIN_D or turned >= UPDATE_MIN_A:
            self.filter_update()


def robot(namespace):
    """The robot of ``namespace`` (None: nothing runs there)."""
    if not _ROBOTS:
        with open(os.environ["GVDN_STANDIN_WORLD"], encoding="utf-8") as f:
            for ns, doc in json.load(f)["robots"].items():
                _ROBOTS[ns.strip("/")] = Robot(ns.strip("/"), doc)
    return _ROBOTS.get(namespace.strip("/"))


def log(event):
    """Append one line to the world's event log (``GVDN_STANDIN_LOG``): what the runner asked of the robots."""
    path = os.environ.get("GVDN_STANDIN_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(event) + "\n")
