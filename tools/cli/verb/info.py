"""`vchain info`: what a recording holds: duration, robots, channels, counts, truncation."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from tools.cli.args import UsageError
from tools.recording.info import format_info
from tools.recording.reader import RecordingError, open_recording
from tools.recording.segments import SegmentsError, segment_parts

HELP = "what a recording holds: duration, robots, channels, counts, truncation"
DESCRIPTION = ("Summarise an MCAP recording: simulated duration, robots (from join events and keys), each channel "
               "with its schema and message count, the message total, and whether the file is complete and "
               "indexed (read from its summary section: fast) or truncated (read through up to the break: how "
               "much is readable); for a resumed run's run.mcap, each of its segments. Exit 2 for what is not a "
               "vchain recording.")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def main(args) -> int:
    try:
        parts = segment_parts(args.recording)
        infos = [open_recording(part) for part, _, _ in parts]
    except (RecordingError, SegmentsError) as exc:
        raise UsageError(str(exc)) from None
    try:
        if len(parts) == 1:
            print(json.dumps(infos[0].to_json(), indent=1) if args.json else format_info(infos[0]))
        elif args.json:
            print(json.dumps({"segments": [dict(info.to_json(), after_stamp_ns=after, until_stamp_ns=until)
                                           for info, (_, after, until) in zip(infos, parts)]}, indent=1))
        else:
            print("\n\n".join(f"segment {part.name}{_span(after, until)}:\n{format_info(info)}"
                               for info, (part, after, until) in zip(infos, parts)))
    except BrokenPipeError:   # `vchain info run.mcap | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _span(after: int | None, until: int | None) -> str:
    """Which part of a resumed run a segment holds, in simulated seconds."""
    low = "the start" if after is None else f"{after / 1e9:g} s"
    return f" (the run from {low}" + ("" if until is None else f" to {until / 1e9:g} s") + ")"
