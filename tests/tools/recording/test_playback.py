"""`vchain play` with real Zenoh on loopback: a replay into a fresh namespace recorded by a real `vchain record`
holds the original payloads key by key; topics, offset, rate and pause; bad options exit 2 in one line.
Also the recorder's capture of the world's config, which a replay depends on."""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
import uuid
import warnings
from functools import partial
from pathlib import Path

import pytest

from tools.recording.reader import TruncatedRecordingWarning, read_recording
from world.protocol.session import free_port, open_session, session_config
from world import protocol as wire

from tests.processes import assert_one_line_error, start as start_process, vchain, wait_until
from tests.processes import processes  # noqa: F401  (a fixture)

from tests.tools.recordings import cut_mid_chunk, make_recording

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("play") / "run.mcap"
    make_recording(path, robots=2, sim_seconds=60.0, seed=2)
    return path


start = partial(start_process, text=True)


def tokens(session, key: str) -> set[str]:
    return {str(reply.ok.key_expr) for reply in session.liveliness().get(key, timeout=2.0) if reply.ok is not None}


def payloads_by_key(path: Path, namespace: str) -> dict[str, list[bytes]]:
    """Payloads per key of the raw channels, keys relative to the namespace (the Foxglove channels, named
    /..., are drawn from the raw ones by the recorder and are not replayed)."""
    grouped: dict[str, list[bytes]] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        for topic, _, payload in read_recording(path):
            if topic.startswith("/"):
                continue
            assert topic.startswith(namespace + "/"), topic
            grouped.setdefault(topic[len(namespace) + 1:], []).append(payload)
    return grouped


def stop(proc: subprocess.Popen, timeout: float = 20) -> tuple[str, str]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return out, err


# ---------------------------------------------------------------- the replay, recorded
def test_a_replay_into_a_fresh_namespace_records_the_same_payloads_per_key(run, tmp_path, processes):
    endpoint, namespace = f"tcp/127.0.0.1:{free_port()}", f"replay_{uuid.uuid4().hex[:8]}"
    keys = wire.Keys(namespace)
    processes.append(player := start("play", run, "--listen", endpoint, "--namespace", namespace,
                                     "--wait-recorder", "--rate", "25"))
    with open_session(session_config("client", connect=[endpoint]), 15.0) as session:
        # Before anything is played, the replay looks like a live world to tools that wait for one.
        wait_until(lambda: tokens(session, keys.alive_world), 15, "the world's token")
        assert tokens(session, keys.alive_robots) == {keys.alive_robot("r0"), keys.alive_robot("r1")}
        replies = [r.ok.payload.to_bytes() for r in session.get(keys.config, timeout=5.0) if r.ok is not None]
        assert replies == payloads_by_key(run, "vc")["world/config"]
        refusal = [wire.decode(r.ok.payload.to_bytes(), wire.ValuesReply)
                   for r in session.get(keys.set_values, payload=wire.encode(wire.SetValues((1.0, 2.0))),
                                        timeout=5.0) if r.ok is not None]
        assert len(refusal) == 1 and not refusal[0].accepted and "replay" in refusal[0].error
    replay = tmp_path / "replay.mcap"
    processes.append(recorder := start("record", "-o", replay, "--namespace", namespace, "--connect", endpoint))
    assert player.wait(60) == 0, player.stderr.read()
    _, recorder_log = stop(recorder)
    player_log = player.stderr.read()
    original = payloads_by_key(run, "vc")
    assert payloads_by_key(replay, namespace) == original
    published = sum(len(v) for k, v in original.items() if k != "world/config")
    assert f"published {published:,} messages on {len(original) - 1} keys" in player_log
    assert f"{published + 1} messages on {len(original)} keys" in recorder_log


