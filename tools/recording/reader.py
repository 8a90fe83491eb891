"""The one reader of recordings: what a file holds (`inspect`), its raw messages in file order (`read_recording`,
also of a cut file), and the run it records, decoded (`read_run`). `vchain info`, `analyze`, `render`, `play`,
`recover`, the trials and the bench read recordings through it; none walks an MCAP file itself.
"""
from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from tools.analysis.run_record import EVENT_TYPES, RunRecord
from tools.recording.segments import segment_parts
from world import protocol as wire

# 2024-01-01T00:00:00Z. Simulated time starts near 0; shifting it to a plausible wall-clock date keeps
# Foxglove from mixing "near zero" and wall-clock times, and every channel shares this one clock.
RECORDING_EPOCH_NS = 1_704_067_200 * 1_000_000_000
MCAP_MAGIC = b"\x89MCAP0\r\n"
NS_PER_S = 1_000_000_000


class RecordingError(Exception):
    """A file that cannot be read as a recording at all (missing, empty, not MCAP)."""


class TruncatedRecordingWarning(UserWarning):
    """read_recording hit the end of an unfinished or damaged file; messages up to there were yielded."""


# ---------------------------------------------------------------- raw messages
def read_recording(path: Path | str, warn_truncated: bool = True) -> Iterator[tuple[str, int, bytes]]:
    """Yield (topic, log_time_ns, payload) in file order.

    Reads finished files and unfinished ones (writer killed): for the latter every complete chunk is
    yielded, then (unless `warn_truncated` is off) a TruncatedRecordingWarning is issued. Raises RecordingError
    for a missing, empty or non-MCAP file.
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
        yielded = yield from _messages(records, path, warn_truncated)
        if warn_truncated and yielded is not None and stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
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


def _messages(records: Iterator[Any], path: Path, warn_truncated: bool = True) -> Iterator[tuple[str, int, bytes]]:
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
            if warn_truncated:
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


# ---------------------------------------------------------------- what a recording holds
@dataclass
class ChannelInfo:
    topic: str
    schema: str          # the schema's name ("" for none): the protocol message type
    encoding: str
    messages: int = 0


@dataclass
class RecordingInfo:
    path: str
    size_bytes: int
    indexed: bool                    # a summary section was found and used
    complete: bool                   # footer and closing magic present
    library: str
    metadata: dict[str, dict[str, str]]
    channels: dict[str, ChannelInfo]
    messages: int
    start_s: float | None            # simulated seconds of the first and last message
    end_s: float | None
    readable_bytes: int              # where the last complete record ends
    truncation: str | None = None    # what broke, for a truncated file
    robots: list[str] = field(default_factory=list)
    joins: list[tuple[float, str]] = field(default_factory=list)
    removals: list[tuple[float, str, str]] = field(default_factory=list)
    seed: int | None = None
    finished: bool = False           # the world's RunEvent 'finish' is in the file
    wall_seconds: float | None = None   # from the world's last Progress report

    @property
    def namespace(self) -> str:
        return self.metadata.get("vchain", {}).get("namespace", wire.DEFAULT_NAMESPACE)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_s is None or self.end_s is None else self.end_s - self.start_s

    @property
    def is_vchain(self) -> bool:
        return is_vchain_recording(self.library, self.metadata)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["channels"] = {topic: asdict(c) for topic, c in sorted(self.channels.items())}
        out.update(namespace=self.namespace, duration_s=self.duration_s)
        return out


def _run_reader(info: RecordingInfo) -> RunReader:
    """The run reader below, for world events only (no statuses, no states)."""
    return RunReader(info.namespace, states=False, statuses=False)


def _take_run_facts(info: RecordingInfo, reader) -> None:
    """Robots, joins, removals, seed, end of run and wall time from what the reader collected."""
    record = reader.record
    info.joins, info.removals, info.seed = record.joins, record.removals, record.seed
    info.finished, info.wall_seconds = record.finished, record.wall_seconds
    keys = wire.Keys(info.namespace)
    from_keys = {keys.robot_of(topic) for topic in info.channels} - {None} - set(record.robots)
    info.robots = record.robots + sorted(from_keys, key=lambda r: (len(r), r))   # e.g. joined before the recording


def epoch_from_metadata(metadata: dict[str, dict[str, str]]) -> int:
    try:
        return int(metadata.get("vchain", {}).get("epoch_ns", RECORDING_EPOCH_NS))
    except ValueError:
        return RECORDING_EPOCH_NS


def epoch_of(info: RecordingInfo) -> int:
    """The log time (ns) of simulated time 0 in a recording."""
    return epoch_from_metadata(info.metadata)


def inspect(path: Path | str) -> RecordingInfo:
    """What a recording holds: from its summary section when it has one (fast), else by reading it through.

    Raises RecordingError for missing, empty or non-MCAP files (not for other programs' MCAP: see is_vchain).
    """
    path = Path(path)
    indexed = _inspect_indexed(path)
    return indexed if indexed is not None else _inspect_by_scan(path)


def _inspect_indexed(path: Path) -> RecordingInfo | None:
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            stats = summary.statistics
            channels = {}
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                info = channels.setdefault(channel.topic, ChannelInfo(
                    channel.topic, schema.name if schema else "", channel.message_encoding))
                info.messages += stats.channel_message_counts.get(channel.id, 0)
            epoch = epoch_from_metadata(metadata)
            has_messages = stats.message_count > 0
            info = RecordingInfo(
                path=str(path), size_bytes=os.fstat(stream.fileno()).st_size, indexed=True, complete=True,
                library=header.library, metadata=metadata, channels=channels, messages=stats.message_count,
                start_s=(stats.message_start_time - epoch) / NS_PER_S if has_messages else None,
                end_s=(stats.message_end_time - epoch) / NS_PER_S if has_messages else None,
                readable_bytes=0)
            info.readable_bytes = info.size_bytes
            run = _run_reader(info)
            progress = run.progress_key
            wanted = [t for t in channels if run.wants(t) and t != progress]
            if wanted:
                for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
                    run.add(channel.topic, message.data)
            if progress in channels:   # the last progress report only: read backwards
                for _, channel, message in reader.iter_messages(topics=[progress], reverse=True):
                    run.add(channel.topic, message.data)
                    break
            _take_run_facts(info, run)
            return info
    except OSError as exc:
        raise RecordingError(f"cannot open recording {path}: {exc.strerror}") from None
    except Exception:   # no footer, no summary, a damaged index: read it through instead
        return None


def _inspect_by_scan(path: Path) -> RecordingInfo:
    scan = RecordScan(path)
    info = RecordingInfo(path=str(path), size_bytes=0, indexed=False, complete=False, library="", metadata={},
                         channels={}, messages=0, start_s=None, end_s=None, readable_bytes=0)
    schemas: dict[int, str] = {}
    topics: dict[int, str] = {}
    first_ns = last_ns = None
    run = None   # made at the first message, when the metadata (and so the namespace) has been read
    for record in scan:
        if isinstance(record, Message):
            topic = topics.get(record.channel_id)
            if topic is None:
                continue
            info.channels[topic].messages += 1
            info.messages += 1
            first_ns = record.log_time if first_ns is None else min(first_ns, record.log_time)
            last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
            if run is None:
                run = _run_reader(info)
            run.add(topic, record.data)
        elif isinstance(record, Channel):
            topics[record.id] = record.topic
            info.channels.setdefault(record.topic, ChannelInfo(record.topic, schemas.get(record.schema_id, ""),
                                                                record.message_encoding))
        elif isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Metadata):
            info.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Header):
            info.library = record.library
    info.size_bytes, info.complete, info.readable_bytes = scan.size, scan.complete, scan.good_bytes
    info.truncation = None if scan.complete else scan.reason
    epoch = epoch_from_metadata(info.metadata)
    if first_ns is not None:
        info.start_s, info.end_s = (first_ns - epoch) / NS_PER_S, (last_ns - epoch) / NS_PER_S
    _take_run_facts(info, run or _run_reader(info))
    return info


def open_recording(path: Path | str) -> RecordingInfo:
    """inspect(), refusing what is not a vchain recording with a RecordingError (one line)."""
    info = inspect(path)
    if not info.is_vchain:
        raise RecordingError(f"{path} is an MCAP file but not a vchain recording "
                             f"(written by {info.library or 'an unnamed program'})")
    return info


def open_run(path: Path | str) -> RecordingInfo:
    """open_recording of a whole run: for a resumed run's run.mcap, its first segment's facts with the end (time,
    finish, completeness) of its last segment (tools/recording/segments.py)."""
    parts = segment_parts(Path(path))
    first = open_recording(parts[0][0])
    if len(parts) == 1:
        return first
    last = open_recording(parts[-1][0])
    return replace(first, complete=last.complete, truncation=last.truncation, end_s=last.end_s,
                   finished=last.finished, wall_seconds=last.wall_seconds)


def read_messages(info: RecordingInfo, topics: list[str], starting_at: int) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, payload) in file order from `starting_at` on: through the index when there is one."""
    wanted = set(topics)
    if info.indexed:
        from mcap.reader import make_reader
        with open(info.path, "rb") as stream:
            reader = make_reader(stream)
            for _, channel, message in reader.iter_messages(topics=topics, starting_at=starting_at,
                                                            log_time_order=False):
                yield channel.topic, message.log_time, message.data
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)   # said once, before playing
        for topic, log_time, payload in read_recording(info.path):
            if topic in wanted and log_time >= starting_at:
                yield topic, log_time, payload


