"""A PettingZoo ParallelEnv of the vacancy-chain world: each robot is an agent whose learner picks its behaviour."""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from robot_agent.agent import Agent, actions_of
from robot_agent.node import agent_rngs
from robot_agent.policies import STATES
from tools.run.inproc import lockstep_world
from world import protocol as wire
from world.loop import FINISHED
from world.protocol.scenario import Scenario


class Given:
    """The policy of a robot whose learner is outside: its next choice is set before the Agent asks for it."""
    name = "external"

    def __init__(self, n_actions: int):
        self.q = np.zeros((STATES, n_actions))   # the Agent's status reports a table; this policy has none
        self.choice: int | None = None

    def choose(self, state: int, applicable: list[int]) -> int:
        choice, self.choice = self.choice, None
        if choice not in applicable:
            raise RuntimeError(f"the given choice {choice} is not one of the applicable behaviours {applicable}")
        return choice

    def update(self, *_) -> None:
        pass


class VacancyChainEnv(ParallelEnv):
    """The arena with `robots` robots for `sim_seconds` of simulated time.

    The world and the robots are the in-process ones of `vchain run --transport inproc` (tools/run/inproc.py's lockstep
    world, robot_agent's Agent with its own sensing, behaviours and avoidance counting); only the high-level choice,
    which the Agent asks its policy for at a decision point, comes from outside, through a `Given` policy.

    **A step** is decision-level (a semi-Markov step). `step(actions)` hands each robot that was at a decision point its
    chosen behaviour, then runs the world tick by tick (10 Hz), every robot driving its behaviour, until

    - at least one robot reaches a decision point (an arrival at a target: the Agent's own test, `Agent.due`),
    - a robot is removed (a breakdown: the `breakdowns` schedule or `remove()`), or
    - the run ends (`sim_seconds`).

    **Who is in a step's dicts.** Every robot alive before the step, in all five dicts (PettingZoo's parallel API asks
    for that): `infos[a]["decision"]` says whether `a` is at a decision point now. Only those robots' actions are used
    at the next step; an action for any other robot is ignored, as it keeps driving. An agent that is at a decision
    point must be given an action.

    - observation: its own sensors: `carrying` (0/1), `arrival` (0 for none, else 1 + the index of the action whose
      target it has just reached), `action_mask` (1 for the applicable behaviours: sinks while carrying, sources while
      not); with
      `sensors=True` also `laser` (its ranges, float32) and `blobs` (bearing, range, size of each robot marking in view,
      zero rows after the `blobs_seen` first ones).
    - reward: at an arrival, the paper's: the arrival's value less p for each avoidance of another robot that the robot
      itself sensed since its last decision (robot_agent's `Agent.reward`); else 0. An arrival on the run's last tick is
      rewarded too, though no decision follows it (the Agent of `vchain run` never sees that one).
    - infos: `decision`, `elapsed` (simulated seconds since that robot's last decision: the step's duration for a robot
      at a decision point), `avoidances` (sensed since its last decision) and `tick`.
    - termination: the robot was removed (it then leaves `agents`); truncation: the run ended, for every robot left. The
      run's last tick is no decision point: the robots stop there, as in `vchain run`.

    An action outside the mask is taken as the applicable behaviour of its circuit (approach source 1 while carrying:
    approach sink 1), so that an unmasked sampler still drives a robot somewhere.
    """
    metadata = {"name": "vchain_v0", "render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, robots: int = 6, sim_seconds: float = 3600.0, scenario: Scenario | None = None,
                 sensors: bool = False, breakdowns: dict[str, float] | None = None, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: only 'rgb_array' is offered")
        self.scenario = scenario or Scenario()
        self.sim_seconds = sim_seconds
        self.sensors = sensors
        self.render_mode = render_mode
        self.possible_agents = [wire.robot_id_of(i) for i in range(robots)]
        unknown = set(breakdowns or {}) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"breakdowns of robots that are not in the run: {', '.join(sorted(unknown))}")
        self.breakdowns = dict(breakdowns or {})
        self.actions = actions_of(self.scenario)
        self._action_of_beacon = {a.beacon_id: a.index for a in self.actions}
        # one space object per agent, the same at every call (PettingZoo seeds an agent's space once)
        self._observation_spaces = {a: self._observation_space() for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(len(self.actions)) for a in self.possible_agents}
        self._seeds = np.random.default_rng()
        self._canvas = None
        self.agents: list[str] = []

    # ------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    def _observation_space(self) -> spaces.Dict:
        n = len(self.actions)
        parts: dict[str, spaces.Space] = {"carrying": spaces.Discrete(2), "arrival": spaces.Discrete(n + 1),
                                          "action_mask": spaces.Box(0, 1, (n,), np.int8)}
        if self.sensors:
            laser, camera, others = self.scenario.laser, self.scenario.blob_finder, len(self.possible_agents) - 1
            parts["laser"] = spaces.Box(0.0, laser.max_range, (laser.beams,), np.float32)
            low = np.tile(np.array([-math.pi, 0.0, 0.0], np.float32), (others, 1))
            widest = math.pi * camera.image_width / math.radians(camera.fov_deg)   # a blob's size: 2 atan(w / r) < pi
            high = np.tile(np.array([math.pi, camera.max_range, widest], np.float32), (others, 1))
            parts["blobs"] = spaces.Box(low, high, (others, 3), np.float32)
            parts["blobs_seen"] = spaces.Discrete(others + 1)
        return spaces.Dict(parts)

    # ------------------------------------------------------------ the run
    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new run: the world and every robot seeded with `seed` exactly as `vchain run --seed SEED` seeds
        them; without a seed, one drawn from the last seeded reset's stream."""
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        else:
            seed = int(self._seeds.integers(2 ** 31))
        self.seed = seed
        self.loop, parsed = lockstep_world(self.scenario, seed, self.sim_seconds, len(self.possible_agents))
        self.robots = {rid: Agent(rid, parsed, Given(len(self.actions)), agent_rngs(seed, rid)[1])
                       for rid in self.possible_agents}
        self._obs_keys = {self.loop.keys.obs(rid): rid for rid in self.possible_agents}
        self._latest: dict[str, wire.Observation] = {}   # each robot's last observation
        self._held: dict[str, wire.Observation] = {}     # observations at a decision point, awaiting a choice
        self._decided_ns = dict.fromkeys(self.possible_agents, 0)
        self._circuits: dict[str, int] = {}              # the circuit of each robot's last arrival, for render()
        dt = self.scenario.clock.dt
        self._schedule: dict[int, list[str]] = {}
        for rid, seconds in sorted(self.breakdowns.items()):
            self._schedule.setdefault(round(seconds / dt), []).append(rid)
        self._removals: list[str] = []
        self.agents = list(self.possible_agents)
        for rid in self.agents:
            self.loop.on_join(rid)
        self._take(self.loop.start())
        observations, _, _, _, infos = self._report([])
        return observations, infos

    def step(self, actions: dict):
        """Hand the robots at a decision point their behaviours and run until the next decision point, removal or
        the end (see the class's docstring)."""
        if not self.agents:
            return {}, {}, {}, {}, {}
        loop = self.loop
        for rid, obs in self._held.items():
            if rid in self._removals:   # broken down before it could act on its decision
                continue
            if rid not in actions:
                raise ValueError(f"{rid} is at a decision point and needs an action")
            robot = self.robots[rid]
            robot.policy.choice = self._applicable(robot, obs, actions[rid])
            command, _ = robot.step(obs)
            loop.on_local_command(rid, command)
            self._decided_ns[rid] = obs.stamp_ns
        self._held = {}
        while True:
            removed = self._remove_due()   # at a tick boundary, after every robot answered: as on_tick does
            if removed or loop.phase == FINISHED or not loop.world.robot_ids:
                break
            self._take(loop.advance())
            if self._held:
                break
        return self._report(removed)

    def remove(self, agent: str) -> None:
        """Break a robot down now: it leaves the world before the next tick, and the next step reports it
        terminated (without acting on a decision it was at)."""
        if agent not in self.agents:
            raise ValueError(f"{agent} is not in the run")
        self._removals.append(agent)

    def _take(self, pending) -> None:
        """Answer one tick's observations, holding those at a decision point for the learner."""
        obs_keys, robots, latest, held, loop = self._obs_keys, self.robots, self._latest, self._held, self.loop
        for key, msg in pending:
            rid = obs_keys.get(key)
            if rid is None:
                continue
            latest[rid] = msg
            if msg.final:
                continue
            robot = robots[rid]
            if robot.due(msg):
                held[rid] = msg
                if msg.arrival is not None:
                    self._circuits[rid] = int(msg.arrival[1])
            else:
                loop.on_local_command(rid, robot.step(msg)[0])

    def _remove_due(self) -> list[str]:
        due = self._schedule.pop(self.loop.world.tick, []) + self._removals
        self._removals = []
        gone = []
        for rid in due:
            if rid in self.loop.world.targets:
                self.loop.on_leave(rid, "breakdown")
                self._held.pop(rid, None)
                gone.append(rid)
        return gone

    def _applicable(self, robot: Agent, obs: wire.Observation, action) -> int:
        """The action if applicable, else the applicable one of its circuit."""
        index = int(action)
        if not 0 <= index < len(self.actions):
            raise ValueError(f"action {action} for {robot.robot_id}: there are {len(self.actions)} actions")
        applicable = robot.applicable(obs.carrying)
        if index in applicable:
            return index
        circuit = self.actions[index].circuit
        return next((i for i in applicable if self.actions[i].circuit == circuit), applicable[0])

    def _report(self, removed: list[str]):
        finished = self.loop.phase == FINISHED
        stamp_ns, tick = self.loop.world.stamp_ns, self.loop.world.tick
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for rid in self.agents:
            robot, obs = self.robots[rid], self._latest[rid]
            decision = rid in self._held
            observations[rid] = self._observe(robot, obs)
            rewards[rid] = robot.reward(obs) if obs.arrival is not None and (decision or obs.final) else 0.0
            terminations[rid] = rid in removed
            truncations[rid] = finished and rid not in removed
            infos[rid] = {"decision": decision, "elapsed": (stamp_ns - self._decided_ns[rid]) / 1e9,
                          "avoidances": robot.tally.avoidances_since_decision, "tick": tick}
        self.agents = [rid for rid in self.agents if not (terminations[rid] or truncations[rid])]
        return observations, rewards, terminations, truncations, infos

    def _observe(self, robot: Agent, obs: wire.Observation) -> dict:
        mask = np.zeros(len(self.actions), np.int8)
        mask[robot.applicable(obs.carrying)] = 1
        arrival = 0 if obs.arrival is None else self._action_of_beacon[int(obs.arrival[0])] + 1
        out = {"carrying": int(obs.carrying), "arrival": arrival, "action_mask": mask}
        if self.sensors:
            others = len(self.possible_agents) - 1
            blobs = np.zeros((others, 3), np.float32)
            seen = obs.blobs[:others]
            if seen:
                blobs[:len(seen)] = seen
            out.update(laser=np.array(obs.laser_ranges, np.float32), blobs=blobs, blobs_seen=len(seen))
        return out

    # ------------------------------------------------------------ rendering
    def render(self):
        """An RGB frame (height x width x 3, uint8) of the arena and the robots' true poses, each robot coloured by
        the circuit of its last arrival, as `vchain render` draws them."""
        if self.render_mode is None:
            return None
        from tools.marl.frame import Frame

        if self._canvas is None:
            self._canvas = Frame(self.scenario)
        return self._canvas.draw(self.loop.world.state(), self._circuits, self.loop.world.referee.values)

    def close(self) -> None:
        self._canvas = None
