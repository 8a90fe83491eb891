"""The bare Zenoh lockstep floor: the world/agent message pattern with no simulation and no controller.

`python -m tools.cli.floor world ...` is a Zenoh router that, each tick, publishes one real encoded observation
to each of N agents and waits for each one's command; `... agent ...` is a client that answers every observation
with a real encoded command. Sessions, keys and congestion control are those of world/node.py and
robot_agent/node.py, so `vchain bench` can report each lockstep figure as a fraction of this one.
"""
from __future__ import annotations

import queue
import threading
import time

from world.protocol.session import open_session, session_config
from world import protocol as wire

# The lease of robot_agent/node.py (AGENT_LEASE_MS), not imported so that a floor agent loads no controller code.
AGENT_LEASE_MS = 1000
REPLY_TIMEOUT_SECONDS = 30.0     # a lost command stalls lockstep; after this the floor gives up
JOIN_TIMEOUT_SECONDS = 120.0     # for every agent (and the recorder, if asked) to show up


class FloorError(RuntimeError):
    """The floor could not run: agents missing, a command lost."""


def observation_payloads(scenario, robot_ids: list[str]) -> dict[str, bytes]:
    """Each robot's first observation in `scenario`, encoded: the size and content of a real one."""
    from world.sim import World   # only the world side builds them; agents never load the simulator

    world = World(scenario, 0)
    for robot_id in robot_ids:
        world.add_robot(robot_id)
    return {robot_id: wire.encode(obs) for robot_id, obs in world.observe().items()}


def command_payload(robot_id: str) -> bytes:
    return wire.encode(wire.Command(0, 0, robot_id, 0.3, 0.1, 1, "approach_target_location"))


# ---------------------------------------------------------------- world side
def run_world(robots: int, ticks: int, namespace: str, listen: list[str], scenario,
              wait_recorder: bool = False) -> dict:
    """Serve `ticks` lockstep ticks to `robots` agents; returns the timing and what was published, per key."""
    import zenoh

    keys = wire.Keys(namespace)
    robot_ids = [wire.robot_id_of(i) for i in range(robots)]
    observations = observation_payloads(scenario, robot_ids)
    arrivals: queue.SimpleQueue = queue.SimpleQueue()
    config_reply = wire.encode(wire.WorldConfig(scenario.to_dict(), scenario.referee.circuit_values))
    block = zenoh.CongestionControl.BLOCK
    with open_session(session_config("router", listen=listen)) as session:
        publishers = [(session.declare_publisher(keys.obs(r), congestion_control=block), observations[r])
                      for r in robot_ids]
        ticker = _Ticker(publishers, robots, ticks)
        session.declare_subscriber(keys.all_cmds, ticker.on_command)
        session.liveliness().declare_subscriber(keys.alive_robots, lambda s: arrivals.put(str(s.key_expr)),
                                                history=True)
        session.liveliness().declare_subscriber(keys.alive_recorder, lambda s: arrivals.put("recorder"),
                                                history=True)
        session.declare_queryable(keys.config, lambda q: q.reply(keys.config, config_reply))
        done = session.declare_publisher(keys.event("run"), congestion_control=block)
        token = session.liveliness().declare_token(keys.alive_world)
        _wait_for_arrivals(arrivals, robots, wait_recorder)
        started = time.monotonic()
        ticker.start()
        ticker.wait()
        finished = time.monotonic()
        done.put(wire.encode(wire.RunEvent(0, "finish", tuple(robot_ids), 0)))
        token.undeclare()
    published = {keys.obs(r): ticks for r in robot_ids}
    published[keys.event("run")] = 1
    return {"robots": robots, "ticks": ticks, "wall_seconds": finished - started, "started": started,
            "finished": finished, "obs_bytes": round(sum(map(len, observations.values())) / robots),
            "published": published}


class _Ticker:
    """As world/node.py's Inbox in lockstep: the callback that brings a tick's last command sends the next tick."""

    def __init__(self, publishers, robots: int, ticks: int):
        self.publishers, self.robots, self.ticks = publishers, robots, ticks
        self.tick = self.replies = 0
        self.lock = threading.Lock()
        self.finished = threading.Event()
        self.last_reply = time.monotonic()

    def start(self) -> None:
        with self.lock:
            self.last_reply = time.monotonic()
            self._send()

    def on_command(self, sample) -> None:
        sample.payload.to_bytes()   # the copy the world makes of each command
        with self.lock:
            self.last_reply = time.monotonic()
            self.replies += 1
            if self.replies == self.robots:
                self.replies, self.tick = 0, self.tick + 1
                if self.tick < self.ticks:
                    self._send()
                else:
                    self.finished.set()

    def _send(self) -> None:
        for publisher, payload in self.publishers:
            publisher.put(payload)

    def wait(self) -> None:
        while not self.finished.wait(0.5):
            if time.monotonic() - self.last_reply > REPLY_TIMEOUT_SECONDS:
                raise FloorError(f"a command did not come within {REPLY_TIMEOUT_SECONDS:g} s")


def _wait_for_arrivals(arrivals: queue.SimpleQueue, robots: int, wait_recorder: bool) -> None:
    seen: set[str] = set()
    deadline = time.monotonic() + JOIN_TIMEOUT_SECONDS
    while len(seen - {"recorder"}) < robots or (wait_recorder and "recorder" not in seen):
        try:
            seen.add(arrivals.get(timeout=max(0.0, deadline - time.monotonic())))
        except queue.Empty:
            raise FloorError(f"only {len(seen - {'recorder'})} of {robots} agents"
                             f"{' and no recorder' if wait_recorder and 'recorder' not in seen else ''} "
                             f"came within {JOIN_TIMEOUT_SECONDS:g} s") from None


# ---------------------------------------------------------------- agent side
def run_agent(robot_id: str, namespace: str, connect: list[str], wait_seconds: float = 30.0) -> dict:
    """Answer every observation with one command until the world's finish; returns what was published."""
    import zenoh

    keys = wire.Keys(namespace)
    ends: queue.SimpleQueue = queue.SimpleQueue()
    reply = command_payload(robot_id)
    config = session_config("client", connect=connect, lease_ms=AGENT_LEASE_MS)
    sent = [0]
    with open_session(config, wait_seconds) as session:
        cmd_pub = session.declare_publisher(keys.cmd(robot_id), congestion_control=zenoh.CongestionControl.BLOCK)

        def answer(sample) -> None:   # in Zenoh's callback, as the real agent answers
            sample.payload.to_bytes()   # the copy a real agent makes of each observation
            cmd_pub.put(reply)
            sent[0] += 1

        observations = session.declare_subscriber(keys.obs(robot_id), answer)
        session.declare_subscriber(keys.event("run"), lambda sample: ends.put(None))
        session.liveliness().declare_subscriber(   # a world that dies also ends the agent, as in the real one
            keys.alive_world, lambda s: ends.put(None) if s.kind == zenoh.SampleKind.DELETE else None)
        token = session.liveliness().declare_token(keys.alive_robot(robot_id))   # last, as the real agent
        ends.get()
        observations.undeclare()
        token.undeclare()
    return {"robot_id": robot_id, "published": {keys.cmd(robot_id): sent[0]}}
