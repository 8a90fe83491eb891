"""`vchain render`: a recording as the paper draws its runs: the arena with its circuits and beacons, each
robot's ground-truth trajectory coloured by the circuit of the last target it reached (Figure 1), and the share
of time spent in each h:l state (Figure 2); or, with --animate, a GIF or MP4 of the robots moving.

The arena comes from the world's config the recorder keeps on `<ns>/world/config`; the trajectories from the
WorldState messages (2 Hz ground truth); the states and colours from the world's events. It draws what the
recording reader (tools/recording/reader.py) read; it reads no file itself.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.analysis.colours import CIRCUIT_HEX, NO_CIRCUIT_HEX
from tools.analysis.run_record import RunRecord
from tools.analysis.states import (Summary, composition_state, high_circuit, state_order, summarize, value_order,
                                   value_rank)
from world import protocol as wire
from world.protocol.scenario import SOURCE, Scenario

NS_PER_S = 1_000_000_000
GAP_SECONDS = 1.5            # a longer gap between two poses of a robot is not drawn as a line
NO_CIRCUIT_COLOUR = NO_CIRCUIT_HEX
CIRCUIT_COLOURS = CIRCUIT_HEX
MAX_FRAMES = 900
PICTURE_INCHES = (10.5, 4.9)   # a full-width figure in print, with fonts that stay readable there
PICTURE_DPI = 200
PNG_COLOURS = 128              # antialiased lines need no more; saves three quarters of the file
ANIMATION_SUFFIXES = (".gif", ".mp4")
CONTROLLER_NAMES = {"vc": "Q-learning (vacancy chain)", "random": "random", "static": "static"}



@dataclass
class Track:
    robot: str
    t: list[float] = field(default_factory=list)        # simulated seconds
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    circuit: list[int] = field(default_factory=list)    # of the last target reached; 0: none yet


@dataclass
class RunData:
    info: Any                           # the recording's RecordingInfo (tools.recording.reader)
    scenario: Scenario
    scenario_recorded: bool
    tracks: dict[str, Track]
    events: list
    values: tuple[float, ...]
    seed: int | None = None
    controllers: tuple[str, ...] = ()   # the robots' controllers, from their statuses

    @property
    def high_circuit(self) -> int:
        return high_circuit(self.values)

    @property
    def value_order(self) -> list[int]:
        return value_order(self.values, self.scenario.circuits)

    def rank(self, circuit: int) -> str:
        return value_rank(circuit, self.values or (0.0,) * self.scenario.circuits) + " value"


def run_data(info, record: RunRecord) -> RunData:
    """The arena, the trajectories and the events of a recording, from what the reader found in it: its
    RecordingInfo and its RunRecord read with states (a truncated one: up to its break)."""
    scenario, recorded = record.scenario()
    values = record.initial_values or tuple(scenario.referee.circuit_values)
    seed = record.seed if record.seed is not None else info.seed
    controllers = tuple(sorted({s.controller for s in record.statuses}))
    return RunData(info, scenario, recorded, tracks_of(record), record.events, values, seed, controllers)


def tracks_of(record: RunRecord) -> dict[str, Track]:
    """Each robot's ground-truth poses (its join pose first), with the circuit of the last target it had
    reached at each (0 before the first, and again after a removal)."""
    tracks: dict[str, Track] = {}
    last_circuit: dict[str, int] = {}
    events = sorted(record.events, key=lambda e: e.stamp_ns)   # stable: recorded order within a tick
    k = 0
    for state in record.states:
        while k < len(events) and events[k].stamp_ns <= state.stamp_ns:
            _apply_event(events[k], tracks, last_circuit)
            k += 1
        for robot, pose in zip(state.robot_ids, state.poses):
            _add_pose(tracks, robot, state.stamp_ns / NS_PER_S, pose, last_circuit.get(robot, 0))
    for event in events[k:]:
        _apply_event(event, tracks, last_circuit)
    for track in tracks.values():   # a join pose recorded after a later world state: keep time order
        if track.t != sorted(track.t):
            order = sorted(range(len(track.t)), key=track.t.__getitem__)
            for name in ("t", "x", "y", "theta", "circuit"):
                setattr(track, name, [getattr(track, name)[i] for i in order])
    return tracks


def _apply_event(event, tracks: dict[str, Track], last_circuit: dict[str, int]) -> None:
    if isinstance(event, wire.JoinEvent):   # where it starts (the first world state is 0.5 s later)
        _add_pose(tracks, event.robot_id, event.stamp_ns / NS_PER_S, event.pose, 0)
    elif isinstance(event, wire.ArrivalEvent):
        last_circuit[event.robot_id] = event.circuit
    elif isinstance(event, wire.RemovalEvent):
        last_circuit.pop(event.robot_id, None)


def _add_pose(tracks: dict[str, Track], robot: str, t: float, pose, circuit: int) -> None:
    track = tracks.setdefault(robot, Track(robot))
    if track.t and track.t[-1] == t:   # the world repeats its state at the end: keep the last one
        for series in (track.t, track.x, track.y, track.theta, track.circuit):
            series.pop()
    track.t.append(t)
    track.x.append(pose[0])
    track.y.append(pose[1])
    track.theta.append(pose[2])
    track.circuit.append(circuit)


# ---------------------------------------------------------------- drawing
def circuit_colour(circuit: int) -> str:
    return NO_CIRCUIT_COLOUR if circuit <= 0 else CIRCUIT_COLOURS[(circuit - 1) % len(CIRCUIT_COLOURS)]


def _closed_loop(walls) -> list[tuple[float, float]] | None:
    """The corners when the walls chain into one closed polygon (the solid block), else None."""
    if len(walls) < 3:
        return None
    points = [(walls[0][0], walls[0][1])]
    for (_, _, x2, y2), following in zip(walls, list(walls[1:]) + [walls[0]]):
        if (x2, y2) != (following[0], following[1]):
            return None
        points.append((x2, y2))
    return points[:-1]


def draw_arena(ax, run: RunData) -> None:
    """Walls, the solid block, beacons and the circuits as dashed arrows (the paper's Figure 1)."""
    from matplotlib.patches import FancyArrowPatch, Polygon, Rectangle

    scenario = run.scenario
    w, h = scenario.arena.width, scenario.arena.height
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, linewidth=3, edgecolor="0.15", zorder=4))
    walls = scenario.arena.walls
    block = _closed_loop(walls)
    if block is not None:
        ax.add_patch(Polygon(block, closed=True, facecolor="0.82", edgecolor="0.15", linewidth=2.5, zorder=3))
    else:
        for x1, y1, x2, y2 in walls:
            ax.plot([x1, x2], [y1, y2], color="0.15", linewidth=2.5, solid_capstyle="butt", zorder=3)
    for circuit in range(1, scenario.circuits + 1):
        colour = circuit_colour(circuit)
        sources, sinks = scenario.targets(circuit, SOURCE), scenario.targets(circuit, "sink")
        for source, sink in zip(sources, sinks):
            ax.add_patch(FancyArrowPatch((source.x, source.y), (sink.x, sink.y), arrowstyle="<|-|>",
                                         mutation_scale=16, linestyle=(0, (6, 4)), linewidth=1.4, color=colour,
                                         alpha=0.55, shrinkA=18, shrinkB=18, zorder=2))
    if block is not None:
        _label_corridors(ax, run, block)
    for beacon in scenario.beacons:
        colour = circuit_colour(beacon.circuit)
        marker = ">" if beacon.role == SOURCE else "s"
        ax.plot(beacon.x, beacon.y, marker=marker, markersize=11, color=colour, markeredgecolor="black",
                clip_on=False, zorder=6)
        inward = 1 if beacon.x < w / 2 else -1
        away = 1 if beacon.y > h / 2 else -1   # off the circuit's line, towards the outer wall
        ax.annotate(f"{beacon.role} {beacon.circuit}", (beacon.x, beacon.y), xytext=(10 * inward, 11 * away),
                    textcoords="offset points", ha="left" if inward > 0 else "right", va="center",
                    fontsize=9, color=colour, fontweight="bold", zorder=6,
                    bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.8))
    ax.set_xlim(-0.3, w + 0.3)
    ax.set_ylim(-0.3, h + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _label_corridors(ax, run: RunData, block: list[tuple[float, float]]) -> None:
    """Name each circuit's corridor on the edge of the block that faces it (the block is empty space)."""
    xs, ys = [x for x, _ in block], [y for _, y in block]
    scenario = run.scenario
    for circuit in range(1, scenario.circuits + 1):
        targets = scenario.targets(circuit, SOURCE) + scenario.targets(circuit, "sink")
        if not targets:
            continue
        y = sum(t.y for t in targets) / len(targets)
        if min(ys) <= y <= max(ys):
            continue   # a corridor beside the block, not above or below it: no room for a label
        above = y > max(ys)
        value = run.values[circuit - 1] if circuit - 1 < len(run.values) else float("nan")
        rank = "high" if circuit == run.high_circuit else "low"
        ax.text((min(xs) + max(xs)) / 2, max(ys) - 0.3 if above else min(ys) + 0.3,
                f"{'▲' if above else '▼'}  corridor of circuit {circuit}: {rank} value, r = {value:g}  "
                f"{'▲' if above else '▼'}", ha="center", va="top" if above else "bottom", fontsize=10,
                color=circuit_colour(circuit), fontweight="bold", zorder=4)


def _segments(track: Track, until: float | None = None, since: float | None = None):
    """Line segments of a track with the circuit at their start, skipping gaps (a robot away or removed)."""
    segments, circuits = [], []
    for i in range(1, len(track.t)):
        if until is not None and track.t[i] > until:
            break
        if since is not None and track.t[i - 1] < since:
            continue
        if track.t[i] - track.t[i - 1] > GAP_SECONDS:
            continue
        segments.append(((track.x[i - 1], track.y[i - 1]), (track.x[i], track.y[i])))
        circuits.append(track.circuit[i - 1])
    return segments, circuits


def draw_robot(ax, run: RunData, x: float, y: float, theta: float, circuit: int, label: str):
    """A robot's body coloured by its circuit, with a nose for its heading and its label; returns both artists."""
    from matplotlib.patches import Polygon

    length, width = run.scenario.robot.length, run.scenario.robot.width
    c, s = math.cos(theta), math.sin(theta)
    corners = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2 + 0.12, 0),
               (length / 2, width / 2), (-length / 2, width / 2)]   # a nose shows the heading
    points = [(x + c * px - s * py, y + s * px + c * py) for px, py in corners]
    body = ax.add_patch(Polygon(points, closed=True, facecolor=circuit_colour(circuit), edgecolor="black",
                                linewidth=1.0, zorder=7))
    text = ax.annotate(label, (x, y), xytext=(0, 12), textcoords="offset points", ha="center", fontsize=8,
                       fontweight="bold", zorder=8,
                       bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.7))
    return body, text


