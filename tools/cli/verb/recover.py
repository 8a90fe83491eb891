"""`vchain recover CUT.mcap -o GOOD.mcap`: a complete, indexed copy of a recording whose writer was killed."""
from __future__ import annotations

from pathlib import Path

from tools.cli.args import UsageError
from tools.recording.reader import RecordingError
from tools.recording.recover import recover

HELP = "rewrite a cut or unfinished recording as a complete, indexed MCAP"
DESCRIPTION = ("Copy everything readable in a recording whose writer was killed (no summary, cut mid-chunk) into "
               "a complete MCAP file with index and summary, keeping log times, sequence numbers, schemas and "
               "metadata. Every message in a complete chunk is kept; the chunk the cut went through cannot be "
               "decompressed and is lost.")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, help="the damaged .mcap file")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="GOOD.mcap",
                        help="the file to write (replaced if it exists; never the input)")


def main(args) -> int:
    source, target = args.recording, args.output
    if target.exists() and target.resolve() == source.resolve():
        raise UsageError("the output must be another file than the input")
    if target.is_dir():
        raise UsageError(f"output {target} is a directory")
    if not target.parent.is_dir():
        raise UsageError(f"output directory {target.parent} does not exist")
    try:
        result = recover(source, target)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot write {target}: {exc.strerror or exc}") from None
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
