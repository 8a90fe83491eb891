"""`vchain info`: what a recording holds: duration, robots, channels, counts, truncation."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from tools.cli.args import UsageError
from tools.recording.info import format_info
from tools.recording.reader import RecordingError, open_recording

HELP = "what a recording holds: duration, robots, channels, counts, truncation"
DESCRIPTION = ("Summarise an MCAP recording: simulated duration, robots (from join events and keys), each channel "
               "with its schema and message count, the message total, and whether the file is complete and "
               "indexed (read from its summary section: fast) or truncated (read through up to the break: how "
               "much is readable). Exit 2 for what is not a vchain recording.")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def main(args) -> int:
    try:
        info = open_recording(args.recording)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    try:
        print(json.dumps(info.to_json(), indent=1) if args.json else format_info(info))
    except BrokenPipeError:   # `vchain info run.mcap | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
