"""`vchain view` with a real world and agents over Zenoh, watched by a real Foxglove WebSocket client."""
from __future__ import annotations

import json
import re
import signal
import struct
import time

import jsonschema
import pytest
from websockets.exceptions import InvalidHandshake, InvalidURI
from websockets.sync.client import connect

from tests.integration.conftest import start, wait_until
from tools.recording.foxglove import schema
from world.protocol.session import free_port

pytestmark = pytest.mark.integration

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA, TIME = 0x01, 0x02   # the server's binary opcodes


def connect_when_up(port: int, view, timeout: float = 60.0):
    def attempt():
        if view.poll() is not None:
            raise AssertionError(f"vchain view exited with {view.returncode}: {view.communicate()[1].decode()}")
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=2)
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError):
            return None
    return wait_until(attempt, timeout, f"the Foxglove WebSocket server on port {port}", interval=0.2)


class Client:
    """The app's side of the protocol: read advertisements, subscribe to every channel, collect messages."""

    def __init__(self, ws):
        self.ws = ws
        self.channels: dict[int, dict] = {}        # channel id -> advertised channel
        self.subscriptions: dict[int, int] = {}    # subscription id -> channel id
        self.messages: dict[str, list[tuple[int, bytes]]] = {}   # topic -> (timestamp, payload)
        self.times: list[int] = []
        self.server_info: dict | None = None
        self.other: list[dict] = []   # status messages and anything else
        self.resubscribed = 0         # subscriptions the server refused and we made again

    def pump(self, timeout: float) -> None:
        frame = self.ws.recv(timeout=timeout)
        if isinstance(frame, str):
            self._on_json(json.loads(frame))
        elif frame[0] == MESSAGE_DATA:
            subscription, timestamp = struct.unpack_from("<IQ", frame, 1)
            topic = self.channels[self.subscriptions[subscription]]["topic"]
            self.messages.setdefault(topic, []).append((timestamp, bytes(frame[13:])))
        elif frame[0] == TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def _on_json(self, message: dict) -> None:
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            for channel in message["channels"]:
                self.channels[channel["id"]] = channel
            self._subscribe([channel["id"] for channel in message["channels"]])
        else:
            self.other.append(message)
            # foxglove-sdk 0.30 sends an advertisement before it records the channels for this client, so a
            # subscribe that comes back at once can be refused; the app's answer is to subscribe again.
            refused = re.fullmatch(r"Unknown channel ID: (\d+)", str(message.get("message", "")))
            if message["op"] == "status" and refused and int(refused[1]) in self.channels:
                self.resubscribed += 1
                self._subscribe([int(refused[1])])

    def _subscribe(self, channel_ids: list[int]) -> None:
        new = []
        for channel_id in channel_ids:
            subscription = len(self.subscriptions) + 1
            self.subscriptions[subscription] = channel_id
            new.append({"id": subscription, "channelId": channel_id})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def topics(self) -> dict[str, dict]:
        return {channel["topic"]: channel for channel in self.channels.values()}


def test_view_serves_the_foxglove_channels_of_a_live_run(net, processes):
    port = free_port()
    processes.append(net.world("--robots", "2", "--sim-seconds", "600"))
    view = start("view", "--connect", net.endpoint, "--namespace", net.namespace, "--port", str(port))
    processes.append(view)
    with connect_when_up(port, view) as ws:
        client = Client(ws)
        assert ws.subprotocol == SUBPROTOCOL
        wait_for(client, view, lambda: "/arena" in client.topics(), "the arena's channel (from the world's config)")
        processes += [net.agent("r0"), net.agent("r1")]
        wait_for(client, view, lambda: len(client.messages.get("/scene", [])) >= 3 and client.messages.get("/group")
                 and all(f"/robot/{r}/laser" in client.messages for r in ("r0", "r1"))
                 and client.messages.get("/arena"),   # sent before we subscribed: it must come again
                 "SceneUpdate, arena, group and laser messages")

    print(f"subscriptions refused by the server and made again: {client.resubscribed}")
    assert client.server_info is not None and "time" in client.server_info["capabilities"]
    topics = client.topics()
    assert {"/arena", "/scene", "/tf", "/group", "/robot/r0/laser", "/robot/r1/laser"} <= set(topics)
    for name in ("/arena", "/scene"):
        assert (topics[name]["schemaName"], topics[name]["encoding"], topics[name]["schemaEncoding"]) == (
            "foxglove.SceneUpdate", "json", "jsonschema")
        assert json.loads(topics[name]["schema"]) == schema("foxglove.SceneUpdate")
    assert topics["/robot/r0/laser"]["schemaName"] == "foxglove.LaserScan"
    assert topics["/tf"]["schemaName"] == "foxglove.FrameTransforms"

    scene_validator = jsonschema.Draft202012Validator(schema("foxglove.SceneUpdate"))
    scenes = [json.loads(payload) for _, payload in client.messages["/scene"]]
    for scene in scenes:
        scene_validator.validate(scene)
    assert {entity["id"] for entity in scenes[-1]["entities"]} == {"robot/r0", "robot/r1"}
    arena = json.loads(client.messages["/arena"][-1][1])
    assert {"arena/walls", "arena/beacon/0"} <= {entity["id"] for entity in arena["entities"]}
    laser = json.loads(client.messages["/robot/r0/laser"][-1][1])
    jsonschema.validate(laser, schema("foxglove.LaserScan"))
    assert laser["frame_id"] == "r0" and len(laser["ranges"]) == 181
    # message timestamps are on the recorder's clock (2024-01-01 + simulated time), and so is the server time
    stamps = [timestamp for timestamp, _ in client.messages["/scene"]]
    assert stamps == sorted(stamps) and all(1_704_067_200 * 10 ** 9 <= t < 1_704_153_600 * 10 ** 9 for t in stamps)
    assert client.times and client.times[-1] >= stamps[0]

    view.send_signal(signal.SIGINT)
    _, stderr = view.communicate(timeout=30)
    assert view.returncode == 0, stderr.decode()
    assert "Foxglove messages on" in stderr.decode().strip().splitlines()[-1]


def wait_for(client: Client, view, done, what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            counts = {topic: len(messages) for topic, messages in sorted(client.messages.items())}
            view.send_signal(signal.SIGINT)   # its last line says what it published
            raise AssertionError(f"timed out after {timeout} s waiting for {what}; advertised "
                                 f"{sorted(client.topics())}, received {counts}; other {client.other[:5]}; "
                                 f"the view said {view.communicate(timeout=30)[1].decode()[-2000:]}")
        try:
            client.pump(timeout=min(1.0, remaining))
        except TimeoutError:
            pass


def test_view_refuses_a_port_in_use_with_one_line(net, processes):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        view = start("view", "--connect", net.endpoint, "--namespace", net.namespace, "--port", str(taken))
        processes.append(view)
        _, stderr = view.communicate(timeout=30)
    lines = stderr.decode().strip().splitlines()
    assert view.returncode == 2 and len(lines) == 1, stderr.decode()
    assert f"cannot serve on 127.0.0.1:{taken}" in lines[0] and "in use" in lines[0]