# ---------------------------------------------------------------- the run a recording holds
class RunReader:
    """Collects a RunRecord from (topic, payload) pairs; the caller chooses how to walk the file.

    `wants(topic)` says which topics it decodes, so an indexed reader can skip the rest. World states (the
    largest part after sensor data) are decoded only when `states` is set, statuses only when `statuses` is.
    """

    def __init__(self, namespace: str = wire.DEFAULT_NAMESPACE, states: bool = False, statuses: bool = True):
        keys = wire.Keys(namespace)
        self.record = RunRecord(namespace)
        self.event_prefix = keys.ns + "/world/event/"
        self.status_prefix = keys.ns + "/robot/"
        self.config_key, self.progress_key, self.state_key = keys.config, keys.progress, keys.state
        self.with_states, self.with_statuses = states, statuses

    def wants(self, topic: str) -> bool:
        return (topic.startswith(self.event_prefix) or topic in (self.config_key, self.progress_key)
                or (self.with_states and topic == self.state_key)
                or (self.with_statuses and topic.startswith(self.status_prefix) and topic.endswith("/status")))

    def add(self, topic: str, payload: bytes) -> None:
        if not self.wants(topic):
            return
        record = self.record
        try:
            if topic.startswith(self.event_prefix):
                msg = wire.decode(payload)
                if isinstance(msg, EVENT_TYPES):
                    record.events.append(msg)
            elif topic == self.state_key:
                record.states.append(wire.decode(payload, wire.WorldState))
            elif topic == self.progress_key:
                record.wall_seconds = wire.decode(payload, wire.Progress).wall_seconds
            elif topic == self.config_key:
                if record.config is None:   # the first answer describes the arena
                    record.config = wire.decode(payload, wire.WorldConfig)
            else:
                record.statuses.append(wire.decode(payload, wire.AgentStatus))
        except wire.ProtocolError:
            record.rejected += 1


