"""Recording files: `vchain info` (what a recording holds) and `vchain recover` (an indexed copy of a cut file).

Also registers the recording subcommands (info, recover, play, render) on the `vchain` parser, and turns a
TruncatedRecordingWarning into one clean line for the commands that read recordings.
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from tools.recorder import (CHUNK_SIZE_BYTES, RECORDING_EPOCH_NS, RecordingError, RecordScan,
                            TruncatedRecordingWarning, check_vchain_recording, is_vchain_recording)
from world import protocol as wire

NS_PER_S = 1_000_000_000
RECOVERED_METADATA = "vchain.recovered"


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


def _run_reader(info: RecordingInfo):
    """The shared reader of world events (tools.analysis.RunReader), without statuses and states."""
    from tools.analysis import RunReader
    return RunReader(info.namespace, states=False, statuses=False)


def _take_run_facts(info: RecordingInfo, reader) -> None:
    """Robots, joins, removals, seed, end of run and wall time from what the reader collected."""
    record = reader.record
    info.joins, info.removals, info.seed = record.joins, record.removals, record.seed
    info.finished, info.wall_seconds = record.finished, record.wall_seconds
    keys = wire.Keys(info.namespace)
    from_keys = {keys.robot_of(topic) for topic in info.channels} - {None} - set(record.robots)
    info.robots = record.robots + sorted(from_keys, key=lambda r: (len(r), r))   # e.g. joined before the recording


def _epoch(metadata: dict[str, dict[str, str]]) -> int:
    try:
        return int(metadata.get("vchain", {}).get("epoch_ns", RECORDING_EPOCH_NS))
    except ValueError:
        return RECORDING_EPOCH_NS


def epoch_of(info: RecordingInfo) -> int:
    """The log time (ns) of simulated time 0 in a recording."""
    return _epoch(info.metadata)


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
            epoch = _epoch(metadata)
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
    epoch = _epoch(info.metadata)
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


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _seconds(s: float) -> str:
    if s >= 3600:
        return f"{s:.1f} s ({s / 3600:.2f} h)"
    if s >= 120:
        return f"{s:.1f} s ({s / 60:.1f} min)"
    return f"{s:.1f} s"


def truncation_line(info: RecordingInfo) -> str:
    lost = info.size_bytes - info.readable_bytes
    return (f"{info.path} is truncated ({info.truncation}): read {info.messages:,} messages up to byte "
            f"{info.readable_bytes:,} of {info.size_bytes:,}; the last {lost:,} bytes (an unfinished chunk) "
            f"are lost; `vchain recover` writes an indexed copy")


def format_info(info: RecordingInfo) -> str:
    vchain = info.metadata.get("vchain", {})
    if info.complete and info.indexed:
        state = "complete, indexed"
    elif info.complete:
        state = "complete, without index"
    else:
        state = f"TRUNCATED ({info.truncation}), no index"
    lines = [f"recording   {info.path} ({_size(info.size_bytes)}, {state})",
             f"written by  {info.library or '?'} (protocol {vchain.get('protocol_version', '?')}, "
             f"namespace {info.namespace})"]
    if not info.complete:
        lost = info.size_bytes - info.readable_bytes
        lines.append(f"readable    {info.messages:,} messages up to byte {info.readable_bytes:,} of "
                     f"{info.size_bytes:,} ({100 * info.readable_bytes / max(1, info.size_bytes):.1f}%); "
                     f"{lost:,} bytes of an unfinished chunk are lost")
        lines.append("            `vchain recover FILE -o FIXED.mcap` writes an indexed copy of what is readable")
    if info.start_s is None:
        lines.append("simulated   no messages")
    else:
        run = "finished" if info.finished else "no finish event (cut short)"
        seed = f"seed {info.seed}, " if info.seed is not None else ""
        lines.append(f"simulated   {_seconds(info.duration_s)}, from {info.start_s:.1f} s to {info.end_s:.1f} s "
                     f"({seed}{run})")
    if info.wall_seconds is not None:
        lines.append(f"wall time   {info.wall_seconds:.1f} s (the world's last progress report)")
    joined = {robot: t for t, robot in info.joins}
    robots = ", ".join(f"{r} (joined {joined[r]:.1f} s)" if r in joined else r for r in info.robots)
    lines.append(f"robots      {len(info.robots)}: {robots or '-'}")
    for t, robot, reason in info.removals:
        lines.append(f"            {robot} removed at {t:.1f} s ({reason})")
    recovered = info.metadata.get(RECOVERED_METADATA)
    if recovered:
        lines.append(f"recovered   from {recovered.get('source', '?')} ({recovered.get('reason', '?')})")
    lines.append(f"messages    {info.messages:,} on {len(info.channels)} channels")
    if info.channels:
        width = max(len("channel"), *(len(t) for t in info.channels))
        swidth = max(len("schema"), *(len(c.schema) for c in info.channels.values()))
        lines.append("")
        lines.append(f"{'channel':<{width}}  {'schema':<{swidth}}  {'messages':>9}")
        for topic, channel in sorted(info.channels.items()):
            lines.append(f"{topic:<{width}}  {channel.schema or '-':<{swidth}}  {channel.messages:>9,}")
    return "\n".join(lines)


# ---------------------------------------------------------------- recover
@dataclass
class RecoverResult:
    messages: int
    channels: int
    was_complete: bool
    reason: str | None
    readable_bytes: int
    size_bytes: int
    start_s: float | None
    end_s: float | None


def recover(source: Path | str, target: Path | str) -> RecoverResult:
    """Copy every readable record of `source` (up to the break of a cut file) into a complete, indexed MCAP.

    Log and publish times, sequence numbers, schemas, channel metadata and metadata records are kept; a
    metadata record 'vchain.recovered' says where the copy came from. Written to a temporary file first, so
    `target` is either the whole result or untouched. Raises RecordingError for what is not a vchain recording.
    """
    source, target = Path(source), Path(target)
    check_vchain_recording(source)
    scan = RecordScan(source)
    partial = target.with_name(f".{target.name}.partial")
    messages, first_ns, last_ns, epoch = 0, None, None, RECORDING_EPOCH_NS
    try:
        with open(partial, "wb") as out:
            writer = Writer(out, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
            schema_ids: dict[int, int] = {0: 0}
            channel_ids: dict[int, int] = {}
            for record in scan:
                if isinstance(record, Message):
                    channel_id = channel_ids.get(record.channel_id)
                    if channel_id is None:
                        continue   # its channel record was lost: nothing can name it
                    writer.add_message(channel_id, log_time=record.log_time, data=record.data,
                                       publish_time=record.publish_time, sequence=record.sequence)
                    messages += 1
                    first_ns = record.log_time if first_ns is None else min(first_ns, record.log_time)
                    last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
                elif isinstance(record, Channel):
                    if record.id not in channel_ids:
                        channel_ids[record.id] = writer.register_channel(
                            record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                            dict(record.metadata))
                elif isinstance(record, Schema):
                    if record.id not in schema_ids:
                        schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Metadata):
                    if record.name == "vchain":
                        epoch = _epoch({"vchain": dict(record.metadata)})
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.log_time, record.create_time, record.name, record.media_type,
                                          record.data)
                elif isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
            writer.add_metadata(RECOVERED_METADATA, {
                "source": source.name, "messages": str(messages),
                "reason": "complete" if scan.complete else f"truncated ({scan.reason}) at byte "
                                                           f"{scan.good_bytes} of {scan.size}"})
            writer.finish()
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return RecoverResult(messages, len(channel_ids), scan.complete, scan.reason, scan.good_bytes, scan.size,
                         None if first_ns is None else (first_ns - epoch) / NS_PER_S,
                         None if last_ns is None else (last_ns - epoch) / NS_PER_S)


# ---------------------------------------------------------------- truncation as one clean line
@contextlib.contextmanager
def truncation_reported(prog: str):
    """Within this block a TruncatedRecordingWarning prints as one 'PROG: warning: ...' line on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        try:
            yield
        finally:
            for warning in caught:
                if issubclass(warning.category, TruncatedRecordingWarning):
                    print(f"{prog}: warning: {warning.message}", file=sys.stderr)
                else:
                    warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)


