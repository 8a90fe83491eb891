"""`vchain analyze`: the summary of a recording: states, deliveries, interference, vacancy chains."""
from __future__ import annotations

import json
from pathlib import Path

from tools.analysis.analyze import analyze, format_analysis
from tools.analysis.chains import MIN_STAY
from tools.cli.args import UsageError, positive_float, positive_int, truncation_reported
from tools.recording.reader import RecordingError, read_run

HELP = "summary of an MCAP recording: states, deliveries, interference, vacancy chains"
DESCRIPTION = (
    "Summarise a recording: the share of time in each h:l state (h robots whose last target was on the "
    "high-value circuit), deliveries and pick-ups per circuit, group performance (deliveries weighted 10 high, "
    "1 low), avoidances per traversal per circuit (from the robots' statuses), each breakdown (removal), "
    "later join and value change with its time, and the vacancy-chain moves that followed each: which robot "
    "moved from which circuit to which, and when; with --legs, each robot's time from one arrival to the next by "
    "(from, to) target and which corridor each kind of leg drove along. A truncated recording (recorder killed) "
    "is read up to the break, with a one-line warning.")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap recording")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--start", type=float, default=0.0, metavar="SECONDS",
                        help="analyse from this simulated second (default: 0)")
    parser.add_argument("--end", type=float, default=None, metavar="SECONDS",
                        help="analyse up to this simulated second (default: the end)")
    parser.add_argument("--min-stay", type=positive_int, default=MIN_STAY, metavar="K",
                        help="a change of circuit is a move once the robot reaches K targets in a row on the new "
                             "circuit; fewer are exploration (default: %(default)s)")
    parser.add_argument("--legs", action="store_true",
                        help="also the legs: each robot's time from one arrival to its next by (from, to) target, "
                             "and which corridor each kind of leg drove along, from the recorded true poses "
                             "(slower: reads every world state)")
    parser.add_argument("--chain-window", type=positive_float, default=None, metavar="SECONDS",
                        help="moves belong to a disruption for at most this long after it (default: until the "
                             "next disruption)")


def main(args) -> int:
    if args.end is not None and args.end <= args.start:
        raise UsageError(f"--end {args.end:g} must come after --start {args.start:g}")
    try:
        with truncation_reported("vchain analyze"):   # a cut file: one warning line, then its summary
            record = read_run(args.recording, states=args.legs)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    result = analyze(record, args.start, args.end, args.min_stay, args.chain_window)
    print(json.dumps(result.to_json(), indent=1) if args.json else format_analysis(result))
    return 0
