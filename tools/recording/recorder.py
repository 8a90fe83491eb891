"""The MCAP recorder: logs every message of one run (`<ns>/**`) byte for byte, one channel per key,
with JSON Schemas named after the protocol types and log times on one simulated-time clock; beside them,
JSON channels that Foxglove shows as they are (tools/recording/foxglove.py)."""
from __future__ import annotations

import json
import queue
import threading
import time
import types
import typing
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from tools.recording import foxglove
from tools.recording.reader import RECORDING_EPOCH_NS
from world import protocol
from world.protocol import Keys, ProtocolError
from world.protocol.session import open_session, session_config

_MAX_LOG_TIME = (1 << 64) - 1

FLUSH_EVERY_MESSAGES = 100     # a writer killed with -9 loses at most this many messages ...
FLUSH_INTERVAL_SECONDS = 1.0   # ... or this much wall time, whichever comes first
CHUNK_SIZE_BYTES = 256 * 1024  # an upper bound only: flushes close chunks long before this
STOP_QUIET_SECONDS = 0.25      # on stop, keep receiving until the subscriber was silent this long ...
STOP_LINGER_LIMIT_SECONDS = 2.0  # ... but never longer than this, so a flood cannot prevent exit
CONFIG_WAIT_SECONDS = 2.0      # how long the recorder asks for the world's config before recording without it


# ---------------------------------------------------------------- schemas
_FLOAT32_BYTES = {
    "type": "string",
    "contentEncoding": "base64",
    "contentMediaType": "application/octet-stream",
    "description": "float32 little-endian bytes (msgpack bin on the wire; base64 when shown as JSON)",
}
_SCALARS = {bool: {"type": "boolean"}, int: {"type": "integer"}, float: {"type": "number"},
            str: {"type": "string"}, dict: {"type": "object"}, bytes: _FLOAT32_BYTES,
            np.ndarray: _FLOAT32_BYTES, type(None): {"type": "null"}}


def _type_schema(annotation: Any) -> dict:
    """JSON Schema of one field annotation (the subset the protocol uses: scalars, tuples, optionals)."""
    if annotation in _SCALARS:
        return dict(_SCALARS[annotation])
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (types.UnionType, typing.Union):
        return {"anyOf": [_type_schema(arg) for arg in args]}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0])}
        if len(set(args)) == 1:
            return {"type": "array", "items": _type_schema(args[0]), "minItems": len(args), "maxItems": len(args)}
        return {"type": "array", "prefixItems": [_type_schema(arg) for arg in args],
                "minItems": len(args), "maxItems": len(args)}
    raise TypeError(f"no JSON Schema for annotation {annotation!r}")


def json_schema(message_cls: type) -> dict:
    """The JSON Schema of a protocol message as it is on the wire: its fields plus the 'v' and 'type' tags."""
    hints = typing.get_type_hints(message_cls)
    properties = {"v": {"const": protocol.PROTOCOL_VERSION, "description": "protocol version"},
                  "type": {"const": message_cls.__name__, "description": "message type"}}
    for field in fields(message_cls):
        properties[field.name] = _type_schema(hints[field.name])
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": message_cls.__name__,
              "type": "object", "properties": properties, "required": list(properties)}
    if message_cls.__doc__ and not message_cls.__doc__.startswith(message_cls.__name__ + "("):
        schema["description"] = message_cls.__doc__.strip()  # skip the docstring dataclass makes up
    return schema