def test_topics_offset_rate_and_pause_on_a_cut_recording(run, tmp_path, processes):
    cut = tmp_path / "cut.mcap"
    cut_mid_chunk(run, cut, 0.6)
    endpoint, namespace = f"tcp/127.0.0.1:{free_port()}", f"part_{uuid.uuid4().hex[:8]}"
    keys = wire.Keys(namespace)
    offset, rate = 20.0, 10.0
    processes.append(player := start("play", cut, "--topics", "vc/robot/r0/cmd", "vc/world/event/*",
                                     f"{namespace}/world/state", "--start-offset", offset, "--rate", rate,
                                     "--listen", endpoint, "--namespace", namespace, "--start-paused",
                                     "--wait-recorder"))
    received: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            received.append((str(sample.key_expr), sample.payload.to_bytes()))
    with open_session(session_config("client", connect=[endpoint]), 15.0) as session:
        wait_until(lambda: tokens(session, keys.alive_world), 15, "the world's token")
        session.declare_subscriber(keys.everything, on_sample)
        token = session.liveliness().declare_token(keys.alive_recorder)   # after the subscriber: in order
        time.sleep(1.0)
        assert not received and player.poll() is None   # paused
        resumed = time.monotonic()
        os.kill(player.pid, signal.SIGUSR1)
        assert player.wait(60) == 0
        elapsed = time.monotonic() - resumed
        token.undeclare()
    log = player.stderr.read()
    assert "warning:" in log and "truncated" in log
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        readable = list(read_recording(cut))
    wanted = {"vc/robot/r0/cmd", "vc/world/state"} | {t for t, _, _ in readable if t.startswith("vc/world/event/")}
    start_ns = readable[0][1] + int(offset * 1e9)
    expected = [(namespace + t[2:], p) for t, log_time, p in readable if t in wanted and log_time >= start_ns]
    assert expected and sorted(received) == sorted(expected)
    last_ns = max(log_time for t, log_time, _ in readable if t in wanted)
    assert elapsed >= 0.9 * (last_ns - start_ns) / 1e9 / rate   # timing kept, scaled by --rate
    stamps = [wire.decode(p).stamp_ns for k, p in received if k.endswith("/cmd")]
    assert min(stamps) >= offset * 1e9 and stamps == sorted(stamps)


# ---------------------------------------------------------------- bad options
def test_unknown_topics_exit_2_naming_them(run):
    result = vchain("play", run, "--topics", "vc/robot/r0/obs", "vc/robot/r9/obs", "nope/**",
                    "--listen", f"tcp/127.0.0.1:{free_port()}")
    assert_one_line_error(result, "unknown topics vc/robot/r9/obs, nope/**")
    assert "vc/robot/r0/obs" not in result.stderr.split("unknown")[1].split(":")[0]


def test_bad_play_options_exit_2_in_one_line(run, tmp_path):
    port = free_port()
    assert_one_line_error(vchain("play", run, "--start-offset", "61", "--listen", f"tcp/127.0.0.1:{port}"),
                          "past the end", "60.0 s long")
    assert_one_line_error(vchain("play", run, "--rate", "0"), "positive")
    assert_one_line_error(vchain("play", tmp_path / "none.mcap"), "No such file")
    (tmp_path / "text.mcap").write_text("no")
    assert_one_line_error(vchain("play", tmp_path / "text.mcap"), "not an MCAP file")
    import socket
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        busy_port = busy.getsockname()[1]
        assert_one_line_error(vchain("play", run, "--listen", f"tcp/127.0.0.1:{busy_port}"), "in use")


# ---------------------------------------------------------------- the recorder keeps the world's config
def test_the_recorder_records_the_config_of_a_world_that_comes_later(tmp_path, processes):
    endpoint, namespace = f"tcp/127.0.0.1:{free_port()}", f"cfg_{uuid.uuid4().hex[:8]}"
    keys = wire.Keys(namespace)
    config = wire.encode(wire.WorldConfig({"name": "test"}, (17.0, 14.0)))
    output = tmp_path / "late.mcap"
    with open_session(session_config("router", listen=[endpoint])) as router:
        processes.append(recorder := start("record", "-o", output, "--namespace", namespace, "--connect", endpoint))
        wait_until(lambda: tokens(router, keys.alive_recorder), 20, "the recorder")   # it gave up asking
        router.declare_queryable(keys.config, lambda query: query.reply(keys.config, config))
        world = router.liveliness().declare_token(keys.alive_world)
        deadline = time.monotonic() + 10
        recorded: list = []
        while time.monotonic() < deadline and keys.config not in [t for t, _, _ in recorded]:
            time.sleep(0.3)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TruncatedRecordingWarning)
                recorded = list(read_recording(output))   # flushed within a second
        stop(recorder)
        world.undeclare()
    topics = [(t, p) for t, _, p in read_recording(output)]
    assert (keys.config, config) in topics and topics.count((keys.config, config)) == 1
    info = vchain("info", "--json", output)
    assert '"schema": "WorldConfig"' in info.stdout
