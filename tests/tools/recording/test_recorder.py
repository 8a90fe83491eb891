"""Tests of tools.recording.recorder with real MCAP files, real child processes and real Zenoh sessions on loopback."""
from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from dataclasses import fields
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from mcap.reader import make_reader

from tools.recording.reader import RECORDING_EPOCH_NS, RecordingError, TruncatedRecordingWarning, read_recording
from tools.recording.recorder import RecordingWriter, json_schema
from world import protocol
from world.protocol import (AgentStatus, ArrivalEvent, Command, Keys, Observation, RunEvent,
                            SetValues, WorldConfig, WorldState, encode)

PYTHON = sys.executable
GARBAGE = b"\xc1 not msgpack at all"


# ---------------------------------------------------------------- helpers
def observation(tick: int, robot: str, beams: int = 181,
                rng=np.random.default_rng(1)) -> Observation:   # noqa: B008  (one generator for all calls)
    return Observation(tick=tick, stamp_ns=tick * 50_000_000, robot_id=robot, pose=(1.0, 2.0, 0.5),
                       laser_ranges=rng.uniform(0, 8, beams).astype("<f4"), beacons=((3.0, 1.2, -0.4),),
                       blobs=((0.1, 2.0, 14.0), (-0.3, 4.0, 6.0)), stalled=False, carrying=tick % 2 == 0,
                       arrival=(1.0, 1.0, 17.0) if tick % 10 == 0 else None, final=False)


def command(tick: int, robot: str) -> Command:
    return Command(tick=tick, stamp_ns=tick * 50_000_000, robot_id=robot, linear=0.4, angular=-0.1,
                   target=tick % 4, behaviour="approach")


def sample_run(ticks: int = 60) -> list[tuple[str, bytes]]:
    """A few hundred encoded messages across many keys and types, plus stamp-less and undecodable ones."""
    keys = Keys("rt")
    messages = [(keys.config, encode(WorldConfig(scenario={"arena": [12, 8]}, values=(17.0, 14.0))))]
    for tick in range(ticks):
        stamp = tick * 50_000_000
        for robot in ("r0", "r1", "r2"):
            messages.append((keys.obs(robot), encode(observation(tick, robot))))
            messages.append((keys.cmd(robot), encode(command(tick, robot))))
        if tick % 7 == 0:
            messages.append((keys.event("arrival"), encode(ArrivalEvent(
                stamp_ns=stamp, robot_id="r1", target=2, circuit=1, delivery=True, reward=17.0))))
            messages.append((keys.status("r1"), encode(AgentStatus(
                stamp_ns=stamp, robot_id="r1", controller="q", carrying=True, target=1,
                q_values=tuple(range(8)), cumulative_reward=3.5, avoidances=2, decisions=9))))
        if tick % 20 == 0:
            messages.append((keys.state, encode(WorldState(
                stamp_ns=stamp, tick=tick, robot_ids=("r0", "r1"), poses=((0, 0, 0), (1, 1, 1)),
                carrying=(True, False), targets=(1, -1), values=(17.0, 14.0)))))
            messages.append((keys.set_values, encode(SetValues(values=(20.0, 14.0)))))
        if tick == 30:
            messages.append((keys.event("garbage"), GARBAGE))
    messages.append((keys.event("run"), encode(RunEvent(stamp_ns=ticks * 50_000_000, phase="finish",
                                                       robots=("r0", "r1", "r2"), seed=7))))
    return messages


def expected_log_times(messages: list[tuple[str, bytes]]) -> list[int]:
    """Epoch + stamp_ns; a message without a stamp (or undecodable) takes the last one seen."""
    last, times = RECORDING_EPOCH_NS, []
    for _, payload in messages:
        try:
            last = RECORDING_EPOCH_NS + protocol.decode(payload).stamp_ns
        except (protocol.ProtocolError, AttributeError):
            pass
        times.append(last)
    return times


def by_key(items) -> dict[str, list[bytes]]:
    grouped: dict[str, list[bytes]] = {}
    for key, payload in items:
        grouped.setdefault(key, []).append(payload)
    return grouped


def write_recording(path: Path, messages, **options) -> RecordingWriter:
    with RecordingWriter(path, **options) as writer:
        for key, payload in messages:
            writer.write(key, payload)
    return writer