# ---------------------------------------------------------------- command line
def _usage_error(message: str) -> Exception:
    from tools.cli import UsageError
    return UsageError(message)


def cmd_info(args) -> int:
    try:
        info = open_recording(args.recording)
    except RecordingError as exc:
        raise _usage_error(str(exc)) from None
    try:
        print(json.dumps(info.to_json(), indent=1) if args.json else format_info(info))
    except BrokenPipeError:   # `vchain info run.mcap | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def cmd_recover(args) -> int:
    source, target = args.recording, args.output
    if target.exists() and target.resolve() == source.resolve():
        raise _usage_error("the output must be another file than the input")
    if target.is_dir():
        raise _usage_error(f"output {target} is a directory")
    if not target.parent.is_dir():
        raise _usage_error(f"output directory {target.parent} does not exist")
    try:
        result = recover(source, target)
    except RecordingError as exc:
        raise _usage_error(str(exc)) from None
    except OSError as exc:
        raise _usage_error(f"cannot write {target}: {exc.strerror or exc}") from None
    span = ("" if result.start_s is None else
            f", simulated {result.start_s:.1f} s to {result.end_s:.1f} s")
    if result.was_complete:
        print(f"vchain recover: {source} was already complete; copied {result.messages:,} messages on "
              f"{result.channels} channels{span} into {target}")
    else:
        lost = result.size_bytes - result.readable_bytes
        print(f"vchain recover: recovered {result.messages:,} messages on {result.channels} channels{span} "
              f"into {target} (indexed); {source} broke off at byte {result.readable_bytes:,} of "
              f"{result.size_bytes:,} ({result.reason}): the last {lost:,} bytes, an unfinished chunk, are lost")
    return 0


