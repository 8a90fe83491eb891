"""The paper's learners in an abstract congestion model: legs whose times and avoidances follow a few numbers.

Each robot runs the agent's own policy objects (robot_agent.agent.make_policy with the paper's scenario: alpha,
gamma, epsilon, Q init, r1, r2, p as the physical trials have them) and chooses, at each arrival, the next of the
four targets. A leg's avoidances are Poisson with a mean read from the interference table at the number of robots
then headed for the leg's circuit(s); its time is a gamma-distributed base time plus a fixed time per avoidance.
The arrivals are written as the world's ArrivalEvents and summarised by tools.analysis.states, so the model's
trials have the physical trials' result shape and the report's claims (tools.experiments.stats.claims_for) test
them unchanged. What the model leaves out is everything the physical world decides: here a change of circuit costs
exactly what `change_time`, `change_share` and `change_extra` say.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

from robot_agent.agent import actions_of, applicable, make_policy
from tools.analysis.states import summarize
from tools.experiments.experiments import ORDER, PHASES, choose_removal, durations, removal_rng, static_circuits
from tools.experiments.stats import claims_for
from tools.experiments.trials import greedy_circuit, greedy_policy, source_values, trial_seed
from world import protocol as wire
from world.protocol.scenario import Scenario

NS_PER_S = 1_000_000_000
PAPER_TRAVERSAL_S = 36.0   # 500 traversals a robot in 5 h (Section 6.1), the group in 3:3
PAPER_INTERFERENCE = (0.0, 0.5, 2.0, 4.0, 6.0, 8.0, 10.0)   # i(n, m) for m = 0..6: the paper's 4 and 6 at m = 3, 4


@dataclass(frozen=True)
class CongestionWorld:
    """What a leg costs. Defaults: the paper's stated numbers and a change of circuit that costs what an own leg
    of the circuit it goes to costs."""
    interference: tuple[float, ...] = PAPER_INTERFERENCE   # mean avoidances a leg, by robots headed for its circuit
    avoidance_s: float = 3.0     # time an avoidance costs; this decides c(n, 3) / c(n, 2)
    leg_s: float | None = None   # an own leg's time without avoidances; None: 36 s less 4 avoidances' time
    leg_shape: float = 4.0       # gamma shape of the base time
    change_time: float = 1.0     # a change leg's base time, in own legs
    change_share: float = 1.0    # share of a change leg's interference met on the destination's circuit
    change_extra: float = 0.0    # avoidances a change leg meets beyond both circuits' (the crossing)

    @property
    def base_s(self) -> float:
        return self.leg_s if self.leg_s is not None else PAPER_TRAVERSAL_S - self.interference[3] * self.avoidance_s

    def crowd(self, robots: int) -> float:
        return self.interference[min(robots, len(self.interference) - 1)]

    def leg(self, origin: int | None, dest: int, headed: dict[int, int], rng: np.random.Generator) -> tuple[int, float]:
        """(avoidances, seconds) of a leg from a target of circuit `origin` to one of `dest`."""
        change = origin is not None and origin != dest
        mean = self.crowd(headed[dest])
        if change:
            mean = self.change_share * mean + (1.0 - self.change_share) * self.crowd(headed[origin] + 1) \
                + self.change_extra
        avoidances = int(rng.poisson(mean))
        base = self.base_s * (self.change_time if change else 1.0)
        return avoidances, base * rng.gamma(self.leg_shape, 1.0 / self.leg_shape) + self.avoidance_s * avoidances


@dataclass
class _Robot:
    robot_id: str
    policy: object
    carrying: bool = False
    action: object = None
    circuit: int | None = None   # of the last target reached
    avoidances: int = 0          # on the leg under way


@dataclass(frozen=True)
class ModelTrial:
    """One trial of the model: what a TrialSpec says of a physical trial, without the world's files."""
    experiment: str
    group: str
    trial: int
    seed: int
    robot_ids: tuple[str, ...]
    sim_seconds: float
    stable_start: float
    early_s: float
    bin_s: float
    values: tuple[float, float] = (17.0, 14.0)
    circuits: tuple[int, ...] = ()                 # static group: each robot's circuit
    qtables: dict = field(default_factory=dict)    # robot id -> Q-table to start from


def run_model_trial(spec: ModelTrial, world: CongestionWorld, scenario: Scenario | None = None) -> dict:
    """A trial's result, in the fields tools.experiments.stats reads from a physical trial's result.json."""
    scenario = scenario or Scenario()
    actions = actions_of(scenario)
    rng = np.random.default_rng(spec.seed)
    robots = [_Robot(r, make_policy(spec.group, scenario, rng, spec.circuits[i] if spec.circuits else 1,
                                    spec.qtables.get(r))) for i, r in enumerate(spec.robot_ids)]
    start_q = {r.robot_id: np.array(r.policy.q) for r in robots}
    events: list = [wire.ValuesEvent(0, spec.values)]
    events += [wire.JoinEvent(0, r.robot_id, (0.0, 0.0, 0.0)) for r in robots]
    open_to = {carrying: applicable(actions, carrying) for carrying in (False, True)}
    headed = {1: 0, 2: 0}
    agenda: list[tuple[float, int]] = []
    for i, robot in enumerate(robots):
        heapq.heappush(agenda, (_depart(robot, actions, open_to, world, headed, rng, 0.0), i))
    while agenda:
        now, i = heapq.heappop(agenda)
        if now > spec.sim_seconds:
            break
        robot = robots[i]
        events.append(_arrive(robot, open_to, spec.values, scenario.learning.punishment, headed, now))
        heapq.heappush(agenda, (_depart(robot, actions, open_to, world, headed, rng, now), i))
    return _result(spec, events, robots, start_q, actions)


