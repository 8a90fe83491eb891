"""The MCAP recorder: logs every message of one run (`<ns>/**`) byte for byte, one channel per key,
with JSON Schemas named after the protocol types and log times on one simulated-time clock; beside them,
JSON channels that Foxglove shows as they are (tools/foxglove.py)."""
from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import sys
import threading
import time
import types
import typing
import warnings
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from tools import foxglove
from world.protocol.session import DEFAULT_ENDPOINT, SessionError, open_session, resolve_endpoints, session_config
from world import protocol
from world.protocol import DEFAULT_NAMESPACE, Keys, ProtocolError

# 2024-01-01T00:00:00Z. Simulated time starts near 0; shifting it to a plausible wall-clock date keeps
# Foxglove from mixing "near zero" and wall-clock times, and every channel shares this one clock.
RECORDING_EPOCH_NS = 1_704_067_200 * 1_000_000_000
MCAP_MAGIC = b"\x89MCAP0\r\n"
_MAX_LOG_TIME = (1 << 64) - 1

FLUSH_EVERY_MESSAGES = 100     # a writer killed with -9 loses at most this many messages ...
FLUSH_INTERVAL_SECONDS = 1.0   # ... or this much wall time, whichever comes first
CHUNK_SIZE_BYTES = 256 * 1024  # an upper bound only: flushes close chunks long before this
STOP_QUIET_SECONDS = 0.25      # on stop, keep receiving until the subscriber was silent this long ...
STOP_LINGER_LIMIT_SECONDS = 2.0  # ... but never longer than this, so a flood cannot prevent exit
CONFIG_WAIT_SECONDS = 2.0      # how long the recorder asks for the world's config before recording without it


class RecordingError(Exception):
    """A file that cannot be read as a recording at all (missing, empty, not MCAP)."""


class TruncatedRecordingWarning(UserWarning):
    """read_recording hit the end of an unfinished or damaged file; messages up to there were yielded."""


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
    lasers, transforms, plottable values: tools/foxglove.py) as JSON channels; `counts` counts raw payloads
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


# ---------------------------------------------------------------- reading
def read_recording(path: Path | str) -> Iterator[tuple[str, int, bytes]]:
    """Yield (topic, log_time_ns, payload) in file order.

    Reads finished files and unfinished ones (writer killed): for the latter every complete chunk is
    yielded, then a TruncatedRecordingWarning is issued. Raises RecordingError for a missing, empty or
    non-MCAP file.
    """
    path = Path(path)
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"cannot open recording {path}: {exc.strerror}") from None
    with stream:
        _check_start(stream, path)
        stream.seek(len(MCAP_MAGIC))
        records = StreamReader(stream, skip_magic=True, emit_chunks=True).records
        yielded = yield from _messages(records, path)
        if yielded is not None and stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            _warn_truncated(path, yielded, "no closing magic")


class RecordScan:
    """Every record of a recording in file order, chunks unpacked (and CRC-checked) whole; tolerant of a cut.

    Iterate once. Afterwards `complete` tells whether the footer and closing magic were reached, `good_bytes`
    is where the last complete record ends (everything after it is lost), `reason` names what broke.
    Raises RecordingError (on iteration) for a missing, empty or non-MCAP file.
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.complete = False
        self.good_bytes = 0
        self.reason: str | None = None
        self.size = 0

    def __iter__(self) -> Iterator[Any]:
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"cannot open recording {self.path}: {exc.strerror}") from None
        with stream:
            self.size = os.fstat(stream.fileno()).st_size
            _check_start(stream, self.path)
            stream.seek(len(MCAP_MAGIC))
            self.good_bytes = len(MCAP_MAGIC)
            records = StreamReader(stream, skip_magic=True, emit_chunks=True).records
            while True:
                try:
                    record = next(records)
                    contents = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    self.reason = "no footer"
                    return
                except Exception as exc:   # a partial record: see _messages for the variety of errors
                    self.reason = type(exc).__name__
                    return
                self.good_bytes = stream.tell()
                yield from contents
                if isinstance(record, Footer):
                    if stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC:
                        self.complete, self.good_bytes = True, self.size
                    else:
                        self.reason = "no closing magic"
                    return


def is_vchain_recording(library: str, metadata_names) -> bool:
    """Whether a file was written by this project: our writer's library string or our metadata record."""
    return library.startswith("vchain") or "vchain" in set(metadata_names)


def check_vchain_recording(path: Path | str) -> dict[str, str]:
    """The 'vchain' metadata of a recording, reading only its first records; RecordingError when it is not one.

    Refuses missing, empty and non-MCAP files, and MCAP files written by another program.
    """
    path = Path(path)
    library, metadata = "", {}
    for record in RecordScan(path):
        if isinstance(record, Header):
            library = record.library
        elif isinstance(record, Metadata) and record.name == "vchain":
            metadata = dict(record.metadata)
            break
        elif isinstance(record, (Message, Footer)):
            break
    if not is_vchain_recording(library, ["vchain"] if metadata else []):
        raise RecordingError(f"{path} is an MCAP file but not a vchain recording "
                             f"(written by {library or 'an unnamed program'})")
    return metadata


def _check_start(stream, path: Path) -> None:
    start = stream.read(len(MCAP_MAGIC))
    if not start:
        raise RecordingError(f"{path} is empty, not an MCAP recording")
    if start != MCAP_MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (bad magic)")
    try:
        first = next(StreamReader(stream, skip_magic=True).records)
    except Exception:  # any parse error here means there is not even a header
        first = None
    if not isinstance(first, Header):
        raise RecordingError(f"{path} has the MCAP magic but no header: not a recording")


