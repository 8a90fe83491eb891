"""An agent process's side of checkpoints, on plain objects: its file of each checkpoint tick, and the rollback to
it when the world goes back in time; a file it cannot write costs the checkpoint, never the answer."""
from __future__ import annotations

from types import SimpleNamespace

from robot_agent.node import AgentOptions, ObservationServer, agent_for
from tests.robot_agent.test_agent import observation
from world import protocol as wire
from world.protocol import checkpoints
from world.protocol.scenario import Scenario


class _Sent(list):
    def put(self, payload: bytes) -> None:
        self.append(wire.decode(payload))


def _obs(tick: int) -> SimpleNamespace:
    payload = wire.encode(observation(tick, carrying=tick % 4 == 0))
    return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: payload))


def _server(tmp_path, **options) -> tuple[ObservationServer, _Sent]:
    opts = AgentOptions("r0", seed=7, checkpoint_every_s=0.5, checkpoint_dir=tmp_path, **options)
    sent = _Sent()
    return ObservationServer(agent_for(opts, Scenario()), sent, _Sent(), opts), sent


def test_an_observation_of_a_tick_already_answered_rolls_the_agent_back_to_its_checkpoint(tmp_path):
    server, sent = _server(tmp_path)
    for tick in range(1, 13):
        server.on_observation(_obs(tick))
    assert checkpoints.ticks_of(tmp_path, "r0") == [5, 10]          # every 5 ticks, the last two
    first = server.agent
    server.on_observation(_obs(11))                                   # the world resumed from tick 10
    assert server.agent is not first
    assert sent[-1] == sent[10] and sent[-1].tick == 11               # the same answer as the first time
    server.on_observation(_obs(12))
    assert sent[-1] == sent[11]


def test_a_resumed_agent_starts_from_its_file_and_without_one_it_ends_with_status_5(tmp_path):
    server, sent = _server(tmp_path)
    for tick in range(1, 12):
        server.on_observation(_obs(tick))
    resumed, resumed_sent = _server(tmp_path, resume=True)
    resumed.on_observation(_obs(11))
    assert resumed_sent == [sent[10]]
    lost, lost_sent = _server(tmp_path, resume=True)
    lost.on_observation(_obs(8))                                      # no file of tick 7
    assert lost_sent == [] and lost.ends.get_nowait() == 5


def test_a_checkpoint_that_cannot_be_written_is_counted_and_the_answer_still_goes_out(tmp_path):
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    server, sent = _server(blocked)
    for tick in range(1, 7):
        server.on_observation(_obs(tick))
    assert [c.tick for c in sent] == [1, 2, 3, 4, 5, 6] and server.checkpoint_failures == 1
