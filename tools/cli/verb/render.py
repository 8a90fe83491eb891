"""`vchain render`: a recording drawn as the paper draws its runs (PNG, SVG, PDF), or animated (GIF, MP4)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.analysis.render import (ANIMATION_SUFFIXES, MAX_FRAMES, PICTURE_DPI, ffmpeg_binary, render_animation,
                                   render_picture, run_data)
from tools.cli.args import UsageError, positive_float, truncation_reported
from tools.recording.reader import RecordingError, open_run, read_run

HELP = "draw a recording: arena, trajectories, time per h:l state (PNG) or an animation (GIF or MP4)"
DESCRIPTION = (
    "Draw a recording as the paper draws its runs: the arena (outer and inner walls from the world's config "
    "in the recording) with its beacons and circuits, each robot's ground-truth trajectory coloured by the "
    "circuit of the last target it reached, and beside it the share of time in each h:l state (h robots "
    "whose last target was on the high-value circuit). The format follows the output's suffix (png, svg, "
    "pdf). With --animate, write a GIF or an MP4 of the robots moving instead, with the time shares so far "
    "beside them.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap recording to draw")
    parser.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                        help="the picture to write: .png (default: next to the recording), .svg or .pdf; "
                             "with --animate a .gif or .mp4")
    parser.add_argument("--animate", action="store_true",
                        help="write an animation of the robots moving instead of the picture: a GIF, or an MP4 "
                             "(H.264, with the ffmpeg of the imageio-ffmpeg package)")
    parser.add_argument("--frames-per-minute", type=positive_float, default=6.0, metavar="N",
                        help=f"with --animate: frames per simulated minute (default: 6; at most {MAX_FRAMES} "
                             "frames in all)")
    parser.add_argument("--fps", type=positive_float, default=8.0,
                        help="with --animate: frames per second of playback (default: 8)")
    parser.add_argument("--start", type=float, default=0.0, metavar="SECONDS",
                        help="time shares from this simulated second, e.g. the end of convergence (default: 0)")
    parser.add_argument("--end", type=float, default=None, metavar="SECONDS",
                        help="time shares up to this simulated second (default: the end)")
    parser.add_argument("--dpi", type=int, default=None,
                        help=f"resolution (default: {PICTURE_DPI} for pictures, 80 for animations)")


def main(args) -> int:
    suffix = ".gif" if args.animate else ".png"
    if args.output is None and not args.recording.name:   # '', '.' or '/': no name to derive the output from
        raise UsageError(f"{str(args.recording) or repr('')} is not a recording file")
    output = args.output or args.recording.with_suffix(suffix)
    if args.animate and output.suffix.lower() not in ANIMATION_SUFFIXES:
        raise UsageError(f"with --animate the output is a GIF or an MP4: name it .gif or .mp4, not {output.name}")
    if not args.animate and output.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise UsageError(f"the output {output.name} should end in .png, .svg or .pdf (or use --animate and .gif "
                         f"or .mp4)")
    if args.dpi is not None and not 10 <= args.dpi <= 1200:
        raise UsageError(f"--dpi must be between 10 and 1200, got {args.dpi}")
    if args.animate and output.suffix.lower() == ".mp4" and ffmpeg_binary() is None:
        raise UsageError("an MP4 needs ffmpeg: .venv/bin/pip install imageio-ffmpeg")
    if output.is_dir() or not output.parent.is_dir():
        raise UsageError(f"cannot write {output}: {'a directory' if output.is_dir() else 'no such directory'}")
    if args.end is not None and args.end <= args.start:
        raise UsageError(f"--end {args.end:g} must come after --start {args.start:g}")
    if args.animate:
        try:
            import PIL  # noqa: F401  (PillowWriter needs it)
        except ImportError:
            raise UsageError("--animate needs Pillow: .venv/bin/pip install pillow") from None
    try:
        with truncation_reported("vchain render"):
            run = run_data(open_run(args.recording), read_run(args.recording, states=True))
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    if not run.tracks:
        raise UsageError(f"{args.recording} holds no world state (no {run.info.namespace}/world/state "
                         "messages): nothing to draw")
    if not run.scenario_recorded:
        print(f"vchain render: note: {args.recording} holds no world config; drawing the paper's default arena",
              file=sys.stderr)
    try:
        if args.animate:
            frames = render_animation(run, output, args.frames_per_minute, args.fps, dpi=args.dpi or 80)
            print(f"vchain render: wrote {output} ({frames} frames, {len(run.tracks)} robots)")
        else:
            render_picture(run, output, args.start, args.end, dpi=args.dpi or PICTURE_DPI)
            print(f"vchain render: wrote {output}")
    except OSError as exc:
        raise UsageError(f"cannot write {output}: {exc.strerror or exc}") from None
    return 0