# ---------------------------------------------------------------- writing
class RecordingWriter:
    """An MCAP file of raw payloads, one msgpack channel per key, flushed often enough to survive kill -9.

    With `foxglove` (the default) it also writes the Foxglove channels built from those payloads (scene,
    lasers, transforms, plottable values: tools/recording/foxglove.py) as JSON channels; `counts` counts raw payloads
    only, `foxglove_counts` those.
    """

    def __init__(self, path: Path | str, *, flush_every: int = FLUSH_EVERY_MESSAGES,
                 flush_interval: float = FLUSH_INTERVAL_SECONDS, chunk_size: int = CHUNK_SIZE_BYTES,
                 compression: CompressionType = CompressionType.ZSTD, metadata: dict[str, str] | None = None,
                 foxglove: bool = True):
        self.path = Path(path)
        self.counts: dict[str, int] = {}
        self.foxglove_counts: dict[str, int] = {}
        self.undecodable = 0
        self._foxglove = foxglove_channels() if foxglove else None
        self._flush_every = flush_every
        self._flush_interval = flush_interval
        self._file = open(self.path, "wb")
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._mcap.start(library="vchain recorder")
        self._mcap.add_metadata("vchain", {"epoch_ns": str(RECORDING_EPOCH_NS),
                                           "protocol_version": str(protocol.PROTOCOL_VERSION),
                                           **(metadata or {})})
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._last_log_time = RECORDING_EPOCH_NS
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._finished = False
        self.flush()  # the header alone already makes a readable (empty) recording

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.finish()

    def write(self, key: str, payload: bytes) -> None:
        """Append one payload as received; a payload that does not decode is kept and counted."""
        if self._finished:
            raise ValueError("write to a finished recording")
        payload = bytes(payload)
        try:
            message_cls, stamp_ns = protocol.peek(payload)
            if key not in self._channels:
                protocol.decode(payload)   # the first payload on a key picks its schema: check it in full
        except ProtocolError:
            message_cls, stamp_ns = None, None
            self.undecodable += 1
        log_time = self._log_time_of(stamp_ns)
        sequence = self.counts.get(key, 0)
        self._mcap.add_message(self._channel_for(key, message_cls), log_time=log_time, data=payload,
                               publish_time=log_time, sequence=sequence & 0xFFFFFFFF)
        self.counts[key] = sequence + 1
        self._unflushed += 1
        if self._foxglove is not None and message_cls is not None:
            for message in self._foxglove.feed(key, payload, (message_cls, stamp_ns)):
                self._write_foxglove(message)
        self.maybe_flush()

    @property
    def foxglove_rejected(self) -> int:
        """Payloads that decoded as messages but could not be turned into Foxglove messages (skipped)."""
        return self._foxglove.rejected if self._foxglove is not None else 0

    def _write_foxglove(self, message: foxglove.FoxgloveMessage) -> None:
        channel_id = self._channels.get(message.topic)
        if channel_id is None:
            # Foxglove topics start with '/', the raw keys never do (Zenoh keys cannot), so they cannot clash.
            channel_id = self._mcap.register_channel(message.topic, MessageEncoding.JSON,
                                                     self._foxglove_schema_for(message.schema))
            self._channels[message.topic] = channel_id
        log_time = min(max(message.log_time_ns, 0), _MAX_LOG_TIME)
        sequence = self.foxglove_counts.get(message.topic, 0)
        self._mcap.add_message(channel_id, log_time=log_time, data=foxglove.to_json_bytes(message.message),
                               publish_time=log_time, sequence=sequence & 0xFFFFFFFF)
        self.foxglove_counts[message.topic] = sequence + 1
        # Not counted in _unflushed: flushes (chunks) stay as many as without Foxglove; these are derived
        # messages, and the next flush, at most a second later, takes them along.

    def _foxglove_schema_for(self, name: str) -> int:
        return self._schema_id(name, lambda: json.dumps(foxglove.schema(name)).encode())

    def maybe_flush(self) -> None:
        """Flush when enough messages or enough time went by; call it also while idle."""
        if self._unflushed and (self._unflushed >= self._flush_every
                                or time.monotonic() - self._last_flush >= self._flush_interval):
            self.flush()

    def flush(self) -> None:
        """Close the current chunk and hand everything to the OS: after this a kill -9 loses nothing."""
        self._mcap.flush()  # finalizes the chunk in progress and flushes the file object
        self._unflushed = 0
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        """Write the summary and index so the file is a complete MCAP; a second call does nothing."""
        if self._finished:
            return
        self._finished = True
        try:
            self._mcap.finish()
        finally:
            self._file.close()

    def _log_time_of(self, stamp_ns: int | None) -> int:
        if stamp_ns is not None:
            self._last_log_time = min(max(RECORDING_EPOCH_NS + stamp_ns, 0), _MAX_LOG_TIME)
        return self._last_log_time  # messages without a stamp sit at the last time seen

    def _channel_for(self, key: str, message_cls: type | None) -> int:
        # One channel per key: its schema comes from the first payload seen on it (0 = no schema).
        channel_id = self._channels.get(key)
        if channel_id is None:
            schema_id = 0 if message_cls is None else self._schema_for(message_cls)
            channel_id = self._mcap.register_channel(key, MessageEncoding.MessagePack, schema_id)
            self._channels[key] = channel_id
        return channel_id

    def _schema_for(self, message_cls: type) -> int:
        return self._schema_id(message_cls.__name__, lambda: json.dumps(json_schema(message_cls), indent=1).encode())

    def _schema_id(self, name: str, encoded: Callable[[], bytes]) -> int:
        """The id of the JSON Schema `name`, registered on first use (protocol and Foxglove names never clash)."""
        if name not in self._schemas:
            self._schemas[name] = self._mcap.register_schema(name, SchemaEncoding.JSONSchema, encoded())
        return self._schemas[name]


def foxglove_channels() -> foxglove.FoxgloveChannels:
    """The Foxglove channel builder of a recording (and of `vchain view`): this recorder's one epoch."""
    return foxglove.FoxgloveChannels(RECORDING_EPOCH_NS)


# ---------------------------------------------------------------- recording from Zenoh
def enqueue_into(inbox: queue.Queue) -> Callable[[Any], None]:
    import zenoh

    def on_sample(sample) -> None:
        # Runs on a Zenoh thread: copy the bytes out and return; the writer loop does the rest.
        if sample.kind == zenoh.SampleKind.PUT:
            inbox.put((str(sample.key_expr), sample.payload.to_bytes()))
    return on_sample