def read_run(path, states: bool = False) -> RunRecord:
    """The events, statuses, config (and with `states` the world states) of a recording.

    Raises RecordingError for what is not a vchain recording (missing, empty, not MCAP, another program's);
    a truncated one yields what it holds up to the break, with a TruncatedRecordingWarning.
    """
    metadata = check_vchain_recording(path)
    reader = RunReader(metadata.get("namespace", wire.DEFAULT_NAMESPACE), states=states)
    for topic, _, payload in read_run_messages(path):
        if reader.wants(topic):
            reader.add(topic, payload)
    return reader.record


def read_run_messages(path) -> Iterator[tuple[str, int, bytes]]:
    """read_recording of a whole run: a resumed run's segments one after the other, each cut where the next one's
    checkpoint is (tools/recording/segments.py).

    A segment holds what is stamped up to the cut; the next one what is stamped after it, and of the world's events
    stamped at the cut those the segment before did not hold: a robot removed at the checkpoint's tick boundary is
    removed after the snapshot (so the resumed world removes it again), or before it (so only the killed world's
    recording has it)."""
    at_cut: set[tuple[str, bytes]] = set()   # the events stamped at the last cut, as the segment before held them
    for part, after, until in segment_parts(Path(path)):
        low = None if after is None else RECORDING_EPOCH_NS + after
        high = None if until is None else RECORDING_EPOCH_NS + until
        held: set[tuple[str, bytes]] = set()
        # A segment that a later one supersedes lost only what that one holds: no warning for its cut end.
        for topic, log_time, payload in read_recording(part, warn_truncated=until is None):
            if high is not None and log_time > high:
                continue
            if low is not None and log_time <= low:
                if not (log_time == low and "/world/event/" in topic and (topic, payload) not in at_cut):
                    continue
            if high is not None and log_time == high and "/world/event/" in topic:
                held.add((topic, payload))
            yield topic, log_time, payload
        at_cut = held


def recorded_until(run_dir) -> int | None:
    """The last stamp a run's recording holds, its segments read as one run (a killed recorder loses what it had
    not flushed); None without a recording."""
    latest = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedRecordingWarning)   # the last segment's recorder was killed
            for _, log_time, _ in read_run_messages(Path(run_dir) / "run.mcap"):
                latest = log_time if latest is None else max(latest, log_time)
    except RecordingError:
        return None
    return None if latest is None else latest - RECORDING_EPOCH_NS


def read_events(path) -> list:
    """The world's events in a recording, decoded, in recorded order (see read_run)."""
    return read_run(path).events