def _depart(robot: _Robot, actions, open_to: dict[bool, list[int]], world: CongestionWorld, headed: dict[int, int],
            rng, now: float) -> float:
    """Choose the next target as the agent does at an arrival, and return when the robot reaches it."""
    robot.action = actions[robot.policy.choose(int(robot.carrying), open_to[robot.carrying])]
    headed[robot.action.circuit] += 1
    robot.avoidances, seconds = world.leg(robot.circuit, robot.action.circuit, headed, rng)
    return now + seconds


def _arrive(robot: _Robot, open_to: dict[bool, list[int]], values, punishment: float, headed: dict[int, int],
            now: float):
    action = robot.action
    headed[action.circuit] -= 1
    reward = values[action.circuit - 1] - punishment * robot.avoidances
    state = int(robot.carrying)
    robot.carrying = action.role == "source"
    robot.policy.update(state, action.index, reward, int(robot.carrying), open_to[robot.carrying])
    robot.circuit = action.circuit
    return wire.ArrivalEvent(int(now * NS_PER_S), robot.robot_id, action.beacon_id, action.circuit,
                             action.role == "sink", reward)


def _result(spec: ModelTrial, events: list, robots: list[_Robot], start_q: dict, actions) -> dict:
    end = spec.sim_seconds
    windows = {"early": summarize(events, 0.0, spec.early_s, spec.bin_s).to_json()}
    dedicated = {}
    for r in robots:
        q = np.array(r.policy.q)
        dedicated[r.robot_id] = {"greedy_circuit": greedy_circuit(q, actions),
                                 "greedy_circuit_at_start": greedy_circuit(start_q[r.robot_id], actions),
                                 "greedy_policy": greedy_policy(q, actions), "q_source": source_values(q, actions)}
    return {"spec": {"experiment": spec.experiment, "group": spec.group, "trial": spec.trial, "seed": spec.seed,
                     "robot_ids": list(spec.robot_ids)},
            "values": list(spec.values), "high_circuit": 1 + int(np.argmax(spec.values)),
            "stable": summarize(events, spec.stable_start, end, spec.bin_s).to_json(),
            "convergence": summarize(events, 0.0, spec.stable_start, spec.bin_s).to_json(),
            "windows": windows, "dedicated": dedicated,
            "qtables": {r.robot_id: np.array(r.policy.q).tolist() for r in robots}}


# ---------------------------------------------------------------- the four phases
def phase_trials(name: str, trials: int, seed: int, earlier: dict[str, list[dict]]) -> list[ModelTrial]:
    """The model trials of phase `name` (vchain experiment's phases, paper's durations), built as build_specs does."""
    phase = PHASES[name]
    d = durations(phase, 1.0)
    common = dict(sim_seconds=d["sim_seconds"], stable_start=d["stable_start"], early_s=d["early_s"],
                  bin_s=d["bin_s"])

    def make(group: str, i: int, ids, **kw) -> ModelTrial:
        return ModelTrial(name, group, i, trial_seed(seed, f"{name}:{group}", i), tuple(ids), **common, **kw)
    if phase.source is None:
        ids = [f"r{i}" for i in range(phase.robots)]
        return [make(group, i, ids) for i in range(trials) for group in phase.groups]
    out = []
    for i, src in enumerate(earlier[phase.source][:trials]):
        ids = list(src["spec"]["robot_ids"])
        values = tuple(src["values"])
        if phase.remove:
            removed, _ = choose_removal(src, phase.remove, removal_rng(seed, phase, i))
            ids.remove(removed)
        if phase.swap_values:
            values = values[::-1]
        for group in phase.groups:
            kw: dict = {"values": values}
            if group == "vc":
                kw["qtables"] = {r: np.array(src["qtables"][r]) for r in ids}
            elif group == "static":
                kw["circuits"] = static_circuits(values, phase.static_high, len(ids))
            out.append(make(group, i, ids, **kw))
    return out


def run_model_experiment(world: CongestionWorld, trials: int = 20, seed: int = 0,
                         scenario: Scenario | None = None) -> dict:
    """All four phases in the model: experiment -> group -> results, and every claim's verdict."""
    data: dict[str, dict[str, list[dict]]] = {}
    learners: dict[str, list[dict]] = {}
    for name in ORDER:
        data[name] = {}
        for spec in phase_trials(name, trials, seed, learners):
            data[name].setdefault(spec.group, []).append(run_model_trial(spec, world, scenario))
        learners[name] = sorted(data[name].get("vc", []), key=lambda r: r["spec"]["trial"])
    claims = [c for name in ORDER for c in claims_for(name, data)]
    return {"data": data, "claims": claims}