def write_pending(inbox: queue.Queue, writer, wait: float) -> int:
    """Hand whatever is queued to writer.write(topic, payload) (a RecordingWriter, or the live view's bridge),
    waiting up to `wait` seconds for the first item; returns how many."""
    written = 0
    try:
        item = inbox.get(timeout=wait) if wait > 0 else inbox.get_nowait()
        while True:
            writer.write(*item)
            written += 1
            item = inbox.get_nowait()
    except queue.Empty:
        return written


def _write_until_stopped(inbox: queue.Queue, writer: RecordingWriter, stop: threading.Event,
                         on_idle: Callable[[], None] = lambda: None) -> None:
    while not stop.is_set():
        write_pending(inbox, writer, wait=0.1)
        on_idle()
        writer.maybe_flush()  # also when idle, so the last messages are durable within a second


def _write_until_quiet(inbox: queue.Queue, writer: RecordingWriter) -> None:
    # A put with BLOCK returns once queued, not delivered: without this wait a recorder stopped right
    # after a 20,000-message burst lost up to 30% of it. Stop only after a short silence.
    deadline = time.monotonic() + STOP_LINGER_LIMIT_SECONDS
    while time.monotonic() < deadline and write_pending(inbox, writer, wait=STOP_QUIET_SECONDS):
        pass


def world_config_payload(scenario) -> bytes:
    """The world's answer to a config query, byte for byte (what a recording holds on `<ns>/world/config`)."""
    return protocol.encode(protocol.WorldConfig(scenario.to_dict(), scenario.referee.circuit_values))


def query_world_config(session, keys: Keys, wait_seconds: float) -> bytes | None:
    """The world's WorldConfig payload from its config queryable, asking until `wait_seconds` have passed."""
    deadline = time.monotonic() + wait_seconds
    while True:
        # A get before the queryable exists returns no reply at once, so asking again is cheap.
        for reply in session.get(keys.config, timeout=max(0.5, min(2.0, wait_seconds))):
            if reply.ok is None:
                continue
            payload = reply.ok.payload.to_bytes()
            try:
                protocol.decode(payload, protocol.WorldConfig)
            except ProtocolError:
                continue
            return payload
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)


class ConfigCapture:
    """The world's config, written once to `<ns>/world/config`: at the start, or when a world appears later.

    `writer` is anything with write(key, payload): the recording, or `vchain view`'s bridge.
    """

    def __init__(self, session, keys: Keys, writer):
        self.session, self.keys, self.writer = session, keys, writer
        self.done = False
        self.world_seen = threading.Event()

    def on_world_liveliness(self, sample) -> None:
        import zenoh
        if sample.kind == zenoh.SampleKind.PUT:
            self.world_seen.set()   # Zenoh's thread: only flag it; the writer loop does the query

    def capture(self, wait_seconds: float) -> None:
        if self.done:
            return
        payload = query_world_config(self.session, self.keys, wait_seconds)
        if payload is not None:
            self.writer.write(self.keys.config, payload)
            self.done = True

    def poll(self) -> None:
        if not self.done and self.world_seen.is_set():
            self.world_seen.clear()
            self.capture(CONFIG_WAIT_SECONDS)


def record(output: Path, namespace: str, connect: list[str], stop: threading.Event,
           wait_seconds: float = 30.0, on_ready: Callable[[], None] | None = None,
           zenoh_config: Path | None = None, foxglove: bool = True) -> RecordingWriter:
    """Record `<namespace>/**` into `output` until `stop` is set; returns the finished writer (its counts per
    key, and what it wrote and rejected of the Foxglove channels).

    With `foxglove`, the Foxglove channels are written beside the raw ones.

    The world's config (its answer on `<ns>/world/config`, which is a queryable, not a publication) is
    recorded first on that key, so a recording describes its arena; without a world it is recorded when one
    appears. Raises SessionError when no router answers within `wait_seconds`, OSError when `output` cannot
    be written.
    """
    keys = Keys(namespace)
    inbox: queue.Queue = queue.Queue()
    settings = session_config("client", connect=connect, config_file=zenoh_config)
    with open_session(settings, wait_seconds) as session:
        with RecordingWriter(output, metadata={"namespace": namespace}, foxglove=foxglove) as writer:
            subscriber = session.declare_subscriber(keys.everything, enqueue_into(inbox))
            config = ConfigCapture(session, keys, writer)
            config.capture(CONFIG_WAIT_SECONDS)   # before the world starts: it waits for our token
            world_watch = session.liveliness().declare_subscriber(keys.alive_world, config.on_world_liveliness)
            # Only now announce ourselves: the world waits for this token before stepping.
            token = session.liveliness().declare_token(keys.alive_recorder)
            try:
                if on_ready is not None:
                    on_ready()
                _write_until_stopped(inbox, writer, stop, config.poll)
            finally:
                world_watch.undeclare()
                token.undeclare()
                _write_until_quiet(inbox, writer)
                subscriber.undeclare()
                write_pending(inbox, writer, wait=0)
    return writer