def add_commands(commands) -> dict[str, Callable]:
    """Register info, recover, play and render on the `vchain` subparsers; returns their handlers by name."""
    from tools import playback, render

    info = commands.add_parser(
        "info", help="what a recording holds: duration, robots, channels, counts, truncation",
        description="Summarise an MCAP recording: simulated duration, robots (from join events and keys), each "
                    "channel with its schema and message count, the message total, and whether the file is "
                    "complete and indexed (read from its summary section: fast) or truncated (read through "
                    "up to the break: how much is readable). Exit 2 for what is not a vchain recording.")
    info.add_argument("recording", type=Path, help="the .mcap file")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")

    recover_parser = commands.add_parser(
        "recover", help="rewrite a cut or unfinished recording as a complete, indexed MCAP",
        description="Copy everything readable in a recording whose writer was killed (no summary, cut "
                    "mid-chunk) into a complete MCAP file with index and summary, keeping log times, sequence "
                    "numbers, schemas and metadata. Every message in a complete chunk is kept; the chunk the "
                    "cut went through cannot be decompressed and is lost.")
    recover_parser.add_argument("recording", type=Path, help="the damaged .mcap file")
    recover_parser.add_argument("-o", "--output", type=Path, required=True, metavar="GOOD.mcap",
                                help="the file to write (replaced if it exists; never the input)")

    playback.add_arguments(commands.add_parser(
        "play", help="republish a recording on Zenoh with its original timing (like ros2 bag play)",
        description=playback.DESCRIPTION))
    render.add_arguments(commands.add_parser(
        "render", help="draw a recording: arena, trajectories, time per h:l state (PNG) or an animation (GIF or MP4)",
        description=render.DESCRIPTION))
    return handlers()


def handlers() -> dict[str, Callable]:
    """The handlers of the subcommands add_commands registers."""
    from tools import playback, render

    return {"info": cmd_info, "recover": cmd_recover, "play": playback.cmd_play, "render": render.cmd_render}