def read_all_strictly(path: Path) -> list[tuple[str, int, bytes]]:
    """read_recording, failing on any warning (a finished file must not look truncated)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return list(read_recording(path))


def read_truncated(path: Path) -> list[tuple[str, int, bytes]]:
    with pytest.warns(TruncatedRecordingWarning):
        return list(read_recording(path))


# A validator for the JSON Schema subset json_schema emits (the jsonschema package is not installed here).
def conforms(value, schema: dict) -> bool:
    if "anyOf" in schema:
        return any(conforms(value, option) for option in schema["anyOf"])
    if "const" in schema and value != schema["const"]:
        return False
    kind = schema.get("type")
    checks = {"object": lambda v: isinstance(v, dict), "array": lambda v: isinstance(v, list),
              "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
              "null": lambda v: v is None,
              "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
              "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)}
    if kind is not None and not checks[kind](value):
        return False
    if kind == "object":
        if any(name not in value for name in schema.get("required", [])):
            return False
        return all(conforms(value[name], sub) for name, sub in schema.get("properties", {}).items()
                   if name in value)
    if kind == "array":
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            return False
        return all(conforms(item, schema["items"]) for item in value) if "items" in schema else True
    return True


def as_json_value(value):
    """A wire value as a JSON document shows it: bytes as base64 text."""
    if isinstance(value, bytes):
        return base64.b64encode(value).decode()
    if isinstance(value, dict):
        return {key: as_json_value(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_json_value(item) for item in value]
    return value


# ---------------------------------------------------------------- writing and reading back
def test_round_trip_keeps_every_payload_per_key_with_channels_schemas_and_log_times(tmp_path):
    messages = sample_run()
    path = tmp_path / "run.mcap"
    writer = write_recording(path, messages)

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        everything = [(channel.topic, message.log_time, message.publish_time, message.data, schema, channel)
                      for schema, channel, message in reader.iter_messages(log_time_order=False)]
    # The Foxglove channels beside the raw ones (tested in their own tests below) start with '/'.
    read_back = [item for item in everything if not item[0].startswith("/")]
    foxglove_topics = {item[0] for item in everything if item[0].startswith("/")}
    assert foxglove_topics == set(writer.foxglove_counts) and "/tf" in foxglove_topics

    assert len(read_back) == len(messages) == sum(writer.counts.values())
    assert by_key((topic, data) for topic, _, _, data, _, _ in read_back) == by_key(messages)
    assert writer.counts == {key: len(payloads) for key, payloads in by_key(messages).items()}
    assert len(summary.channels) - len(foxglove_topics) == len(writer.counts) == len({key for key, _ in messages})
    assert summary.statistics.message_count == len(messages) + sum(writer.foxglove_counts.values())
    assert [log for _, log, _, _, _, _ in read_back] == expected_log_times(messages)
    assert all(log == publish for _, log, publish, _, _, _ in read_back)

    for _, _, _, data, schema, channel in read_back:
        assert channel.message_encoding == "msgpack"
        if data == GARBAGE:
            assert schema is None or schema.name in ("", "unknown")
        else:
            type_name = protocol.decode(data).__class__.__name__
            assert (schema.encoding, schema.name) == ("jsonschema", type_name)
            assert json.loads(schema.data) == json_schema(protocol.message_types()[type_name])
    assert writer.undecodable == 1
    assert GARBAGE in by_key(messages)[Keys("rt").event("garbage")]

    # read_recording agrees with mcap's own reader, in file order, and sees a finished file.
    assert read_all_strictly(path) == [(topic, log, data) for topic, log, _, data, _, _ in everything]


def test_json_schemas_are_structurally_valid_and_describe_every_field():
    for name, cls in protocol.message_types().items():
        schema = json_schema(cls)
        json.dumps(schema)  # a JSON document
        assert schema["type"] == "object" and schema["title"] == name
        assert set(schema["properties"]) == {f.name for f in fields(cls)} | {"v", "type"}
        assert set(schema["required"]) == set(schema["properties"])
        assert schema["properties"]["type"] == {"const": name, "description": "message type"}
        for prop in schema["properties"].values():
            assert prop.get("type") in {None, "object", "array", "string", "boolean", "integer", "number"}
            assert "type" in prop or "anyOf" in prop or "const" in prop
    laser = json_schema(Observation)["properties"]["laser_ranges"]
    assert "float32 little-endian bytes" in laser["description"]
    assert json_schema(Observation)["properties"]["arrival"]["anyOf"][1] == {"type": "null"}


def test_every_recorded_message_conforms_to_its_channel_schema(tmp_path):
    path = tmp_path / "run.mcap"
    write_recording(path, sample_run(ticks=25))
    checked = set()
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            if message.data == GARBAGE or channel.message_encoding == "json":   # Foxglove's: tested below
                continue
            wire = as_json_value(msgpack.unpackb(message.data, raw=False))
            assert conforms(wire, json.loads(schema.data)), (schema.name, wire)
            checked.add(schema.name)
    assert {"Observation", "Command", "ArrivalEvent", "AgentStatus", "WorldState", "RunEvent",
            "WorldConfig", "SetValues"} <= checked
    # and the validator is not vacuous
    bad = as_json_value(msgpack.unpackb(encode(command(1, "r0")), raw=False)) | {"linear": "fast"}
    assert not conforms(bad, json_schema(Command))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["h/a", "h/b/c", "h/**odd key**"]), st.binary(max_size=300)),
                max_size=60))
def test_arbitrary_payloads_round_trip_byte_for_byte(messages):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "any.mcap"
        writer = write_recording(path, messages, flush_every=7)
        assert [(topic, data) for topic, _, data in read_all_strictly(path)] == messages
        assert writer.undecodable == len(messages)  # random bytes are not protocol messages
        assert all(log == RECORDING_EPOCH_NS for _, log, _ in read_all_strictly(path))


def test_finish_twice_is_harmless_and_writing_after_finish_is_refused(tmp_path):
    writer = RecordingWriter(tmp_path / "x.mcap")
    writer.write("k/a", encode(command(3, "r0")))
    writer.finish()
    writer.finish()
    with pytest.raises(ValueError):
        writer.write("k/a", b"late")
    assert [(t, log) for t, log, _ in read_all_strictly(tmp_path / "x.mcap")] == [
        ("k/a", RECORDING_EPOCH_NS + 150_000_000)]


# ---------------------------------------------------------------- durability
def test_unflushed_messages_reach_the_file_within_the_flush_interval(tmp_path):
    path = tmp_path / "open.mcap"
    writer = RecordingWriter(path, flush_interval=0.2)
    for tick in range(5):
        writer.write("k/cmd", encode(command(tick, "r0")))
    assert read_truncated(path) == []  # still in the open chunk: nothing on disk yet
    time.sleep(0.25)
    writer.maybe_flush()  # what the recorder's loop calls while idle
    assert len(read_truncated(path)) == 5
    writer.finish()
    assert len(read_all_strictly(path)) == 5


_CHILD_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from tools.recording.recorder import RecordingWriter
    from world.protocol import Observation, encode

    mode, path = sys.argv[1], sys.argv[2]
    rng = np.random.default_rng(0)

    def payload(i):
        return encode(Observation(tick=i, stamp_ns=i, robot_id="r0", pose=(0.0, 0.0, 0.0),
                                  laser_ranges=rng.uniform(0, 8, 181).astype("<f4"), beacons=(), blobs=(),
                                  stalled=False, carrying=False, arrival=None, final=False))

    writer = RecordingWriter(path)  # the recorder's own flush policy
    if mode == "pause":  # 1050 messages, then hang: the last 50 were never flushed
        for i in range(1050):
            writer.write("k/obs", payload(i))
        print("ready", flush=True)
        time.sleep(60)
    else:  # stream on at about 4000 messages/s, reporting progress, until killed
        i = 0
        while True:
            for _ in range(20):
                writer.write("k/obs", payload(i))
                i += 1
            writer.maybe_flush()
            if i % 200 == 0:
                print(i, flush=True)
            time.sleep(0.005)
""")


