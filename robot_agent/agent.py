"""The robot's controller core: one observation in, one command (and at decision points a status) out. No I/O.

Rewards come only from the robot's own sensing: the arrival the world reports to it, and the avoidances of other
robots it detects itself (laser proximity together with a visible colour marking).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_agent.behaviours import DriveLimits, Laser, MotorState, approach
from robot_agent.policies import Action, QLearning, RandomChoice, Static
from robot_agent.routes import Lane, Route, lane_radius, route_map
from world import protocol as wire
from world.protocol.scenario import LANE_ROUTES, SINK, SOURCE, Scenario

CONTROLLERS = ("vc", "random", "static")


def actions_of(scenario: Scenario) -> list[Action]:
    """Source then sink of circuit 1, then circuit 2, ...: the paper's four approach behaviours."""
    ordered = sorted(scenario.beacons, key=lambda b: (b.circuit, b.role != SOURCE, b.id))
    return [Action(i, b.id, b.circuit, b.role) for i, b in enumerate(ordered)]


def applicable(actions: list[Action], carrying: bool) -> list[int]:
    """The indexes of the behaviours open to a robot: the sinks when it carries, else the sources."""
    role = SINK if carrying else SOURCE
    return [a.index for a in actions if a.role == role]


def make_policy(controller: str, scenario: Scenario, rng: np.random.Generator, circuit: int = 1,
                q: np.ndarray | None = None):
    actions = actions_of(scenario)
    if controller == "vc":
        p = scenario.learning
        return QLearning(len(actions), p.alpha, p.gamma, p.epsilon, p.q_init, rng, q)
    if controller == "random":
        return RandomChoice(len(actions), rng)
    if controller == "static":
        return Static(actions, circuit)
    raise ValueError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")


def _lanes(scenario: Scenario, routes) -> dict[int, Lane]:
    """Beacon id -> the lane of its circuit (Scenario.lane)."""
    lanes = {}
    for circuit in range(1, scenario.circuits + 1):
        a, b = scenario.lane(circuit)
        lane = Lane(a, b, lane_radius(routes, a, b))
        lanes.update({beacon.id: lane for beacon in scenario.beacons if beacon.circuit == circuit})
    return lanes


@dataclass
class Tally:
    """What the robot has sensed and earned, for its status and for the reward since its last decision."""
    cumulative_reward: float = 0.0
    avoidances: int = 0
    avoidances_since_decision: int = 0
    decisions: int = 0
    ticks_clear: int = 10 ** 9


