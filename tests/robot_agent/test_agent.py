"""The controller core (one observation in, one command out) and its low-level behaviours."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.agent import Agent, actions_of, make_policy
from robot_agent.behaviours import (AVOID, ESCAPE, TARGET_LOCATION, VISIBLE_TARGET, DriveLimits, Laser, MotorState,
                                    approach, target_location)
from robot_agent.policies import QLearning, RandomChoice, Static
from world import protocol as wire
from world.protocol.scenario import SINK, SOURCE, Scenario

SCENARIO = Scenario()
BEAMS = SCENARIO.laser.beams
CENTRE = BEAMS // 2                       # beam straight ahead of the 181-beam, 180-degree laser
AHEAD = slice(CENTRE - 20, CENTRE + 21)   # the beams within 20 degrees of straight ahead
ALPHA, GAMMA, P = SCENARIO.learning.alpha, SCENARIO.learning.gamma, SCENARIO.learning.punishment
REARM_TICKS = round(SCENARIO.avoidance.rearm_seconds / SCENARIO.clock.dt)
ROBOT_BLOB = (0.0, 1.0, 30.0)             # bearing, range 1.0 m (within marking range), size


def clear_laser() -> np.ndarray:
    return np.full(BEAMS, 8.0, dtype=np.float32)


def blocked_laser(distance: float = 0.4) -> np.ndarray:
    laser = clear_laser()
    laser[AHEAD] = distance
    return laser


def observation(tick: int = 0, carrying: bool = False, arrival=None, laser=None, blobs=(), beacons=(),
                pose=(6.0, 4.0, 0.0), stalled: bool = False) -> wire.Observation:
    return wire.Observation(tick=tick, stamp_ns=tick * 100_000_000, robot_id="r0", pose=pose,
                            laser_ranges=clear_laser() if laser is None else laser, beacons=tuple(beacons),
                            blobs=tuple(blobs), stalled=stalled, carrying=carrying, arrival=arrival, final=False)


def make_agent(controller: str = "vc", seed: int = 0, **kwargs) -> Agent:
    policy = make_policy(controller, SCENARIO, np.random.default_rng(seed), **kwargs)
    return Agent("r0", SCENARIO, policy, np.random.default_rng(seed + 1))


def beacon_role(beacon_id: int) -> str:
    return SCENARIO.beacon(beacon_id).role


class Ticker:
    """Feeds an agent consecutive ticks."""

    def __init__(self, agent: Agent):
        self.agent, self.tick = agent, 0

    def step(self, **kwargs):
        result = self.agent.step(observation(tick=self.tick, **kwargs))
        self.tick += 1
        return result

    def avoid(self, ticks: int = 1, **kwargs):
        for _ in range(ticks):
            command, _ = self.step(laser=blocked_laser(), blobs=(ROBOT_BLOB,), **kwargs)
            assert command.behaviour.endswith(AVOID)

    def clear(self, ticks: int = 1, **kwargs):
        for _ in range(ticks):
            self.step(**kwargs)


# ---------------------------------------------------------------- policies and actions
def test_actions_are_source_then_sink_per_circuit():
    assert [(a.index, a.circuit, a.role) for a in actions_of(SCENARIO)] == [
        (0, 1, SOURCE), (1, 1, SINK), (2, 2, SOURCE), (3, 2, SINK)]


def test_make_policy_builds_each_controller_with_the_scenarios_parameters():
    vc = make_policy("vc", SCENARIO, np.random.default_rng(0))
    assert isinstance(vc, QLearning) and (vc.alpha, vc.gamma, vc.epsilon) == (0.1, 0.95, 0.1)
    assert isinstance(make_policy("random", SCENARIO, np.random.default_rng(0)), RandomChoice)
    assert isinstance(make_policy("static", SCENARIO, np.random.default_rng(0), circuit=2), Static)
    with pytest.raises(ValueError):
        make_policy("oracle", SCENARIO, np.random.default_rng(0))


# ---------------------------------------------------------------- decisions
@pytest.mark.parametrize("seed", range(6))
def test_first_observation_decides_on_an_applicable_source(seed):
    agent = make_agent(seed=seed)
    command, status = agent.step(observation())
    assert isinstance(status, wire.AgentStatus)
    assert beacon_role(command.target) == SOURCE
    assert status.target == command.target and status.decisions == 1 and not status.carrying
    assert command.robot_id == "r0" and command.tick == 0


def test_command_and_status_survive_the_wire():
    command, status = make_agent().step(observation())
    assert wire.decode(wire.encode(command), wire.Command) == command
    assert wire.decode(wire.encode(status), wire.AgentStatus) == status


def test_no_decision_between_arrivals():
    ticker = Ticker(make_agent())
    first, _ = ticker.step()
    for _ in range(5):
        command, status = ticker.step()
        assert status is None and command.target == first.target


def test_arrival_while_carrying_chooses_a_sink():
    ticker = Ticker(make_agent())
    first, _ = ticker.step()
    command, status = ticker.step(carrying=True, arrival=(float(first.target), 1.0, 17.0))
    assert status is not None and status.carrying and status.decisions == 2
    assert beacon_role(command.target) == SINK


def test_arrival_updates_q_of_previous_state_action_exactly():
    agent = make_agent()
    agent.policy.q[:] = [[0.05, -0.02, 0.08, 0.01], [0.5, 1.25, -0.3, 0.75]]
    first, _ = agent.step(observation(tick=0))
    previous = agent.action.index
    old = agent.policy.q.copy()
    agent.step(observation(tick=1, carrying=True, arrival=(float(first.target), 1.0, 17.0)))
    expected = old[0, previous] + ALPHA * (17.0 + GAMMA * max(old[1, 1], old[1, 3]) - old[0, previous])
    assert agent.policy.q[0, previous] == pytest.approx(expected, rel=1e-12)
    others = np.ones_like(old, dtype=bool)
    others[0, previous] = False
    assert np.array_equal(agent.policy.q[others], old[others])


def test_status_reports_the_updated_q_values():
    ticker = Ticker(make_agent())
    first, _ = ticker.step()
    _, status = ticker.step(carrying=True, arrival=(float(first.target), 1.0, 17.0))
    assert status.q_values == tuple(ticker.agent.policy.q.ravel())
    assert status.cumulative_reward == 17.0


def test_carrying_change_without_arrival_redecides_without_learning():
    agent = make_agent()
    agent.step(observation(tick=0))
    old = agent.policy.q.copy()
    command, status = agent.step(observation(tick=1, carrying=True))
    assert status is not None and beacon_role(command.target) == SINK
    assert np.array_equal(agent.policy.q, old) and status.cumulative_reward == 0.0


def test_static_agent_serves_its_circuit():
    ticker = Ticker(make_agent("static", circuit=2))
    first, _ = ticker.step()
    second, _ = ticker.step(carrying=True, arrival=(float(first.target), 2.0, 14.0))
    assert SCENARIO.beacon(first.target).circuit == SCENARIO.beacon(second.target).circuit == 2


# ---------------------------------------------------------------- avoidance counting
def test_front_obstacle_with_robot_marking_counts_one_avoidance():
    ticker = Ticker(make_agent())
    ticker.avoid()
    assert ticker.agent.tally.avoidances == 1


def test_avoiding_every_tick_counts_once():
    ticker = Ticker(make_agent())
    ticker.avoid(ticks=20)
    assert ticker.agent.tally.avoidances == 1


def test_avoidance_counts_again_after_rearm_time_clear():
    ticker = Ticker(make_agent())
    ticker.avoid()
    ticker.clear(REARM_TICKS)
    ticker.avoid()
    assert ticker.agent.tally.avoidances == 2


def test_avoid_episodes_starting_within_the_rearm_time_are_one_avoidance():
    ticker = Ticker(make_agent())
    ticker.avoid()
    ticker.clear(REARM_TICKS - 2)   # the second episode starts REARM_TICKS - 1 ticks after the first
    ticker.avoid()
    assert ticker.agent.tally.avoidances == 1


def test_front_obstacle_without_blob_is_a_wall_not_an_avoidance():
    ticker = Ticker(make_agent())
    for _ in range(5):
        command, _ = ticker.step(laser=blocked_laser())
        assert command.behaviour.endswith(AVOID)
    assert ticker.agent.tally.avoidances == 0


def test_distant_blob_with_front_obstacle_is_not_an_avoidance():
    ticker = Ticker(make_agent())
    ticker.step(laser=blocked_laser(), blobs=((0.0, SCENARIO.avoidance.marking_range + 1.0, 10.0),))
    assert ticker.agent.tally.avoidances == 0


def test_close_blob_without_obstacle_ahead_is_not_an_avoidance():
    ticker = Ticker(make_agent())
    ticker.step(blobs=(ROBOT_BLOB,))
    assert ticker.agent.tally.avoidances == 0


def test_each_avoidance_is_punished_in_the_next_arrival_reward():
    agent = make_agent()
    agent.policy.q[:] = [[0.05, -0.02, 0.08, 0.01], [0.5, 1.25, -0.3, 0.75]]
    ticker = Ticker(agent)
    first, _ = ticker.step()
    previous = agent.action.index
    ticker.avoid()
    ticker.clear(REARM_TICKS)
    ticker.avoid()
    old = agent.policy.q.copy()
    _, status = ticker.step(carrying=True, arrival=(float(first.target), 1.0, 17.0))
    reward = 17.0 - P * 2
    expected = old[0, previous] + ALPHA * (reward + GAMMA * max(old[1, 1], old[1, 3]) - old[0, previous])
    assert agent.policy.q[0, previous] == pytest.approx(expected, rel=1e-12)
    assert status.cumulative_reward == pytest.approx(reward) and status.avoidances == 2


def test_punishment_applies_only_to_the_leg_it_happened_on():
    ticker = Ticker(make_agent())
    first, _ = ticker.step()
    ticker.avoid()
    ticker.clear(REARM_TICKS)
    second, status = ticker.step(carrying=True, arrival=(float(first.target), 1.0, 17.0))
    ticker.clear(3, carrying=True)
    _, status = ticker.step(carrying=False, arrival=(float(second.target), 1.0, 17.0))
    assert status.cumulative_reward == pytest.approx((17.0 - P) + 17.0)
    assert status.avoidances == 1


# ---------------------------------------------------------------- behaviours
LIMITS = DriveLimits(SCENARIO.robot.max_speed, SCENARIO.robot.max_turn_rate, SCENARIO.avoidance.avoid_distance)
LASER = Laser(BEAMS, SCENARIO.laser.fov_deg)
FAR_TARGET = (11.0, 4.0)


def drive(obs, target_id: int = 1, target_xy=FAR_TARGET, limits: DriveLimits = LIMITS, state: MotorState | None = None):
    return approach(obs, target_id, target_xy, LASER, limits, state or MotorState(), np.random.default_rng(0))


@pytest.mark.parametrize("distance", [0.1, 0.4, 0.59])
def test_approach_avoids_when_something_is_close_ahead(distance):
    assert drive(observation(laser=blocked_laser(distance)))[2] == AVOID


@pytest.mark.parametrize("distance", [0.61, 2.0])
def test_approach_does_not_avoid_beyond_avoid_distance(distance):
    assert drive(observation(laser=blocked_laser(distance)))[2] == TARGET_LOCATION


def test_obstacle_at_the_side_does_not_trigger_avoidance():
    laser = clear_laser()
    laser[:20] = 0.2          # 70 to 90 degrees to the right
    laser[-20:] = 0.2         # and to the left
    assert drive(observation(laser=laser))[2] == TARGET_LOCATION


def test_avoidance_turns_toward_the_freer_side():
    laser = blocked_laser(0.4)
    laser[:CENTRE - 20] = 0.5                       # right side cluttered, left side open
    _, angular, behaviour = drive(observation(laser=laser))
    assert behaviour == AVOID and angular > 0
    laser = blocked_laser(0.4)
    laser[CENTRE + 21:] = 0.5                       # left side cluttered
    assert drive(observation(laser=laser))[1] < 0


def test_avoidance_keeps_its_turn_direction_until_clear():
    state = MotorState()
    laser = blocked_laser(0.4)
    laser[:CENTRE - 20] = 0.5
    first = drive(observation(laser=laser), state=state)[1]
    laser = blocked_laser(0.4)
    laser[CENTRE + 21:] = 0.5                       # now the other side looks worse
    assert math.copysign(1, drive(observation(laser=laser), state=state)[1]) == math.copysign(1, first)


@pytest.mark.parametrize("target_xy,sign", [((8.0, 6.0), 1), ((8.0, 2.0), -1), ((6.0, 8.0), 1), ((6.0, 0.0), -1)])
def test_target_location_turns_toward_the_target(target_xy, sign):
    linear, angular, behaviour = drive(observation(pose=(6.0, 4.0, 0.0)), target_xy=target_xy)
    assert behaviour == TARGET_LOCATION and math.copysign(1, angular) == sign


def test_target_location_straight_ahead_drives_at_full_speed_without_turning():
    linear, angular = target_location((1.0, 1.0, 0.0), (5.0, 1.0), LIMITS)
    assert linear == pytest.approx(LIMITS.max_speed) and angular == pytest.approx(0.0)


def test_target_location_wraps_heading_error_across_pi():
    # heading 3.0 rad; the target lies at bearing -3.0 rad, i.e. 0.28 rad to the left, not 6 rad to the right
    bearing = -3.0
    target = (math.cos(bearing) * 5.0, math.sin(bearing) * 5.0)
    _, angular = target_location((0.0, 0.0, 3.0), target, LIMITS)
    assert angular == pytest.approx(2.0 * (math.tau - 6.0))


def test_target_behind_turns_without_driving_forward_fast():
    linear, angular = target_location((0.0, 0.0, 0.0), (-5.0, 0.1), LIMITS)
    assert abs(angular) == pytest.approx(LIMITS.max_turn_rate) and linear < 0.01


def test_visible_target_steers_on_the_beacon_bearing():
    obs = observation(beacons=[(1.0, 1.2, 0.3), (3.0, 1.0, -0.5)])
    linear, angular, behaviour = drive(obs, target_id=1, target_xy=(6.0, 0.0))   # odometry says: to the right
    assert behaviour == VISIBLE_TARGET and angular > 0


def test_unread_beacon_falls_back_to_target_location():
    obs = observation(beacons=[(-1.0, 3.0, 0.3)])
    assert drive(obs, target_id=1)[2] == TARGET_LOCATION


def test_stalled_robot_escapes_backwards():
    state = MotorState()
    behaviours = [drive(observation(stalled=True), state=state) for _ in range(6)]
    assert [b[2] for b in behaviours[:4]] == [TARGET_LOCATION] * 4
    linear, _, behaviour = behaviours[4]
    assert behaviour == ESCAPE and linear < 0


obstacle_lasers = st.lists(st.floats(0.0, 8.0, width=32), min_size=BEAMS, max_size=BEAMS).map(
    lambda values: np.array(values, dtype=np.float32))


@settings(max_examples=150, deadline=None)
@given(laser=obstacle_lasers, x=st.floats(0, 12), y=st.floats(0, 8), heading=st.floats(-10, 10),
       tx=st.floats(0, 12), ty=st.floats(0, 8), stalls=st.lists(st.booleans(), min_size=1, max_size=12),
       bearing=st.none() | st.floats(-math.pi, math.pi))
def test_commands_never_exceed_the_drive_limits(laser, x, y, heading, tx, ty, stalls, bearing):
    state = MotorState()
    beacons = () if bearing is None else ((1.0, 1.0, bearing),)
    for stalled in stalls:
        obs = observation(laser=laser, pose=(x, y, heading), stalled=stalled, beacons=beacons)
        linear, angular, _ = drive(obs, target_xy=(tx, ty), state=state)
        assert abs(linear) <= LIMITS.max_speed + 1e-12
        assert abs(angular) <= LIMITS.max_turn_rate + 1e-12


def test_escape_respects_the_limits_of_a_slow_robot():
    slow = DriveLimits(max_speed=0.1, max_turn_rate=0.5, avoid_distance=0.6)
    state = MotorState()
    commands = [drive(observation(stalled=True), limits=slow, state=state) for _ in range(6)]
    assert commands[-1][2] == ESCAPE
    for linear, angular, _ in commands:
        assert abs(linear) <= slow.max_speed and abs(angular) <= slow.max_turn_rate


# ---------------------------------------------------------------- the "pickup" route
def ends_agent(route: str) -> Agent:
    from world.protocol.scenario import from_dict

    scenario = from_dict({"layout": {"kind": "block", "corridor_width": 1.85, "beacons": "ends"},
                          "navigation": {"route": route}})
    return Agent("r0", scenario, Static(actions_of(scenario), 1), np.random.default_rng(0))


def heading_for_sink_2(agent: Agent, source: int) -> tuple[float, float]:
    """Where the agent heads just after loading at `source` (beacon id) and choosing circuit 2's sink."""
    actions = {a.beacon_id: a for a in agent.actions}
    sink_2 = next(b.id for b in agent.scenario.beacons if b.circuit == 2 and b.role == SINK)
    at = agent.scenario.beacon(source)
    agent.action = actions[source]
    agent.step(observation(0, carrying=False, pose=(at.x + 0.3, at.y, 0.0)))   # on the way to the source
    agent.action = actions[sink_2]
    return agent.route.waypoint((at.x + 0.3, at.y, 0.0), (agent.scenario.beacon(sink_2).x,
                                agent.scenario.beacon(sink_2).y), agent._lane(agent.action))


