"""`vchain export --ros2 RUN.mcap -o BAGDIR`: a recording as a ROS 2 bag, for ros2 bag, rviz2, Foxglove, PlotJuggler."""
from __future__ import annotations

from pathlib import Path

from tools.cli.args import truncation_reported
from tools.recording.ros2 import check_export, export_ros2
from tools.run.progress import move_to, progress_bar

HELP = "write a recording as a ROS 2 bag (rosbag2, MCAP storage, ROS 2 message types)"
DESCRIPTION = ("Write the run of a recording as a rosbag2 bag directory (MCAP storage, metadata.yaml) of CDR-encoded "
               "ROS 2 messages: each robot's scan, odometry, commands and status, /tf, markers and the world's "
               "events (topics: tools/recording/ros2.py). Stamps are the recording's log times.")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap recording")
    parser.add_argument("--ros2", action="store_true", required=True,
                        help="a ROS 2 bag (rosbag2 with MCAP storage): the one format so far")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="BAGDIR",
                        help="the bag directory to make (it must not exist)")


def main(args) -> int:
    check_export(args.recording, args.output)   # before the bar: bad input is one line
    with progress_bar(total=0, unit="msg", desc="exporting") as bar, truncation_reported("vchain export"):
        def progress(done: int, total: int) -> None:
            bar.total = total
            move_to(bar, done)
        result = export_ros2(args.recording, args.output, progress)
    rejected = f"; {result.rejected} messages could not be converted" if result.rejected else ""
    print(f"vchain export: wrote {result.written:,} messages on {len(result.counts)} topics from {result.read:,} "
          f"recorded ones to {args.output}{rejected} (see `ros2 bag info {args.output}`)")
    return 0