def _legend_handles(run: RunData, with_start: bool = True):
    from matplotlib.lines import Line2D

    handles = []
    for circuit in range(1, run.scenario.circuits + 1):
        value = run.values[circuit - 1] if circuit - 1 < len(run.values) else float("nan")
        rank = run.rank(circuit)
        handles.append(Line2D([], [], color=circuit_colour(circuit), linewidth=2.5,
                              label=f"last target on circuit {circuit} (r = {value:g}, {rank})"))
    handles.append(Line2D([], [], color=NO_CIRCUIT_COLOUR, linewidth=2.5, label="no target reached yet"))
    handles.append(Line2D([], [], linestyle="", marker=">", color="0.4", markeredgecolor="black", label="source"))
    handles.append(Line2D([], [], linestyle="", marker="s", color="0.4", markeredgecolor="black", label="sink"))
    if with_start:
        handles.append(Line2D([], [], linestyle="", marker="o", markerfacecolor="white", color="black",
                              label="start"))
        handles.append(Line2D([], [], linestyle="", marker="p", color="0.6", markeredgecolor="black",
                              label="final pose"))
    return handles


def _state_bars(summary: Summary) -> tuple[list[str], list[float], list[int]]:
    """States in the order the table prints them (largest group first), their shares, and group sizes."""
    shares = summary.state_shares()
    sizes = sorted({sum(map(int, s.split(":"))) for s in shares}, reverse=True) or []
    circuits = max((s.count(":") + 1 for s in shares), default=2)
    labels, heights, groups = [], [], []
    for size in sizes:
        for state in state_order(size, circuits):
            if circuits > 2 and not shares.get(state):   # of the many states of three or more circuits, those seen
                continue
            labels.append(state)
            heights.append(shares.get(state, 0.0))
            groups.append(size)
    return labels, heights, groups


