"""`vchain recover`: an indexed, complete copy of everything readable in a recording whose writer was killed."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from tools.recording.reader import (NS_PER_S, RECORDING_EPOCH_NS, RecordScan, check_vchain_recording,
                                    epoch_from_metadata)
from tools.recording.recorder import CHUNK_SIZE_BYTES

RECOVERED_METADATA = "vchain.recovered"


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
                        epoch = epoch_from_metadata({"vchain": dict(record.metadata)})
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