def run_child_until(tmp_path: Path, mode: str, until) -> tuple[Path, list[str]]:
    path = tmp_path / f"killed-{mode}.mcap"
    child = subprocess.Popen([PYTHON, "-c", _CHILD_WRITER, mode, str(path)], stdout=subprocess.PIPE, text=True)
    lines: list[str] = []
    try:
        for line in child.stdout:
            lines.append(line.strip())
            if until(lines[-1]):
                break
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    return path, lines


def assert_ticks_are_a_prefix(recovered) -> None:
    ticks = [protocol.decode(payload).tick for _, _, payload in recovered]
    assert ticks == list(range(len(ticks)))
    assert all(log == RECORDING_EPOCH_NS + tick for (_, log, _), tick in zip(recovered, ticks))


def test_a_writer_killed_after_unflushed_writes_loses_only_those(tmp_path):
    path, _ = run_child_until(tmp_path, "pause", lambda line: line == "ready")
    with pytest.raises(Exception):
        make_reader(open(path, "rb")).get_summary()  # really unfinished: no summary to find
    recovered = read_truncated(path)
    assert 1050 - 100 <= len(recovered) < 1050
    assert_ticks_are_a_prefix(recovered)


def test_a_writer_killed_mid_stream_keeps_all_but_the_last_flush(tmp_path):
    path, lines = run_child_until(tmp_path, "stream", lambda line: int(line) >= 2000)
    written_before_kill = int(lines[-1])
    recovered = read_truncated(path)
    assert len(recovered) >= written_before_kill - 100
    assert_ticks_are_a_prefix(recovered)