@pytest.mark.parametrize("route, corridor", [("circuit", 2), ("pickup", 1)])
def test_loaded_at_source_1_for_sink_2_the_pickup_route_keeps_to_corridor_1_and_the_circuit_route_does_not(
        route, corridor):
    agent = ends_agent(route)
    source_1 = next(b.id for b in agent.scenario.beacons if b.circuit == 1 and b.role == SOURCE)
    _, y = heading_for_sink_2(agent, source_1)
    start_y = agent.scenario.beacon(source_1).y
    assert (y > start_y + 0.5) if corridor == 1 else (y < start_y - 0.5)   # north to corridor 1, south to 2
    if route == "pickup":
        assert agent.last_source == source_1


def test_bound_for_a_source_the_pickup_route_drives_that_sources_corridor_as_the_circuit_route_does():
    pickup, circuit = ends_agent("pickup"), ends_agent("circuit")
    sink_2 = next(b for b in pickup.scenario.beacons if b.circuit == 2 and b.role == SINK)
    source_1 = next(b for b in pickup.scenario.beacons if b.circuit == 1 and b.role == SOURCE)
    ways = []
    for agent in (pickup, circuit):
        agent.action = next(a for a in agent.actions if a.beacon_id == source_1.id)
        ways.append(agent.route.waypoint((sink_2.x - 0.3, sink_2.y, math.pi), (source_1.x, source_1.y),
                                         agent._lane(agent.action)))
    assert ways[0] == ways[1] and ways[0][1] > sink_2.y + 0.5   # north, to corridor 1's east mouth