def draw_histogram(ax, run: RunData, summary: Summary, robots_hint: int) -> list:
    """The share of assigned time per h:l state (the paper's Figure 2); returns the bars."""
    labels, heights, groups = _state_bars(summary)
    if not labels:
        labels, heights, groups = state_order(robots_hint), [0.0] * (robots_hint + 1), [robots_hint] * (robots_hint + 1)
    positions, x, previous = [], 0.0, None
    for group in groups:
        if previous is not None and group != previous:
            x += 0.8   # a gap between group sizes (after a breakdown)
        positions.append(x)
        x += 1.0
        previous = group
    colours = ["0.35" if len(set(groups)) == 1 or g == groups[0] else "0.6" for g in groups]
    bars = ax.bar(positions, heights, width=0.75, color=colours, edgecolor="black", zorder=3)
    for bar, value in zip(bars, heights):
        ax.annotate(f"{value:.1f}", (bar.get_x() + bar.get_width() / 2, bar.get_height()), xytext=(0, 2),
                    textcoords="offset points", ha="center", va="bottom", fontsize=8)
    many = labels and labels[0].count(":") > 1
    ax.set_xticks(positions, labels, rotation=90 if many else 0, fontsize=7 if many else None)
    ax.set_ylim(0, max(10.0, max(heights, default=0) * 1.3))   # room for the note at the top
    ax.grid(axis="y", color="0.9", zorder=0)
    if many:
        ax.set_xlabel("state: robots on circuits " + ", ".join(map(str, run.value_order)) + " (by value)")
    else:
        ax.set_xlabel(f"state h:l (h on circuit {run.high_circuit}, l on the other)")
    ax.set_ylabel("share of time [%]")
    return list(bars)