def test_a_file_cut_anywhere_reads_as_a_prefix_or_is_refused(tmp_path):
    messages = sample_run(ticks=12)
    path = tmp_path / "whole.mcap"
    write_recording(path, messages, flush_every=10)
    whole = path.read_bytes()
    full = read_all_strictly(path)
    cut = tmp_path / "cut.mcap"
    for size in sorted(set(range(0, len(whole), 97)) | {8, 9, len(whole) - 1}):
        cut.write_bytes(whole[:size])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                recovered = list(read_recording(cut))
            except RecordingError:
                assert size < 100, f"a file cut at {size} bytes still has its header"
                continue
        assert recovered == full[:len(recovered)], size
        assert [w.category for w in caught] == [TruncatedRecordingWarning], size
    assert len([topic for topic, _, _ in full if not topic.startswith("/")]) == len(messages)


def test_files_that_are_not_recordings_are_refused_with_one_line(tmp_path):
    cases = {"empty.mcap": b"", "text.mcap": b"hello, this is not mcap\n", "magic.mcap": b"\x89MCAP0\r\n"}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(RecordingError) as error:
            list(read_recording(tmp_path / name))
        assert str(tmp_path / name) in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(RecordingError, match="cannot open"):
        list(read_recording(tmp_path / "missing.mcap"))


def test_writer_throughput_for_1kb_payloads(tmp_path):
    """Measured and printed (run with -s), not asserted: the machine is shared and noisy."""
    payload = encode(observation(1, "r0", beams=200))
    assert 900 <= len(payload) <= 1200
    count = 20_000
    started = time.perf_counter()
    with RecordingWriter(tmp_path / "speed.mcap") as writer:
        for _ in range(count):
            writer.write("speed/robot/r0/obs", payload)
    rate = count / (time.perf_counter() - started)
    print(f"\nRecordingWriter: {rate:,.0f} messages/s for {len(payload)} B payloads (decode + write + flushes)")
    assert writer.counts == {"speed/robot/r0/obs": count}