class Agent:
    """Chooses a high-level approach behaviour at each arrival and drives it until the next one."""

    def __init__(self, robot_id: str, scenario: Scenario, policy, rng: np.random.Generator):
        self.robot_id = robot_id
        self.scenario = scenario
        self.policy = policy
        self.rng = rng
        self.actions = actions_of(scenario)
        self.laser = Laser(scenario.laser.beams, scenario.laser.fov_deg, scenario.avoidance.front_half_angle_deg)
        self.limits = DriveLimits(scenario.robot.max_speed, scenario.robot.max_turn_rate,
                                  scenario.avoidance.avoid_distance)
        routes = route_map(scenario.arena.walls, scenario.arena.width, scenario.arena.height)
        self.route = Route(routes)
        self._lanes = _lanes(scenario, routes) if scenario.navigation.route in LANE_ROUTES else {}
        # "pickup": a loaded robot keeps to the lane of the source it loaded at, so a change of circuit at the
        # sink decision crosses over at the end instead of driving the other corridor one way
        self._load_keeps_lane = scenario.navigation.route == "pickup"
        self.last_source: int | None = None   # the beacon id of the source headed for last ("pickup" only)
        self.motor = MotorState()
        self.tally = Tally()
        self.action: Action | None = None
        self.state = 0
        self._positions = {b.id: (b.x, b.y) for b in scenario.beacons}
        self._rearm_ticks = max(1, round(scenario.avoidance.rearm_seconds / scenario.clock.dt))
        self._behaviours: dict[tuple, str] = {}   # (action index, low-level behaviour) -> the command's behaviour text

    def applicable(self, carrying: bool) -> list[int]:
        return applicable(self.actions, carrying)

    def step(self, obs: wire.Observation) -> tuple[wire.Command, wire.AgentStatus | None]:
        status = None
        action = self.action
        if self.due(obs):
            action, status = self._decide(obs)
        assert action is not None   # due() holds while no behaviour runs
        goal = self.route.waypoint(obs.pose, self._positions[action.beacon_id], self._lane(action))
        linear, angular, low_level = approach(obs, action.beacon_id, goal, self.laser, self.limits,
                                              self.motor, self.rng)
        self._count_avoidance(obs)
        behaviour = self._behaviours.get((action.index, low_level))
        if behaviour is None:
            behaviour = self._behaviours[action.index, low_level] = f"{action.name}: {low_level}"
        command = wire.Command(obs.tick, obs.stamp_ns, self.robot_id, linear, angular, action.beacon_id,
                               behaviour)
        return command, status

    def _lane(self, action: Action) -> Lane | None:
        """The lane the current behaviour drives by (None: the shortest way). Under "pickup" it also notes the
        source headed for, whose lane the next sink leg keeps: the agent's own memory of where it loaded."""
        if self._load_keeps_lane:
            if action.role == SOURCE:
                self.last_source = action.beacon_id
            elif self.last_source is not None:
                return self._lanes[self.last_source]
        return self._lanes.get(action.beacon_id)

    def due(self, obs: wire.Observation) -> bool:
        """Whether this observation is a decision point: an arrival, no behaviour yet, or one of the wrong role.
        A caller that makes the high-level choice outside (tools/marl) asks this before `step`."""
        action = self.action
        return obs.arrival is not None or action is None or action.role != (SINK if obs.carrying else SOURCE)

    def reward(self, obs: wire.Observation) -> float:
        """The paper's reward of an arrival: its value less p for each avoidance sensed since the last decision."""
        assert obs.arrival is not None
        return obs.arrival[2] - self.scenario.learning.punishment * self.tally.avoidances_since_decision

    def _decide(self, obs: wire.Observation) -> tuple[Action, wire.AgentStatus]:
        next_state = int(obs.carrying)
        applicable = self.applicable(obs.carrying)
        if obs.arrival is not None:
            reward = self.reward(obs)
            self.tally.cumulative_reward += reward
            if self.action is not None:
                self.policy.update(self.state, self.action.index, reward, next_state, applicable)
        self.tally.avoidances_since_decision = 0
        self.tally.decisions += 1
        self.state = next_state
        action = self.action = self.actions[self.policy.choose(next_state, applicable)]
        return action, self.status(obs.stamp_ns, obs.carrying)

    def _count_avoidance(self, obs: wire.Observation) -> None:
        """The paper's avoidance of a robot: something within laser_proximity ahead while a colour marking
        is in view. One avoidance lasts until the condition has been clear for rearm_seconds."""
        rule = self.scenario.avoidance
        tally = self.tally
        close = self.laser.front_clearance(obs.laser_ranges) < rule.laser_proximity
        if close and any(blob[1] <= rule.marking_range for blob in obs.blobs):
            if tally.ticks_clear >= self._rearm_ticks:
                tally.avoidances += 1
                tally.avoidances_since_decision += 1
            tally.ticks_clear = 0
        else:
            tally.ticks_clear += 1

    def status(self, stamp_ns: int, carrying: bool) -> wire.AgentStatus:
        return wire.AgentStatus(
            stamp_ns=stamp_ns, robot_id=self.robot_id, controller=self.policy.name, carrying=carrying,
            target=self.action.beacon_id if self.action else -1,
            q_values=tuple(float(v) for v in self.policy.q.ravel()),
            cumulative_reward=self.tally.cumulative_reward, avoidances=self.tally.avoidances,
            decisions=self.tally.decisions)