def _messages(records: Iterator[Any], path: Path) -> Iterator[tuple[str, int, bytes]]:
    """Yield the messages; return their count when the footer was reached, None when the file ended early."""
    topics: dict[int, str] = {}
    yielded = 0
    while True:
        try:
            record = next(records)
            # A chunk is unpacked (and CRC-checked) whole before any of it is yielded: all or nothing.
            contents = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
        except Exception as exc:
            # A killed writer leaves a partial record; the errors it causes vary (mcap EndOfFile,
            # struct.error, zstd/lz4 errors, CRC mismatch), so any of them marks the end of what is readable.
            _warn_truncated(path, yielded, type(exc).__name__)
            return None
        for item in contents:
            if isinstance(item, Channel):
                topics[item.id] = item.topic
            elif isinstance(item, Message):
                yielded += 1
                yield topics.get(item.channel_id, f"<channel {item.channel_id}>"), item.log_time, item.data
            elif isinstance(item, Footer):
                return yielded


def _warn_truncated(path: Path, yielded: int, reason: str) -> None:
    warnings.warn(f"{path} is truncated or unfinished ({reason}): read {yielded} messages up to the last "
                  f"complete chunk", TruncatedRecordingWarning, stacklevel=4)


# ---------------------------------------------------------------- command line
class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:
        from tools.cli import one_line   # a file name with a line break in it cannot split the error line

        self.exit(2, f"{self.prog}: error: {one_line(message)} (see --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="vchain record",
        description="Record every message of a run (<namespace>/**) into an MCAP file, one msgpack channel "
                    "per key with a JSON Schema per message type; log time = 2024-01-01T00:00Z + simulated "
                    "time. The world waits for this recorder before it starts. Stop with Ctrl-C (SIGINT) "
                    "or SIGTERM; the file is flushed every second, so even a killed recorder leaves a "
                    "readable file (`vchain recover` makes it indexed again). The world's config (its "
                    "answer on <namespace>/world/config) is recorded first, so a recording describes its arena. "
                    "Beside the raw channels it writes JSON channels that the Foxglove app shows without "
                    "plugins: /arena and /scene (foxglove.SceneUpdate: walls, beacons, robots coloured by the "
                    "circuit of their last target), /robot/<id>/laser (foxglove.LaserScan), /tf "
                    "(foxglove.FrameTransforms), /robot/<id>/status and /group (Q-values, reward, avoidances, "
                    "h:l state, performance: plottable).")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="FILE.mcap",
                        help="the MCAP file to write (overwritten if it exists)")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE,
                        help=f"the run's key namespace (default: {DEFAULT_NAMESPACE})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help=f"the world's Zenoh endpoint; repeatable (default: {DEFAULT_ENDPOINT})")
    parser.add_argument("--wait", type=float, default=30.0, metavar="SECONDS",
                        help="how long to wait for the world to come up (default: 30)")
    parser.add_argument("--no-foxglove", dest="foxglove", action="store_false",
                        help="write only the raw msgpack channels, not the Foxglove channels beside them")
    from tools.cli import add_zenoh_config
    add_zenoh_config(parser)
    return parser


def _argument_problem(args: argparse.Namespace) -> str | None:
    if args.output.is_dir():
        return f"output {args.output} is a directory"
    if not args.output.parent.is_dir():
        return f"output directory {args.output.parent} does not exist"
    try:
        Keys(args.namespace)
    except ValueError as exc:
        return str(exc)
    if not args.wait >= 0:
        return f"--wait must be a number of seconds >= 0, got {args.wait}"
    bad = [endpoint for endpoint in args.connect if "/" not in endpoint]
    if bad:
        return f"bad endpoint {bad[0]!r}: expected e.g. {DEFAULT_ENDPOINT}"
    return None


def _install_stop_handlers(stop: threading.Event, recording: threading.Event) -> None:
    def on_signal(signum, frame) -> None:
        if not recording.is_set():
            raise KeyboardInterrupt  # still connecting: nothing to save, just leave
        stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def _summary(counts: dict[str, int], output: Path, foxglove_counts: dict[str, int] | None = None) -> str:
    per_key = ", ".join(f"{key} {count}" for key, count in sorted(counts.items()))
    line = f"vchain record: {sum(counts.values())} messages on {len(counts)} keys in {output}" + (
        f" ({per_key})" if per_key else "")
    if foxglove_counts is not None:
        line += f"; Foxglove: {sum(foxglove_counts.values())} messages on {len(foxglove_counts)} channels"
    return line


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2), already reported
        return exc.code if isinstance(exc.code, int) else 2
    args.connect = resolve_endpoints(args.connect, args.zenoh_config, "connect", "client")
    problem = _argument_problem(args)
    if problem:
        print(f"{parser.prog}: error: {problem}", file=sys.stderr)
        return 2
    stop, recording = threading.Event(), threading.Event()
    _install_stop_handlers(stop, recording)

    def on_ready() -> None:
        recording.set()
        print(f"{parser.prog}: writing {args.output} ({args.namespace}/** from {', '.join(args.connect)})",
              file=sys.stderr)
    try:
        writer = record(args.output, args.namespace, args.connect, stop, args.wait, on_ready=on_ready,
                        zenoh_config=args.zenoh_config, foxglove=args.foxglove)
    except SessionError as exc:
        print(f"{parser.prog}: error: no Zenoh router at {', '.join(args.connect)} after {args.wait:g} s: {exc}",
              file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{parser.prog}: error: cannot write {args.output}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted before recording started", file=sys.stderr)
        return 130
    if writer.foxglove_rejected:
        print(f"{parser.prog}: {writer.foxglove_rejected} messages could not be shown in Foxglove (kept raw)",
              file=sys.stderr)
    print(_summary(dict(writer.counts), args.output, writer.foxglove_counts if args.foxglove else None), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