# ---------------------------------------------------------------- the Foxglove channels
def channels_and_messages(path: Path) -> tuple[dict, list]:
    """Every channel (topic -> (channel, schema)) and message (topic, message) of a file, by mcap's own reader."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        channels = {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
        messages = [(channel.topic, message) for _, channel, message in reader.iter_messages(log_time_order=False)]
    return channels, messages


def test_a_recording_has_the_foxglove_channels_and_the_raw_channels_unchanged(tmp_path):
    import jsonschema

    from tests.tools.recordings import make_recording
    from tools.recording import foxglove

    with_foxglove = make_recording(tmp_path / "on.mcap", robots=2, sim_seconds=30.0)
    without = make_recording(tmp_path / "off.mcap", robots=2, sim_seconds=30.0, foxglove=False)
    channels_on, messages_on = channels_and_messages(tmp_path / "on.mcap")
    channels_off, messages_off = channels_and_messages(tmp_path / "off.mcap")

    # The raw channels: the same payloads, log times and sequence numbers in the same order, the same counts.
    def raw(messages):
        return [(topic, m.log_time, m.sequence, m.data) for topic, m in messages if not topic.startswith("/")]
    assert raw(messages_on) == raw(messages_off) and len(raw(messages_on)) == sum(without.counts.values())
    assert with_foxglove.counts == without.counts and without.foxglove_counts == {}
    assert {topic for topic in channels_off if topic.startswith("/")} == set()

    expected = {"/arena": "foxglove.SceneUpdate", "/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
                "/group": "vchain.GroupState", "/robot/r0/laser": "foxglove.LaserScan",
                "/robot/r1/laser": "foxglove.LaserScan", "/robot/r0/status": "vchain.RobotStatus",
                "/robot/r1/status": "vchain.RobotStatus"}
    foxglove_channels = {topic: pair for topic, pair in channels_on.items() if topic.startswith("/")}
    assert {topic: schema.name for topic, (_, schema) in foxglove_channels.items()} == expected
    validators = {}
    for topic, (channel, schema) in foxglove_channels.items():
        assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
        assert json.loads(schema.data) == foxglove.schema(schema.name)   # the vendored published schema
        validators[topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
    counted = {}
    for topic, message in messages_on:
        if topic in validators:
            document = json.loads(message.data)
            validators[topic].validate(document)
            if "timestamp" in document:   # one clock: log time = the message's own timestamp
                stamp = document["timestamp"]
                assert message.log_time == stamp["sec"] * 1_000_000_000 + stamp["nsec"] >= RECORDING_EPOCH_NS
            counted[topic] = counted.get(topic, 0) + 1
    assert counted == with_foxglove.foxglove_counts and counted["/scene"] == with_foxglove.counts["vc/world/state"]
    assert with_foxglove.foxglove_rejected == 0


def test_the_recorder_writes_foxglove_channels_unless_told_not_to():
    from tools.cli.verb import record

    assert record.record_parser().parse_args(["-o", "x.mcap"]).foxglove is True
    assert record.record_parser().parse_args(["-o", "x.mcap", "--no-foxglove"]).foxglove is False
    line = record._summary({"vc/world/state": 4}, Path("x.mcap"), {"/scene": 4, "/tf": 4})
    assert line.endswith("; Foxglove: 8 messages on 2 channels")
    assert "Foxglove" not in record._summary({"vc/world/state": 4}, Path("x.mcap"))


# ---------------------------------------------------------------- live over Zenoh
def start_recorder(output: Path, namespace: str, port: int, wait: float = 10.0) -> subprocess.Popen:
    return subprocess.Popen([PYTHON, "-m", "tools", "record", "-o", str(output), "--namespace", namespace,
                             "--connect", f"tcp/127.0.0.1:{port}", "--wait", str(wait)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_token(session, key: str, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(reply.ok is not None for reply in session.liveliness().get(key, timeout=1.0)):
            return
        time.sleep(0.05)
    raise AssertionError(f"no liveliness token {key} after {timeout} s")


@pytest.mark.integration
def test_live_recorder_keeps_every_message_published_with_block(tmp_path):
    import zenoh
    from world.protocol.session import free_port, open_session, session_config

    port, namespace = free_port(), f"rec{os.getpid()}"
    keys = Keys(namespace)
    output = tmp_path / "live.mcap"
    topics = [keys.obs("r0"), keys.cmd("r0"), keys.obs("r1"), keys.event("arrival")]
    with open_session(session_config("router", listen=[f"tcp/127.0.0.1:{port}"])) as router:
        recorder = start_recorder(output, namespace, port)
        try:
            wait_for_token(router, keys.alive_recorder)
            publishers = [router.declare_publisher(topic, congestion_control=zenoh.CongestionControl.BLOCK)
                          for topic in topics]
            sent = []
            for tick in range(750):
                for topic, publisher in zip(topics, publishers):
                    payload = (encode(observation(tick, "r0")) if topic.endswith("obs") else
                               encode(command(tick, "r0")))
                    publisher.put(payload)
                    sent.append((topic, payload))
            recorder.send_signal(signal.SIGINT)
            _, stderr = recorder.communicate(timeout=15)
        finally:
            recorder.kill()
        assert recorder.returncode == 0, stderr
        assert not list(router.liveliness().get(keys.alive_recorder, timeout=1.0))  # token gone
    recovered = read_all_strictly(output)
    assert by_key((topic, payload) for topic, _, payload in recovered) == by_key(sent)
    assert len(recovered) == 3000
    summary = stderr.strip().splitlines()[-1]
    assert "3000 messages on 4 keys" in summary and all(f"{topic} 750" in summary for topic in topics)


def test_bad_output_path_exits_2_with_one_line(tmp_path):
    for output in (tmp_path / "missing" / "run.mcap", tmp_path):
        result = subprocess.run([PYTHON, "-m", "tools", "record", "-o", str(output)],
                                capture_output=True, text=True, timeout=30)
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
        assert str(output.parent if output != tmp_path else output) in result.stderr


def test_nothing_listening_exits_2_with_one_line(tmp_path):
    from world.protocol.session import free_port

    result = subprocess.run([PYTHON, "-m", "tools", "record", "-o", str(tmp_path / "x.mcap"), "--wait", "0.3",
                             "--connect", f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "no Zenoh router" in result.stderr
    assert not (tmp_path / "x.mcap").exists()