def _title(run: RunData) -> str:
    info = run.info
    robots = len(run.tracks) or len(info.robots)
    seed = f", seed {run.seed}" if run.seed is not None else ""
    cut = ", truncated recording" if not info.complete else ""
    kind = CONTROLLER_NAMES.get(run.controllers[0], run.controllers[0]) + " " if len(run.controllers) == 1 else ""
    return (f"{robots} {kind}robots, {_duration(info.duration_s)} simulated{seed}{cut} "
            f"({Path(info.path).name})")


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.2f} h"
    if seconds >= 120:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.0f} s"


def _window_text(summary: Summary, start_s: float, end_s: float | None, high: int = 1, circuits: int = 2) -> str:
    meaning = (f"h:l: h robots whose last target was on\nthe high-value circuit {high}, l on the low one\n"
               if circuits == 2 else "robots whose last target was on each\ncircuit, the most valuable first\n")
    window = (meaning
              + f"shares of {sum(summary.state_seconds.values()):.0f} s, from {start_s:g} s") + (
        f" to {end_s:g} s" if end_s is not None else " to the end")
    unassigned = summary.state_seconds.get("unassigned", 0.0)
    note = f"\nnot counted: {unassigned:.0f} s before every robot\nhad reached a target" if unassigned else ""
    return f"{window}{note}"


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(2.3, 1))
    return fig, fig.add_subplot(grid[0]), fig.add_subplot(grid[1])


def render_picture(run: RunData, output: Path, start_s: float = 0.0, end_s: float | None = None,
                   dpi: int = PICTURE_DPI) -> None:
    from matplotlib.collections import LineCollection

    fig, arena, histogram = _figure(*PICTURE_INCHES)
    draw_arena(arena, run)
    samples = sum(len(track.t) for track in run.tracks.values())
    alpha = 0.8 if samples < 1500 else 0.55 if samples < 15000 else 0.35   # dense runs stay readable
    for robot, track in sorted(run.tracks.items(), key=lambda item: wire.robot_index(item[0])):
        segments, circuits = _segments(track)
        arena.add_collection(LineCollection(segments, colors=[circuit_colour(c) for c in circuits],
                                            linewidths=1.2, alpha=alpha, zorder=5, capstyle="round"))
        arena.plot(track.x[0], track.y[0], marker="o", markersize=7, markerfacecolor="white",
                   markeredgecolor="black", zorder=7)
        draw_robot(arena, run, track.x[-1], track.y[-1], track.theta[-1], track.circuit[-1], robot)
    arena.legend(handles=_legend_handles(run), loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=3,
                 fontsize=8.5, frameon=False)
    arena.set_title("Trajectories (ground truth, coloured by the circuit of the last target reached)",
                    fontsize=11)
    summary = summarize(run.events, start_s=start_s, end_s=end_s)
    draw_histogram(histogram, run, summary, len(run.tracks))
    histogram.set_title("Time per state " + ("h:l" if run.scenario.circuits == 2 else "h:m:l"), fontsize=11)
    note = _window_text(summary, start_s, end_s, run.high_circuit, run.scenario.circuits)
    histogram.annotate(note, (0.02, 0.98), xycoords="axes fraction", va="top", fontsize=8, color="0.3", wrap=True)
    fig.suptitle(_title(run), fontsize=13, fontweight="bold")
    if not run.scenario_recorded:
        fig.text(0.01, 0.01, "arena: the paper's default (no world config in this recording)", fontsize=8,
                 color="tab:red")
    save_picture(fig, output, dpi)


