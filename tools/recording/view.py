"""`vchain view`: a live bridge from a run's Zenoh namespace to the Foxglove app, over foxglove-sdk's WebSocket
server, with the same Foxglove channels the recorder writes (tools/recording/foxglove.py)."""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tools.recording import foxglove as channels
from tools.recording.recorder import ConfigCapture, enqueue_into, foxglove_channels, write_pending
from world.protocol import Keys
from world.protocol.session import open_session, session_config

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
WAIT_SLICE_SECONDS = 0.1
log = logging.getLogger(__name__)


class ServerError(RuntimeError):
    """The WebSocket server could not start (port in use, unknown host)."""


@dataclass
class ViewOptions:
    namespace: str
    connect: list[str]
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    wait_seconds: float = 30.0
    zenoh_config: Path | None = None


@dataclass
class ViewStats:
    received: int = 0                                       # payloads from Zenoh
    published: dict[str, int] = field(default_factory=dict)  # Foxglove messages per topic
    rejected: int = 0


# The arena changes only with the task values and comes every ARENA_PERIOD_S simulated seconds; a client that
# subscribes in between gets the last one again within this many wall seconds. (Logging it from the server's
# on_subscribe callback was not enough: the subscription did not always take effect before the message.)
LATCHED_TOPICS = frozenset({channels.ARENA_TOPIC})
LATCH_REPEAT_SECONDS = 1.0


class Bridge:
    """Payloads in, Foxglove messages out on SDK channels (created on first use, so the server advertises them)."""

    def __init__(self, context, server=None):
        import foxglove as sdk

        self._sdk, self._context, self._server = sdk, context, server
        self._channels: dict[str, object] = {}
        self._latched: dict[str, channels.FoxgloveMessage] = {}
        self._latched_at = 0.0
        self._builder = foxglove_channels()
        self._time_ns = 0
        self.stats = ViewStats()

    def write(self, key: str, payload: bytes) -> None:
        """One payload from the namespace (named write so ConfigCapture can hand the world's config here)."""
        self.stats.received += 1
        self.resend_latched()
        for message in self._builder.feed(key, payload):
            self._log(message)
            if message.topic in LATCHED_TOPICS:
                self._latched[message.topic] = message
                self._latched_at = time.monotonic()
        if self._builder.rejected > self.stats.rejected:
            self.stats.rejected = self._builder.rejected
            log.warning("not shown in Foxglove (%d so far): %s", self.stats.rejected, self._builder.last_error)

    def resend_latched(self) -> None:
        """The last arena again, once a second, for the clients that subscribed since it was sent."""
        now = time.monotonic()
        if now - self._latched_at >= LATCH_REPEAT_SECONDS:
            self._latched_at = now
            for message in self._latched.values():
                self._log(message)

    def _log(self, message: channels.FoxgloveMessage) -> None:
        self._channel(message).log(channels.to_json_bytes(message.message), log_time=message.log_time_ns)
        self.stats.published[message.topic] = self.stats.published.get(message.topic, 0) + 1
        if message.log_time_ns > self._time_ns and self._server is not None:
            self._time_ns = message.log_time_ns   # Foxglove's clock follows simulated time, not wall time
            self._server.broadcast_time(self._time_ns)

    def _channel(self, message: channels.FoxgloveMessage):
        channel = self._channels.get(message.topic)
        if channel is None:
            channel = self._channels[message.topic] = self._sdk.Channel(
                message.topic, schema=channels.schema(message.schema), context=self._context)
        return channel


def start_server(host: str, port: int, name: str, context):
    """foxglove-sdk's WebSocket server, advertising the time capability; ServerError when it cannot bind."""
    import foxglove as sdk
    from foxglove.websocket import Capability

    try:
        return sdk.start_server(name=name, host=host, port=port, context=context, capabilities=[Capability.Time])
    except RuntimeError as exc:
        raise ServerError(f"cannot serve on {host}:{port}: {str(exc).removeprefix('FoxgloveError: ')}") from None


def view(options: ViewOptions, stop: threading.Event,
         on_ready: Callable[[object], None] | None = None) -> ViewStats:
    """Bridge `<namespace>/**` to a Foxglove WebSocket server until `stop` is set.

    `on_ready(server)` runs once the server is up and the subscriber declared. Raises ServerError when the
    server cannot start, SessionError when no router answers within `options.wait_seconds`.
    """
    import foxglove as sdk

    keys = Keys(options.namespace)
    context = sdk.Context()
    server = start_server(options.host, options.port, f"vchain {options.namespace}", context)
    try:
        config = session_config("client", connect=options.connect, config_file=options.zenoh_config)
        with open_session(config, options.wait_seconds) as session:
            bridge = Bridge(context, server)
            inbox: queue.Queue = queue.Queue()
            subscriber = session.declare_subscriber(keys.everything, enqueue_into(inbox))
            world_config = ConfigCapture(session, keys, bridge)   # the arena: the config is a query, not a put
            world_watch = session.liveliness().declare_subscriber(keys.alive_world, world_config.on_world_liveliness)
            world_config.world_seen.set()   # ask once at the start; again whenever a world appears
            try:
                if on_ready is not None:
                    on_ready(server)
                _bridge_until_stopped(inbox, bridge, stop, lambda: (world_config.poll(), bridge.resend_latched()))
            finally:
                world_watch.undeclare()
                subscriber.undeclare()
    finally:
        server.stop()
    return bridge.stats


def _bridge_until_stopped(inbox: queue.Queue, bridge: Bridge, stop: threading.Event, on_idle: Callable[[], None]):
    while not stop.is_set():
        on_idle()
        write_pending(inbox, bridge, wait=WAIT_SLICE_SECONDS)