def save_picture(fig, output: Path, dpi: int) -> None:
    """Save a figure; a PNG with a palette of PNG_COLOURS (a quarter of the bytes, the same look)."""
    if output.suffix.lower() != ".png":
        fig.savefig(output, dpi=dpi)
        return
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    with Image.open(buffer) as image:
        palette = image.convert("RGB").quantize(PNG_COLOURS, method=Image.Quantize.MEDIANCUT,
                                                dither=Image.Dither.NONE)
    palette.save(output, format="PNG", optimize=True)


def render_animation(run: RunData, output: Path, frames_per_minute: float = 6.0, fps: float = 8.0,
                     trail_s: float = 60.0, dpi: int = 80) -> int:
    """A GIF or MP4 (by the suffix) of the robots moving, with the time shares so far; returns the frame count."""
    from matplotlib.collections import LineCollection

    info = run.info
    first = info.start_s or 0.0
    last = info.end_s if info.end_s is not None else first
    step = 60.0 / frames_per_minute
    count = int((last - first) // step) + 1
    if count > MAX_FRAMES:
        step = (last - first) / (MAX_FRAMES - 1)
        count = MAX_FRAMES
    times = [first + i * step for i in range(count)]
    if times[-1] < last:
        times.append(last)
    fig, arena, histogram = _figure(12, 5.2)
    draw_arena(arena, run)
    arena.legend(handles=_legend_handles(run, with_start=False), loc="upper center",
                 bbox_to_anchor=(0.5, -0.11), ncols=3, fontsize=7.5, frameon=False)
    title = fig.suptitle("", fontsize=11, fontweight="bold")
    event_times = [e.stamp_ns for e in run.events]
    robots_hint = max(1, len(run.tracks))
    trails = LineCollection([], linewidths=1.2, alpha=0.6, zorder=5)
    arena.add_collection(trails)
    writer = animation_writer(output, fps)
    dynamic: list = []
    with writer.saving(fig, str(output), dpi):
        for t in times:
            for artist in dynamic:
                artist.remove()
            dynamic.clear()
            t_ns = int(t * NS_PER_S)
            # The shares so far: every event up to t, then a marker event at t that closes the interval.
            upto = run.events[:bisect_right(event_times, t_ns)] + [wire.RunEvent(t_ns, "frame", (), 0)]
            summary = summarize(upto)
            histogram.clear()
            draw_histogram(histogram, run, summary, robots_hint)
            histogram.set_title("Time per state so far", fontsize=10)
            segments, colours = [], []
            present: dict[str, int] = {}
            for robot, track in run.tracks.items():
                i = bisect_right(track.t, t) - 1
                if i < 0 or t - track.t[i] > GAP_SECONDS:
                    continue   # not in the run (yet, or any more)
                present[robot] = track.circuit[i]
                seg, circuits = _segments(track, until=t, since=t - trail_s)
                segments += seg
                colours += [circuit_colour(c) for c in circuits]
                dynamic.extend(draw_robot(arena, run, track.x[i], track.y[i], track.theta[i],
                                           track.circuit[i], robot))
            trails.set_segments(segments)
            trails.set_color(colours)
            state = composition_state(list(present.values()), run.value_order)
            title.set_text(f"{Path(info.path).name}: t = {_clock(t)} simulated, {len(present)} robots"
                           + (f", state {state}" if state else ""))
            writer.grab_frame()
            if fig.get_layout_engine() is not None:
                fig.set_layout_engine("none")   # laid out once, on the first frame: twice as fast after
    return len(times)


def animation_writer(output: Path, fps: float):
    """Pillow for a GIF; for an MP4 ffmpeg (H.264), the binary of the imageio-ffmpeg package or one on PATH."""
    from matplotlib.animation import FFMpegWriter, PillowWriter

    if output.suffix.lower() != ".mp4":
        return PillowWriter(fps=fps)
    import matplotlib

    matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg_binary()
    # yuv420p: the pixel format every player decodes; it needs even sizes, which the pad filter makes.
    return FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p",
                                                              "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])


def ffmpeg_binary() -> str | None:
    try:
        import imageio_ffmpeg
        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        import shutil
        return shutil.which("ffmpeg")


def _clock(seconds: float) -> str:
    minutes, s = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{s:02d}" if hours else f"{minutes}:{s:02d}"
